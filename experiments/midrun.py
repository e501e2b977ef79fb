"""Changes in the middle of a run: the nail correction switched on after driving without it,
and a gyro drift the navigation did not expect, injected at once.

**Switched on mid-run.** What an operator does after a reset: the vehicle starts in the
conventional mode on the trapezoid and is switched to the improved mode (of each profile) at
each of :data:`SWITCH_TIMES_S` (or the command's ``--switch-times``). The switch opens a fresh fix window from the estimate as it is
(:meth:`twin.Twin.set_mode`); the question is whether the first nails take the vehicle back to
the line. A switch counts against the target only while the vehicle is still within the sensor
bar's reach of the line (the span of the reading its profile uses: eq. 12's table, ±28–30 mm,
for ``paper``; the normalised difference's, ±43–58 mm, for ``extended``): a vehicle further
off is past what a nail reading can tell it, and its line state is what matters then. Per run:
the vehicle's offset from the plan at the switch, the time to the first applied fix, the
largest offset over the lap (one path length driven) that starts at that fix and over the lap
after it, and whether the line was ever lost (and the vehicle stopped with the alarm). Target
(issue 11): at most 5 cm within one lap, that is over the lap from the first fix; beside it, the
runs that are within 5 cm from one lap after the first fix on (over the lap after it, the line
kept), the target read as settling within a lap: a vehicle switched on 5 cm off, or with its
heading degrees off, cannot meet the first and may meet the second. Offsets are
distances to the nearest point of the whole planned path (the trapezoid's legs lie far apart).

**A drift step.** The improved mode drives :data:`STEP_AT_S` s, then the gyro's drift steps
by :data:`STEP_DPS` °/s at once (a gyro warming, a fault) and the run goes on for
:data:`STEP_RUN_S` s. A vehicle keeps the line or, if the drift is learnt too slowly and the
line is lost, stops with the alarm raised; the one outcome that must not happen is a silent one:
the vehicle beyond the bar's capture range while the line state still says ``locked``, and still
says so after the time it takes to drive to the next nail and half way to the one after
(:class:`experiments.drive.SilentLossWatch`). Each run also reports how long its vehicle was
beyond the capture range while ``locked`` at the longest (the nail under-read before the loss).
"""

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from experiments import figures
from experiments.drive import SilentLossWatch, reach_m
from experiments.output import (
    Context,
    Section,
    markdown_table,
    seeds_note,
    text_table,
    verdict,
    write_json,
    write_text,
)
from experiments.profiles import improved_label, with_profile
from experiments.stats import spread
from experiments.table3 import on_path
from twin import GyroDrift, ModeConfig, Snapshot, Twin, TwinConfig

#: When the improved mode is switched on, s after the start.
SWITCH_TIMES_S = (1.0, 3.0, 6.0, 10.0, 15.0, 20.0)
#: The latest switch the command takes, s (the conventional mode is metres off by then).
MAX_SWITCH_S = 600.0
#: The target: the largest offset from the plan over the lap from the first fix, m.
SWITCH_TARGET_M = 0.05
#: A run with no fix this long after the switch is given up, s.
FIRST_FIX_TIMEOUT_S = 60.0
#: The drift step: when, how large and how long the run goes on after it.
STEP_AT_S = 15.0
STEP_DPS = 0.5
STEP_RUN_S = 45.0
PATH = "trapezoid"


@dataclass(frozen=True, slots=True)
class SwitchRun:
    """One switch to the improved mode: where the vehicle was, and what the nails made of it.
    Distances in m, times in s; NaN where the run never got there (no fix)."""

    seed: int
    switch_s: float
    offset_at_switch_m: float
    reach_m: float
    first_fix_after_s: float
    max_before_fix_m: float
    max_first_lap_m: float
    max_second_lap_m: float
    line_lost: bool
    stopped_by_alarm: bool
    silent_loss: bool
    longest_beyond_capture_locked_s: float
    end_state: str

    @property
    def in_reach(self) -> bool:
        return self.offset_at_switch_m <= self.reach_m


