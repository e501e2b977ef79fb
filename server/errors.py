"""Errors as the clients see them: one shape for REST bodies and WebSocket error frames.

Every refusal names the field and the reason::

    {"detail": "waypoints.2: waypoints 1 and 2 repeat the same point ...",
     "errors": [{"field": "waypoints.2", "reason": "...", "type": "value_error"}]}

The offending input is never echoed back: a refused body may be a megabyte of points.
"""

from collections.abc import Iterable, Sequence
from typing import Any

from pydantic import BaseModel, Field
from pydantic_core import ErrorDetails

#: How many field errors the one-line ``detail`` spells out before it says "and N more".
DETAIL_ERRORS = 3
#: Field errors listed at most in one answer.
MAX_ERRORS = 50
#: The error kind of a refusal that concerns no one field, by HTTP status.
KINDS = {
    400: "bad_frame",
    404: "not_found",
    409: "conflict",
    413: "too_large",
    422: "invalid",
    500: "internal",
    503: "unavailable",
}


class FieldError(BaseModel):
    """One reason an input was refused."""

    field: str = Field(description="Dotted path of the offending field ('' for the whole input).")
    reason: str = Field(description="What is wrong with it.")
    type: str = Field(description="A machine-readable error kind (pydantic's, or the service's).")


class ErrorBody(BaseModel):
    """The body of every 4xx/5xx answer of the REST API."""

    detail: str = Field(description="One line: the first errors as 'field: reason'.")
    errors: list[FieldError] = Field(default_factory=list, description="Every field error.")


class ApiError(Exception):
    """A refusal with an HTTP status, raised by the command layer and the loop."""

    def __init__(
        self,
        status: int,
        detail: str | None = None,
        errors: Sequence[FieldError] = (),
        kind: str | None = None,
    ) -> None:
        self.status = status
        self.errors = list(errors)[:MAX_ERRORS]
        self.detail = detail if detail is not None else summarize(self.errors)
        if not self.errors:
            # Every answer lists at least one error, so clients need to read only one place.
            kind = kind or KINDS.get(status, f"http_{status}")
            self.errors = [FieldError(field="", reason=self.detail, type=kind)]
        super().__init__(self.detail)

    def body(self) -> ErrorBody:
        return ErrorBody(detail=self.detail, errors=self.errors)


def summarize(errors: Sequence[FieldError]) -> str:
    """The one-line ``detail`` of a list of field errors."""
    if not errors:
        return "invalid input"
    parts = [f"{e.field}: {e.reason}" if e.field else e.reason for e in errors[:DETAIL_ERRORS]]
    more = len(errors) - DETAIL_ERRORS
    if more > 0:
        parts.append(f"and {more} more")
    return "; ".join(parts)


def field_name(loc: Iterable[int | str], drop: Sequence[str] = ()) -> str:
    """A pydantic location as a dotted field path, without leading parts named in ``drop``."""
    parts = [str(p) for p in loc]
    while parts and parts[0] in drop:
        parts.pop(0)
    return ".".join(parts)


def _reason(error: ErrorDetails | dict[str, Any]) -> str:
    msg = str(error.get("msg", "invalid"))
    # A ValueError raised in a validator reads "Value error, <message>": the message is enough.
    for prefix in ("Value error, ", "Assertion failed, "):
        if msg.startswith(prefix):
            msg = msg[len(prefix) :]
    ctx = error.get("ctx") or {}
    if error.get("type") == "json_invalid" and "error" in ctx:
        msg = f"the body is not valid JSON ({ctx['error']})"
    return msg


def from_pydantic(
    errors: Iterable[ErrorDetails | dict[str, Any]],
    prefix: str = "",
    drop: Sequence[str] = ("body",),
    default_field: str = "",
) -> list[FieldError]:
    """Field errors from pydantic's (or FastAPI's) error list.

    ``prefix`` is put before every field (``args`` for a WebSocket command); ``default_field``
    names errors that pydantic reports for the whole model (a model validator's).
    """
    out: list[FieldError] = []
    for error in errors:
        loc = error.get("loc", ())
        name = field_name(loc, drop)
        if error.get("type") == "json_invalid" or not name:
            name = default_field
        if prefix:
            name = f"{prefix}.{name}" if name else prefix
        out.append(FieldError(field=name, reason=_reason(error), type=str(error.get("type"))))
        if len(out) >= MAX_ERRORS:
            break
    return out
