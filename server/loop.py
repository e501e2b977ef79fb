"""The real-time loop: the one task that steps the twins and carries out every command.

Clock. The loop ticks on the wall clock (``tick_rate_hz``). At a tick at wall time w it works
out where the simulated clock should be,

    k* = k_a + ⌊(w − w_a) · speed / dt⌋

from an anchor (w_a, k_a) set at the last resume, speed change or reset, and advances the twins
by the k* − k base steps that are missing. Because the target comes from the elapsed wall time
and never from a sum of per-tick increments, rounding and late ticks do not add up: the
simulated clock tracks the wall clock without drift.

Slow machines. The catching up runs in slices of about ``slice_s`` of work, each followed by a
hand-back to the event loop, so sockets are served even at high speed factors; and it stops for
the tick when ``tick_budget`` of the tick period is spent. What is still missing is the lag,
reported in /healthz. A backlog of more than ``max_lag_s`` (wall) is given up rather than
caught up later in a burst: the anchor moves, and the simulated time given up is reported as
slipped. The service then runs at the speed the machine can give, and says so.

Commands. REST handlers, WebSocket handlers (and, later, viser callbacks through
:meth:`SimLoop.submit_threadsafe`) put commands on one queue and await their answer; only this
task reads the queue, so only this task ever touches a twin. Commands are served between ticks,
as soon as they arrive. A change of path or a reset builds fresh twins (off the event loop, in
a worker thread: a twin takes tens of milliseconds to build) and swaps them in only once they
are built, so a configuration the twin refuses changes nothing.

Faults. An exception from a twin puts the loop in the fault state: stepping stops, the reason
shows in /healthz and in an ``event`` frame, frames keep flowing (with ``state: "fault"``) and
commands keep being served; a reset (or a new path) recovers.

Several twins can run in the loop side by side, stepped in lockstep on the same clock (the two
modes under one seed is a planned use); every command applies to all of them for now.
"""

import asyncio
import concurrent.futures
import dataclasses
import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

from server import frames
from server.commands import (
    ClearGyroDrift,
    Command,
    LoadScenario,
    Pause,
    Reset,
    Resume,
    SetGyroDrift,
    SetMode,
    SetPath,
    SetSpeed,
    Step,
)
from server.errors import ApiError
from server.events import EventLog
from server.hub import Hub
from server.schemas import (
    FaultsInfo,
    GyroDriftInfo,
    LoopHealth,
    MetricsInfo,
    ModeInfo,
    PathInfo,
    SimStatus,
)
from server.settings import ServerSettings
from twin import GyroDrift, ModeConfig, NailMapConfig, Snapshot, Twin, TwinConfig

log = logging.getLogger(__name__)

TwinFactory = Callable[[TwinConfig, int], Twin]

#: Commands waiting at most; beyond that a request is answered 503 at once.
QUEUE_SIZE = 1000
#: Commands served at most between two ticks, so a flood cannot stop the clock.
COMMANDS_PER_TICK = 100
#: A first guess of the wall time of one base step, refined as the loop runs.
INITIAL_STEP_COST_S = 20e-6
#: Window over which the simulated rate is measured for /healthz.
RATE_WINDOW_S = 1.0
#: The fault kinds that can be injected (GET /api/faults).
FAULT_KINDS = ["gyro-drift"]

State = Literal["starting", "running", "paused", "fault", "stopped"]


class NonFiniteStateError(ArithmeticError):
    """A twin returned a snapshot with a NaN or an infinity where a number must be."""


def non_finite(snap: Snapshot) -> str | None:
    """What is not finite in a snapshot's poses, headings and clock (None if all is)."""
    values = {"t_s": snap.t_s, "true_yaw_rad": snap.true_yaw_rad}
    values["filtered_yaw_rad"] = snap.filtered_yaw_rad
    for name in ("true_pose", "estimate", "dead_reckoning"):
        pose = getattr(snap, name)
        values[f"{name}.x_m"], values[f"{name}.y_m"] = pose.x_m, pose.y_m
        values[f"{name}.yaw_rad"] = pose.yaw_rad
    for name, value in values.items():
        if not math.isfinite(value):
            return f"non-finite {name} ({value}) at t = {snap.t_s:.3f} s"
    return None


def default_twin_factory(config: TwinConfig, seed: int) -> Twin:
    return Twin(config, seed=seed)


