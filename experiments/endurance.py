"""Endurance: many laps per seed, the deviation lap by lap, and what the navigation reports
about its line.

One lap is what Table 3 drives; a vehicle runs for hours. Each seed drives ``--laps`` laps (50
by default) of three closed paths in the conventional mode and in the improved mode of each
profile:

- the trapezoid (the paper's closed path);
- the curve there and back: the paper's open S curve driven to its end, turned on the spot and
  driven back over the same nails to the start, and round again (a closed path whose two legs
  overlap; its nails are the curve's, laid once, read in both directions);
- a waypoint loop with turns of several angles, left and right (:data:`WAYPOINT_LOOP`).

Per lap: the mean x and y deviation, the largest offset from the plan, the nail events that did
not correct the estimate, the lap's duration. Per run: the longest run of such events in a row
(three or more: the vehicle has left the bar's reach and nothing brings it back, as in
:mod:`experiments.heading`), laps that took more than twice the median lap (the vehicle stalled
or crawled), and, where the snapshot has the nail navigation's line state (``snapshot.line``),
its changes, losses, re-acquisitions and stalls.
"""

from typing import Any

from experiments import figures
from experiments.drive import RunResult
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    text_table,
    write_json,
    write_text,
)
from experiments.profiles import improved_label, with_profile
from experiments.stats import spread
from experiments.table3 import per_lap
from twin import ModeConfig, NailSpec, PathConfig, TwinConfig
from twin import Path as PlannedPath

DEFAULT_LAPS = 50
#: A run whose nail events fail to correct the estimate this many times in a row has lost the
#: line (as :data:`experiments.heading.LOST_AFTER_MISSES`).
LOST_AFTER_UNUSED = 3
#: A lap this many times longer than the run's median lap is a stall (or a crawl).
STALL_FACTOR = 2.0

#: A closed loop of waypoints, m (14.5 m round): turns of 45° to 127° to the left and one of
#: 109° to the right, into and out of a bay.
WAYPOINT_LOOP: tuple[tuple[float, float], ...] = (
    (0.0, 0.0),
    (4.0, 0.0),
    (5.0, 1.5),
    (3.0, 3.0),
    (3.0, 1.8),
    (1.0, 2.5),
    (0.0, 1.5),
)

PATH_NAMES = ("trapezoid", "curve there and back", "waypoint loop")


def path_configs(base: TwinConfig) -> dict[str, TwinConfig]:
    """``base`` on each of the three paths, with the nails each is laid with."""
    curve = PlannedPath(PathConfig(preset="curve"))
    forth = [(float(x), float(y)) for x, y in curve.waypoints]
    there_and_back = PathConfig(waypoints=tuple(forth + forth[-2:0:-1]), closed=True)
    curve_nails = tuple(
        NailSpec(x_m=float(x), y_m=float(y))
        for x, y in curve.points_every(base.nails.spacing_m, base.nails.first_at_m)
    )
    return {
        "trapezoid": base.model_copy(update={"path": PathConfig(preset="trapezoid")}),
        "curve there and back": base.model_copy(
            update={
                "path": there_and_back,
                "nails": base.nails.model_copy(update={"nails": curve_nails}),
            }
        ),
        "waypoint loop": base.model_copy(
            update={"path": PathConfig(waypoints=WAYPOINT_LOOP, closed=True)}
        ),
    }


def systems(ctx: Context) -> dict[str, TwinConfig]:
    """The conventional mode and each profile's improved mode, on the command's configuration."""
    first = ctx.profiles[0]
    result = {
        "conventional": with_profile(ctx, first).model_copy(
            update={"mode": ModeConfig.conventional()}
        )
    }
    for profile in ctx.profiles:
        result[improved_label(profile)] = with_profile(ctx, profile).model_copy(
            update={"mode": ModeConfig.improved()}
        )
    return result