@dataclass(frozen=True, slots=True)
class StepRun:
    """One drift step: the largest offset after it, and how the line came out of it."""

    seed: int
    state_at_step: str
    max_after_step_m: float
    max_while_locked_m: float
    line_lost: bool
    stopped_by_alarm: bool
    silent_loss: bool
    longest_beyond_capture_locked_s: float
    lost_at_s: float
    end_state: str


def _offset_m(twin: Twin, snap: Snapshot) -> float:
    """How far the vehicle is from the nearest point of the planned path, m."""
    pose = snap.true_pose
    near = twin.path.nearest(pose.x_m, pose.y_m)
    return math.hypot(pose.x_m - near.x, pose.y_m - near.y)


def switch_on(config: TwinConfig, seed: int, switch_s: float) -> SwitchRun:
    """Drive ``config`` in the conventional mode until ``switch_s``, switch to its improved mode
    and follow the first fix and the two laps after it."""
    improved = config.mode
    twin = Twin(config.model_copy(update={"mode": ModeConfig.conventional()}), seed)
    snap = twin.run_for(switch_s)
    reach = reach_m(twin) or twin.calibration.difference_range_m
    watch = SilentLossWatch.of(twin)
    at_switch = _offset_m(twin, snap)
    twin.set_mode(improved)
    chunk = config.rates.guidance_every
    lap_m = twin.path.length
    first_fix_t = math.nan
    fix_distance = 0.0
    before = first = second = 0.0
    lost = False
    while True:
        snap = twin.advance(chunk)
        offset = _offset_m(twin, snap)
        lost = lost or snap.line.state == "lost"
        watch.sample(snap.t_s, snap.line.state, offset)
        if math.isnan(first_fix_t):
            if any(e.decision == "applied" for e in snap.nail_events):
                first_fix_t = snap.t_s
                fix_distance = snap.metrics.distance_m
                first = offset
            else:
                before = max(before, offset)
                if snap.t_s > switch_s + FIRST_FIX_TIMEOUT_S:
                    break
        else:
            driven = snap.metrics.distance_m - fix_distance
            if driven <= lap_m:
                first = max(first, offset)
            elif driven <= 2.0 * lap_m:
                second = max(second, offset)
            else:
                break
        if snap.stalled and snap.line.response == "stop":
            break
    fixed = not math.isnan(first_fix_t)
    return SwitchRun(
        seed=seed,
        switch_s=switch_s,
        offset_at_switch_m=at_switch,
        reach_m=reach,
        first_fix_after_s=first_fix_t - switch_s if fixed else math.nan,
        max_before_fix_m=before,
        max_first_lap_m=first if fixed else math.nan,
        max_second_lap_m=second if fixed else math.nan,
        line_lost=lost,
        stopped_by_alarm=snap.line.response == "stop",
        silent_loss=watch.silent > 0,
        longest_beyond_capture_locked_s=watch.longest_s,
        end_state=snap.line.state,
    )


def drift_step(config: TwinConfig, seed: int, step_dps: float = STEP_DPS) -> StepRun:
    """Drive ``config`` for :data:`STEP_AT_S`, step the gyro's drift by ``step_dps`` and go on
    for :data:`STEP_RUN_S`."""
    twin = Twin(config, seed)
    at_step = twin.run_for(STEP_AT_S)
    watch = SilentLossWatch.of(twin)
    twin.set_gyro_drift(GyroDrift(bias_dps=step_dps))
    chunk = config.rates.guidance_every
    worst = 0.0
    lost = False
    lost_at = math.nan
    snap = twin.snapshot()
    while snap.t_s < STEP_AT_S + STEP_RUN_S:
        snap = twin.advance(chunk)
        offset = _offset_m(twin, snap)
        worst = max(worst, offset)
        watch.sample(snap.t_s, snap.line.state, offset)
        if snap.line.state == "lost" and not lost:
            lost = True
            lost_at = snap.t_s
    return StepRun(
        seed=seed,
        state_at_step=at_step.line.state,
        max_after_step_m=worst,
        max_while_locked_m=watch.worst_locked_m,
        line_lost=lost,
        stopped_by_alarm=snap.line.response == "stop",
        silent_loss=watch.silent > 0,
        longest_beyond_capture_locked_s=watch.longest_s,
        lost_at_s=lost_at,
        end_state=snap.line.state,
    )


