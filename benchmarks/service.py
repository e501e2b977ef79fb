"""A real ``agv-twin serve`` for the benchmarks that measure one.

:func:`service` starts it on a free loopback port (in this checkout, or in another source tree
given as ``root``), with recordings kept in a folder of its own and the caller's ``AGV_TWIN_*``
settings left out, polls ``/healthz`` until it answers, and stops it (SIGTERM, then SIGKILL)
when the block ends. Its log is kept for :meth:`Service.output` until then.
"""

import contextlib
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port: int = sock.getsockname()[1]
        return port


def rss_mb(pid: int) -> float:
    """Resident memory of a process, MB (from /proc)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


@dataclass
class Service:
    process: subprocess.Popen[bytes]
    port: int
    log: Path
    #: The whole log, read once the service has stopped.
    final_output: str | None = None

    @property
    def base(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def ws_url(self) -> str:
        return f"ws://127.0.0.1:{self.port}/ws/telemetry"

    def output(self) -> str:
        """What the service has logged so far (all of it, once it has stopped)."""
        if self.final_output is not None:
            return self.final_output
        return self.log.read_text(errors="replace")


@contextlib.contextmanager
def service(
    args: Sequence[str] = (),
    *,
    env: Mapping[str, str] | None = None,
    root: Path = ROOT,
    startup_s: float = 120.0,
    stop_s: float = 20.0,
) -> Iterator[Service]:
    """``agv-twin serve --port P *args`` until the block ends; SystemExit (with the log) if it
    exits or does not answer within ``startup_s``."""
    port = free_port()
    log = Path(tempfile.mkstemp(prefix="agv-twin-bench-", suffix=".log")[1])
    environ = {k: v for k, v in os.environ.items() if not k.startswith("AGV_TWIN_")}
    path = os.pathsep.join(p for p in (str(root), environ.get("PYTHONPATH", "")) if p)
    recordings = tempfile.TemporaryDirectory(prefix="agv-twin-bench-recordings-")
    environ.update(
        {
            "PYTHONPATH": path,
            "PYTHONUNBUFFERED": "1",
            "AGV_TWIN_RECORDINGS_DIR": recordings.name,
            **(env or {}),
        }
    )
    command = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), *args]
    with log.open("w") as out:
        process = subprocess.Popen(
            command, cwd=root, env=environ, stdout=out, stderr=subprocess.STDOUT
        )
    served = Service(process=process, port=port, log=log)
    try:
        deadline = time.monotonic() + startup_s
        while True:
            if process.poll() is not None:
                raise SystemExit(f"the service exited before it answered:\n{served.output()}")
            with contextlib.suppress(httpx.TransportError):
                if httpx.get(f"{served.base}/healthz", timeout=5).status_code == 200:
                    break
            if time.monotonic() > deadline:
                raise SystemExit(f"the service did not answer /healthz in {startup_s:g} s")
            time.sleep(0.2)
        yield served
    finally:
        if process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=stop_s)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        served.final_output = log.read_text(errors="replace")
        log.unlink(missing_ok=True)
        recordings.cleanup()
