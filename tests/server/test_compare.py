"""The same-seed A/B: a compare twin beside the main one, in lockstep, on the same noise.

The loop tests tick a loop by hand on a fake clock (as tests/server/test_loop.py does); the REST
tests go through the app.
"""

import asyncio
import json
from typing import Any

from fastapi.testclient import TestClient

from experiments.table3 import PAPER_CM
from server.app import create_app
from server.commands import (
    ClearCompare,
    Reset,
    SetCompare,
    SetGyroDrift,
    SetMode,
    SetPath,
)
from server.errors import ApiError
from server.hub import ClientChannel
from server.loop import PAPER_TABLE3_CM
from server.schemas import TelemetryFrame, server_frame_adapter
from server.settings import ServerSettings
from tests.server.conftest import local_client, observable, wait_for
from tests.server.test_loop import make_loop
from twin import GyroDrift, PathConfig

CONVENTIONAL = SetCompare(preset="conventional", switches={})


async def drain(channel: ClientChannel) -> list[Any]:
    frames = []
    while channel.pending:
        frames.append(server_frame_adapter.validate_json(await channel.get()))
    return frames


def state(loop: Any, twin: str) -> dict[str, Any]:
    """A twin's latest frame without what differs between two loops (wall time, seq)."""
    frame: dict[str, Any] = json.loads(loop.latest_json(twin))
    for key in ("wall_time", "seq"):
        frame.pop(key)
    return frame


def test_both_twins_publish_in_lockstep_pairs_with_the_same_gyro_noise() -> None:
    async def body() -> None:
        loop, clock, hub = make_loop(stream_rate_hz=50.0, tick_rate_hz=100.0)
        channel = hub.connect()
        await loop.start(run=False)
        for _ in range(30):
            clock.now += 0.01
            await loop.tick(clock.now)
        step = loop.status().step
        info = await loop.execute(CONVENTIONAL)
        assert info.mode.name == "conventional" and info.caught_up_steps == step > 200
        assert loop.twin_names == ["main", "compare"]
        await drain(channel)
        frames: list[TelemetryFrame] = []
        for _ in range(100):
            clock.now += 0.01
            await loop.tick(clock.now)
            # The channel keeps the newest two telemetry frames: read them each tick.
            frames += [f for f in await drain(channel) if isinstance(f, TelemetryFrame)]
        assert len(frames) >= 40 and len(frames) % 2 == 0
        for main, compare in zip(frames[::2], frames[1::2], strict=True):
            assert (main.twin, compare.twin) == ("main", "compare")
            assert main.t_s == compare.t_s and main.step == compare.step
            assert main.seed == compare.seed
            assert (main.mode.name, compare.mode.name) == ("improved", "conventional")
            # Common random numbers: the gyro's bias walk is the same draw in both.
            assert main.faults.gyro_bias_rad_s == compare.faults.gyro_bias_rad_s
        # ... while the modes make the runs differ.
        last_main, last_compare = frames[-2], frames[-1]
        assert last_main.true_pose != last_compare.true_pose

    asyncio.run(body())


def test_a_twin_added_mid_run_is_where_it_would_be_had_it_run_from_the_start() -> None:
    drift = SetGyroDrift(drift=GyroDrift(bias_dps=0.5, ramp_dps_per_s=0.05))

    async def late() -> dict[str, Any]:
        loop, clock, _hub = make_loop()
        await loop.start(run=False)
        clock.now += 0.3
        await loop.tick(clock.now)
        await loop.execute(drift)  # before the compare twin exists: it is replayed
        clock.now += 0.5
        await loop.tick(clock.now)
        info = await loop.execute(CONVENTIONAL)
        assert info.caught_up_steps == 800 and info.t_s == 0.8
        clock.now += 0.7
        await loop.tick(clock.now)
        return state(loop, "compare")

    async def early() -> dict[str, Any]:
        loop, clock, _hub = make_loop()
        await loop.start(run=False)
        await loop.execute(CONVENTIONAL)
        clock.now += 0.3
        await loop.tick(clock.now)
        await loop.execute(drift)
        clock.now += 1.2
        await loop.tick(clock.now)
        return state(loop, "compare")

    joined, from_start = asyncio.run(late()), asyncio.run(early())
    assert joined["t_s"] == from_start["t_s"] == 1.5
    assert joined["faults"]["gyro_drift"]["since_t_s"] == 0.3
    assert joined == from_start