def _cm(value: float) -> float:
    return 100.0 * value


def switch_summary(runs: list[SwitchRun]) -> dict[str, Any]:
    """One profile's switches: those within the bar's reach against the target, and the rest."""
    reached = [r for r in runs if r.in_reach]
    fixed = [r for r in reached if not math.isnan(r.max_first_lap_m)]
    met = [r for r in fixed if r.max_first_lap_m <= SWITCH_TARGET_M and not r.line_lost]
    settled = [r for r in fixed if r.max_second_lap_m <= SWITCH_TARGET_M and not r.line_lost]
    by_time: dict[str, Any] = {}
    for t in sorted({r.switch_s for r in runs}):
        at = [r for r in runs if r.switch_s == t]
        inside = [r for r in at if r.in_reach]
        by_time[f"{t:g}"] = {
            "runs": len(at),
            "in_reach": len(inside),
            "offset_at_switch_cm": spread([_cm(r.offset_at_switch_m) for r in at]).as_dict(),
            "first_fix_after_s": spread([r.first_fix_after_s for r in inside]).as_dict(),
            "max_first_lap_cm": spread([_cm(r.max_first_lap_m) for r in inside]).as_dict(),
            "max_second_lap_cm": spread([_cm(r.max_second_lap_m) for r in inside]).as_dict(),
            "met": sum(1 for r in inside if r in met),
        }
    return {
        "runs": len(runs),
        "in_reach": len(reached),
        "fixed": len(fixed),
        "met": len(met),
        "settled": len(settled),
        "max_first_lap_cm": spread([_cm(r.max_first_lap_m) for r in fixed]).as_dict(),
        "max_second_lap_cm": spread([_cm(r.max_second_lap_m) for r in fixed]).as_dict(),
        "first_fix_after_s": spread([r.first_fix_after_s for r in fixed]).as_dict(),
        "not_met": [
            {"seed": r.seed, "switch_s": r.switch_s, "max_first_lap_cm": _cm(r.max_first_lap_m)}
            for r in reached
            if r not in met
        ],
        "out_of_reach": [
            {
                "seed": r.seed,
                "switch_s": r.switch_s,
                "offset_at_switch_cm": _cm(r.offset_at_switch_m),
                "line_lost": r.line_lost,
                "stopped_by_alarm": r.stopped_by_alarm,
                "end_state": r.end_state,
            }
            for r in runs
            if not r.in_reach
        ],
        "silent_losses": sum(r.silent_loss for r in runs),
        "by_time": by_time,
    }


def step_summary(runs: list[StepRun]) -> dict[str, Any]:
    kept = [r for r in runs if not r.line_lost]
    return {
        "runs": len(runs),
        "lost_before_the_step_seeds": [r.seed for r in runs if r.state_at_step == "lost"],
        "kept_the_line": len(kept),
        "lost_seeds": [r.seed for r in runs if r.line_lost],
        "lost_and_stopped_seeds": [r.seed for r in runs if r.line_lost and r.stopped_by_alarm],
        "silent_losses": sum(r.silent_loss for r in runs),
        "max_after_step_cm_kept": spread([_cm(r.max_after_step_m) for r in kept]).as_dict(),
        "max_while_locked_cm": spread([_cm(r.max_while_locked_m) for r in runs]).as_dict(),
        "longest_beyond_capture_locked_s": spread(
            [r.longest_beyond_capture_locked_s for r in runs]
        ).as_dict(),
        "seeds_beyond_capture_while_locked": [
            r.seed for r in runs if r.longest_beyond_capture_locked_s > 0.0
        ],
    }


def _cell(d: dict[str, Any], digits: int = 2) -> str:
    if not d["n"]:
        return "–"
    text = f"{d['mean']:.{digits}f}"
    if d["n"] > 1 and math.isfinite(d["ci_low"]):
        text += f" [{d['ci_low']:.{digits}f}, {d['ci_high']:.{digits}f}]"
    return text + f", max {d['max']:.{digits}f}"


