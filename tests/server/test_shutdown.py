"""Ctrl-C and SIGTERM: ``agv-twin serve`` stops its loop, closes the WebSockets with 1001
(going away), and exits within 2 s, even with a client that stopped reading."""

import asyncio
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
    print(f"\n{sig.name}: exited {took:.2f} s after the signal, close code {code}")
    assert code == 1001, output
    assert served.process.returncode == 0, output
    assert took < EXIT_WITHIN_S, f"{took:.2f} s\n{output}"
    assert "Traceback" not in output, output
    assert "ERROR" not in output, output  # no "graceful shutdown exceeded"
