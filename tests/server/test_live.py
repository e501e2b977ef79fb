"""The service as a user meets it: ``agv-twin serve`` on a port, real WebSocket clients.

The timed assertions are the ones the service promises, with margins that hold on a loaded
2-core machine: telemetry paced at the configured period with nothing lost, a stalled client
costing the others nothing, and the simulated clock tracking the wall clock (less the time the
service reports as slipped). Rates as figures are benchmarks' business
(``benchmarks/bench_server.py``).
"""

import asyncio
import base64
import itertools
import math
import os
import socket
import time
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest

from server.schemas import TelemetryFrame, server_frame_adapter
from server.settings import ServerSettings
from tests.server.conftest import LiveServer, wait_for
from tests.server.wsclient import Frame, Stream, connect

STREAM_RATE_HZ = 50.0
#: The service's default bound on how far behind the wall clock it lets the twin fall.
MAX_LAG_S = ServerSettings().max_lag_s


def run(coro: Any) -> Any:
    return asyncio.run(coro)


def median_period_s(frames: list[Frame], stamp: str = "wall_time") -> float:
    """The median time between two frames, on the server's own stamps (or the client's
    ``_received``): a late tick on a busy machine moves a few frames, not the median."""
    gaps = sorted(b[stamp] - a[stamp] for a, b in itertools.pairwise(frames))
    return gaps[len(gaps) // 2]


def assert_paced(frames: list[Frame], stamp: str = "wall_time") -> None:
    """Frames come at the configured period (within a half period either way)."""
    period = median_period_s(frames, stamp)
    assert period == pytest.approx(1.0 / STREAM_RATE_HZ, rel=0.5), period


def test_serve_prints_its_addresses(live_server: LiveServer) -> None:
    text = live_server.log.read_text()
    port = urlsplit(live_server.base).port
    assert f"http://127.0.0.1:{port}/" in text  # the dashboard
    assert f"http://127.0.0.1:{port}/api" in text
    assert f"ws://127.0.0.1:{port}/ws/telemetry" in text


def test_telemetry_at_the_configured_rate_with_increasing_sequence(live: LiveServer) -> None:
    async def body() -> list[Frame]:
        async with connect(live.ws_url) as ws:
            stream = Stream(ws)
            hello = await stream.next(lambda f: f["type"] == "hello")
            assert hello["schema_version"] >= 1
            assert hello["stream_rate_hz"] == STREAM_RATE_HZ
            await stream.collect(0.3)  # past the connection's start
            return await stream.collect(2.5)

    frames = run(body())
    seqs = [f["seq"] for f in frames]
    assert all(b > a for a, b in itertools.pairwise(seqs))
    assert_paced(frames)
    # A client that keeps reading loses nothing.
    assert seqs[-1] - seqs[0] + 1 == len(seqs)
    for frame in frames[:5]:
        frame.pop("_received")
        TelemetryFrame.model_validate(frame)


def test_simulated_clock_tracks_wall_clock(live: LiveServer) -> None:
    """Simulated time over wall time is the speed factor, once the time the service gave up on
    a machine too slow for it (``slipped_s``, reported) is counted back in."""

    async def measure(speed: float, seconds: float) -> float:
        async with httpx.AsyncClient(base_url=live.base) as http:
            assert (await http.put("/api/sim/speed", json={"speed": speed})).status_code == 200
        async with connect(live.ws_url) as ws:
            stream = Stream(ws)
            first = await stream.telemetry(lambda f: f["speed"] == speed)
            slipped_before = live.get("/healthz")["loop"]["slipped_s"]
            last = first
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                last = await stream.telemetry()
            slipped = live.get("/healthz")["loop"]["slipped_s"] - slipped_before
        assert last["run"] == first["run"]
        simulated = last["t_s"] - first["t_s"] + slipped
        return simulated / (last["wall_time"] - first["wall_time"])

    # The margin is the service's own bound on the lag at either end of the window: it never
    # keeps more than max_lag_s of wall time behind (the rest it slips, and reports).
    margin = MAX_LAG_S
    assert run(measure(1.0, 4.0)) == pytest.approx(1.0, abs=margin / 4.0)
    assert run(measure(8.0, 3.0)) == pytest.approx(8.0, abs=8.0 * margin / 3.0)


def test_rest_changes_take_effect_in_the_stream(live: LiveServer) -> None:
    async def body() -> None:
        async with connect(live.ws_url) as ws, httpx.AsyncClient(base_url=live.base) as http:
            stream = Stream(ws)
            before = await stream.telemetry()

            response = await http.put("/api/mode", json={"mode": "conventional"})
            assert response.status_code == 200
            frame = await stream.telemetry(lambda f: f["mode"]["name"] == "conventional")
            assert frame["mode"]["heading_filter"] is False
            assert frame["t_s"] >= before["t_s"] and frame["run"] == before["run"]

            response = await http.put("/api/mode", json={"fuzzy_pid": True})
            assert response.json()["name"] == "custom"
            await stream.telemetry(lambda f: f["mode"] == response.json())

            response = await http.put(
                "/api/faults/gyro-drift", json={"bias_dps": 2.0, "ramp_dps_per_s": 0.1}
            )
            assert response.status_code == 200
            frame = await stream.telemetry(lambda f: f["faults"]["gyro_drift"]["active"])
            assert frame["faults"]["gyro_drift"]["bias_dps"] == 2.0
            assert frame["faults"]["injected_drift_rad_s"] >= math.radians(2.0)
            await http.delete("/api/faults/gyro-drift")
            frame = await stream.telemetry(lambda f: not f["faults"]["gyro_drift"]["active"])
            assert frame["faults"]["injected_drift_rad_s"] == 0.0

            waypoints = [[1.0, 1.0], [4.0, 1.0], [4.0, 3.0], [1.0, 3.0]]
            response = await http.put(
                "/api/path", json={"waypoints": waypoints, "closed": True, "nail_spacing_m": 0.5}
            )
            assert response.status_code == 200
            frame = await stream.telemetry(lambda f: f["path_rev"] > before["path_rev"])
            assert frame["run"] == before["run"] + 1
            assert frame["t_s"] < 0.5
            assert frame["true_pose"]["x_m"] == pytest.approx(1.0, abs=0.05)
            assert frame["true_pose"]["y_m"] == pytest.approx(1.0, abs=0.05)
            # The mode carries over to the new path.
            assert frame["mode"]["name"] == "custom"
            path = (await http.get("/api/path")).json()
            assert path["waypoints"] == waypoints and path["closed"] is True
            assert len(path["nails"]) == 20

    run(body())


def test_websocket_commands_take_effect_in_the_stream(live: LiveServer) -> None:
    async def body() -> None:
        async with connect(live.ws_url) as ws:
            stream = Stream(ws)
            before = await stream.telemetry()

            ack = await stream.command("set_mode", {"mode": "conventional"})
            assert ack["type"] == "ack" and ack["result"]["name"] == "conventional"
            await stream.telemetry(lambda f: f["mode"]["name"] == "conventional")

            ack = await stream.command("set_gyro_drift", {"bias_dps": -3.0})
            assert ack["type"] == "ack", ack
            frame = await stream.telemetry(lambda f: f["faults"]["gyro_drift"]["active"])
            assert frame["faults"]["injected_drift_rad_s"] == pytest.approx(math.radians(-3.0))
            assert (await stream.command("clear_gyro_drift"))["type"] == "ack"
            await stream.telemetry(lambda f: not f["faults"]["gyro_drift"]["active"])

            ack = await stream.command("set_path", {"preset": "curve"})
            assert ack["type"] == "ack" and ack["result"]["closed"] is False
            frame = await stream.telemetry(lambda f: f["path_rev"] > before["path_rev"])
            assert frame["run"] == before["run"] + 1

            ack = await stream.command("set_speed", {"speed": 4.0})
            assert ack["result"]["speed"] == 4.0
            await stream.telemetry(lambda f: f["speed"] == 4.0)

            # A refusal over the socket names the same field as over REST; nothing changes.
            error = await stream.command("set_path", {"waypoints": [[0, 0], [1e9, 0]]})
            assert error["type"] == "error" and error["code"] == 422
            assert error["errors"][0]["field"] == "args.waypoints"
            frame = await stream.telemetry()
            assert frame["path_rev"] == before["path_rev"] + 1

    run(body())


def test_nail_frames_arrive_on_a_preset_path(live: LiveServer) -> None:
    async def body() -> tuple[list[Frame], dict[str, Any]]:
        async with connect(live.ws_url) as ws, httpx.AsyncClient(base_url=live.base) as http:
            stream = Stream(ws)
            await http.put("/api/sim/speed", json={"speed": 20.0})
            path = (await http.get("/api/path")).json()
            reads = [await stream.next(lambda f: f["type"] == "nail" and f["kind"] == "read")]
            reads.append(await stream.next(lambda f: f["type"] == "nail" and f["kind"] == "read"))
            return reads, path

    reads, path = run(body())
    assert path["preset"] == "trapezoid"
    for frame in reads:
        frame.pop("_received")
        server_frame_adapter.validate_python(frame)
        nail = path["nails"][frame["nail_id"]]
        assert [frame["nail_x_m"], frame["nail_y_m"]] == pytest.approx(nail)
        assert abs(frame["delta_d_m"]) < 0.05
    assert reads[1]["id"] > reads[0]["id"]
    # The same events are in the log, behind the cursor.
    page = live.get(f"/api/events?since={reads[0]['id'] - 1}")
    assert page["events"][0]["id"] == reads[0]["id"]
    assert page["events"][0]["type"] == "nail"


def stalled_client(base: str) -> socket.socket:
    """A WebSocket connection that reads nothing after the handshake, with a tiny receive
    buffer so that the server's writes back up within a second or two."""
    parts = urlsplit(base)
    host, port = parts.hostname or "127.0.0.1", parts.port or 80
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    sock.connect((host, port))
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET /ws/telemetry HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)
    assert head.startswith(b"HTTP/1.1 101"), head
    return sock


