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
from typing import Annotated

from fastapi import Depends, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.errors import ApiError

#: Methods that only read, and so need no token.
READ_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
#: Prefix of the ``Sec-WebSocket-Protocol`` entry that carries the token.
PROTOCOL_PREFIX = "bearer."
#: The subprotocol the service answers with when a client offered it (browsers need an answer
#: to the protocols they offered; the token entry is never echoed back).
SUBPROTOCOL = "agv-twin"

_bearer = HTTPBearer(
    auto_error=False,
    description="The steering token (AGV_TWIN_TOKEN); needed only by calls that change something.",
)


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


async def require_token(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """A dependency of every REST route: writes need the token, reads do not."""
    expected = request.app.state.token
    if expected is None or request.method in READ_METHODS:
        return
    if credentials is None:
        raise unauthorized("none was sent")
    if not token_matches(expected, credentials.credentials):
        raise unauthorized("the token sent is not the right one")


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
