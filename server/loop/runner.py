"""The loop task: it builds the twins, ticks on the wall clock, and keeps what it publishes.

Each tick serves the commands waiting (:mod:`server.loop.handling`), works out from the clock
(:mod:`server.loop.clock`) how many base steps the twins are short of the wall clock, and
advances them by those in slices of about ``slice_s`` of work, each followed by a hand-back to
the event loop, so sockets are served even at high speed factors; it stops for the tick when
``tick_budget`` of the tick period is spent. Telemetry goes out at the stream rate, whatever the
tick rate (:mod:`server.loop.publisher`).

Faults. An exception from a twin, or a snapshot with a NaN where a number must be, puts the
loop in the fault state: stepping stops, the reason shows in /healthz and in an ``event``
frame, frames keep flowing (with ``state: "fault"``, and the last good snapshot) and commands
keep being served; a reset (or a new path) recovers.

Several twins can run in the loop side by side, stepped in lockstep on the same clock: the
twins it is built with (``names``; "main" in the service) and, on request, a compare twin in
another mode on the same seed (:mod:`server.loop.compare`). Resets, path changes, scenarios,
drift and the clock's commands apply to every twin; a mode change to the first only.
"""

import asyncio
import concurrent.futures
import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

from server.collector import build_in_thread
from server.commands import Command, SetCompare, Step
from server.errors import ApiError
from server.events import EventLog
from server.hub import Hub
from server.loop.clock import SimClock
from server.loop.compare import COMPARE, DriftAt, paper_table3, reduction
from server.loop.handling import FAULT_KINDS, BuiltTwins, CommandHandling
from server.loop.publisher import FrameState, Observer, Publisher, Tap, mode_info
from server.schemas import (
    DEFAULT_SCENARIO,
    CompareInfo,
    EventKind,
    FaultsInfo,
    GyroDriftInfo,
    LoopHealth,
    MetricsInfo,
    MetricsReport,
    ModeInfo,
    NavigationHealth,
    PathInfo,
    ScenarioInfo,
    SimStatus,
)
from server.settings import ServerSettings
from twin import Layout, ModeConfig, Snapshot, Twin, TwinConfig

log = logging.getLogger(__name__)

TwinFactory = Callable[[TwinConfig, int], Twin]

#: Commands waiting at most; beyond that a request is answered 503 at once.
QUEUE_SIZE = 1000
#: Commands served at most between two ticks, so a flood cannot stop the clock.
COMMANDS_PER_TICK = 100
#: How many times the measured step cost a request waits per step a compare twin catches up.
CATCH_UP_MARGIN = 4.0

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
    """One twin in the loop, with its latest snapshot."""

    name: str
    twin: Twin
    snapshot: Snapshot
    finished: bool = False
    stalled: bool = False