def test_a_client_that_never_reads_does_not_slow_another(live: LiveServer) -> None:
    stalled = stalled_client(live.base)
    try:
        # The stalled client's buffer overflows: its stale frames are dropped, not queued.
        wait_for(lambda: live.get("/healthz")["stream"]["dropped"] > 0, what="frames dropped")

        async def body() -> list[Frame]:
            async with connect(live.ws_url) as ws:
                stream = Stream(ws)
                await stream.collect(0.2)
                return await stream.collect(2.0)

        frames = run(body())
        # The stalled client is still connected and reported so (once its send has waited over
        # a second: polled, as a loaded machine may take a while to get there).
        stream_health = wait_for(
            lambda: (h := live.get("/healthz")["stream"])["stalled"] >= 1 and h,
            what="the stalled client reported",
        )
        assert stream_health["clients"] >= 1
    finally:
        stalled.close()
    seqs = [f["seq"] for f in frames]
    assert seqs[-1] - seqs[0] + 1 == len(seqs)
    assert_paced(frames)
    assert_paced(frames, "_received")


def test_pause_step_and_reset(live: LiveServer) -> None:
    async def body() -> None:
        async with connect(live.ws_url) as ws, httpx.AsyncClient(base_url=live.base) as http:
            stream = Stream(ws)
            # Stepping a running simulation is refused.
            response = await http.post("/api/sim/step", json={"steps": 5})
            assert response.status_code == 409
            assert "pause" in response.json()["detail"]

            paused = (await http.post("/api/sim/pause")).json()
            assert paused["state"] == "paused"
            held = await stream.telemetry(lambda f: f["state"] == "paused")
            later = await stream.collect(0.3)
            assert later and all(f["step"] == held["step"] for f in later)
            assert all(f["seq"] > held["seq"] for f in later)  # frames keep flowing

            stepped = (await http.post("/api/sim/step", json={"steps": 20})).json()
            assert stepped["step"] == held["step"] + 20
            await stream.telemetry(lambda f: f["step"] == held["step"] + 20)
            single = (await http.post("/api/sim/step")).json()
            assert single["step"] == held["step"] + 21

            reset = (await http.post("/api/sim/reset", json={"seed": 7})).json()
            assert reset["seed"] == 7 and reset["step"] == 0 and reset["state"] == "paused"
            assert reset["run"] == held["run"] + 1
            frame = await stream.telemetry(lambda f: f["run"] == reset["run"])
            assert frame["step"] == 0 and frame["seed"] == 7

            resumed = (await http.post("/api/sim/resume")).json()
            assert resumed["state"] == "running"
            await stream.telemetry(lambda f: f["step"] > 0 and f["state"] == "running")

            # Over the socket: the same commands, the same answers.
            ack = await stream.command("pause")
            assert ack["result"]["state"] == "paused"
            ack = await stream.command("step", {"steps": 3})
            assert ack["result"]["step"] == (await http.get("/api/sim")).json()["step"]
            ack = await stream.command("reset")
            assert ack["result"]["seed"] == 7
            ack = await stream.command("resume")
            assert ack["result"]["state"] == "running"

    run(body())


def test_rest_state_is_the_telemetry_frame(live: LiveServer) -> None:
    state = live.get("/api/state")
    TelemetryFrame.model_validate(state)
    metrics = live.get("/api/metrics")["main"]
    assert metrics["run"] == state["run"]
    assert set(metrics["metrics"]) == set(state["metrics"])
    health = live.get("/healthz")
    assert health["status"] == "ok" and health["loop"]["state"] == "running"
