"""``agv-twin serve`` in a subprocess of its own, for the tests that need one to themselves
(fuzzing, shutdown): started on a free loopback port and polled on /healthz until it answers."""

import os
import signal
import subprocess
import sys
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import httpx

from tests.server.conftest import ROOT, LiveServer, free_port, wait_for


@dataclass
class Served:
    process: subprocess.Popen[bytes]
    port: int
    log: Path

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/ws/telemetry"

    def output(self) -> str:
        return self.log.read_text(errors="replace")


@contextmanager
def serve(
    args: Sequence[str] = (), env: dict[str, str] | None = None, port: int | None = None
) -> Iterator[Served]:
    """A running service (on ``port``, or a free one); stopped (SIGTERM, then SIGKILL) on
    leaving."""
    port = free_port() if port is None else port
    log = Path(tempfile.mkstemp(prefix="agv-twin-serve-", suffix=".log")[1])
    environ = {k: v for k, v in os.environ.items() if not k.startswith("AGV_TWIN_")}
    # Recordings a test (or a fuzzer) starts go to a folder of the test's, not the user's.
    recordings = tempfile.TemporaryDirectory(prefix="agv-twin-recordings-")
    environ.update(
        {"PYTHONUNBUFFERED": "1", "AGV_TWIN_RECORDINGS_DIR": recordings.name, **(env or {})}
    )
    with log.open("w") as out:
        process = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "serve", "--port", str(port), *args],
            cwd=ROOT,
            env=environ,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    served = Served(process=process, port=port, log=log)

    def healthy() -> bool:
        if process.poll() is not None:
            raise AssertionError(f"the server exited:\n{served.output()}")
        try:
            return httpx.get(f"{served.base}/healthz", timeout=5).status_code == 200
        except httpx.TransportError:
            return False

    try:
        wait_for(healthy, what="the server's /healthz")
        yield served
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        log.unlink(missing_ok=True)
        recordings.cleanup()


@contextmanager
def own_live_server(
    args: Sequence[str] = ("--no-scene", "--log-level", "warning"),
) -> Iterator[LiveServer]:
    """A :class:`LiveServer` of one's own, for tests that leave marks (dropped frames, stalled
    clients) that the session's shared server should not carry into other tests."""
    with serve(args) as served, httpx.Client(base_url=served.base, timeout=10.0) as http:
        yield LiveServer(base=served.base, ws_url=served.ws_url, log=served.log, http=http)
