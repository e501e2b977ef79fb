"""Running the app under uvicorn with the service's settings.

The listening socket is made here rather than by uvicorn so that its send buffer can be set:
Linux hands the listener's buffer sizes to every connection it accepts.
"""

import asyncio
import contextlib
import logging
import re
import signal
import socket
import time
from collections.abc import Iterator
from types import FrameType

import h11
import uvicorn
from fastapi import FastAPI
from uvicorn.protocols.http.h11_impl import H11Protocol

from server.app import create_app
from server.collector import freeze_long_lived
from server.settings import ServerSettings

log = logging.getLogger(__name__)

#: Longest wait, at shutdown, for the WebSocket clients to answer the service's close frame
#: (1001, going away) before uvicorn closes what is left.
CLOSE_CLIENTS_S = 0.5

#: The WebSocket protocol layer closes a connection on a frame this many times the command
#: limit; frames between the two limits get an error frame and the connection stays open.
PROTOCOL_SIZE_FACTOR = 16


def head_deadline_protocol(seconds: float) -> type[H11Protocol]:
    """uvicorn's h11 protocol with a deadline on each request's head.

    uvicorn times out idle keep-alive connections, but a client that sends a head one byte at a
    time (slowloris) is held for as long as it likes: here the head must be complete within
    ``seconds`` of the connection, or of the first byte of a later request on it."""

    class HeadDeadlineProtocol(H11Protocol):
        _head_timer: asyncio.TimerHandle | None = None

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._head_timer = self.loop.call_later(seconds, self._head_overdue)

        def data_received(self, data: bytes) -> None:
            if self._head_timer is None and self.conn.their_state is h11.IDLE:
                self._head_timer = self.loop.call_later(seconds, self._head_overdue)
            super().data_received(data)
            # Past IDLE, h11 has parsed the head (a WebSocket upgrade hands the transport on).
            if self._head_timer is not None and self.conn.their_state is not h11.IDLE:
                self._head_timer.cancel()
                self._head_timer = None

        def connection_lost(self, exc: Exception | None) -> None:
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None
            super().connection_lost(exc)

        def _head_overdue(self) -> None:
            self._head_timer = None
            if self.conn.their_state is h11.IDLE and not self.transport.is_closing():
                self.transport.close()

    return HeadDeadlineProtocol


def uvicorn_config(settings: ServerSettings) -> uvicorn.Config:
    return uvicorn.Config(
        create_app(settings),
        host=settings.host,
        port=settings.api_port,
        log_level=settings.log_level,
        # h11 bounds the request head as it arrives (httptools, uvicorn's other choice, reads
        # a header of any size before the app can refuse it).
        http=head_deadline_protocol(settings.header_timeout_s),
        h11_max_incomplete_event_size=settings.max_header_bytes,
        timeout_keep_alive=settings.keep_alive_timeout_s,
        limit_concurrency=settings.max_connections,
        ws_max_size=settings.ws_max_message_bytes * PROTOCOL_SIZE_FACTOR,
        # A shutdown should not wait on clients that stopped reading.
        timeout_graceful_shutdown=settings.shutdown_timeout_s,  # type: ignore[arg-type]
    )


class RedactTokens(logging.Filter):
    """Masks ``token=…`` in log lines: uvicorn logs a WebSocket's URL, query string included,
    and a client may put the steering token there (``/ws/telemetry?token=…``)."""

    PATTERN = re.compile(r"(token=)[^&\s\"']+", re.IGNORECASE)

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        if "token=" in message.lower():
            record.msg, record.args = self.PATTERN.sub(r"\1***", message), ()
        return True


def redact_tokens_in_logs() -> None:
    """Install :class:`RedactTokens` on uvicorn's loggers (after uvicorn set them up)."""
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access"):
        logger = logging.getLogger(name)
        if not any(isinstance(f, RedactTokens) for f in logger.filters):
            logger.addFilter(RedactTokens())


