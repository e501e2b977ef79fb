"""How the loop carries out a command.

REST handlers, WebSocket handlers and viser callbacks (through
:meth:`~server.loop.SimLoop.submit_threadsafe`) put commands on one queue and await their
answer; only the loop task reads the queue, so only the loop task ever touches a twin.
Commands are served between ticks, as soon as they arrive.

A change of path, a scenario or a reset builds fresh twins (off the event loop, in a worker
thread: a twin takes tens of milliseconds to build) and swaps them in only once they are
built, so a configuration the twin refuses changes nothing. A live change of gyro drift
applies to every twin at once, a mode change to the main twin only (a compare twin keeps its
own mode); an exception from one is a fault. After any change a fresh telemetry frame is
published at once, so that a read right after a write sees it.

Adding a compare twin builds it and advances it to the main twin's step in a worker thread
(:func:`server.loop.compare.caught_up`), bounded by ``compare_max_catch_up_s`` of simulated
time. The twins do not step meanwhile (telemetry keeps flowing), and the clock is re-anchored
once it is in, so the wait costs no simulated time.
"""

import asyncio
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from pydantic_core import to_jsonable_python

from server.commands import (
    ClearCompare,
    ClearGyroDrift,
    Command,
    LoadScenario,
    Pause,
    Reset,
    Resume,
    SetCompare,
    SetGyroDrift,
    SetMode,
    SetPath,
    SetSpeed,
    Step,
)
from server.errors import ApiError, FieldError
from server.loop.clock import SimClock
from server.loop.compare import COMPARE, DriftAt, caught_up
from server.loop.publisher import Publisher, mode_info
from server.schemas import (
    CompareInfo,
    EventKind,
    FaultsInfo,
    ModeInfo,
    PathInfo,
    ScenarioInfo,
    SimStatus,
)
from server.settings import ServerSettings
from twin import (
    GyroDrift,
    Layout,
    ModeConfig,
    NailMapConfig,
    Twin,
    TwinConfig,
    check_nail_count,
)

T = TypeVar("T")

#: The fault kinds that can be injected (GET /api/faults).
FAULT_KINDS = ["gyro-drift"]


@dataclass(frozen=True, slots=True)
class BuiltTwins:
    """The twins of an install, by name, with the main twin's layout and its path record
    (``path_rev`` and ``run`` still 0: the install numbers them)."""

    twins: dict[str, Twin]
    layout: Layout
    path_info: PathInfo


