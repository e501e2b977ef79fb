"""One experiment run: a twin driven over a path under a seed, reduced to figures.

``drive(config, seed)`` is a pure function: it builds a :class:`~twin.Twin` with the given
configuration and seed, steps it by whole guidance periods until a closed path has been driven
``laps`` times round (``metrics.laps >= laps``, one by default) or an open one is finished, and
returns the run's figures, over the whole run and lap by lap.
The same (config, seed) always gives the same figures, in any process, so runs can be spread
over a process pool and put back in order without changing a number.

Figures, sampled at the guidance rate (the twin's metrics rate):

- the paper's Table 3 metric from the twin's own metrics: mean |x_true − x_ref| and
  |y_true − y_ref| against the nearest point of the planned path;
- the navigation error |estimate − truth| (what the navigation system gets wrong, as opposed to
  where the vehicle ends up relative to the plan);
- heading errors against the truth, each wrapped to (−π, π]: the heading in use, the inertial
  unit's angle alone, the heading filter's output and the encoders' dead reckoning, RMS and max;
- the nail events by kind (read, clipped, unmatched, missed), and the longest run of nail
  events in a row none of which corrected the estimate (a vehicle that has lost the line);
- where the snapshot has them, the nail navigation's line state (``snapshot.line``): changes of
  state, losses, re-acquisitions and stalls;
- with an instrument (``instrument_sigma_m`` > 0), the Table 3 metric as that instrument
  would measure it (:class:`twin.MeasuringInstrument`), beside the true one.

Each lap's figures (:class:`LapFigures`: the deviations, the largest offset from the plan, the
navigation error at the lap's end, its nail events and line changes, its duration) are kept in
``RunResult.laps``. With ``trace=True`` the per-sample series are returned as well, for the
figures.
"""

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from twin import MeasuringInstrument, Snapshot, Twin, TwinConfig

FloatArray = npt.NDArray[np.float64]

#: A run that has not closed its lap (or finished its path) after this many times the time the
#: path takes at cruise speed, plus the margin below, is stopped and flagged incomplete.
TIME_LIMIT_FACTOR = 6.0
TIME_LIMIT_MARGIN_S = 120.0

NAIL_EVENT_KINDS = ("read", "ambiguous", "clipped", "unmatched", "missed")
#: The kinds of nail event whose reading corrected the estimate.
USED_KINDS = ("read", "ambiguous")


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


class _LapCounter:
    """Sums at the start of the current lap, to take each lap's figures as differences."""

    def __init__(self) -> None:
        self.laps: list[dict[str, float | int]] = []
        self._start: dict[str, float] = {"t_s": 0.0, "samples": 0.0, "sx": 0.0, "sy": 0.0}
        self._start.update({"mx": 0.0, "my": 0.0, "ms": 0.0})
        self.max_cross_track = 0.0
        self.used = 0
        self.unused = 0
        self.missed = 0
        self.line_changes = 0
        self.lost = 0

    def close(
        self, snap: Snapshot, nav_error: float, instrument: MeasuringInstrument | None
    ) -> None:
        """The lap ends at this snapshot."""
        metrics = snap.metrics
        n = float(metrics.samples)
        sx = metrics.mean_abs_x_dev_m * n
        sy = metrics.mean_abs_y_dev_m * n
        start = self._start
        count = max(n - start["samples"], 1.0)
        lap: dict[str, float | int] = {
            "lap": len(self.laps) + 1,
            "duration_s": snap.t_s - start["t_s"],
            "mean_abs_x_dev_m": (sx - start["sx"]) / count,
            "mean_abs_y_dev_m": (sy - start["sy"]) / count,
            "max_cross_track_m": self.max_cross_track,
            "end_nav_error_m": nav_error,
            "nails_used": self.used,
            "nails_unused": self.unused,
            "nails_missed": self.missed,
            "line_changes": self.line_changes,
            "line_lost": self.lost,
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
        self._start.update({"mx": mx, "my": my, "ms": ms})
        self.max_cross_track = 0.0
        self.used = self.unused = self.missed = self.line_changes = self.lost = 0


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
    reads: list[tuple[float, float]] = []
    completed = False
    steps = 0
    snap = twin.snapshot()
    instrument = (
        MeasuringInstrument(path, instrument_sigma_m, seed) if instrument_sigma_m > 0.0 else None
    )
    lap = _LapCounter()
    unused_in_row = 0
    worst_unused_in_row = 0
    line_state = _line_state(snap)
    line = {"changes": 0, "lost": 0, "reacquired": 0, "stalls": 0}
    stalled = _stalled(snap)
    while steps < max_steps:
        snap = twin.advance(chunk)
        steps += chunk
        for event in snap.nail_events:
            counts[event.kind] = counts.get(event.kind, 0) + 1
            if event.kind in USED_KINDS:
                reads.append((event.nail_x_m, event.nail_y_m))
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
        if instrument is not None:
            instrument.sample(true_pose.x_m, true_pose.y_m)
        lap.max_cross_track = max(lap.max_cross_track, abs(snap.cross_track_m))
        t_s.append(snap.t_s)
        tx.append(true_pose.x_m)
        ty.append(true_pose.y_m)
        ex.append(estimate.x_m)
        ey.append(estimate.y_m)
        prog.append(snap.progress_m)
        xt.append(snap.cross_track_m)
        tyaw.append(snap.true_yaw_rad)
        e_use.append(estimate.yaw_rad - snap.true_yaw_rad)
        e_in.append(snap.inertial_yaw_rad - snap.true_yaw_rad)
        e_f.append(snap.filtered_yaw_rad - snap.true_yaw_rad)
        e_dr.append(snap.dead_reckoning.yaw_rad - snap.true_yaw_rad)
        if path.closed and snap.metrics.laps > len(lap.laps):
            nav = math.hypot(estimate.x_m - true_pose.x_m, estimate.y_m - true_pose.y_m)
            lap.close(snap, nav, instrument)
            if snap.metrics.laps >= laps:
                completed = True
                break
    if not path.closed and tx:
        lap.close(snap, math.hypot(ex[-1] - tx[-1], ey[-1] - ty[-1]), instrument)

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
    # "Read" counts every reading that was used, near the bar's reach or not.
    figures["nails_read"] = counts["read"] + counts["ambiguous"]
    figures["laps"] = len(lap.laps)
    figures["nails_unused_in_row_max"] = worst_unused_in_row
    if line_state is not None:
        figures["line_changes"] = line["changes"]
        figures["line_lost"] = line["lost"]
        figures["line_reacquired"] = line["reacquired"]
    if stalled is not None:
        figures["stalls"] = line["stalls"]
    if instrument is not None:
        figures["measured_mean_abs_x_dev_m"] = instrument.mean_abs_x_dev_m
        figures["measured_mean_abs_y_dev_m"] = instrument.mean_abs_y_dev_m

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


def _stalled(snap: Snapshot) -> bool | None:
    """Whether the twin reports a stall, where the snapshot says (``stalled``, on the snapshot
    or its line state)."""
    for holder in (snap, getattr(snap, "line", None)):
        value = getattr(holder, "stalled", None)
        if value is not None:
            return bool(value)
    return None
