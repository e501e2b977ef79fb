"""Clients that misbehave at the transport level: they vanish mid-frame, mid-handshake, or
reconnect in a tight loop. The service notices each one, forgets it, and goes on."""

import asyncio
import os
import socket
import struct
from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest

from tests.server.conftest import LiveServer, wait_for
from tests.server.procs import own_live_server
from tests.server.test_live import stalled_client
from tests.server.wsclient import Stream, connect

#: How many times each misbehaviour is repeated.
ROUNDS = 50


@pytest.fixture(scope="module")
def live() -> Iterator[LiveServer]:
    """A server of this module's own: what these clients leave behind stays here."""
    with own_live_server() as server:
        yield server


def _address(base: str) -> tuple[str, int]:
    parts = urlsplit(base)
    return parts.hostname or "127.0.0.1", parts.port or 80


def _clients(live: LiveServer) -> int:
    clients: int = live.get("/healthz")["stream"]["clients"]
    return clients


def _healthy_and_answering(live: LiveServer) -> None:
    async def body() -> None:
        async with connect(live.ws_url) as ws:
            stream = Stream(ws)
            await stream.telemetry()
            assert (await stream.command("set_speed", {"speed": 1.0}))["type"] == "ack"

    asyncio.run(body())
    assert live.get("/healthz")["status"] == "ok"


def test_clients_that_vanish_mid_frame_or_mid_handshake(live: LiveServer) -> None:
    before = _clients(live)
    host, port = _address(live.base)
    for i in range(ROUNDS):
        if i % 2:
            sock = stalled_client(live.base)  # handshake done
            # A masked text frame that announces 1000 bytes and sends 10, then the client goes.
            header = bytes([0x81, 0x80 | 126]) + struct.pack("!H", 1000) + os.urandom(4)
            sock.sendall(header + b"x" * 10)
        else:
            sock = socket.create_connection((host, port))
            sock.sendall(b"GET /ws/telemetry HTTP/1.1\r\nHost: x\r\nUpgrade: websock")
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
        sock.close()  # a reset, not a polite close
    wait_for(lambda: _clients(live) <= before, what="the vanished clients to be forgotten")
    _healthy_and_answering(live)


def test_a_client_that_reconnects_in_a_tight_loop(live: LiveServer) -> None:
    before = _clients(live)

    async def body() -> None:
        for _ in range(ROUNDS * 2):
            async with connect(live.ws_url) as ws:
                assert "hello" in await asyncio.wait_for(ws.recv(), 20)

    asyncio.run(body())
    wait_for(lambda: _clients(live) <= before, what="the reconnecting client to be forgotten")
    health = live.get("/healthz")
    assert health["status"] == "ok" and health["stream"]["stalled"] == 0
    _healthy_and_answering(live)


def test_many_clients_that_never_read_are_dropped_behind_not_queued(live: LiveServer) -> None:
    socks = [stalled_client(live.base) for _ in range(10)]
    try:
        wait_for(lambda: live.get("/healthz")["stream"]["stalled"] >= 10, what="10 stalled")
        _healthy_and_answering(live)
    finally:
        for sock in socks:
            sock.close()
    wait_for(lambda: live.get("/healthz")["stream"]["stalled"] == 0, what="stalled ones gone")
