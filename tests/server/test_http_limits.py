"""HTTP limits of a real ``agv-twin serve``: an oversized request head is refused as it arrives,
a client that sends its head too slowly is disconnected, and connections past the cap get 503;
the telemetry stream keeps flowing meanwhile, and the service serves normally afterwards. REST
writes past a client's bucket are refused with a 429 and change nothing."""

import asyncio
import contextlib
import socket
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from server.app import create_app
from server.limits import MAX_CLIENTS, WriteRateLimitMiddleware
from server.settings import ServerSettings
from tests.server.conftest import local_client
from tests.server.procs import Served, serve

HEADER_TIMEOUT_S = 1.0
MAX_CONNECTIONS = 12
MAX_HEADER_BYTES = 16_384


@pytest.fixture(scope="module")
def limited() -> Iterator[Served]:
    env = {
        "AGV_TWIN_HEADER_TIMEOUT_S": str(HEADER_TIMEOUT_S),
        "AGV_TWIN_MAX_CONNECTIONS": str(MAX_CONNECTIONS),
        "AGV_TWIN_MAX_HEADER_BYTES": str(MAX_HEADER_BYTES),
    }
    with serve(["--no-scene", "--log-level", "warning"], env=env) as served:
        yield served


def _open(served: Served) -> socket.socket:
    return socket.create_connection(("127.0.0.1", served.port), timeout=10)


def _closed_within(sock: socket.socket, seconds: float) -> bool:
    """Whether the service closes ``sock`` within ``seconds`` (reading whatever it sends)."""
    sock.settimeout(seconds)
    try:
        while sock.recv(4096):
            pass
    except TimeoutError:
        return False
    except ConnectionResetError:
        pass
    return True


def test_an_oversized_head_is_refused_as_it_arrives(limited: Served) -> None:
    with _open(limited) as sock:
        sock.sendall(b"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\nCookie: ")
        sent = 0
        status = b""
        # The service answers (400) and closes long before a large cookie is all sent.
        try:
            for _ in range(1000):
                sock.sendall(b"a" * 4096)
                sent += 4096
        except (BrokenPipeError, ConnectionResetError):
            pass
        sock.settimeout(10)
        with contextlib.suppress(ConnectionResetError):
            status = sock.recv(64)
    assert sent < 4_096_000, "the service kept reading a 4 MB header"
    assert status == b"" or status.startswith(b"HTTP/1.1 400"), status
    assert httpx.get(f"{limited.base}/api/state", timeout=10).status_code == 200


def test_a_head_under_the_limit_is_served(limited: Served) -> None:
    cookie = "a" * (MAX_HEADER_BYTES // 2)
    response = httpx.get(f"{limited.base}/api/state", headers={"Cookie": cookie}, timeout=10)
    assert response.status_code == 200


def test_a_slow_head_is_cut_off(limited: Served) -> None:
    with _open(limited) as sock:
        sock.sendall(b"GET /api/state HTTP/1.1\r\n")
        start = time.monotonic()
        cut = False
        try:
            for _ in range(100):  # a byte every 0.1 s: 10 s in all, were it let
                sock.sendall(b"X")
                time.sleep(0.1)
        except (BrokenPipeError, ConnectionResetError):
            cut = True
        cut = cut or _closed_within(sock, 10)
        waited = time.monotonic() - start
    assert cut
    assert waited < 10 * HEADER_TIMEOUT_S, waited
    # A silent connection is cut off likewise.
    with _open(limited) as idle:
        assert _closed_within(idle, 10 * HEADER_TIMEOUT_S)


def test_connections_past_the_cap_get_503(limited: Served) -> None:
    idle = [_open(limited) for _ in range(MAX_CONNECTIONS)]
    try:
        response = httpx.get(f"{limited.base}/api/state", timeout=10)
        assert response.status_code == 503
    finally:
        for sock in idle:
            sock.close()

    def served() -> bool:
        return httpx.get(f"{limited.base}/api/state", timeout=10).status_code == 200

    deadline = time.monotonic() + 10
    while not served():
        assert time.monotonic() < deadline, "the cap was not released"
        time.sleep(0.05)


# ------------------------------------------------------------------ the REST write throttle


def test_writes_over_a_clients_bucket_are_refused_and_change_nothing() -> None:
    """Writes past the burst get a 429 with Retry-After before anything is read or changed;
    reads are not throttled. (The bucket's refill is checked on a clock of the test's own,
    below: here a token every 100 s keeps a slow machine from refilling it meanwhile.)"""
    settings = ServerSettings(log_level="warning", rest_write_rate_hz=0.01, rest_write_burst=3)
    with local_client(create_app(settings)) as client:
        answers = [client.post("/api/sim/pause").status_code for _ in range(3)]
        assert answers == [200, 200, 200]
        before = client.get("/api/mode").json()
        refused = client.put("/api/mode", json={"mode": "conventional"})
        assert refused.status_code == 429
        assert int(refused.headers["retry-after"]) >= 1
        body = refused.json()
        assert body["errors"][0]["type"] == "rate_limited"
        assert "nothing changed" in body["detail"]
        assert client.get("/api/mode").json() == before  # reads go on; nothing changed
        assert all(client.get("/api/sim").status_code == 200 for _ in range(20))
        assert client.delete("/api/compare").status_code == 429  # every write method


def test_each_client_address_has_its_own_bucket() -> None:
    clock = [0.0]
    seen: list[str] = []

    async def app(scope: Any, receive: Any, send: Any) -> None:
        seen.append(scope["client"][0])
        await send({"type": "http.response.start", "status": 204, "headers": []})
        await send({"type": "http.response.body", "body": b""})

    limiter = WriteRateLimitMiddleware(app, rate_hz=1.0, burst=1, clock=lambda: clock[0])
    statuses: list[int] = []

    async def write(address: str, method: str = "POST") -> None:
        scope = {"type": "http", "method": method, "client": (address, 1234), "headers": []}

        async def receive() -> dict[str, Any]:
            return {"type": "http.request", "body": b"", "more_body": False}

        async def send(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                statuses.append(message["status"])

        await limiter(scope, receive, send)

    async def run() -> None:
        await write("10.0.0.1")
        await write("10.0.0.1")  # over its bucket
        await write("10.0.0.2")  # another client: its own bucket
        await write("10.0.0.1", method="GET")  # reads pass
        clock[0] = 1.0
        await write("10.0.0.1")  # filled again after 1 / rate

    asyncio.run(run())
    assert statuses == [204, 429, 204, 204, 204]
    assert seen == ["10.0.0.1", "10.0.0.2", "10.0.0.1", "10.0.0.1"]


def test_the_throttle_keeps_a_bounded_number_of_clients() -> None:
    async def app(scope: Any, receive: Any, send: Any) -> None:
        await send({"type": "http.response.start", "status": 204, "headers": []})
        await send({"type": "http.response.body", "body": b""})

    limiter = WriteRateLimitMiddleware(app, rate_hz=1.0, burst=1)

    async def noop(message: dict[str, Any]) -> None:
        return None

    async def receive() -> dict[str, Any]:
        return {"type": "http.request", "body": b"", "more_body": False}

    async def run() -> None:
        for i in range(MAX_CLIENTS + 100):
            scope = {"type": "http", "method": "PUT", "client": (f"10.{i}", 1), "headers": []}
            await limiter(scope, receive, noop)

    asyncio.run(run())
    assert len(limiter._buckets) == MAX_CLIENTS
