"""The loop's clock on a fake wall clock: exact catch-up, no drift, lag and slip when slow.

The loop is started without its task (``start(run=False)``) and ticked by hand, so the wall
time of each tick is chosen by the test.
"""

import asyncio
import math
import random
import threading
from typing import Any

import pytest

from server.commands import (
    ClearGyroDrift,
    LoadScenario,
    Pause,
    Resume,
    SetGyroDrift,
    SetPath,
    SetSpeed,
    Step,
)
from server.events import EventLog
from server.hub import Hub
from server.loop import SimClock, SimLoop
from server.schemas import TelemetryFrame, server_frame_adapter
from server.settings import ServerSettings
from twin import GyroDrift, PathConfig, Twin, TwinConfig


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


def make_loop(
    names: tuple[str, ...] = ("main",), **settings: Any
) -> tuple[SimLoop, FakeClock, Hub]:
    # A one-second tick budget: the CPU time the twin takes never cuts a hand-made tick short
    # (except where a test asks for a small budget).
    settings = {"tick_rate_hz": 1.0, "stream_rate_hz": 1.0, **settings}
    clock = FakeClock()
    hub = Hub(telemetry_slots=2, event_slots=1000)
    loop = SimLoop(
        ServerSettings(**settings), TwinConfig(), hub, EventLog(1000), clock=clock, names=names
    )
    return loop, clock, hub


def test_the_clock_catches_up_exactly_without_drift() -> None:
    async def body() -> None:
        loop, clock, _hub = make_loop(speed=2.0)
        await loop.start(run=False)
        start = clock.now
        rng = random.Random(1)
        # Irregular, late and early ticks: the step count is always the one the wall asks for.
        for _ in range(60):
            clock.now += rng.uniform(0.001, 0.03)
            await loop.tick(clock.now)
            expected = math.floor((clock.now - start) * 2.0 / 0.001 + 1e-6)
            assert loop.status().step == expected
        assert loop.status().lag_s == 0.0

    asyncio.run(body())


def test_speed_change_and_pause_reanchor_the_clock() -> None:
    async def body() -> None:
        loop, clock, _hub = make_loop(speed=1.0)
        await loop.start(run=False)
        clock.now += 0.1
        await loop.tick(clock.now)
        assert loop.status().step == 100
        await loop.execute(SetSpeed(speed=5.0))
        clock.now += 0.1
        await loop.tick(clock.now)
        assert loop.status().step == 100 + 500
        await loop.execute(Pause())
        clock.now += 10.0  # a long pause costs no simulated time
        await loop.tick(clock.now)
        await loop.execute(Step(steps=7))
        assert loop.status().step == 607
        await loop.execute(Resume())
        clock.now += 0.01
        await loop.tick(clock.now)
        assert loop.status().step == 607 + 50

    asyncio.run(body())


def test_a_machine_too_slow_lags_then_slips_and_says_so() -> None:
    async def body() -> None:
        # A tiny budget per tick stands for a slow machine.
        loop, clock, _hub = make_loop(
            speed=1.0, tick_rate_hz=100.0, tick_budget=0.001, max_lag_s=0.5
        )
        await loop.start(run=False)
        clock.now += 30.0  # 30 000 steps asked at once
        await loop.tick(clock.now)
        status = loop.status()
        health = loop.health()
        assert status.step < 30_000
        assert status.lag_s == 0.5  # the backlog kept is max_lag_s × speed
        assert health.slipped_s > 29.0
        assert math.isclose(health.slipped_s + status.lag_s + status.t_s, 30.0, abs_tol=1e-9)
        # Caught up: the lag is worked off tick by tick, nothing more is slipped.
        slipped = health.slipped_s
        for _ in range(200):
            clock.now += 0.001
            await loop.tick(clock.now)
        assert loop.status().lag_s < 0.5
        assert loop.health().slipped_s == slipped

    asyncio.run(body())


def test_frames_follow_the_stream_rate_not_the_tick_rate() -> None:
    async def body() -> None:
        loop, clock, hub = make_loop(tick_rate_hz=200.0, stream_rate_hz=50.0)
        await loop.start(run=False)
        published = hub.published
        for _ in range(200):  # one second of ticks
            clock.now += 0.005
            await loop.tick(clock.now)
        frames = hub.published - published
        assert 49 <= frames <= 51

    asyncio.run(body())


def test_several_twins_step_in_lockstep() -> None:
    async def body() -> None:
        loop, clock, hub = make_loop(names=("improved", "conventional"))
        channel = hub.connect()
        await loop.start(run=False)
        clock.now += 0.2
        await loop.tick(clock.now)
        seen: dict[str, dict[str, Any]] = {}
        while channel.pending:
            frame = server_frame_adapter.validate_json(await channel.get())
            if isinstance(frame, TelemetryFrame):
                seen[frame.twin] = frame.model_dump()
        assert set(seen) == {"improved", "conventional"}
        assert seen["improved"]["step"] == seen["conventional"]["step"] == 200

    asyncio.run(body())


def test_the_clock_keeps_at_most_max_lag_and_slips_the_rest() -> None:
    clock = SimClock(dt=0.001)
    clock.restart(10.0)
    assert clock.missing(10.5, speed=2.0) == 1000
    clock.advanced(400, elapsed_s=0.004)
    assert clock.step == 400 and clock.step_cost_s < 20e-6
    clock.settle(600, speed=2.0, max_lag_s=0.1)  # 0.1 s of wall time at 2× is 200 steps
    assert clock.lag_steps == 200 and clock.slipped_s == pytest.approx(0.4)
    # The anchor moved by what was given up: only the kept lag is still missing.
    assert clock.missing(10.5, speed=2.0) == 200
    clock.reanchor(11.0)
    assert clock.missing(11.0, speed=2.0) == 0 and clock.lag_s == 0.0