def run(ctx: Context) -> Section:
    """Run both studies, write midrun.json, midrun.md and their figures."""
    configs = {
        profile: on_path(with_profile(ctx, profile), PATH).model_copy(
            update={"mode": ModeConfig.improved()}
        )
        for profile in ctx.profiles
    }
    times = ctx.switch_times_s or SWITCH_TIMES_S
    calls = [(configs[p], seed, t) for p in ctx.profiles for t in times for seed in ctx.seeds]
    results = ctx.runner.map(switch_on, calls, "midrun switch")
    per = len(times) * len(ctx.seeds)
    switches = {p: results[i * per : (i + 1) * per] for i, p in enumerate(ctx.profiles)}
    step_calls = [(configs[p], seed) for p in ctx.profiles for seed in ctx.seeds]
    step_results = ctx.runner.map(drift_step, step_calls, "midrun drift step")
    n = len(ctx.seeds)
    steps = {p: step_results[i * n : (i + 1) * n] for i, p in enumerate(ctx.profiles)}

    summary = {
        p: {"switch": switch_summary(switches[p]), "drift_step": step_summary(steps[p])}
        for p in ctx.profiles
    }
    data = ctx.meta("midrun")
    data["path"] = PATH
    data["profiles"] = list(ctx.profiles)
    data["switch_times_s"] = list(times)
    data["switch_target_cm"] = _cm(SWITCH_TARGET_M)
    data["drift_step"] = {"at_s": STEP_AT_S, "bias_dps": STEP_DPS, "run_after_s": STEP_RUN_S}
    data["summary"] = summary
    data["switch_runs"] = [
        {"profile": p, **_fields(r), "in_reach": r.in_reach}
        for p in ctx.profiles
        for r in switches[p]
    ]
    data["step_runs"] = [{"profile": p, **_fields(r)} for p in ctx.profiles for r in steps[p]]
    write_json(ctx.out / "midrun.json", data)

    figure_files = ["midrun_switch.png", "midrun_drift_step.png"]
    figures.switch_scatter(
        ctx.out / figure_files[0],
        f"{PATH}, {ctx.config.budget} budget: the improved mode switched on mid-run\n"
        f"largest offset over the lap from the first fix ({seeds_note(ctx.seeds)})",
        {
            improved_label(p): [
                (
                    r.switch_s,
                    _cm(r.max_first_lap_m),
                    r.in_reach,
                    _cm(r.offset_at_switch_m),
                    r.line_lost,
                )
                for r in switches[p]
            ]
            for p in ctx.profiles
        },
        _cm(SWITCH_TARGET_M),
    )
    figures.step_outcomes(
        ctx.out / figure_files[1],
        f"{PATH}: a {STEP_DPS:g} °/s drift step at t = {STEP_AT_S:g} s, largest offset over "
        f"the next {STEP_RUN_S:g} s per seed",
        {
            improved_label(p): [
                (
                    r.seed,
                    _cm(r.max_after_step_m),
                    r.line_lost and r.state_at_step != "lost",
                    r.state_at_step == "lost",
                )
                for r in steps[p]
            ]
            for p in ctx.profiles
        },
        {improved_label(p): _cm(min(r.reach_m for r in switches[p])) for p in ctx.profiles},
    )

    header = [
        "profile",
        "switches in reach",
        "met (≤ 5 cm, line kept)",
        "within 5 cm from a lap on",
        "first fix after, s",
        "max offset, lap from the first fix, cm",
        "max offset, the lap after, cm",
        "out of reach: lost / stopped",
        "silent losses",
    ]
    rows = []
    lines = []
    for p in ctx.profiles:
        s = summary[p]["switch"]
        out = s["out_of_reach"]
        rows.append(
            [
                p,
                f"{s['in_reach']} of {s['runs']}",
                f"{s['met']} of {s['in_reach']}",
                f"{s['settled']} of {s['in_reach']}",
                _cell(s["first_fix_after_s"], 1),
                _cell(s["max_first_lap_cm"]),
                _cell(s["max_second_lap_cm"]),
                f"{len(out)}: {sum(o['line_lost'] for o in out)} / "
                f"{sum(o['stopped_by_alarm'] for o in out)}",
                str(s["silent_losses"]),
            ]
        )
        lines.append(
            verdict(
                s["met"] == s["in_reach"] and s["in_reach"] > 0,
                f"{p} profile, switched on within the bar's reach: {s['met']} of "
                f"{s['in_reach']} runs within {_cm(SWITCH_TARGET_M):g} cm over the lap from "
                f"the first fix (worst {s['max_first_lap_cm']['max']:.2f} cm)",
            )
        )
        lines.append(
            verdict(
                s["settled"] == s["in_reach"] and s["in_reach"] > 0,
                f"{p} profile, switched on within the bar's reach: {s['settled']} of "
                f"{s['in_reach']} runs within {_cm(SWITCH_TARGET_M):g} cm from one lap after "
                f"the first fix on, the line kept",
            )
        )
    time_header = ["profile", "switch at, s", "in reach", "offset at the switch, cm"]
    time_header += ["max offset, lap from the first fix, cm", "met"]
    time_rows = []
    for p in ctx.profiles:
        for t, e in summary[p]["switch"]["by_time"].items():
            time_rows.append(
                [
                    p,
                    t,
                    f"{e['in_reach']} of {e['runs']}",
                    _cell(e["offset_at_switch_cm"]),
                    _cell(e["max_first_lap_cm"]),
                    f"{e['met']} of {e['in_reach']}",
                ]
            )
    step_header = [
        "profile",
        "kept the line",
        "lost before the step (seeds)",
        "lost (seeds)",
        "of them stopped with the alarm",
        "max offset after the step (line kept), cm",
        "max offset while locked, cm",
        "beyond the capture range while locked: seeds, longest s",
        "silent losses",
    ]
    step_rows = []
    for p in ctx.profiles:
        s = summary[p]["drift_step"]
        step_rows.append(
            [
                p,
                f"{s['kept_the_line']} of {s['runs']}",
                _seeds(s["lost_before_the_step_seeds"]),
                _seeds(s["lost_seeds"]),
                _seeds(s["lost_and_stopped_seeds"]),
                _cell(s["max_after_step_cm_kept"]),
                _cell(s["max_while_locked_cm"]),
                f"{', '.join(map(str, s['seeds_beyond_capture_while_locked'])) or 'none'}; "
                f"{s['longest_beyond_capture_locked_s']['max']:.2f}",
                str(s["silent_losses"]),
            ]
        )
        lines.append(
            verdict(
                s["silent_losses"] == 0,
                f"{p} profile, {STEP_DPS:g} °/s drift step: {s['kept_the_line']} of {s['runs']} "
                f"seeds keep the line, {len(s['lost_and_stopped_seeds'])} stop with the alarm, "
                f"{s['silent_losses']} silent losses",
            )
        )
    caption = (
        f"{PATH}, {ctx.config.budget} budget, {seeds_note(ctx.seeds)}; switched from the "
        f"conventional to the improved mode at {', '.join(f'{t:g}' for t in times)} s; "
        "mean [95 % CI], max over the runs"
    )
    step_caption = (
        f"a {STEP_DPS:g} °/s gyro drift step at t = {STEP_AT_S:g} s in the improved mode, "
        f"{STEP_RUN_S:g} s after it"
    )
    console = "\n".join(
        [
            f"Mid-run: {caption}",
            text_table(header, rows),
            "",
            text_table(time_header, time_rows),
            "",
            f"Drift step: {step_caption}",
            text_table(step_header, step_rows),
            "",
            *lines,
        ]
    )
    md = "\n".join(
        [
            "## Changes mid-run: the correction switched on, a drift step",
            "",
            f"Switched on mid-run, {caption}.",
            "",
            markdown_table(header, rows),
            "",
            markdown_table(time_header, time_rows),
            "",
            f"Drift step, {step_caption}.",
            "",
            markdown_table(step_header, step_rows),
            "",
            *[f"- {line}" for line in lines],
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "midrun.md", md)
    return Section("midrun", "Changes mid-run", console, md, figure_files, lines)


def _seeds(seeds: list[int], most: int = 12) -> str:
    if not seeds:
        return "none"
    shown = ", ".join(map(str, seeds[:most]))
    return shown + (f" and {len(seeds) - most} more" if len(seeds) > most else "")


def _fields(run: SwitchRun | StepRun) -> dict[str, Any]:
    return {f.name: getattr(run, f.name) for f in dataclasses.fields(run)}
