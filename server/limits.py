"""The request body limit and the REST write throttle, answered in the service's error shape.

A body whose declared length is over the limit is refused before it is read; a body sent
without a length (chunked) is counted as it arrives and refused once it passes the limit. Both
get a 413 with the usual JSON error body. (Raising an HTTPException from ``receive`` is what
lets FastAPI's body reader pass the refusal on instead of calling it a parse error.)

Writes (every method but GET, HEAD and OPTIONS) are throttled per client address with the same
token bucket as the WebSocket's commands: ``rate`` per second on average, ``burst`` at once; a
write over it gets a 429 with ``Retry-After`` before its body is read, and nothing changes.
Every write queues a command for the loop, and some (a path change) cost a build: without the
throttle, one client sending fifty at once starves every stream for seconds. The buckets are
kept for at most ``MAX_CLIENTS`` addresses (the least recently seen go first), so a spread of
source addresses cannot grow the service's memory.
"""

import math
import time
from collections import OrderedDict
from collections.abc import Callable

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.auth import READ_METHODS, TokenBucket
from server.errors import ErrorBody, FieldError

#: Client addresses whose write buckets are kept.
MAX_CLIENTS = 4096


class BodyTooLargeError(HTTPException):
    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {limit} bytes")


def _error_body(detail: str, kind: str) -> bytes:
    return (
        ErrorBody(detail=detail, errors=[FieldError(field="", reason=detail, type=kind)])
        .model_dump_json()
        .encode()
    )


async def _answer(send: Send, status: int, body: bytes, headers: list[tuple[bytes, bytes]]) -> None:
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *headers,
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


class BodySizeLimitMiddleware:
    """Refuse HTTP request bodies over ``max_bytes`` with a 413."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.max_bytes
        for name, value in scope.get("headers", ()):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > limit:
                    await self._refuse(send)
                    return
        received = 0

        async def counted() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > limit:
                    raise BodyTooLargeError(limit)
            return message

        await self.app(scope, counted, send)

    async def _refuse(self, send: Send) -> None:
        detail = str(BodyTooLargeError(self.max_bytes).detail)
        body = _error_body(detail, "body_too_large")
        await _answer(send, 413, body, [(b"connection", b"close")])


class WriteRateLimitMiddleware:
    """Refuse REST writes over a client's token bucket with a 429 and ``Retry-After``."""

    def __init__(
        self,
        app: ASGIApp,
        rate_hz: float,
        burst: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.app = app
        self.rate_hz = rate_hz
        self.burst = burst
        self._clock = clock
        self._buckets: OrderedDict[str, TokenBucket] = OrderedDict()

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope["method"] in READ_METHODS:
            await self.app(scope, receive, send)
            return
        client = scope.get("client")
        address = client[0] if client else ""
        now = self._clock()
        bucket = self._buckets.get(address)
        if bucket is None:
            bucket = TokenBucket(self.rate_hz, self.burst, now)
            self._buckets[address] = bucket
            if len(self._buckets) > MAX_CLIENTS:
                self._buckets.popitem(last=False)
        else:
            self._buckets.move_to_end(address)
        if bucket.take(now):
            await self.app(scope, receive, send)
            return
        wait_s = (1.0 - bucket.tokens) / self.rate_hz
        detail = (
            f"too many writes: at most {self.rate_hz:g} per second on average and "
            f"{self.burst} at once per client; nothing changed, retry in {wait_s:.2f} s"
        )
        body = _error_body(detail, "rate_limited")
        await _answer(send, 429, body, [(b"retry-after", str(math.ceil(wait_s)).encode())])