@dataclass(slots=True)
class TwinSlot:
    """One twin in the loop, with what the loop keeps about it."""

    name: str
    twin: Twin
    snapshot: Snapshot
    seq: int = 0
    drift: GyroDrift = dataclasses.field(default_factory=GyroDrift)
    drift_since_s: float | None = None
    finished: bool = False
    latest_json: str = ""


class SimLoop:
    """Steps the twins on the wall clock, serves the command queue, publishes frames."""

    def __init__(
        self,
        settings: ServerSettings,
        config: TwinConfig,
        hub: Hub,
        events: EventLog,
        *,
        twin_factory: TwinFactory | None = None,
        names: Iterable[str] = ("main",),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._settings = settings
        self._base_config = config
        self.config = config
        self._hub = hub
        self._events = events
        self._factory = twin_factory or default_twin_factory
        self._names = tuple(names)
        if not self._names:
            raise ValueError("a loop needs at least one twin")
        self._clock = clock
        self._dt = config.rates.base_dt_s
        self._queue: asyncio.Queue[tuple[Command, asyncio.Future[Any]]] = asyncio.Queue(
            maxsize=QUEUE_SIZE
        )
        self._slots: dict[str, TwinSlot] = {}
        self._task: asyncio.Task[None] | None = None
        self._aio: asyncio.AbstractEventLoop | None = None
        self._died: str | None = None
        self._stopped = False

        self.seed = settings.seed or 0  # create_app resolves it against the scenario file
        self.speed = settings.speed
        self.paused = settings.start_paused
        self.fault: str | None = None
        self.run = 0
        self.path_rev = 0
        self._path_info: PathInfo | None = None
        self._step = 0
        self._anchor_wall = 0.0
        self._anchor_step = 0
        self.lag_steps = 0
        self.slipped_steps = 0
        self.ticks = 0
        self.overruns = 0
        self._step_cost = INITIAL_STEP_COST_S
        self._frame_period = 1.0 / settings.stream_rate_hz
        self._next_frame = 0.0
        self._rate_wall = 0.0
        self._rate_step = 0
        self.sim_rate = 0.0
        self._started = time.monotonic()
        self._observers: list[Callable[[dict[str, Any]], None]] = []

    def add_observer(self, observer: Callable[[dict[str, Any]], None]) -> None:
        """Also hand every frame of the first twin (telemetry, nail, event) to ``observer``,
        as a dict, on the event loop's thread. An observer that raises is logged, not fatal."""
        self._observers.append(observer)

    def _notify(self, frame: dict[str, Any]) -> None:
        for observer in self._observers:
            try:
                observer(frame)
            except Exception:
                log.exception("a frame observer failed")

    # ----------------------------------------------------------------------------- lifetime

    async def start(self, run: bool = True) -> None:
        """Build the twins and start ticking (``run=False``: only build them, for a caller
        that drives :meth:`tick` and :meth:`execute` itself)."""
        self._aio = asyncio.get_running_loop()
        twins = await self._build(self.config, self.seed)
        self._install(twins, self.config, self.seed)
        self._next_frame = self._clock()
        self._publish_all()
        if run:
            self._task = asyncio.create_task(self._run(), name="agv-twin loop")

    async def stop(self) -> None:
        """Stop ticking; commands still waiting are refused."""
        task, self._task = self._task, None
        self._stopped = True
        if task is not None:
            task.cancel()
            # The loop task ends by this cancellation; wait() does not re-raise it here.
            await asyncio.wait({task})
        self._fail_pending("the service is shutting down")

    @property
    def alive(self) -> bool:
        return self._task is not None and not self._task.done()

    @property
    def state(self) -> State:
        if self._task is None:
            return "stopped" if self._stopped else "starting"
        if self._died is not None or self._task.done():
            return "stopped"
        if self.fault is not None:
            return "fault"
        return "paused" if self.paused else "running"

    @property
    def frame_state(self) -> Literal["running", "paused", "fault"]:
        if self.fault is not None:
            return "fault"
        return "paused" if self.paused else "running"

    # ----------------------------------------------------------------------------- commands

    async def submit(self, command: Command) -> Any:
        """Carry out a command in the loop; its result, or the ApiError it was refused with."""
        if not self.alive:
            raise ApiError(503, self._died or "the simulation loop is not running")
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        try:
            self._queue.put_nowait((command, future))
        except asyncio.QueueFull:
            raise ApiError(503, "the simulation loop is busy; try again") from None
        try:
            return await asyncio.wait_for(future, self._settings.command_timeout_s)
        except TimeoutError:
            raise ApiError(503, "the simulation loop did not answer in time") from None

    def submit_threadsafe(self, command: Command) -> "concurrent.futures.Future[Any]":
        """Submit from another thread (a viser GUI callback); returns a concurrent future."""
        if self._aio is None:
            raise RuntimeError("the loop has not started")
        return asyncio.run_coroutine_threadsafe(self.submit(command), self._aio)

    def _fail_pending(self, reason: str) -> None:
        while True:
            try:
                _command, future = self._queue.get_nowait()
            except asyncio.QueueEmpty:
                break
            if not future.done():
                future.set_exception(ApiError(503, reason))

    async def _serve_until(self, deadline: float) -> None:
        served = 0
        while served < COMMANDS_PER_TICK:
            remaining = deadline - self._clock()
            try:
                if remaining > 0:
                    async with asyncio.timeout(remaining):
                        item = await self._queue.get()
                else:
                    item = self._queue.get_nowait()
            except (TimeoutError, asyncio.QueueEmpty):
                return
            await self._handle(*item)
            served += 1

    async def _handle(self, command: Command, future: asyncio.Future[Any]) -> None:
        if future.done():  # the requester gave up waiting
            return
        try:
            result = await self.execute(command)
        except ApiError as exc:
            if not future.done():
                future.set_exception(exc)
        except Exception as exc:
            log.exception("command %r failed", command)
            if not future.done():
                future.set_exception(ApiError(500, f"internal error: {type(exc).__name__}: {exc}"))
        else:
            if not future.done():
                future.set_result(result)

    async def execute(self, command: Command) -> Any:
        """Carry out one command now. Only the loop task (or a caller that owns the loop in
        its place, started with ``run=False``) may call this."""
        match command:
            case SetPath():
                return await self._set_path(command)
            case Reset(seed=seed):
                return await self._reset(seed)
            case SetMode():
                return self._set_mode(command)
            case SetGyroDrift(drift=drift):
                return self._set_drift(drift)
            case ClearGyroDrift():
                return self._set_drift(GyroDrift())
            case Pause():
                if not self.paused:
                    self.paused = True
                    self._event("sim", {"action": "paused"})
                    self._refresh()
                return self.status()
            case Resume():
                if self.paused:
                    self.paused = False
                    self._reanchor()
                    self._event("sim", {"action": "resumed"})
                    self._refresh()
                return self.status()
            case Step(steps=steps):
                return await self._single_step(steps)
            case LoadScenario():
                return await self._load_scenario(command)
            case SetSpeed(speed=speed):
                self.speed = speed
                self._reanchor()
                self._event("sim", {"action": "speed", "speed": speed})
                self._refresh()
                return self.status()
        raise ApiError(500, f"unknown command {command!r}")

    async def _load_scenario(self, command: LoadScenario) -> SimStatus:
        seed = self.seed if command.seed is None else command.seed
        try:
            twins = await self._build(command.config, seed)
        except Exception as exc:
            raise ApiError(
                422, f"the twin cannot run this scenario: {type(exc).__name__}: {exc}"
            ) from None
        self._base_config = command.config
        self._install(twins, command.config, seed, path_changed=True)
        self._event(
            "scenario",
            {"seed": seed, "preset": command.config.path.preset, "mode": command.config.mode.name},
        )
        self._publish_all()
        return self.status()

    async def _set_path(self, command: SetPath) -> PathInfo:
        nails = NailMapConfig.model_validate(
            {**self._base_config.nails.model_dump(exclude={"nails"}), **command.nails}
        )
        config = self.config.model_copy(update={"path": command.path, "nails": nails})
        try:
            twins = await self._build(config, self.seed)
        except Exception as exc:
            raise ApiError(
                422, f"path: the twin cannot run this path: {type(exc).__name__}: {exc}"
            ) from None
        self._install(twins, config, self.seed, path_changed=True)
        info = self.path_info
        self._event(
            "path",
            {
                "preset": info.preset,
                "closed": info.closed,
                "length_m": info.length_m,
                "waypoints": len(info.waypoints),
                "nails": len(info.nails),
                "path_rev": self.path_rev,
            },
        )
        self._publish_all()
        return info

    async def _reset(self, seed: int | None) -> SimStatus:
        new_seed = self.seed if seed is None else seed
        try:
            twins = await self._build(self.config, new_seed)
        except Exception as exc:
            raise ApiError(500, f"the twin cannot be reset: {type(exc).__name__}: {exc}") from None
        self._install(twins, self.config, new_seed)
        self._event("sim", {"action": "reset", "seed": new_seed})
        self._publish_all()
        return self.status()

    def _set_mode(self, command: SetMode) -> ModeInfo:
        base = ModeConfig.named(command.preset) if command.preset else self.config.mode
        mode = ModeConfig.model_validate({**base.model_dump(), **command.switches})
        self._guarded(lambda slot: slot.twin.set_mode(mode))
        self.config = self.config.model_copy(update={"mode": mode})
        info = self.mode_info()
        self._event("mode", info.model_dump())
        self._refresh()
        return info

    def _set_drift(self, drift: GyroDrift) -> FaultsInfo:
        def apply(slot: TwinSlot) -> None:
            slot.twin.set_gyro_drift(drift)
            slot.drift = drift
            slot.drift_since_s = slot.twin.time_s

        self._guarded(apply)
        info = self.faults_info()
        self._event("fault", {"fault": "gyro-drift", **info.gyro_drift.model_dump()})
        self._refresh()
        return info

    async def _single_step(self, steps: int) -> SimStatus:
        if self.fault is not None:
            raise ApiError(409, f"the loop is in the fault state ({self.fault}); reset it first")
        if not self.paused:
            raise ApiError(409, "the simulation is running; pause it before stepping")
        left = steps
        while left > 0:
            n = min(left, self._slice_steps())
            if not self._advance(n):
                raise ApiError(500, f"the twin failed: {self.fault}")
            left -= n
            if left:
                await asyncio.sleep(0)
        self._event("sim", {"action": "stepped", "steps": steps})
        self._publish_all()
        return self.status()

    def _guarded(self, action: Callable[[TwinSlot], None]) -> None:
        """Apply a live change to every twin; an exception from one is a fault."""
        try:
            for slot in self._slots.values():
                action(slot)
        except Exception as exc:
            self._enter_fault(exc)
            raise ApiError(500, f"the twin failed: {self.fault}") from None

    # ---------------------------------------------------------------------- building twins

    async def _build(self, config: TwinConfig, seed: int) -> dict[str, Twin]:
        # A new twin is not yet shared with anyone, so it may be built in a worker thread; the
        # event loop goes on serving sockets meanwhile.
        return {name: await asyncio.to_thread(self._factory, config, seed) for name in self._names}

    def _install(
        self, twins: dict[str, Twin], config: TwinConfig, seed: int, path_changed: bool = False
    ) -> None:
        was_fault = self.fault
        self.config = config
        self.seed = seed
        self.run += 1
        if path_changed or self.path_rev == 0:
            self.path_rev += 1
        for name, twin in twins.items():
            old = self._slots.get(name)
            self._slots[name] = TwinSlot(
                name=name,
                twin=twin,
                snapshot=twin.snapshot(),
                seq=old.seq if old else 0,
                drift=config.gyro.drift,
                drift_since_s=0.0,
            )
        main = twins[self._names[0]]
        info = main.path.to_dict()
        surveyed = main.nail_map.surveyed
        self._path_info = PathInfo(
            preset=config.path.preset,
            closed=info["closed"],
            length_m=info["length_m"],
            waypoints=[(float(x), float(y)) for x, y in info["waypoints"]],
            vertex_s_m=info["vertex_s_m"],
            nails=[(float(x), float(y)) for x, y in surveyed.tolist()],
            nail_spacing_m=config.nails.spacing_m if config.nails.nails is None else None,
            path_rev=self.path_rev,
            run=self.run,
        )
        self._step = 0
        self.fault = None
        self._reanchor()
        self._rate_wall, self._rate_step = self._clock(), 0
        if was_fault is not None:
            self._event("loop", {"state": "recovered", "after": was_fault})

    # ------------------------------------------------------------------------------ ticking

    async def _run(self) -> None:
        period = 1.0 / self._settings.tick_rate_hz
        # After an overrun, a short breath for the sockets before the next tick.
        breath = period * (1.0 - self._settings.tick_budget)
        next_tick = self._clock()
        # The time spent between building the twins and this first tick is not the run's.
        self._reanchor()
        self._next_frame = next_tick
        try:
            while True:
                await self._serve_until(next_tick)
                await self.tick(self._clock())
                done = self._clock()
                next_tick += period
                if next_tick < done:
                    self.overruns += 1
                    next_tick = done + breath
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # a bug in the loop itself: say so, keep the service up
            log.exception("the simulation loop stopped")
            self._died = f"the simulation loop stopped: {type(exc).__name__}: {exc}"
            self._fail_pending(self._died)

    async def tick(self, now: float) -> None:
        """One tick at wall time ``now``: catch up with the clock, then publish if due."""
        self.ticks += 1
        if self.fault is None and not self.paused:
            await self._catch_up(now)
        self._measure_rate(now)
        if now >= self._next_frame:
            self._publish_all()
            self._next_frame += self._frame_period
            if self._next_frame <= now:
                self._next_frame = now + self._frame_period

    async def _catch_up(self, now: float) -> None:
        dt = self._dt
        target = self._anchor_step + math.floor((now - self._anchor_wall) * self.speed / dt + 1e-6)
        missing = target - self._step
        if missing <= 0:
            self.lag_steps = 0
            return
        budget_end = time.perf_counter() + self._settings.tick_budget / self._settings.tick_rate_hz
        while missing > 0:
            n = min(missing, self._slice_steps())
            if not self._advance(n):
                return
            missing -= n
            if missing <= 0 or time.perf_counter() >= budget_end:
                break
            await asyncio.sleep(0)  # let the sockets in between slices
        allowed = int(self._settings.max_lag_s * self.speed / dt)
        if missing > allowed:
            slip = missing - allowed
            self._anchor_step -= slip
            self.slipped_steps += slip
            missing = allowed
        self.lag_steps = max(missing, 0)

    def _slice_steps(self) -> int:
        return max(1, int(self._settings.slice_s / self._step_cost))

    def _advance(self, steps: int) -> bool:
        """Advance every twin; False (and the fault state) if one raised."""
        start = time.perf_counter()
        try:
            snaps = [(slot, slot.twin.advance(steps)) for slot in self._slots.values()]
        except Exception as exc:
            self._enter_fault(exc)
            return False
        bad = next((b for _slot, snap in snaps if (b := non_finite(snap)) is not None), None)
        if bad is not None:
            self._enter_fault(NonFiniteStateError(bad))
            return False
        elapsed = time.perf_counter() - start
        if steps >= 10:
            self._step_cost = 0.8 * self._step_cost + 0.2 * (elapsed / steps)
        self._step += steps
        wall = time.time()
        for slot, snap in snaps:
            self._observe(slot, snap, wall)
        return True

    def _observe(self, slot: TwinSlot, snap: Snapshot, wall: float) -> None:
        for event in snap.nail_events:
            self._emit(frames.nail_frame(event, twin=slot.name, wall_time=wall, run=self.run))
        if snap.finished and not slot.finished:
            slot.finished = True
            self._event(
                "finished", {"distance_m": snap.metrics.distance_m}, twin=slot.name, t_s=snap.t_s
            )
        slot.snapshot = snap

    def _refresh(self) -> None:
        """A fresh snapshot after a live change, published at once (read-after-write)."""
        if self.fault is None:
            wall = time.time()
            try:
                snaps = [(slot, slot.twin.snapshot()) for slot in self._slots.values()]
            except Exception as exc:
                self._enter_fault(exc)
                return
            bad = next((b for _slot, snap in snaps if (b := non_finite(snap)) is not None), None)
            if bad is not None:
                self._enter_fault(NonFiniteStateError(bad))
                return
            for slot, snap in snaps:
                self._observe(slot, snap, wall)
        self._publish_all()

    def _reanchor(self) -> None:
        self._anchor_wall = self._clock()
        self._anchor_step = self._step
        self.lag_steps = 0

    def _measure_rate(self, now: float) -> None:
        span = now - self._rate_wall
        if span >= RATE_WINDOW_S:
            self.sim_rate = (self._step - self._rate_step) * self._dt / span
            self._rate_wall, self._rate_step = now, self._step

    def _enter_fault(self, exc: BaseException) -> None:
        reason = f"{type(exc).__name__}: {exc}"
        log.error("twin fault at t = %.3f s: %s", self._step * self._dt, reason, exc_info=exc)
        self.fault = reason
        self.lag_steps = 0
        self._event("loop", {"state": "fault", "reason": reason})
        self._publish_all()

    # ----------------------------------------------------------------------------- frames

    def _publish_all(self) -> None:
        wall = time.time()
        state = self.frame_state
        for slot in self._slots.values():
            slot.seq += 1
            frame = frames.telemetry_frame(
                slot.snapshot,
                seq=slot.seq,
                twin=slot.name,
                wall_time=wall,
                run=self.run,
                state=state,
                speed=self.speed,
                path_rev=self.path_rev,
                drift=frames.drift_info(slot.drift, slot.drift_since_s),
            )
            slot.latest_json = frames.dumps(frame)
            self._hub.publish(slot.latest_json, telemetry=True)
            if slot.name == self._names[0]:
                self._notify(frame)

    def _emit(self, frame: dict[str, Any]) -> None:
        self._events.append(frame)
        self._hub.publish(frames.dumps(frame), telemetry=False)
        if frame.get("twin") == self._names[0]:
            self._notify(frame)

    def _event(
        self, kind: str, data: dict[str, Any], twin: str | None = None, t_s: float | None = None
    ) -> None:
        self._emit(
            frames.event_frame(
                kind,
                data,
                twin=twin or self._names[0],
                wall_time=time.time(),
                t_s=self._step * self._dt if t_s is None else t_s,
                run=self.run,
            )
        )

    # ----------------------------------------------------------------------- read-only views
    # Handlers read these from the event loop's thread; they copy immutable values the loop
    # keeps, and never reach into a twin.

    @property
    def twin_names(self) -> list[str]:
        return list(self._names)

    @property
    def path_info(self) -> PathInfo:
        if self._path_info is None:
            raise ApiError(503, "the simulation has not started")
        return self._path_info

    def latest_json(self, twin: str | None = None) -> str:
        slot = self._slots.get(twin or self._names[0])
        if slot is None or not slot.latest_json:
            raise ApiError(503, "no telemetry yet")
        return slot.latest_json

    def status(self) -> SimStatus:
        return SimStatus(
            state=self.frame_state,
            paused=self.paused,
            speed=self.speed,
            t_s=self._step * self._dt,
            step=self._step,
            run=self.run,
            seed=self.seed,
            fault=self.fault,
            lag_s=self.lag_steps * self._dt,
        )

    def mode_info(self) -> ModeInfo:
        mode = self.config.mode
        return ModeInfo(
            name=mode.name,
            heading_filter=mode.heading_filter,
            fuzzy_pid=mode.fuzzy_pid,
            nail_correction=mode.nail_correction,
        )

    def faults_info(self) -> FaultsInfo:
        slot = self._slots[self._names[0]]
        return FaultsInfo(
            gyro_drift=GyroDriftInfo(**frames.drift_info(slot.drift, slot.drift_since_s)),
            kinds=FAULT_KINDS,
        )

    def metrics_info(self, twin: str | None = None) -> MetricsInfo:
        name = twin or self._names[0]
        slot = self._slots.get(name)
        if slot is None:
            raise ApiError(503, "the simulation has not started")
        snap = slot.snapshot
        return MetricsInfo.model_validate(
            {
                "twin": name,
                "t_s": snap.t_s,
                "run": self.run,
                "mode": self.mode_info(),
                "metrics": dataclasses.asdict(snap.metrics),
            }
        )

    def health(self) -> LoopHealth:
        return LoopHealth(
            state=self.state,
            ticks=self.ticks,
            overruns=self.overruns,
            t_s=self._step * self._dt,
            speed=self.speed,
            lag_s=self.lag_steps * self._dt,
            slipped_s=self.slipped_steps * self._dt,
            sim_rate=self.sim_rate if self.frame_state == "running" else 0.0,
            step_cost_us=self._step_cost * 1e6,
            fault=self.fault or self._died,
            uptime_s=time.monotonic() - self._started,
        )

    @property
    def last_event_id(self) -> int:
        return self._events.last_id
