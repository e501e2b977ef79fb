"""One experiment run: a twin driven over a path under a seed, reduced to figures.

``drive(config, seed)`` is a pure function: it builds a :class:`~twin.Twin` with the given
configuration and seed, steps it by whole guidance periods until a closed path has been driven
``laps`` times round (``metrics.laps >= laps``, one by default) or an open one is finished, and
returns the run's figures, over the whole run and lap by lap.
The same (config, seed) always gives the same figures, in any process, so runs can be spread
over a process pool and put back in order without changing a number.

Figures, sampled at the guidance rate (the twin's metrics rate):

- the paper's Table 3 metric: mean |x_true − x_ref| and |y_true − y_ref| against the nearest
  point of the planned path, and the largest offset from it. ``mean_abs_x_dev_m``,
  ``mean_abs_y_dev_m`` and ``max_cross_track_m`` are the twin's own metrics
  (:class:`twin.metrics.PathTracking`); ``plan_mean_abs_x_dev_m``, ``plan_mean_abs_y_dev_m`` and
  ``plan_max_offset_m`` are the same figures taken here, on the same samples, with the same
  reference point (:class:`twin.metrics.PathReference`: a window around the progress,
  re-seated on the nearest point of the whole path where that is nearer; ``tracking_reseated``
  counts the re-seated samples), so the two are identical to the last bit. The experiments'
  tables are of the ``plan_`` figures, which the laps and the instrument are cut from;
- the navigation error |estimate − truth| (what the navigation system gets wrong, as opposed to
  where the vehicle ends up relative to the plan);
- heading errors against the truth, each wrapped to (−π, π]: the heading in use, the inertial
  unit's angle alone, the heading filter's output and the encoders' dead reckoning, RMS and max;
- the nail events by kind (read, ambiguous, clipped, unmatched, missed) and by what the
  navigation decided (applied, gated, unused). A reading corrects the estimate when it is
  applied: ``read`` and ``ambiguous`` ones, and ``clipped`` ones too, which the nail navigation
  weighs as a coarse fix (the nail lies beyond the calibrated range on the side read, up to the
  bar's capture range), unless the gate rejects them. ``nails_without_fix_in_row_max`` is the
  longest run of nail events in a row none of which was applied (a vehicle that has lost the
  line), ``nails_applied`` per lap those that were; ``nails_used`` / ``nails_unused`` and
  ``nails_unused_in_row_max`` count by kind (read or ambiguous against the rest), as they were
  first recorded;
- where the snapshot has them, the nail navigation's line state (``snapshot.line``): changes of
  state, losses, re-acquisitions and stalls;
- silent losses: the vehicle further from the plan than the sensor bar's capture range (a nail
  there goes by unseen, so the line is gone in fact) while the line state still says
  ``locked``, and still says so :data:`SILENT_AFTER_SPACINGS` nail spacings of driving at cruise
  speed later (the line watch hears of a loss at the next nail, or from its covariance: between
  two nails it cannot know); beside them every episode beyond the capture range while
  ``locked``, the longest, the largest offset while ``locked`` and the time spent ``degraded``
  and ``lost``;
- with an instrument (``instrument_sigma_m`` > 0), the Table 3 metric as that instrument
  would measure it (:class:`twin.MeasuringInstrument`), beside the true one.

Each lap's figures (:class:`LapFigures`: the deviations, the largest offset from the plan, the
navigation error at the lap's end, its nail events and line changes, its duration) are kept in
``RunResult.laps``. With ``trace=True`` the per-sample series are returned as well, for the
figures.

A run whose vehicle has stopped with the alarm raised (the line lost, ``on_lost: stop``) and is
reported stalled ends there: nothing in the run would move it again (only a reset or a mode
switch does), so it is flagged incomplete and ``stopped_by_alarm`` at once rather than held to
the time limit.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from twin import Path as PlannedPath
from twin import Snapshot, Twin, TwinConfig
from twin.metrics import PathReference
from twin.noise import NormalStream, spawn_generators

FloatArray = npt.NDArray[np.float64]

#: A run that has not closed its lap (or finished its path) after this many times the time the
#: path takes at cruise speed, plus the margin below, is stopped and flagged incomplete.
TIME_LIMIT_FACTOR = 6.0
TIME_LIMIT_MARGIN_S = 120.0

#: Nail spacings of driving at cruise speed after which a vehicle beyond the bar's capture range
#: with its line state still ``locked`` is a silent loss.
SILENT_AFTER_SPACINGS = 1.5

#: The figures the experiments' tables are of: the Table 3 metric against the plan, re-seated.
X_DEV = "plan_mean_abs_x_dev_m"
Y_DEV = "plan_mean_abs_y_dev_m"
MAX_OFFSET = "plan_max_offset_m"

NAIL_EVENT_KINDS = ("read", "ambiguous", "clipped", "unmatched", "missed")
NAIL_DECISIONS = ("applied", "gated", "unused")
#: The decision of a nail event whose reading corrected the estimate.
USED_DECISION = "applied"
#: The kinds of nail event read within the bar's range.
READ_KINDS = ("read", "ambiguous")


@dataclass(frozen=True, slots=True)
class Trace:
    """The per-sample series of one run (guidance rate), SI units, yaw errors wrapped."""

    t_s: FloatArray
    true_x_m: FloatArray
    true_y_m: FloatArray
    est_x_m: FloatArray
    est_y_m: FloatArray
    progress_m: FloatArray
    cross_track_m: FloatArray
    true_yaw_rad: FloatArray
    heading_error_rad: FloatArray
    inertial_error_rad: FloatArray
    filter_error_rad: FloatArray
    odometry_error_rad: FloatArray
    planned_xy_m: FloatArray
    closed: bool
    nails_xy_m: FloatArray
    nail_reads_xy_m: FloatArray


#: Line states, as the nail navigation names them, that count as a lost line.
LOST_STATES = ("lost",)


@dataclass(frozen=True, slots=True)
class RunResult:
    """The figures of one run and of each of its laps; ``trace`` only when asked for."""

    seed: int
    figures: dict[str, float | int | bool]
    trace: Trace | None = field(default=None, compare=False)
    laps: tuple[dict[str, float | int], ...] = ()


class _Deviation:
    """The running sums of the Table 3 metric: Σ|x − x_ref|, Σ|y − y_ref|, the samples and the
    largest offset from the plan."""

    def __init__(self, path: PlannedPath) -> None:
        self.tracking = PathReference(path)
        self.sum_x = 0.0
        self.sum_y = 0.0
        self.samples = 0
        self.max_offset = 0.0

    def sample(self, x: float, y: float) -> float:
        """One sample at (x, y); its signed offset from the plan, m."""
        ref_x, ref_y, cross_track = self.tracking.nearest(x, y)
        self.sum_x += abs(x - ref_x)
        self.sum_y += abs(y - ref_y)
        self.samples += 1
        self.max_offset = max(self.max_offset, abs(cross_track))
        return cross_track

    @property
    def sums(self) -> tuple[float, float]:
        return self.sum_x, self.sum_y

    def mean(self) -> tuple[float, float]:
        n = max(self.samples, 1)
        return self.sum_x / n, self.sum_y / n


class _Instrument(_Deviation):
    """The Table 3 metric as an instrument of σ per axis and sample reads it: the reading
    (x + e_x, y + e_y) from the run's own ``instrument`` stream, as
    :class:`twin.MeasuringInstrument` draws it, against the path point nearest to the reading."""

    def __init__(self, path: PlannedPath, sigma_m: float, seed: int) -> None:
        super().__init__(path)
        self.sigma_m = sigma_m
        self._draw = NormalStream(spawn_generators(seed)["instrument"])

    def sample(self, x: float, y: float) -> float:
        sigma = self.sigma_m
        mx = x + sigma * self._draw.next()
        return super().sample(mx, y + sigma * self._draw.next())


class SilentLossWatch:
    """Episodes of a vehicle beyond the bar's capture range while its line state says
    ``locked``; one that lasts ``grace_s`` is a silent loss (see the module's docstring)."""

    def __init__(self, capture_m: float | None, grace_s: float) -> None:
        self.capture_m = capture_m
        self.grace_s = grace_s
        self._since: float | None = None
        self._counted = False
        self.episodes = 0
        self.silent = 0
        self.longest_s = 0.0
        self.worst_locked_m = 0.0

    @classmethod
    def of(cls, twin: Twin) -> "SilentLossWatch":
        """The watch for a twin: its bar's capture range, and the time to drive
        :data:`SILENT_AFTER_SPACINGS` nail spacings at cruise speed."""
        config = twin.config
        grace = SILENT_AFTER_SPACINGS * config.nails.spacing_m / config.guidance.cruise_speed_m_s
        return cls(capture_range_m(twin), grace)

    def sample(self, t_s: float, state: str | None, offset_m: float) -> bool:
        """One sample of the line state and the vehicle's offset from the plan; whether a
        silent loss is counted at it."""
        locked = state == "locked"
        if locked:
            self.worst_locked_m = max(self.worst_locked_m, offset_m)
        if not (locked and self.capture_m is not None and offset_m > self.capture_m):
            self._since = None
            self._counted = False
            return False
        if self._since is None:
            self._since = t_s
            self.episodes += 1
        self.longest_s = max(self.longest_s, t_s - self._since)
        if self._counted or t_s - self._since < self.grace_s:
            return False
        self._counted = True
        self.silent += 1
        return True


class _LapCounter:
    """Sums at the start of the current lap, to take each lap's figures as differences."""

    def __init__(self) -> None:
        self.laps: list[dict[str, float | int]] = []
        self._start: dict[str, float] = {"t_s": 0.0, "samples": 0.0, "sx": 0.0, "sy": 0.0}
        self._start.update({"mx": 0.0, "my": 0.0, "ms": 0.0, "px": 0.0, "py": 0.0})
        self.max_cross_track = 0.0
        self.max_offset = 0.0
        self.used = 0
        self.unused = 0
        self.applied = 0
        self.missed = 0
        self.line_changes = 0
        self.lost = 0
        self.silent = 0

    def close(
        self,
        snap: Snapshot,
        nav_error: float,
        deviation: _Deviation,
        instrument: _Instrument | None,
    ) -> None:
        """The lap ends at this snapshot."""
        metrics = snap.metrics
        n = float(metrics.samples)
        sx = metrics.mean_abs_x_dev_m * n
        sy = metrics.mean_abs_y_dev_m * n
        px, py = deviation.sums
        start = self._start
        count = max(n - start["samples"], 1.0)
        lap: dict[str, float | int] = {
            "lap": len(self.laps) + 1,
            "duration_s": snap.t_s - start["t_s"],
            "mean_abs_x_dev_m": (sx - start["sx"]) / count,
            "mean_abs_y_dev_m": (sy - start["sy"]) / count,
            "max_cross_track_m": self.max_cross_track,
            "plan_mean_abs_x_dev_m": (px - start["px"]) / count,
            "plan_mean_abs_y_dev_m": (py - start["py"]) / count,
            "plan_max_offset_m": self.max_offset,
            "end_nav_error_m": nav_error,
            "nails_used": self.used,
            "nails_unused": self.unused,
            "nails_missed": self.missed,
            "nails_applied": self.applied,
            "line_changes": self.line_changes,
            "line_lost": self.lost,
            "silent_losses": self.silent,
        }
        mx = my = ms = 0.0
        if instrument is not None:
            mx, my = instrument.sums
            ms = float(instrument.samples)
            measured = max(ms - start["ms"], 1.0)
            lap["measured_mean_abs_x_dev_m"] = (mx - start["mx"]) / measured
            lap["measured_mean_abs_y_dev_m"] = (my - start["my"]) / measured
        self.laps.append(lap)
        self._start = {"t_s": snap.t_s, "samples": n, "sx": sx, "sy": sy}
        self._start.update({"mx": mx, "my": my, "ms": ms, "px": px, "py": py})
        self.max_cross_track = 0.0
        self.max_offset = 0.0
        self.used = self.unused = self.applied = self.missed = self.line_changes = self.lost = 0
        self.silent = 0


def _wrap(values: FloatArray) -> FloatArray:
    """Angles folded into [−π, π)."""
    return np.asarray(np.remainder(values + math.pi, 2.0 * math.pi) - math.pi, dtype=float)


def _rms(values: FloatArray) -> float:
    return float(math.sqrt(float(np.mean(values * values)))) if values.size else math.nan


def _max_abs(values: FloatArray) -> float:
    return float(np.max(np.abs(values))) if values.size else math.nan


def drive(
    config: TwinConfig,
    seed: int,
    trace: bool = False,
    laps: int = 1,
    instrument_sigma_m: float = 0.0,
) -> RunResult:
    """Drive ``laps`` laps of a closed path, or an open path to its end; the run's figures."""
    twin = Twin(config, seed)
    path = twin.path
    if laps < 1 or (laps > 1 and not path.closed):
        raise ValueError("laps must be at least 1, and 1 on an open path")
    chunk = config.rates.guidance_every
    nominal_s = laps * path.length / config.guidance.cruise_speed_m_s
    max_steps = round(
        (TIME_LIMIT_FACTOR * nominal_s + TIME_LIMIT_MARGIN_S) / config.rates.base_dt_s
    )

    columns: list[list[float]] = [[] for _ in range(12)]
    (t_s, tx, ty, ex, ey, prog, xt, tyaw, e_use, e_in, e_f, e_dr) = columns
    counts = dict.fromkeys(NAIL_EVENT_KINDS, 0)
    decisions = dict.fromkeys(NAIL_DECISIONS, 0)
    reads: list[tuple[float, float]] = []
    completed = False
    steps = 0
    snap = twin.snapshot()
    deviation = _Deviation(path)
    instrument = _Instrument(path, instrument_sigma_m, seed) if instrument_sigma_m > 0.0 else None
    lap = _LapCounter()
    unused_in_row = 0
    worst_unused_in_row = 0
    without_fix_in_row = 0
    worst_without_fix_in_row = 0
    line_state = _line_state(snap)
    line = {"changes": 0, "lost": 0, "reacquired": 0, "stalls": 0}
    stalled = _stalled(snap)
    silent = SilentLossWatch.of(twin)
    time_in = {"degraded": 0.0, "lost": 0.0}
    stopped_by_alarm = False
    while steps < max_steps:
        snap = twin.advance(chunk)
        steps += chunk
        for event in snap.nail_events:
            counts[event.kind] = counts.get(event.kind, 0) + 1
            decisions[event.decision] = decisions.get(event.decision, 0) + 1
            if event.decision == USED_DECISION:
                reads.append((event.nail_x_m, event.nail_y_m))
                without_fix_in_row = 0
                lap.applied += 1
            else:
                without_fix_in_row += 1
                worst_without_fix_in_row = max(worst_without_fix_in_row, without_fix_in_row)
            if event.kind in READ_KINDS:
                unused_in_row = 0
                lap.used += 1
            else:
                unused_in_row += 1
                worst_unused_in_row = max(worst_unused_in_row, unused_in_row)
                lap.unused += 1
                lap.missed += event.kind == "missed"
        state = _line_state(snap)
        if state != line_state:
            line["changes"] += 1
            lap.line_changes += 1
            if state in LOST_STATES:
                line["lost"] += 1
                lap.lost += 1
            elif line_state in LOST_STATES:
                line["reacquired"] += 1
            line_state = state
        now_stalled = _stalled(snap)
        if now_stalled and not stalled:
            line["stalls"] += 1
        stalled = now_stalled
        if snap.finished:
            # The twin stops sampling its metrics once an open path is finished: so do we.
            completed = True
            break
        true_pose = snap.true_pose
        estimate = snap.estimate
        cross_track = deviation.sample(true_pose.x_m, true_pose.y_m)
        if instrument is not None:
            instrument.sample(true_pose.x_m, true_pose.y_m)
        offset = abs(cross_track)
        lap.max_cross_track = max(lap.max_cross_track, abs(snap.cross_track_m))
        lap.max_offset = max(lap.max_offset, offset)
        if state in time_in:
            time_in[state] += chunk * config.rates.base_dt_s
        if silent.sample(snap.t_s, state, offset):
            lap.silent += 1
        t_s.append(snap.t_s)
        tx.append(true_pose.x_m)
        ty.append(true_pose.y_m)
        ex.append(estimate.x_m)
        ey.append(estimate.y_m)
        prog.append(snap.progress_m)
        xt.append(cross_track)
        tyaw.append(snap.true_yaw_rad)
        e_use.append(estimate.yaw_rad - snap.true_yaw_rad)
        e_in.append(snap.inertial_yaw_rad - snap.true_yaw_rad)
        e_f.append(snap.filtered_yaw_rad - snap.true_yaw_rad)
        e_dr.append(snap.dead_reckoning.yaw_rad - snap.true_yaw_rad)
        if path.closed and snap.metrics.laps > len(lap.laps):
            nav = math.hypot(estimate.x_m - true_pose.x_m, estimate.y_m - true_pose.y_m)
            lap.close(snap, nav, deviation, instrument)
            if snap.metrics.laps >= laps:
                completed = True
                break
        if now_stalled and _alarm_stop(snap):
            stopped_by_alarm = True
            break
    if not path.closed and tx:
        lap.close(snap, math.hypot(ex[-1] - tx[-1], ey[-1] - ty[-1]), deviation, instrument)

    arrays = [np.asarray(column, dtype=float) for column in columns]
    (a_t, a_tx, a_ty, a_ex, a_ey, a_prog, a_xt, a_tyaw) = arrays[:8]
    a_use, a_in, a_f, a_dr = (_wrap(a) for a in arrays[8:])
    nav_error = np.hypot(a_ex - a_tx, a_ey - a_ty)
    metrics = snap.metrics
    figures: dict[str, float | int | bool] = {
        "completed": completed,
        "duration_s": float(a_t[-1]) if a_t.size else 0.0,
        "samples": int(metrics.samples),
        "distance_m": float(metrics.distance_m),
        "mean_abs_x_dev_m": float(metrics.mean_abs_x_dev_m),
        "mean_abs_y_dev_m": float(metrics.mean_abs_y_dev_m),
        "max_cross_track_m": float(metrics.max_cross_track_m),
        "plan_mean_abs_x_dev_m": deviation.mean()[0],
        "plan_mean_abs_y_dev_m": deviation.mean()[1],
        "plan_max_offset_m": deviation.max_offset,
        "mean_nav_error_m": float(np.mean(nav_error)) if nav_error.size else math.nan,
        "max_nav_error_m": float(np.max(nav_error)) if nav_error.size else math.nan,
        "end_nav_error_m": float(nav_error[-1]) if nav_error.size else math.nan,
        "heading_rms_error_rad": _rms(a_use),
        "heading_max_error_rad": _max_abs(a_use),
        "inertial_rms_error_rad": _rms(a_in),
        "inertial_max_error_rad": _max_abs(a_in),
        "filter_rms_error_rad": _rms(a_f),
        "filter_max_error_rad": _max_abs(a_f),
        "odometry_rms_error_rad": _rms(a_dr),
        "odometry_max_error_rad": _max_abs(a_dr),
    }
    for kind in NAIL_EVENT_KINDS:
        figures[f"nails_{kind}"] = counts[kind]
    for decision in NAIL_DECISIONS:
        figures[f"nails_{decision}"] = decisions[decision]
    # "Read" counts the readings within the bar's range (read or ambiguous), applied or gated;
    # "applied" those that corrected the estimate, whatever their kind.
    figures["nails_read"] = counts["read"] + counts["ambiguous"]
    figures["laps"] = len(lap.laps)
    figures["nails_unused_in_row_max"] = worst_unused_in_row
    figures["nails_without_fix_in_row_max"] = worst_without_fix_in_row
    if line_state is not None:
        figures["line_changes"] = line["changes"]
        figures["line_lost"] = line["lost"]
        figures["line_reacquired"] = line["reacquired"]
    if stalled is not None:
        figures["stalls"] = line["stalls"]
    if line_state is not None:
        figures["silent_losses"] = silent.silent
        figures["beyond_capture_while_locked"] = silent.episodes
        figures["longest_beyond_capture_locked_s"] = silent.longest_s
        figures["max_cross_track_locked_m"] = silent.worst_locked_m
        figures["time_degraded_s"] = time_in["degraded"]
        figures["time_lost_s"] = time_in["lost"]
        figures["stopped_by_alarm"] = stopped_by_alarm
    figures["tracking_reseated"] = deviation.tracking.reseated
    if instrument is not None:
        figures["measured_mean_abs_x_dev_m"], figures["measured_mean_abs_y_dev_m"] = (
            instrument.mean()
        )

    run_trace = None
    if trace:
        run_trace = Trace(
            t_s=a_t,
            true_x_m=a_tx,
            true_y_m=a_ty,
            est_x_m=a_ex,
            est_y_m=a_ey,
            progress_m=a_prog,
            cross_track_m=a_xt,
            true_yaw_rad=a_tyaw,
            heading_error_rad=a_use,
            inertial_error_rad=a_in,
            filter_error_rad=a_f,
            odometry_error_rad=a_dr,
            planned_xy_m=np.asarray(path.waypoints, dtype=float),
            closed=path.closed,
            nails_xy_m=np.asarray(twin.nail_map.surveyed, dtype=float).reshape(-1, 2),
            nail_reads_xy_m=np.asarray(reads, dtype=float).reshape(-1, 2),
        )
    return RunResult(seed=seed, figures=figures, trace=run_trace, laps=tuple(lap.laps))


def _line_state(snap: Snapshot) -> str | None:
    """The nail navigation's line state, where the snapshot has one (``snapshot.line``)."""
    line = getattr(snap, "line", None)
    if line is None:
        return None
    return str(getattr(line, "state", line))


def _alarm_stop(snap: Snapshot) -> bool:
    """Whether the vehicle stands stopped with the alarm raised over a lost line."""
    line = getattr(snap, "line", None)
    return line is not None and getattr(line, "response", None) == "stop"


def capture_range_m(twin: Twin) -> float | None:
    """How far across the sensor bar a nail is still detected, m, where the twin's nail
    navigation says (``capture_range_m``)."""
    return _nail_navigation_m(twin, "capture_range_m")


def reach_m(twin: Twin) -> float | None:
    """How far across the sensor bar a nail is read, m, where the twin's nail navigation says
    (``reach_m``: the span of the reading its profile uses)."""
    return _nail_navigation_m(twin, "reach_m")


def _nail_navigation_m(twin: Twin, name: str) -> float | None:
    """A distance the twin's nail navigation holds as ``name``, m; the twin keeps it with its
    nail navigation only."""
    value = getattr(getattr(twin, "_nails", None), name, None)
    return float(value) if value is not None else None


def _stalled(snap: Snapshot) -> bool | None:
    """Whether the twin reports a stall, where the snapshot says (``stalled``, on the snapshot
    or its line state)."""
    for holder in (snap, getattr(snap, "line", None)):
        value = getattr(holder, "stalled", None)
        if value is not None:
            return bool(value)
    return None