class TwinServer(uvicorn.Server):
    """uvicorn, with the WebSocket clients told first that the service goes away (close code
    1001): uvicorn itself would close them with 1012 (service restart) before the app's
    lifespan ends."""

    #: Monotonic time of the signal that asked for the shutdown (None before one).
    stop_requested: float | None = None

    async def startup(self, sockets: list[socket.socket] | None = None) -> None:
        await super().startup(sockets)
        # What the lifespan made (the twin's compiled kernels, the app's routes, the scene)
        # lives as long as the process, like the imports frozen before it started.
        freeze_long_lived()

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        if self.stop_requested is None:
            self.stop_requested = time.monotonic()
        super().handle_exit(sig, frame)

    async def shutdown(self, sockets: list[socket.socket] | None = None) -> None:
        started = self.stop_requested if self.stop_requested is not None else time.monotonic()
        try:
            await self._close_all(sockets)
        finally:
            # What the service's own work took, from the signal to the last socket closed and
            # the loop, the scene and the lifespan stopped (the interpreter's exit follows).
            # On uvicorn's logger, which is set up with the service's log level.
            logging.getLogger("uvicorn.error").info(
                "shut down in %.2f s", time.monotonic() - started
            )

    async def _close_all(self, sockets: list[socket.socket] | None) -> None:
        for server in self.servers:
            server.close()  # no new connections meanwhile (uvicorn's own shutdown repeats it)
        app = self.config.app
        runtime = getattr(app.state, "runtime", None) if isinstance(app, FastAPI) else None
        if runtime is not None:
            runtime.hub.close_all()
            deadline = time.monotonic() + CLOSE_CLIENTS_S
            while runtime.hub.sockets and time.monotonic() < deadline:
                await asyncio.sleep(0.01)
        # A client that has not read for that long would hold its connection open until the
        # graceful timeout (its close frame waits behind a full buffer): reset it instead.
        stalled = 0
        for connection in list(self.server_state.connections):
            transport = getattr(connection, "transport", None)
            if transport is not None and transport.get_write_buffer_size() > 0:
                transport.abort()
                stalled += 1
        if stalled:
            log.info("reset %d client(s) that stopped reading", stalled)
        await super().shutdown(sockets)

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        # uvicorn re-raises the signal that stopped it once it is done; a Ctrl-C would then
        # end in a KeyboardInterrupt traceback. The shutdown was clean: exit normally.
        with super().capture_signals():
            try:
                yield
            finally:
                captured = getattr(self, "_captured_signals", None)
                if captured:
                    log.info("stopped by %s", signal.Signals(captured[-1]).name)
                    captured.clear()


def listening_socket(settings: ServerSettings) -> socket.socket:
    """The bound, listening socket of the service."""
    family, kind, proto, _name, address = socket.getaddrinfo(
        settings.host, settings.api_port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
    )[0]
    sock = socket.socket(family, kind, proto)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if settings.socket_send_buffer_bytes:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, settings.socket_send_buffer_bytes)
    sock.bind(address)
    sock.listen(2048)
    sock.set_inheritable(True)
    return sock


def addresses(settings: ServerSettings) -> dict[str, str]:
    """Where to point a browser or a client."""
    base = f"{settings.host}:{settings.api_port}"
    built = (settings.static_dir / "index.html").is_file()
    return {
        "dashboard": f"http://{base}/" + ("" if built else " (no dashboard built yet)"),
        "api": f"http://{base}/api",
        "docs": f"http://{base}/docs",
        "telemetry": f"ws://{base}/ws/telemetry",
        "viser": f"http://{settings.host}:{settings.viser_port}/"
        if settings.scene
        else "(off: --no-scene)",
    }


def serve(settings: ServerSettings) -> None:
    """Run until interrupted."""
    config = uvicorn_config(settings)
    redact_tokens_in_logs()
    sock = listening_socket(settings)
    # What is imported by now (the app, the twin, numba, pydantic: some 120 000 objects) lives
    # as long as the process. Frozen out of the collector's generations, it is no longer
    # traversed by each full collection, which a new twin's objects set off and which stops
    # every thread, the streams included: 150-200 ms on a 2-core machine, 24 ms after.
    freeze_long_lived()
    try:
        TwinServer(config).run(sockets=[sock])
    finally:
        sock.close()