def run_summary(runs: list[RunResult]) -> dict[str, Any]:
    """One system on one path: lap by lap and per run."""
    durations = [[float(lap["duration_s"]) for lap in r.laps] for r in runs]
    stalls = []
    for laps in durations:
        if laps:
            median = sorted(laps)[len(laps) // 2]
            stalls.append(sum(d > STALL_FACTOR * median for d in laps))
        else:
            stalls.append(0)
    unused_in_row = [int(r.figures["nails_unused_in_row_max"]) for r in runs]
    entry: dict[str, Any] = {
        "per_lap": per_lap(runs),
        "laps_completed": spread([float(r.figures["laps"]) for r in runs]).as_dict(),
        "x_dev_cm": spread([100.0 * float(r.figures["mean_abs_x_dev_m"]) for r in runs]).as_dict(),
        "y_dev_cm": spread([100.0 * float(r.figures["mean_abs_y_dev_m"]) for r in runs]).as_dict(),
        "max_cross_track_cm": spread(
            [100.0 * float(r.figures["max_cross_track_m"]) for r in runs]
        ).as_dict(),
        "nails_unused": spread(
            [float(sum(lap["nails_unused"] for lap in r.laps)) for r in runs]
        ).as_dict(),
        "nails_unused_in_row_max": spread([float(v) for v in unused_in_row]).as_dict(),
        "seeds_that_lost_the_line": [
            r.seed for r, v in zip(runs, unused_in_row, strict=True) if v >= LOST_AFTER_UNUSED
        ],
        "slow_laps": sum(stalls),
        "seeds_with_slow_laps": [r.seed for r, n in zip(runs, stalls, strict=True) if n],
    }
    for key in ("line_changes", "line_lost", "line_reacquired", "stalls"):
        if runs and key in runs[0].figures:
            entry[key] = sum(int(r.figures[key]) for r in runs)
    entry["line_state_reported"] = bool(runs) and "line_changes" in runs[0].figures
    return entry


HEADER = [
    "path",
    "system",
    "lap 1, x / y cm",
    "last lap, x / y cm",
    "whole run, x / y cm",
    "max offset, cm",
    "lost the line (seeds)",
    "slow laps",
    "line changes / losses / re-acquired / stalls",
]


def _rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, by_system in summary.items():
        for system, e in by_system.items():
            laps = e["per_lap"]
            first = f"{laps[0]['x_dev_cm']['mean']:.2f} / {laps[0]['y_dev_cm']['mean']:.2f}"
            last = f"{laps[-1]['x_dev_cm']['mean']:.2f} / {laps[-1]['y_dev_cm']['mean']:.2f}"
            if laps[-1]["seeds"] < laps[0]["seeds"]:
                last += f" ({laps[-1]['seeds']} seeds)"
            line = "not reported"
            if e["line_state_reported"]:
                line = " / ".join(
                    str(e.get(key, "–"))
                    for key in ("line_changes", "line_lost", "line_reacquired", "stalls")
                )
            lost = e["seeds_that_lost_the_line"]
            rows.append(
                [
                    path,
                    system,
                    first,
                    last,
                    f"{e['x_dev_cm']['mean']:.2f} / {e['y_dev_cm']['mean']:.2f}",
                    f"{e['max_cross_track_cm']['max']:.1f}",
                    f"{len(lost)} of {e['x_dev_cm']['n']}",
                    str(e["slow_laps"]),
                    line,
                ]
            )
    return rows


def run(ctx: Context) -> Section:
    """Run the endurance study, write endurance.json, endurance.md and one figure per path."""
    laps = ctx.laps or DEFAULT_LAPS
    variants: dict[tuple[str, str], TwinConfig] = {}
    for system, config in systems(ctx).items():
        for path, on_path in path_configs(config).items():
            variants[path, system] = on_path
    grouped = run_variants(ctx, variants, "endurance", laps=laps)
    summary: dict[str, Any] = {}
    for (path, system), runs in grouped.items():
        summary.setdefault(path, {})[system] = run_summary(runs)
    data = ctx.meta("endurance")
    data["laps"] = laps
    data["profiles"] = list(ctx.profiles)
    data["paths"] = {
        "trapezoid": "the preset",
        "curve there and back": "the curve preset, then back along it (closed); its own nails",
        "waypoint loop": [list(p) for p in WAYPOINT_LOOP],
    }
    data["summary"] = summary
    data["runs"] = [
        {"path": path, "system": system, "seed": r.seed, **r.figures, "per_lap": list(r.laps)}
        for (path, system), runs in grouped.items()
        for r in runs
    ]
    write_json(ctx.out / "endurance.json", data)

    figure_files = []
    for index, (path, by_system) in enumerate(summary.items()):
        name = f"endurance_{index + 1}.png"
        figures.per_lap(
            ctx.out / name,
            f"{path}: mean deviation lap by lap, {laps} laps (mean and 95 % CI over seeds)",
            {system: e["per_lap"] for system, e in by_system.items()},
            log=True,
        )
        figure_files.append(name)

    reported = any(e["line_state_reported"] for s in summary.values() for e in s.values())
    note = (
        "The line state comes from the nail navigation's snapshot (line changes, losses, "
        "re-acquisitions, stalls)."
        if reported
        else "This twin's snapshot reports no line state: 'lost the line' is the proxy of "
        f"{LOST_AFTER_UNUSED} or more nail events in a row that did not correct the estimate, "
        f"a slow lap one over {STALL_FACTOR:g}× the run's median lap."
    )
    caption = (
        f"{laps} laps per seed, {seeds_note(ctx.seeds)}, {ctx.config.budget} budget; deviations "
        "are means over seeds of each lap's (or the run's) mean deviation"
    )
    rows = _rows(summary)
    lines = [
        f"{path}, {system}: lost the line on {len(e['seeds_that_lost_the_line'])} of "
        f"{e['x_dev_cm']['n']} seeds"
        for path, by_system in summary.items()
        for system, e in by_system.items()
        if system != "conventional"
    ]
    console = "\n".join([f"Endurance: {caption}", text_table(HEADER, rows), "", note, *lines])
    md = "\n".join(
        [
            "## Endurance: many laps",
            "",
            f"Endurance, {caption}. {note}",
            "",
            markdown_table(HEADER, rows),
            "",
            *[f"- {line}" for line in lines],
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "endurance.md", md)
    return Section("endurance", "Endurance", console, md, figure_files, [])