def test_reset_path_and_drift_apply_to_both_the_mode_to_main_only() -> None:
    async def body() -> None:
        loop, clock, _hub = make_loop()
        await loop.start(run=False)
        await loop.execute(CONVENTIONAL)
        clock.now += 0.4
        await loop.tick(clock.now)
        await loop.execute(SetMode(preset="conventional", switches={"fuzzy_pid": True}))
        assert state(loop, "main")["mode"]["name"] == "custom"
        assert state(loop, "compare")["mode"]["name"] == "conventional"
        await loop.execute(SetGyroDrift(drift=GyroDrift(bias_dps=1.0)))
        for twin in ("main", "compare"):
            assert state(loop, twin)["faults"]["gyro_drift"]["bias_dps"] == 1.0
        await loop.execute(Reset(seed=9))
        for twin in ("main", "compare"):
            frame = state(loop, twin)
            assert (frame["t_s"], frame["run"], frame["seed"]) == (0.0, 2, 9)
            assert frame["faults"]["gyro_drift"]["active"] is False
        # The modes carry over the reset, each twin its own.
        assert state(loop, "main")["mode"]["name"] == "custom"
        assert state(loop, "compare")["mode"]["name"] == "conventional"
        info = loop.compare_info()
        assert info is not None and (info.run, info.seed, info.t_s) == (2, 9, 0.0)
        await loop.execute(SetPath(path=PathConfig(preset="curve")))
        assert state(loop, "compare")["run"] == 3
        assert loop.metrics_report().paper is not None
        assert loop.metrics_report().paper.path == "curve"  # type: ignore[union-attr]
        await loop.execute(ClearCompare())
        assert loop.twin_names == ["main"] and loop.compare_info() is None
        try:
            loop.latest_json("compare")
        except ApiError as exc:
            assert exc.status == 404
        else:
            raise AssertionError("the removed twin still has a state")

    asyncio.run(body())


def test_rest_compare_metrics_and_removal(client: TestClient) -> None:
    assert client.get("/api/compare").json() is None
    metrics = client.get("/api/metrics").json()
    assert metrics["compare"] is None and metrics["reduction"] is None
    assert metrics["main"]["twin"] == "main"
    assert metrics["paper"]["path"] == "trapezoid"
    assert metrics["paper"]["reduction"]["x"] == 1 - 1.5 / 3.2
    response = client.put("/api/compare", json={"mode": "conventional"})
    assert response.status_code == 200, response.text
    assert response.json()["mode"]["name"] == "conventional"
    assert client.get("/api/compare").json() == response.json()
    assert client.get("/api/state?twin=compare").json()["twin"] == "compare"
    wait_for(
        lambda: client.get("/api/metrics").json()["compare"]["metrics"]["samples"] > 20,
        what="samples in the compare twin",
    )
    metrics = client.get("/api/metrics").json()
    assert metrics["compare"]["mode"]["name"] == "conventional"
    assert metrics["reduction"]["improved"] == "main"
    assert metrics["reduction"]["conventional"] == "compare"
    main_y = metrics["main"]["metrics"]["mean_abs_y_dev_m"]
    compare_y = metrics["compare"]["metrics"]["mean_abs_y_dev_m"]
    assert metrics["reduction"]["y"] == 1 - main_y / compare_y
    # The switches apply over the named mode.
    custom = client.put("/api/compare", json={"mode": "improved", "nail_correction": False})
    assert custom.json()["mode"]["name"] == "custom"
    assert client.delete("/api/compare").json() is None
    assert client.get("/api/compare").json() is None
    assert client.get("/api/state?twin=compare").status_code == 404
    assert client.delete("/api/compare").status_code == 200


def test_refusals_change_nothing() -> None:
    settings = ServerSettings(log_level="warning", compare_max_catch_up_s=0.2)
    with local_client(create_app(settings)) as client:
        for body in ({}, {"mode": "bogus"}, {"fuzzy_pid": 1}, {"mode": "improved", "x": True}):
            before = observable(client)
            response = client.put("/api/compare", json=body)
            assert response.status_code == 422, body
            assert client.get("/api/compare").json() is None
            assert observable(client) == before
        wait_for(lambda: client.get("/api/sim").json()["t_s"] > 0.3, what="0.3 s of run")
        before = observable(client)
        response = client.put("/api/compare", json={"mode": "conventional"})
        assert response.status_code == 409
        assert "compare_max_catch_up_s" in response.json()["detail"]
        assert client.get("/api/compare").json() is None
        assert observable(client) == before
        # After a reset it can be added (paused, so that the run stays under the bound).
        assert client.post("/api/sim/pause").status_code == 200
        assert client.post("/api/sim/reset").status_code == 200
        assert client.put("/api/compare", json={"mode": "conventional"}).status_code == 200


def test_the_paper_numbers_are_the_experiments() -> None:
    assert PAPER_TABLE3_CM == PAPER_CM
