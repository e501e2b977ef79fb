"""Who may steer: the optional token, and the per-connection command throttle.

Watching is open; steering is not once a token is configured (``AGV_TWIN_TOKEN``). A REST call
that changes something (any method but GET, HEAD and OPTIONS) carries it as
``Authorization: Bearer <token>``; a WebSocket client presents it at connect (the same header,
``?token=<token>``, or a ``bearer.<token>`` entry in ``Sec-WebSocket-Protocol``) or in the
``token`` field of each command. Tokens are compared with :func:`hmac.compare_digest` (constant
time) and never logged or echoed.

The throttle is a token bucket per WebSocket connection: ``rate`` commands per second on
average, ``burst`` at once. A client over it gets ``429 slow down`` error frames (cheap: the
frame is not even parsed) and, after ``strikes`` of them in a row, is disconnected.
"""

import hmac
from typing import Any

from fastapi import FastAPI, Request
from fastapi.openapi.utils import get_openapi

from server.errors import ApiError

#: Methods that only read, and so need no token.
READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Prefix of the ``Sec-WebSocket-Protocol`` entry that carries the token.
PROTOCOL_PREFIX = "bearer."
#: The subprotocol the service answers with when a client offered it (browsers need an answer
#: to the protocols they offered; the token entry is never echoed back).
SUBPROTOCOL = "agv-twin"

#: The name of the security scheme in the OpenAPI document.
SCHEME = "steeringToken"


def token_matches(expected: str | None, given: str | None) -> bool:
    """Whether ``given`` is the token (always true when none is configured)."""
    if expected is None:
        return True
    if given is None:
        return False
    return hmac.compare_digest(expected.encode("utf-8"), given.encode("utf-8", "surrogatepass"))


def unauthorized(reason: str = "") -> ApiError:
    detail = "steering needs the token: send 'Authorization: Bearer <token>'"
    return ApiError(401, f"{detail}{f' ({reason})' if reason else ''}", kind="unauthorized")


def bearer(header: str | None) -> str | None:
    """The token of an ``Authorization: Bearer …`` header value."""
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" else None


async def require_token(request: Request) -> None:
    """A dependency of every REST route: writes need the token, reads do not. (It reads the
    header itself rather than through FastAPI's HTTPBearer, which would mark every route, the
    reads too, as secured in the OpenAPI document; :func:`document_security` says it right.)"""
    expected = request.app.state.token
    if expected is None or request.method in READ_METHODS:
        return
    header = request.headers.get("authorization")
    given = bearer(header)
    if given is None:
        raise unauthorized("none was sent" if header is None else "not a bearer token")
    if not token_matches(expected, given):
        raise unauthorized("the token sent is not the right one")


def document_security(app: FastAPI) -> None:
    """With a token configured, the OpenAPI document marks the writes (only) as needing it."""

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            document = get_openapi(
                title=app.title,
                version=app.version,
                description=app.description,
                routes=app.routes,
            )
            document.setdefault("components", {}).setdefault("securitySchemes", {})[SCHEME] = {
                "type": "http",
                "scheme": "bearer",
                "description": "The steering token (AGV_TWIN_TOKEN).",
            }
            for operations in document.get("paths", {}).values():
                for method, operation in operations.items():
                    if method.upper() not in READ_METHODS:
                        operation["security"] = [{SCHEME: []}]
            app.openapi_schema = document
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]


class TokenBucket:
    """``rate`` tokens per second, at most ``burst`` held; :meth:`take` spends one."""

    def __init__(self, rate: float, burst: int, now: float) -> None:
        self.rate = rate
        self.burst = float(burst)
        self.tokens = float(burst)
        self.stamp = now

    def take(self, now: float) -> bool:
        self.tokens = min(self.burst, self.tokens + (now - self.stamp) * self.rate)
        self.stamp = now
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False
