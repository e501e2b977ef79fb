"""``/ws/telemetry``: the frames out, the commands in.

On connection the client gets a ``hello`` frame, then every telemetry, nail and event frame the
loop publishes (through its own bounded buffer, see :mod:`server.hub`). Each text frame it sends
is one command, answered by an ``ack`` or an ``error`` frame with the command's id. A frame that
cannot be a command (binary, too large, not JSON, not an object, wrong shape, unknown name,
invalid arguments) gets an ``error`` frame; the connection stays open and nothing changes.

With a steering token configured (:mod:`server.auth`), a connection that presented it at connect
may command; one that did not must put it in each command's ``token`` field, or the command gets
an error frame with code 401. A wrong token at connect refuses the connection (close 1008). A
client that sends faster than its token bucket allows gets ``429`` error frames and, if it keeps
on, is disconnected with close code 1008 (policy violation).
"""

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Mapping
from typing import Any

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from starlette.websockets import WebSocketState

from server import commands
from server.auth import (
    PROTOCOL_PREFIX,
    SUBPROTOCOL,
    TokenBucket,
    bearer,
    token_matches,
    unauthorized,
)
from server.collector import build_in_thread
from server.deps import Runtime
from server.errors import ApiError, FieldError, from_pydantic
from server.hub import ChannelClosedError, ClientChannel
from server.schemas import (
    MAX_ID_CHARS,
    WS_SCHEMA_VERSION,
    AckFrame,
    ErrorFrame,
    HelloFrame,
    dumps,
)
from server.version import VERSION

log = logging.getLogger(__name__)

router = APIRouter(tags=["websocket"])

#: Close code sent to clients when the service shuts down ("going away").
GOING_AWAY = 1001
#: Close code for a client that broke the rules (a wrong token, a command flood).
POLICY_VIOLATION = 1008
#: Longest wait for a close frame to go out.
CLOSE_TIMEOUT_S = 1.0


class _Envelope(BaseModel):
    """A command frame before its arguments are looked at."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    type: str
    id: Any = None  # checked by _usable_id, for a plainer message than a union's
    name: str = Field(max_length=64)
    args: dict[str, Any] | None = None
    token: str | None = Field(None, max_length=512)


def error_frame(command_id: Any, exc: ApiError) -> ErrorFrame:
    return ErrorFrame(
        type="error", id=command_id, code=exc.status, detail=exc.detail, errors=exc.errors
    )


def _usable_id(value: Any) -> bool:
    """Whether an answer can carry this id (so that even a refusal names its command)."""
    if value is None:
        return True
    if isinstance(value, str):
        return len(value) <= MAX_ID_CHARS
    return isinstance(value, int) and not isinstance(value, bool) and -(2**63) <= value < 2**63


async def answer(
    runtime: Runtime, message: Mapping[str, Any], authorized: bool = True
) -> AckFrame | ErrorFrame:
    """The ack or error frame for one received WebSocket message (``authorized``: whether the
    connection presented the token at connect, or none is needed)."""
    text = message.get("text")
    if text is None:
        return error_frame(
            None, ApiError(400, "binary frames are not accepted: send commands as JSON text")
        )
    limit = runtime.settings.ws_max_message_bytes
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > limit:
        return error_frame(
            None, ApiError(413, f"a frame of {size} bytes exceeds the limit of {limit} bytes")
        )
    try:
        data = json.loads(text)
    except (ValueError, RecursionError) as exc:
        return error_frame(None, ApiError(400, f"the frame is not valid JSON ({exc})"))
    if not isinstance(data, dict):
        return error_frame(
            None,
            ApiError(400, f"a command must be a JSON object, not {type(data).__name__}"),
        )
    command_id = data.get("id")
    if not _usable_id(command_id):
        return error_frame(
            None,
            ApiError(
                422,
                errors=[
                    FieldError(
                        field="id",
                        reason=f"must be a string of at most {MAX_ID_CHARS} characters, "
                        "a 64-bit integer or null",
                        type="id_type",
                    )
                ],
            ),
        )
    try:
        envelope = _Envelope.model_validate(data)
    except ValidationError as exc:
        return error_frame(command_id, ApiError(422, errors=from_pydantic(exc.errors(), drop=())))
    if envelope.type != "command":
        return error_frame(
            command_id,
            ApiError(
                422,
                errors=[
                    FieldError(
                        field="type",
                        reason=f"expected 'command', got {envelope.type[:40]!r}",
                        type="literal_error",
                    )
                ],
            ),
        )
    if not authorized and not token_matches(runtime.settings.token_value, envelope.token):
        reason = (
            "none was sent" if envelope.token is None else "the token sent is not the right one"
        )
        refusal = unauthorized(reason)
        refusal.detail = (
            "steering needs the token: present it at connect (Authorization: Bearer, "
            f"?token=, or a 'bearer.<token>' subprotocol) or in the command's 'token' field ({reason})"
        )
        refusal.errors[0].reason = refusal.detail
        return error_frame(command_id, refusal)
    try:
        # Parsing reads a scenario's nail map and checks a whole configuration: for a large
        # map, tens of milliseconds of Python kept off the event loop's thread (and the streams).
        command = await build_in_thread(commands.parse, envelope.name, envelope.args)
        result = await runtime.loop.submit(command)
    except ApiError as exc:
        return error_frame(command_id, exc)
    return AckFrame(
        type="ack",
        id=command_id,
        name=envelope.name,
        result=result.model_dump(mode="json") if isinstance(result, BaseModel) else result,
    )


async def _close(websocket: WebSocket, code: int = 1000) -> None:
    """Close politely if the client is still there, without waiting long on one that stopped
    reading (its close frame could wait behind a full send buffer)."""
    if (
        websocket.client_state == WebSocketState.CONNECTED
        and websocket.application_state == WebSocketState.CONNECTED
    ):
        with contextlib.suppress(Exception):
            await asyncio.wait_for(websocket.close(code), CLOSE_TIMEOUT_S)


async def _pump(websocket: WebSocket, channel: ClientChannel) -> None:
    """Write the channel's frames to the socket, for as long as both last."""
    try:
        while True:
            text = await channel.get()
            channel.sending_since = time.monotonic()
            await websocket.send_text(text)
            channel.sending_since = None
            channel.sent += 1
    except ChannelClosedError:
        await _close(websocket, channel.close_code)
    except Exception as exc:  # the client went away mid-send
        log.debug("client %d: send failed: %r", channel.client_id, exc)


