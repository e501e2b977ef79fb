"""The request body limit, answered in the service's error shape.

A body whose declared length is over the limit is refused before it is read; a body sent
without a length (chunked) is counted as it arrives and refused once it passes the limit. Both
get a 413 with the usual JSON error body. (Raising an HTTPException from ``receive`` is what
lets FastAPI's body reader pass the refusal on instead of calling it a parse error.)
"""

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from server.errors import ErrorBody, FieldError


class BodyTooLargeError(HTTPException):
    def __init__(self, limit: int) -> None:
        super().__init__(413, f"the request body is larger than the limit of {limit} bytes")


def _body(limit: int) -> bytes:
    error = BodyTooLargeError(limit)
    return (
        ErrorBody(
            detail=str(error.detail),
            errors=[FieldError(field="", reason=str(error.detail), type="body_too_large")],
        )
        .model_dump_json()
        .encode()
    )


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
        body = _body(self.max_bytes)
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})
