"""What the routers share: the documented error answers."""

from typing import Any

from server.errors import ErrorBody

#: The error answers a command endpoint can give, for the OpenAPI document.
COMMAND_ERRORS: dict[int | str, dict[str, Any]] = {
    401: {"model": ErrorBody, "description": "A token is configured and was not sent, or wrong."},
    409: {"model": ErrorBody, "description": "Not possible in the current state."},
    413: {"model": ErrorBody, "description": "The body is larger than the limit."},
    422: {"model": ErrorBody, "description": "Invalid input: the field and the reason."},
    429: {
        "model": ErrorBody,
        "description": "Too many writes from this client; nothing changed (see Retry-After).",
    },
    503: {"model": ErrorBody, "description": "The simulation loop is not running or busy."},
}
