"""Fixtures of the service tests: an app under TestClient, and a real server in a subprocess.

The real server is the ``agv-twin serve`` command on a free port, started once per session and
polled on /healthz until it answers (no fixed sleeps). Tests that use it put it back to the
defaults first (:func:`live`), so they do not depend on each other's order.
"""

import os
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urljoin

import httpx
import pytest

with warnings.catch_warnings():
    # Starlette asks for the httpx2 package for its TestClient; httpx still works.
    warnings.filterwarnings("ignore", message=".*httpx2")
    from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import ServerSettings

ROOT = Path(__file__).resolve().parents[2]
#: The address TestClient's requests name in their Host header: the service answers loopback
#: names and IP addresses only (TestClient's own default, ``testserver``, is refused).
LOCAL_BASE = "http://127.0.0.1"


class LocalClient(TestClient):
    """A TestClient that names 127.0.0.1 as its host, over HTTP and WebSocket alike."""

    def websocket_connect(self, url: str, *args: Any, **kwargs: Any) -> Any:
        return super().websocket_connect(urljoin("ws://127.0.0.1", url), *args, **kwargs)


def local_client(app: Any) -> LocalClient:
    """A TestClient that talks to ``app`` as a client on this machine would address it."""
    return LocalClient(app, base_url=LOCAL_BASE)


#: Longest wait for anything in these tests; reaching it is a failure. Generous: the waits end
#: as soon as their condition holds, and a server's start on a loaded 2-core machine (viser,
#: the twin's calibration) has taken over 20 s.
DEADLINE_S = 60.0


def wait_for(condition: Callable[[], Any], timeout: float = DEADLINE_S, what: str = "") -> Any:
    """Poll ``condition`` until it returns something truthy; that value."""
    end = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what or condition}")
        time.sleep(0.01)


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def observable(client: TestClient) -> dict[str, Any]:
    """Everything a refused request must leave alone."""
    sim = client.get("/api/sim").json()
    return {
        "path": client.get("/api/path").json(),
        "mode": client.get("/api/mode").json(),
        "faults": client.get("/api/faults").json(),
        "sim": {k: sim[k] for k in ("run", "seed", "speed", "paused", "state")},
    }


@pytest.fixture(scope="session", autouse=True)
def _no_scene_in_process() -> Iterator[None]:
    """Apps built in the test process serve no viser scene (it would take port 8080 each
    time); the real server in its subprocess does, on a free port. Session-wide, so that
    module-scoped apps see it too. Their recordings go to a temporary folder."""
    names = ("AGV_TWIN_SCENE", "AGV_TWIN_RECORDINGS_DIR")
    before = {name: os.environ.get(name) for name in names}
    recordings = tempfile.TemporaryDirectory(prefix="agv-twin-recordings-")
    os.environ["AGV_TWIN_SCENE"] = "false"
    # Recordings of apps built in the test process go to a folder of the session's.
    os.environ["AGV_TWIN_RECORDINGS_DIR"] = recordings.name
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
        recordings.cleanup()


@pytest.fixture
def settings() -> ServerSettings:
    return ServerSettings(log_level="warning")


@pytest.fixture
def client(settings: ServerSettings) -> Iterator[TestClient]:
    """A fresh app under TestClient (its lifespan runs the loop)."""
    with local_client(create_app(settings)) as test_client:
        yield test_client


@dataclass
class LiveServer:
    base: str
    ws_url: str
    log: Path
    http: httpx.Client

    def get(self, path: str) -> Any:
        response = self.http.get(path)
        response.raise_for_status()
        return response.json()

    def send(self, method: str, path: str, body: Any = None) -> httpx.Response:
        return self.http.request(method, path, json=body)


@pytest.fixture(scope="session")
def live_server() -> Iterator[LiveServer]:
    """``agv-twin serve`` on a free port, in its own process (its own interpreter and GIL)."""
    port = free_port()
    log = Path(tempfile.mkstemp(prefix="agv-twin-serve-", suffix=".log")[1])
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env = {k: v for k, v in env.items() if not k.startswith("AGV_TWIN_")}
    recordings = tempfile.TemporaryDirectory(prefix="agv-twin-recordings-")
    env["AGV_TWIN_RECORDINGS_DIR"] = recordings.name
    with log.open("w") as out:
        process = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "server.cli",
                "serve",
                "--port",
                str(port),
                "--log-level",
                "warning",
                "--seed",
                "3",
                "--viser-port",
                str(free_port()),
            ],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    base = f"http://127.0.0.1:{port}"
    http = httpx.Client(base_url=base, timeout=10.0)

    def healthy() -> bool:
        if process.poll() is not None:
            raise AssertionError(f"the server exited:\n{log.read_text()}")
        try:
            return http.get("/healthz").status_code == 200
        except httpx.TransportError:
            return False

    try:
        wait_for(healthy, what="the server's /healthz")
        yield LiveServer(
            base=base, ws_url=f"ws://127.0.0.1:{port}/ws/telemetry", log=log, http=http
        )
    finally:
        http.close()
        process.terminate()
        try:
            process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
        log.unlink(missing_ok=True)
        recordings.cleanup()


def restore_defaults(server: LiveServer) -> None:
    """Back to the start-up state: running, 1×, improved, trapezoid, no drift (a new run)."""
    for method, path, body in (
        ("POST", "/api/sim/resume", None),
        ("PUT", "/api/sim/speed", {"speed": 1.0}),
        ("PUT", "/api/mode", {"mode": "improved"}),
        ("PUT", "/api/path", {"preset": "trapezoid"}),
    ):
        response = server.send(method, path, body)
        assert response.status_code == 200, response.text


@pytest.fixture
def live(live_server: LiveServer) -> LiveServer:
    restore_defaults(live_server)
    return live_server