def test_the_step_cost_recovers_from_a_stall() -> None:
    """One advance paused for a second by the OS does not pin the estimate: slices shrink,
    then the short advances are timed together and bring it back to the twin's real cost."""
    clock = SimClock(dt=0.001)
    clock.restart(0.0)
    for _ in range(20):
        clock.advanced(100, elapsed_s=100 * 10e-6)
    assert clock.step_cost_s == pytest.approx(10e-6, rel=0.05)
    clock.advanced(100, elapsed_s=1.0)  # a 1 s stall within one slice
    assert clock.step_cost_s < 10 * 10e-6  # raised, but by at most MAX_COST_RISE per sample
    for _ in range(200):
        steps = clock.slice_steps(0.002)
        clock.advanced(steps, elapsed_s=steps * 10e-6)
    assert clock.step_cost_s == pytest.approx(10e-6, rel=0.05)
    # Advances too short to time alone (one step each) still refine it, together.
    clock.step_cost_s = 1e-3
    for _ in range(500):
        clock.advanced(1, elapsed_s=10e-6)
    assert clock.step_cost_s < 20e-6


def test_a_new_run_may_step_by_another_dt() -> None:
    clock = SimClock(dt=0.001)
    clock.restart(0.0)
    clock.settle(1000, speed=1.0, max_lag_s=0.5)
    assert clock.slipped_s == pytest.approx(0.5)
    clock.restart(1.0, dt=0.01)
    # 1 s of wall time at 1× is 100 steps of 10 ms, not 1000.
    assert clock.missing(2.0, speed=1.0) == 100
    assert clock.slipped_s == pytest.approx(0.5)  # seconds, kept across runs


def test_a_scenario_with_another_dt_runs_in_real_time() -> None:
    """A scenario that steps by 10 ms: one wall second at 1× is one simulated second, and the
    status and the frames agree on the time."""

    async def body() -> None:
        loop, clock, hub = make_loop()
        channel = hub.connect()
        await loop.start(run=False)
        coarse = TwinConfig.model_validate({"rates": {"base_dt_s": 0.01}})
        await loop.execute(LoadScenario(config=coarse, seed=None))
        start = clock.now
        for _ in range(10):
            clock.now += 0.1
            await loop.tick(clock.now)
        assert loop.status().t_s == pytest.approx(clock.now - start, abs=0.011)
        last = None
        while channel.pending:
            frame = server_frame_adapter.validate_json(await channel.get())
            if isinstance(frame, TelemetryFrame):
                last = frame
        assert last is not None and last.t_s == pytest.approx(loop.status().t_s)

    asyncio.run(body())


def test_frames_report_the_drift_the_twin_has() -> None:
    async def body() -> None:
        loop, clock, hub = make_loop()
        channel = hub.connect()
        await loop.start(run=False)
        clock.now += 0.25
        await loop.tick(clock.now)
        info = await loop.execute(SetGyroDrift(drift=GyroDrift(bias_dps=1.5, ramp_dps_per_s=0.1)))
        latest: TelemetryFrame | None = None
        while channel.pending:
            frame = server_frame_adapter.validate_json(await channel.get())
            if isinstance(frame, TelemetryFrame):
                latest = frame
        assert latest is not None
        drift = latest.faults.gyro_drift
        assert (drift.bias_dps, drift.ramp_dps_per_s, drift.active) == (1.5, 0.1, True)
        assert drift.since_t_s == latest.t_s == 0.25
        assert info.gyro_drift == drift
        await loop.execute(ClearGyroDrift())
        assert not loop.faults_info().gyro_drift.active
        assert loop.faults_info().gyro_drift.since_t_s is None

    asyncio.run(body())


def test_frames_during_a_build_keep_the_streams_instants() -> None:
    """While a change's twins are built the twins stand still and the frames go on, at the
    instants of the stream's schedule: one each time the wall clock passes the next instant,
    none while it stands before it, however long the build takes in real time."""

    async def body() -> None:
        building = threading.Event()
        release = threading.Event()

        def factory(config: TwinConfig, seed: int) -> Twin:
            twin = Twin(config, seed=seed)
            if config.path.preset == "curve":
                building.set()
                release.wait(30)
            return twin

        clock = FakeClock()
        settings = ServerSettings(tick_rate_hz=50.0, stream_rate_hz=50.0)
        hub = Hub(telemetry_slots=2, event_slots=1000)
        loop = SimLoop(
            settings, TwinConfig(), hub, EventLog(1000), clock=clock, twin_factory=factory
        )
        published: list[float] = []
        loop.add_tap(
            lambda frame, _text: (
                published.append(clock.now) if isinstance(frame, TelemetryFrame) else None
            )
        )
        await loop.start(run=False)
        clock.now += 0.001
        await loop.tick(clock.now)  # the frame of the instant the loop started at; next: +20 ms

        async def until(count: int) -> None:
            deadline = asyncio.get_running_loop().time() + 20.0
            while len(published) < count:
                assert asyncio.get_running_loop().time() < deadline, published
                await asyncio.sleep(0.005)

        change = asyncio.ensure_future(loop.execute(SetPath(path=PathConfig(preset="curve"))))
        try:
            while not building.is_set():
                await asyncio.sleep(0.005)
            before = len(published)
            # Ten of the stream's periods of real time, the wall clock before the next instant.
            await asyncio.sleep(10 / settings.stream_rate_hz)
            assert len(published) == before
            for instant in (1, 2, 3):
                clock.now = 1000.0 + 0.020 * instant + 0.001
                await until(before + instant)
            assert len(published) == before + 3
        finally:
            release.set()
            await change
        assert loop.path_info.preset == "curve"

    asyncio.run(body())