class CommandHandling:
    """The commands of :class:`~server.loop.SimLoop`, which provides what is declared here."""

    config: TwinConfig
    _base_config: TwinConfig
    _settings: ServerSettings
    _sim_clock: SimClock
    _clock: Callable[[], float]
    seed: int
    speed: float
    paused: bool
    fault: str | None
    scenario: ScenarioInfo
    path_rev: int
    run: int
    _main: str
    _slots: dict[str, Any]
    _compare_mode: ModeConfig | None
    _compare_info: CompareInfo | None
    _drifts: list[DriftAt]
    _factory: Callable[[TwinConfig, int], Twin]
    _publisher: Publisher
    _frame_period: float
    _next_frame: float
    _requester: "asyncio.Future[Any] | None"

    # Provided by the loop.
    async def _build(self, config: TwinConfig, seed: int) -> BuiltTwins:
        raise NotImplementedError

    def _install(
        self, built: BuiltTwins, config: TwinConfig, seed: int, path_changed: bool = False
    ) -> None:
        raise NotImplementedError

    def _each_twin(self, action: Callable[[Twin], None], only: str | None = None) -> None:
        raise NotImplementedError

    def _advance(self, steps: int) -> bool:
        raise NotImplementedError

    def _reanchor(self) -> None:
        raise NotImplementedError

    def _resnapshot(self) -> None:
        raise NotImplementedError

    def _refresh(self) -> None:
        raise NotImplementedError

    def _publish_all(self) -> None:
        raise NotImplementedError

    def _publish_if_due(self, now: float) -> None:
        raise NotImplementedError

    def _event(self, kind: EventKind, data: dict[str, Any]) -> None:
        raise NotImplementedError

    def _new_slot(self, name: str, twin: Twin) -> Any:
        raise NotImplementedError

    def status(self) -> SimStatus:
        raise NotImplementedError

    @property
    def path_info(self) -> PathInfo:
        raise NotImplementedError

    def faults_info(self) -> FaultsInfo:
        raise NotImplementedError

    def _refuse_if_abandoned(self) -> None:
        """Refuse to install what was built for a requester that gave up waiting
        (command_timeout_s): the command is cancelled, as its answer said, and nothing changes."""
        requester = self._requester
        if requester is not None and requester.done():
            raise ApiError(503, "the command was cancelled: it took too long; nothing changed")

    async def _streaming_while(self, work: Awaitable[T]) -> T:
        """Await ``work`` (done in a worker thread) with the frames flowing meanwhile, on the
        stream's own schedule (the ticks'): the twins stand still, since what is built will
        replace them or join them at this instant, and every watcher goes on getting frames.

        The frames keep the stream's instants rather than a period counted from each wait:
        counted so, each frame came a wake-up late, and commands served back to back (50 path
        changes at once: two seconds of builds with no tick between them) thinned the stream to
        some 35-40 frames a second."""
        job = asyncio.ensure_future(work)
        while not job.done():
            self._publish_if_due(self._clock())
            until_due = self._next_frame - self._clock()
            await asyncio.wait({job}, timeout=min(self._frame_period, max(0.0, until_due)))
        return job.result()

    # ----------------------------------------------------------------------------- commands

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
            case SetCompare():
                return await self._set_compare(command)
            case ClearCompare():
                return self._clear_compare()
        raise ApiError(500, f"unknown command {command!r}")

    async def _load_scenario(self, command: LoadScenario) -> SimStatus:
        seed = self.seed if command.seed is None else command.seed
        try:
            built = await self._build(command.config, seed)
        except Exception as exc:
            raise ApiError(
                422, f"the twin cannot run this scenario: {type(exc).__name__}: {exc}"
            ) from None
        self._base_config = command.config
        self._install(built, command.config, seed, path_changed=True)
        self.scenario = command.scenario
        self._event(
            "scenario",
            {
                "seed": seed,
                "preset": command.config.path.preset,
                "mode": command.config.mode.name,
                "name": command.scenario.name,
                "fit": None if command.scenario.fit is None else command.scenario.fit.id,
            },
        )
        self._publish_all()
        return self.status()

    async def _set_path(self, command: SetPath) -> PathInfo:
        nails = NailMapConfig.model_validate(
            {**self._base_config.nails.model_dump(exclude={"nails"}), **command.nails}
        )
        try:
            check_nail_count(command.path, nails)
        except ValueError as exc:
            raise ApiError(422, errors=[nail_count_error(str(exc))]) from None
        config = self.config.model_copy(update={"path": command.path, "nails": nails})
        try:
            built = await self._build(config, self.seed)
        except Exception as exc:
            raise ApiError(
                422, f"path: the twin cannot run this path: {type(exc).__name__}: {exc}"
            ) from None
        self._install(built, config, self.seed, path_changed=True)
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
            built = await self._build(self.config, new_seed)
        except Exception as exc:
            raise ApiError(500, f"the twin cannot be reset: {type(exc).__name__}: {exc}") from None
        self._install(built, self.config, new_seed)
        self._event("sim", {"action": "reset", "seed": new_seed})
        self._publish_all()
        return self.status()

    def _set_mode(self, command: SetMode) -> ModeInfo:
        base = ModeConfig.named(command.preset) if command.preset else self.config.mode
        mode = ModeConfig.model_validate({**base.model_dump(), **command.switches})
        self._each_twin(lambda twin: twin.set_mode(mode), only=self._main)
        self.config = self.config.model_copy(update={"mode": mode})
        info = mode_info(mode)
        self._event("mode", info.model_dump())
        self._refresh()
        return info

    def _set_drift(self, drift: GyroDrift) -> FaultsInfo:
        self._each_twin(lambda twin: twin.set_gyro_drift(drift))
        self._drifts.append((self._sim_clock.step, drift))
        # The fresh snapshot says what is injected now, and since when.
        self._resnapshot()
        info = self.faults_info()
        self._event("fault", {"fault": "gyro-drift", **to_jsonable_python(info.gyro_drift)})
        self._publish_all()
        return info

    async def _set_compare(self, command: SetCompare) -> CompareInfo:
        if self.fault is not None:
            raise ApiError(409, f"the loop is in the fault state ({self.fault}); reset it first")
        base = ModeConfig.named(command.preset) if command.preset else self.config.mode
        mode = ModeConfig.model_validate({**base.model_dump(), **command.switches})
        clock = self._sim_clock
        steps = clock.step
        limit_s = self._settings.compare_max_catch_up_s
        if clock.t_s > limit_s:
            raise ApiError(
                409,
                f"the run is {clock.t_s:.1f} s in, and a compare twin is advanced to join it "
                f"for at most {limit_s:g} s (compare_max_catch_up_s): reset the run first "
                "(POST /api/sim/reset), then add it",
            )
        config = self.config.model_copy(update={"mode": mode})
        try:
            twin = await self._streaming_while(
                asyncio.to_thread(
                    caught_up, self._factory, config, self.seed, steps, tuple(self._drifts)
                )
            )
        except Exception as exc:
            raise ApiError(
                422, f"the twin cannot run this mode: {type(exc).__name__}: {exc}"
            ) from None
        self._refuse_if_abandoned()
        self._slots[COMPARE] = self._new_slot(COMPARE, twin)
        self._compare_mode = mode
        info = CompareInfo(
            twin="compare",
            mode=mode_info(mode),
            seed=self.seed,
            run=self.run,
            t_s=clock.t_s,
            caught_up_steps=steps,
        )
        self._compare_info = info
        # The wait was not the run's: the clock takes up from now, with nothing to catch up.
        self._reanchor()
        self._event(
            "compare",
            {"action": "added", "mode": info.mode.model_dump(), "caught_up_steps": steps},
        )
        self._refresh()
        return info

    def _clear_compare(self) -> None:
        self._compare_mode = None
        self._compare_info = None
        if self._slots.pop(COMPARE, None) is not None:
            self._publisher.forget(COMPARE)
            self._event("compare", {"action": "removed"})
            self._refresh()

    async def _single_step(self, steps: int) -> SimStatus:
        if self.fault is not None:
            raise ApiError(409, f"the loop is in the fault state ({self.fault}); reset it first")
        if not self.paused:
            raise ApiError(409, "the simulation is running; pause it before stepping")
        left = steps
        while left > 0:
            n = min(left, self._sim_clock.slice_steps(self._settings.slice_s))
            if not self._advance(n):
                raise ApiError(500, f"the twin failed: {self.fault}")
            left -= n
            if left:
                self._publish_if_due(self._clock())  # watchers see the steps as they go
                await asyncio.sleep(0)
        self._event("sim", {"action": "stepped", "steps": steps})
        self._publish_all()
        return self.status()


def nail_count_error(reason: str) -> FieldError:
    """A path whose nails would be too many: the spacing is what to change."""
    return FieldError(field="nail_spacing_m", reason=reason, type="too_many_nails")