def _connect_token(websocket: WebSocket) -> tuple[str | None, list[str]]:
    """The token a client presented at connect (if any) and the subprotocols it offered."""
    offered = [
        p.strip()
        for p in websocket.headers.get("sec-websocket-protocol", "").split(",")
        if p.strip()
    ]
    token = bearer(websocket.headers.get("authorization"))
    if token is None:
        token = websocket.query_params.get("token")
    if token is None:
        for protocol in offered:
            if protocol.startswith(PROTOCOL_PREFIX):
                token = protocol[len(PROTOCOL_PREFIX) :]
    return token, offered


def _throttled(strikes: int) -> ErrorFrame:
    return error_frame(
        None,
        ApiError(
            429,
            f"429 slow down: too many commands; this frame was ignored ({strikes} in a row)",
            kind="rate_limited",
        ),
    )


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket) -> None:
    runtime: Runtime = websocket.app.state.runtime
    settings = runtime.settings
    given, offered = _connect_token(websocket)
    expected = settings.token_value
    if given is not None and not token_matches(expected, given):
        # Refused before the handshake completes: the client sees a 403.
        await websocket.close(POLICY_VIOLATION)
        return
    authorized = expected is None or given is not None
    await websocket.accept(subprotocol=SUBPROTOCOL if SUBPROTOCOL in offered else None)
    hub = runtime.hub
    hub.sockets += 1
    try:
        await _session(websocket, runtime, authorized)
    finally:
        hub.sockets -= 1


async def _session(websocket: WebSocket, runtime: Runtime, authorized: bool) -> None:
    settings = runtime.settings
    hub = runtime.hub
    loop = runtime.loop
    channel = hub.connect()
    hub.send_to(
        channel,
        dumps(
            HelloFrame(
                type="hello",
                schema_version=WS_SCHEMA_VERSION,
                server_version=VERSION,
                twins=loop.twin_names,
                stream_rate_hz=runtime.settings.stream_rate_hz,
                last_event_id=loop.last_event_id,
                status=loop.status(),
            )
        ),
    )
    pump = asyncio.create_task(_pump(websocket, channel))
    bucket = TokenBucket(settings.ws_command_rate_hz, settings.ws_command_burst, time.monotonic())
    strikes = 0
    close_code = 1000
    try:
        while not pump.done():
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            if not bucket.take(time.monotonic()):
                strikes += 1
                if strikes >= settings.ws_flood_strikes:
                    log.warning("client %d: command flood, disconnected", channel.client_id)
                    close_code = POLICY_VIOLATION
                    break
                hub.send_to(channel, dumps(_throttled(strikes)))
                continue
            if bucket.tokens >= bucket.burst - 1:
                strikes = 0  # it slowed down long enough for the bucket to fill again
            reply = await answer(runtime, message, authorized)
            hub.send_to(channel, dumps(reply))
    except (WebSocketDisconnect, RuntimeError):
        pass  # the client is gone; receive() after a close raises RuntimeError
    finally:
        if close_code == POLICY_VIOLATION:
            # Let the pump deliver what is queued (the 429s) and close with the code.
            channel.close_code = close_code
            hub.disconnect(channel)
            await asyncio.wait({pump}, timeout=CLOSE_TIMEOUT_S)
        hub.disconnect(channel)
        pump.cancel()
        await asyncio.wait({pump})
        await _close(websocket, close_code)
