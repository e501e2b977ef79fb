"""Ctrl-C and SIGTERM: ``agv-twin serve`` stops its loop, closes the WebSockets with 1001
(going away), and has shut down within 2 s, even with a client that stopped reading.

The 2 s are the service's own work, from the signal to the last socket closed and the loop, the
scene and the lifespan stopped, as the service measures and logs it ("shut down in … s"); the
process's exit after that (the interpreter's teardown) is given a wider margin, so that a busy
machine does not fail the test for the scheduler's delays."""

import asyncio
import re
import signal
import subprocess
import time

import httpx
import pytest
import websockets

from tests.server.conftest import free_port, wait_for
from tests.server.procs import serve
from tests.server.test_live import stalled_client
from tests.server.wsclient import Stream, connect

#: What the issue asks of a shutdown.
EXIT_WITHIN_S = 2.0
#: The longest the process may take to be gone after the signal, on a busy machine.
PROCESS_GONE_WITHIN_S = 10.0
SHUT_DOWN_IN = re.compile(r"shut down in (\d+\.\d+) s")


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_closes_the_sockets_with_1001_and_exits_in_time(sig: signal.Signals) -> None:
    args = ["--log-level", "info", "--viser-port", str(free_port())]
    with serve(args) as served:
        stalled = stalled_client(served.base)
        try:
            wait_for(
                lambda: httpx.get(f"{served.base}/healthz").json()["stream"]["stalled"] >= 1,
                what="a stalled client",
            )

            async def body() -> tuple[float, int | None]:
                async with connect(served.ws_url) as ws:
                    stream = Stream(ws)
                    await stream.telemetry()
                    sent = time.monotonic()
                    served.process.send_signal(sig)
                    try:
                        while True:
                            await stream.recv(10)
                    except websockets.ConnectionClosed as exc:
                        return sent, exc.rcvd.code if exc.rcvd else None

            sent, code = asyncio.run(body())
            try:
                served.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pytest.fail(f"still running 10 s after {sig.name}:\n{served.output()}")
            took = time.monotonic() - sent
        finally:
            stalled.close()
        output = served.output()
    reported = SHUT_DOWN_IN.search(output)
    assert reported is not None, output
    shut_down_s = float(reported.group(1))
    print(
        f"\n{sig.name}: shut down in {shut_down_s:.2f} s (the service's own measure), the"
        f" process gone {took:.2f} s after the signal, close code {code}"
    )
    assert code == 1001, output
    assert served.process.returncode == 0, output
    assert shut_down_s < EXIT_WITHIN_S, output
    assert took < PROCESS_GONE_WITHIN_S, f"{took:.2f} s\n{output}"
    assert "Traceback" not in output, output
    assert "ERROR" not in output, output  # no "graceful shutdown exceeded"