class SimLoop(CommandHandling):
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
        scenario: ScenarioInfo = DEFAULT_SCENARIO,
    ) -> None:
        self._settings = settings
        #: Which scenario the run uses (the last one loaded), for GET /api/sim.
        self.scenario = scenario
        self._base_config = config
        self.config = config
        self._events = events
        self._factory = twin_factory or default_twin_factory
        self._names = tuple(names)
        if not self._names or COMPARE in self._names:
            raise ValueError(f"a loop needs at least one twin, none named {COMPARE!r}")
        self._main = self._names[0]
        self._publisher = Publisher(hub, events, self._main)
        self._clock = clock
        self._sim_clock = SimClock(config.rates.base_dt_s)
        self._queue: asyncio.Queue[tuple[Command, asyncio.Future[Any]]] = asyncio.Queue(
            maxsize=QUEUE_SIZE
        )
        self._slots: dict[str, TwinSlot] = {}
        #: The compare twin's mode (None: no compare twin), and what the API says of it.
        self._compare_mode: ModeConfig | None = None
        self._compare_info: CompareInfo | None = None
        #: The drifts injected in this run, at their base steps (a compare twin replays them).
        self._drifts: list[DriftAt] = []
        self._task: asyncio.Task[None] | None = None
        self._aio: asyncio.AbstractEventLoop | None = None
        self._died: str | None = None
        #: The answer the command being carried out owes (None between commands).
        self._requester: asyncio.Future[Any] | None = None
        self._stopped = False

        self.seed = settings.seed or 0  # create_app resolves it against the scenario file
        self.speed = settings.speed
        self.paused = settings.start_paused
        self.fault = None
        self.run = 0
        self.path_rev = 0
        self._layout: Layout | None = None
        self._path_info: PathInfo | None = None
        self.ticks = 0
        self.overruns = 0
        self._frame_period = 1.0 / settings.stream_rate_hz
        self._next_frame = 0.0
        self._started = time.monotonic()

    def add_observer(self, observer: Observer) -> None:
        """Also hand every frame of the first twin (telemetry, nail, event) to ``observer``,
        as a model of :mod:`server.schemas`, on the event loop's thread. An observer that
        raises is logged, not fatal."""
        self._publisher.add_observer(observer)

    def add_tap(self, tap: Tap) -> None:
        """Also hand every frame of every twin, with its JSON text, to ``tap`` (a recorder),
        on the event loop's thread. It must be quick; one that raises is logged, not fatal."""
        self._publisher.add_tap(tap)

    # ----------------------------------------------------------------------------- lifetime

    async def start(self, run: bool = True) -> None:
        """Build the twins and start ticking (``run=False``: only build them, for a caller
        that drives :meth:`tick` and :meth:`execute` itself)."""
        self._aio = asyncio.get_running_loop()
        built = await self._build(self.config, self.seed)
        # The twin's compiled kernels compile on their first steps (seconds, once per install:
        # numba caches them). A throwaway twin takes them here, in a worker thread, so that the
        # loop's clock does not start with that time slipped.
        try:
            await asyncio.to_thread(
                self._factory(self.config, self.seed).advance, self.config.rates.guidance_every
            )
        except Exception:
            # A twin that fails at once fails again in the loop, which reports it (fault).
            log.debug("the warm-up twin failed", exc_info=True)
        self._install(built, self.config, self.seed)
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
    def frame_state(self) -> FrameState:
        if self.fault is not None:
            return "fault"
        return "paused" if self.paused else "running"

    # ------------------------------------------------------------------------ the queue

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
            return await asyncio.wait_for(asyncio.shield(future), self._wait_s(command))
        except TimeoutError:
            if isinstance(command, Step) and self._requester is future:
                # Steps taken cannot be taken back: a step begun is waited for to its end
                # (at most MAX_STEP_STEPS, in slices, with the stream going on).
                return await future
            # Cancelled: a command not yet begun is skipped, and one whose twins are still
            # being built (or a compare twin still catching up) installs nothing.
            future.cancel()
            raise ApiError(
                503, "the simulation loop did not answer in time: the command was cancelled"
            ) from None

    def _wait_s(self, command: Command) -> float:
        """How long a request waits for ``command``: the command timeout, and for a compare
        twin the time its catching up may take (at the measured step cost, with a margin for
        a busy machine)."""
        wait = self._settings.command_timeout_s
        clock = self._sim_clock
        if isinstance(command, SetCompare):
            catch_up_steps = min(clock.t_s, self._settings.compare_max_catch_up_s) / clock.dt
            wait += CATCH_UP_MARGIN * catch_up_steps * clock.step_cost_s
        return wait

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
        self._requester = future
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
        finally:
            self._requester = None

    def _each_twin(self, action: Callable[[Twin], None], only: str | None = None) -> None:
        """Apply a live change to every twin (or to the one named ``only``); an exception
        from one is a fault."""
        try:
            for slot in self._slots.values():
                if only is None or slot.name == only:
                    action(slot.twin)
        except Exception as exc:
            self._enter_fault(exc)
            raise ApiError(500, f"the twin failed: {self.fault}") from None

    # ---------------------------------------------------------------------- building twins

    def _twin_configs(self, config: TwinConfig) -> dict[str, TwinConfig]:
        """The configuration of each twin: ``config``, in its own mode for the compare twin."""
        configs = dict.fromkeys(self._names, config)
        if self._compare_mode is not None:
            configs[COMPARE] = config.model_copy(update={"mode": self._compare_mode})
        return configs

    async def _build(self, config: TwinConfig, seed: int) -> BuiltTwins:
        # A new twin is not yet shared with anyone, so it may be built in a worker thread; the
        # event loop goes on serving sockets meanwhile. The main twin's layout and path record
        # are made there too: for a map of thousands of nails they are tens of milliseconds of
        # Python that would otherwise hold up every stream.
        twins: dict[str, Twin] = {}
        survey: tuple[Layout, PathInfo] | None = None
        for name, twin_config in self._twin_configs(config).items():
            if name == self._main:
                twin, survey = await self._streaming_while(
                    build_in_thread(self._build_surveyed, twin_config, seed)
                )
            else:
                twin = await self._streaming_while(
                    build_in_thread(self._factory, twin_config, seed)
                )
            twins[name] = twin
        assert survey is not None  # the main twin is always among the names
        return BuiltTwins(twins=twins, layout=survey[0], path_info=survey[1])

    def _build_surveyed(
        self, config: TwinConfig, seed: int
    ) -> tuple[Twin, tuple[Layout, PathInfo]]:
        """The main twin with its layout and path record (path_rev and run set on install)."""
        twin = self._factory(config, seed)
        layout = twin.layout()
        info = PathInfo(
            preset=layout.preset,
            closed=layout.closed,
            length_m=layout.length_m,
            waypoints=list(layout.waypoints),
            vertex_s_m=list(layout.vertex_s_m),
            nails=list(layout.nails),
            nail_spacing_m=config.nails.spacing_m if config.nails.nails is None else None,
            path_rev=0,
            run=0,
        )
        return twin, (layout, info)

    def _new_slot(self, name: str, twin: Twin) -> TwinSlot:
        snapshot = twin.snapshot()
        # A twin that joins after the end of an open path has no "finished" event to give.
        return TwinSlot(name=name, twin=twin, snapshot=snapshot, finished=snapshot.finished)

    def _install(
        self, built: BuiltTwins, config: TwinConfig, seed: int, path_changed: bool = False
    ) -> None:
        self._refuse_if_abandoned()
        twins = built.twins
        was_fault = self.fault
        self.config = config
        self.seed = seed
        self.run += 1
        if path_changed or self.path_rev == 0:
            self.path_rev += 1
        self._slots = {
            name: TwinSlot(name=name, twin=twin, snapshot=twin.snapshot())
            for name, twin in twins.items()
        }
        self._drifts = []
        if self._compare_info is not None:
            self._compare_info = self._compare_info.model_copy(
                update={"seed": seed, "run": self.run, "t_s": 0.0, "caught_up_steps": 0}
            )
        self._layout = built.layout
        self._path_info = built.path_info.model_copy(
            update={"path_rev": self.path_rev, "run": self.run}
        )
        self.fault = None
        # A scenario may step by another dt: the clock runs on the twins' own.
        self._sim_clock.restart(self._clock(), config.rates.base_dt_s)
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
        self._sim_clock.measure_rate(now)
        self._publish_if_due(now)

    def _publish_if_due(self, now: float) -> None:
        """Publish every twin's frame if the stream's period has come round."""
        if now >= self._next_frame:
            self._publish_all()
            self._next_frame += self._frame_period
            if self._next_frame <= now:
                self._next_frame = now + self._frame_period

    async def _catch_up(self, now: float) -> None:
        clock = self._sim_clock
        missing = clock.missing(now, self.speed)
        if missing <= 0:
            clock.lag_steps = 0
            return
        budget_end = time.perf_counter() + self._settings.tick_budget / self._settings.tick_rate_hz
        while missing > 0:
            n = min(missing, clock.slice_steps(self._settings.slice_s))
            if not self._advance(n):
                return
            missing -= n
            if missing <= 0 or time.perf_counter() >= budget_end:
                break
            await asyncio.sleep(0)  # let the sockets in between slices
        clock.settle(missing, self.speed, self._settings.max_lag_s)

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
        self._sim_clock.advanced(steps, time.perf_counter() - start)
        wall = time.time()
        for slot, snap in snaps:
            self._observe(slot, snap, wall)
        return True

    def _observe(self, slot: TwinSlot, snap: Snapshot, wall: float) -> None:
        for event in snap.nail_events:
            self._publisher.nail(event, twin=slot.name, wall_time=wall, run=self.run)
        for change in snap.line_events:
            self._event(
                "line",
                {
                    "state": change.state,
                    "previous": change.previous,
                    "reason": change.reason,
                    "missed_in_row": change.missed_in_row,
                    "cross_sigma_m": change.cross_sigma_m,
                },
                twin=slot.name,
                t_s=change.t_s,
            )
        if snap.stalled != slot.stalled:
            slot.stalled = snap.stalled
            self._event(
                "stall",
                {"stalled": snap.stalled, "progress_m": snap.progress_m},
                twin=slot.name,
                t_s=snap.t_s,
            )
        if snap.finished and not slot.finished:
            slot.finished = True
            self._event(
                "finished", {"distance_m": snap.metrics.distance_m}, twin=slot.name, t_s=snap.t_s
            )
        slot.snapshot = snap

    def _resnapshot(self) -> None:
        """Fresh snapshots after a live change (none in the fault state: the last good ones
        stay)."""
        if self.fault is not None:
            return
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

    def _refresh(self) -> None:
        """A fresh snapshot after a live change, published at once (read-after-write)."""
        self._resnapshot()
        self._publish_all()

    def _reanchor(self) -> None:
        self._sim_clock.reanchor(self._clock())

    def _enter_fault(self, exc: BaseException) -> None:
        reason = f"{type(exc).__name__}: {exc}"
        log.error("twin fault at t = %.3f s: %s", self._sim_clock.t_s, reason, exc_info=exc)
        self.fault = reason
        self._sim_clock.lag_steps = 0
        self._event("loop", {"state": "fault", "reason": reason})
        self._publish_all()

    # ----------------------------------------------------------------------------- frames

    def _publish_all(self) -> None:
        wall = time.time()
        state = self.frame_state
        for slot in self._slots.values():
            self._publisher.telemetry(
                slot.name,
                slot.snapshot,
                wall_time=wall,
                run=self.run,
                state=state,
                speed=self.speed,
                path_rev=self.path_rev,
            )

    def announce(self, kind: EventKind, data: dict[str, Any]) -> None:
        """Publish (and log) an event frame of the main twin at the current simulated time,
        for what happens beside the loop (a recording started); on the event loop's thread."""
        self._event(kind, data)

    def _event(
        self,
        kind: EventKind,
        data: dict[str, Any],
        twin: str | None = None,
        t_s: float | None = None,
    ) -> None:
        self._publisher.event(
            kind,
            data,
            twin=twin,
            wall_time=time.time(),
            t_s=self._sim_clock.t_s if t_s is None else t_s,
            run=self.run,
        )

    # ----------------------------------------------------------------------- read-only views
    # Handlers read these from the event loop's thread; they copy immutable values the loop
    # keeps, and never reach into a twin.

    @property
    def twin_names(self) -> list[str]:
        """The twins running, the main one first."""
        return list(self._slots) if self._slots else list(self._names)

    @property
    def layout(self) -> Layout:
        """The path, nails and vehicle geometry of the run (of the first twin)."""
        if self._layout is None:
            raise ApiError(503, "the simulation has not started")
        return self._layout

    @property
    def path_info(self) -> PathInfo:
        if self._path_info is None:
            raise ApiError(503, "the simulation has not started")
        return self._path_info

    def latest_json(self, twin: str | None = None) -> str:
        name = twin or self._main
        if self._slots and name not in self._slots:
            raise ApiError(404, f"no twin {name!r} runs (running: {', '.join(self._slots)})")
        text = self._publisher.latest_json(name)
        if not text:
            raise ApiError(503, "no telemetry yet")
        return text

    def status(self) -> SimStatus:
        clock = self._sim_clock
        return SimStatus(
            state=self.frame_state,
            paused=self.paused,
            speed=self.speed,
            t_s=clock.t_s,
            step=clock.step,
            run=self.run,
            seed=self.seed,
            fault=self.fault,
            lag_s=clock.lag_s,
            scenario=self.scenario,
        )

    def mode_info(self) -> ModeInfo:
        return mode_info(self.config.mode)

    def faults_info(self) -> FaultsInfo:
        slot = self._slots[self._main]
        return FaultsInfo(
            gyro_drift=GyroDriftInfo.of(slot.snapshot.injected_drift), kinds=FAULT_KINDS
        )

    def metrics_info(self, twin: str | None = None) -> MetricsInfo:
        name = twin or self._main
        slot = self._slots.get(name)
        if slot is None:
            raise ApiError(503, "the simulation has not started")
        snap = slot.snapshot
        mode = ModeInfo(
            name=snap.mode,
            heading_filter=snap.heading_filter,
            fuzzy_pid=snap.fuzzy_pid,
            nail_correction=snap.nail_correction,
        )
        return MetricsInfo(twin=name, t_s=snap.t_s, run=self.run, mode=mode, metrics=snap.metrics)

    def metrics_report(self) -> MetricsReport:
        """Both twins' figures, the live reduction and the paper's."""
        main = self.metrics_info(self._main)
        compare = self.metrics_info(COMPARE) if COMPARE in self._slots else None
        return MetricsReport(
            main=main,
            compare=compare,
            reduction=reduction(main, compare) if compare is not None else None,
            paper=paper_table3(self.layout.preset),
        )

    def compare_info(self) -> CompareInfo | None:
        """The compare twin, or None when none runs."""
        return self._compare_info

    def navigation_health(self) -> NavigationHealth | None:
        """The first twin's guide line, from its latest snapshot (None before it has one)."""
        slot = self._slots.get(self._names[0])
        if slot is None:
            return None
        snap = slot.snapshot
        return NavigationHealth(
            twin=slot.name,
            nail_correction=snap.nail_correction,
            line=snap.line,
            stalled=snap.stalled,
        )

    def health(self) -> LoopHealth:
        clock = self._sim_clock
        return LoopHealth(
            state=self.state,
            ticks=self.ticks,
            overruns=self.overruns,
            t_s=clock.t_s,
            speed=self.speed,
            lag_s=clock.lag_s,
            slipped_s=clock.slipped_s,
            sim_rate=clock.sim_rate if self.frame_state == "running" else 0.0,
            step_cost_us=clock.step_cost_s * 1e6,
            fault=self.fault or self._died,
            uptime_s=time.monotonic() - self._started,
        )

    @property
    def last_event_id(self) -> int:
        return self._events.last_id
