"""Table 3 of the paper: mean x and y deviation from the planned path, both modes, both paths,
for each navigation profile, lap by lap.

Each closed path (the trapezoid) is driven ``--laps`` laps per seed (5 by default), each open
one (the curve) once to its end, in the conventional mode and in the improved mode of each
profile (``paper``: the paper's method only; ``extended``: the twin's additions), under the same
seeds, so each seed is a paired comparison with the same gyro, slip, vehicle and nails. The
conventional mode reads neither profile's settings, so one conventional run serves both.

The figure is the twin's Table 3 metric (mean over samples of |x_true − x_ref| and
|y_true − y_ref| against the nearest path point; PAPER.md), in cm, with its spread over seeds:
of the first lap, which is what the paper measured (one run of each path), of every lap, and
of the whole run. The reduction is 1 − improved/conventional, from the means and seed by seed.
With ``--instrument-cm`` the same metric is also given as an instrument of that error would
have measured it (:class:`twin.MeasuringInstrument`), labelled as such.

The targets: the paper profile with the realistic budget within ×1.5 of each of the paper's
cells and a reduction of 40–60 % on both paths (the paper's ≈ 50 %); the extended profile a
reduction of at least 60 %. Judged on the first lap, the paper's experiment.
"""

import math
from collections.abc import Sequence
from typing import Any

from experiments import figures
from experiments.drive import MAX_OFFSET, X_DEV, Y_DEV, RunResult
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    text_table,
    verdict,
    write_json,
    write_text,
)
from experiments.profiles import improved_label, with_profile
from experiments.stats import (
    Spread,
    format_spread,
    paired_reductions,
    reduction_percent,
    spread,
)
from twin import ModeConfig, PathConfig, TwinConfig
from twin import Path as PlannedPath

MODES = ("improved", "conventional")
DEFAULT_LAPS = 5

#: The paper's Table 3, cm: (mean x deviation, mean y deviation).
PAPER_CM: dict[str, dict[str, tuple[float, float]]] = {
    "trapezoid": {"improved": (1.5, 1.7), "conventional": (3.2, 3.8)},
    "curve": {"improved": (2.2, 2.4), "conventional": (3.7, 4.2)},
}

#: The paper profile's targets: every cell within this factor of the paper's, and a reduction
#: in this range (the paper's ≈ 50 %).
PAPER_FACTOR = 1.5
PAPER_REDUCTION_PERCENT = (40.0, 60.0)
#: The extended profile's target: at least this reduction.
EXTENDED_REDUCTION_PERCENT = 60.0

AXES = (("x", X_DEV), ("y", Y_DEV))
DEG = 57.29577951308232


def mode_configs() -> dict[str, ModeConfig]:
    return {"improved": ModeConfig.improved(), "conventional": ModeConfig.conventional()}


def on_path(base: TwinConfig, path: str) -> TwinConfig:
    """``base`` on a preset path."""
    return base.model_copy(update={"path": PathConfig.model_validate({"preset": path})})


def is_closed(path: str) -> bool:
    return PlannedPath(PathConfig.model_validate({"preset": path})).closed


def per_seed(results: Sequence[RunResult], key: str) -> list[float]:
    return [float(r.figures[key]) for r in results]


def first_lap(results: Sequence[RunResult], key: str, closed: bool = True) -> list[float]:
    """The first lap's figure per seed (the whole run's when it has one lap); NaN for a run
    whose first lap never ended (a vehicle stopped with the alarm raised): a part of a lap is
    not a lap's figure."""
    values = []
    for r in results:
        if closed:
            if len(r.laps) > 1:
                values.append(float(r.laps[0][key]))
            elif r.laps:
                values.append(float(r.figures[key]))
            else:
                values.append(math.nan)
        else:
            values.append(float(r.figures[key]) if r.figures["completed"] else math.nan)
    return values


def stops(runs: Sequence[RunResult], closed: bool = True) -> dict[str, Any]:
    """The runs that did not drive all their laps: the seeds stopped with the alarm raised (a
    lost line), when the line was lost and when the run ended, and the seeds that ran out of
    time. A run stopped with the alarm ends when the twin reports it stalled (the guidance's
    ``stall_after_s`` after the stop); it lost its line that long in the ``lost`` state before."""
    stopped = [r for r in runs if r.figures.get("stopped_by_alarm")]
    ended = [float(r.figures["duration_s"]) for r in stopped]
    lost_at = [
        float(r.figures["duration_s"]) - float(r.figures.get("time_lost_s", 0.0)) for r in stopped
    ]
    done = [float(len(r.laps)) if closed else float(bool(r.figures["completed"])) for r in runs]
    return {
        "incomplete_seeds": [r.seed for r in runs if not r.figures["completed"]],
        "stopped_by_alarm_seeds": [r.seed for r in stopped],
        "stopped_at_s": spread(ended).as_dict(),
        "line_lost_at_s": spread(lost_at).as_dict(),
        "line_lost": sum(int(r.figures.get("line_lost", 0)) for r in runs),
        "silent_losses": sum(int(r.figures.get("silent_losses", 0)) for r in runs),
        "laps_completed": spread(done).as_dict(),
    }


def mode_entry(runs: Sequence[RunResult], path: str, mode: str) -> dict[str, Any]:
    """One system's spreads over seeds (cm, °), of the whole run, lap 1 and lap by lap."""
    entry: dict[str, Any] = {
        "x_dev_cm": spread(per_seed(runs, X_DEV)).scaled(100.0).as_dict(),
        "y_dev_cm": spread(per_seed(runs, Y_DEV)).scaled(100.0).as_dict(),
        "max_cross_track_cm": spread(per_seed(runs, MAX_OFFSET)).scaled(100.0).as_dict(),
        "mean_nav_error_cm": spread(per_seed(runs, "mean_nav_error_m")).scaled(100.0).as_dict(),
        "end_nav_error_cm": spread(per_seed(runs, "end_nav_error_m")).scaled(100.0).as_dict(),
        "heading_rms_deg": spread(per_seed(runs, "heading_rms_error_rad")).scaled(DEG).as_dict(),
        "nails_read": spread(per_seed(runs, "nails_read")).as_dict(),
        "nails_missed": spread(per_seed(runs, "nails_missed")).as_dict(),
        "completed": all(bool(r.figures["completed"]) for r in runs),
        "stops": stops(runs, is_closed(path)),
    }
    if path in PAPER_CM:
        entry["paper_cm"] = {"x": PAPER_CM[path][mode][0], "y": PAPER_CM[path][mode][1]}
    closed = is_closed(path)
    for axis, key in AXES:
        entry[f"lap1_{axis}_dev_cm"] = spread(first_lap(runs, key, closed)).scaled(100.0).as_dict()
    entry["per_lap"] = per_lap(runs)
    if runs and "measured_mean_abs_x_dev_m" in runs[0].figures:
        for axis, _ in AXES:
            key = f"measured_mean_abs_{axis}_dev_m"
            entry[f"measured_{axis}_dev_cm"] = spread(per_seed(runs, key)).scaled(100.0).as_dict()
    return entry


def per_lap(runs: Sequence[RunResult]) -> list[dict[str, Any]]:
    """Lap by lap, the spread over seeds of each lap's deviations (cm) and its nail events."""
    laps = max((len(r.laps) for r in runs), default=0)
    rows = []
    for index in range(laps):
        done = [r.laps[index] for r in runs if len(r.laps) > index]
        rows.append(
            {
                "lap": index + 1,
                "seeds": len(done),
                "x_dev_cm": spread([100.0 * float(d[X_DEV]) for d in done]).as_dict(),
                "y_dev_cm": spread([100.0 * float(d[Y_DEV]) for d in done]).as_dict(),
                "max_cross_track_cm": spread(
                    [100.0 * float(d[MAX_OFFSET]) for d in done]
                ).as_dict(),
                "nails_unused": spread([float(d["nails_unused"]) for d in done]).as_dict(),
            }
        )
    return rows


def reduction(
    improved: Sequence[RunResult], conventional: Sequence[RunResult], path: str, lap1: bool
) -> dict[str, Any]:
    """The improved mode's reduction against the conventional, per axis (of the first lap with
    ``lap1``, else of the whole run)."""
    result: dict[str, Any] = {}
    closed = is_closed(path)
    for axis, key in AXES:
        if lap1:
            a = first_lap(improved, key, closed)
            b = first_lap(conventional, key, closed)
        else:
            a = per_seed(improved, key)
            b = per_seed(conventional, key)
        result[axis] = {
            "of_means_percent": reduction_percent(spread(a).mean, spread(b).mean),
            "paired_percent": spread(paired_reductions(a, b)).as_dict(),
        }
        if path in PAPER_CM:
            paper = PAPER_CM[path]
            index = 0 if axis == "x" else 1
            result[axis]["paper_percent"] = reduction_percent(
                paper["improved"][index], paper["conventional"][index]
            )
    return result


def summarise(ctx: Context, grouped: dict[tuple[str, str, str], list[RunResult]]) -> dict[str, Any]:
    """Per path: the conventional mode, each profile's improved mode and reductions (under
    ``profiles``), and, at the top of the entry, the first profile's (as a single-profile
    table reads)."""
    summary: dict[str, Any] = {}
    first = ctx.profiles[0]
    for path in ctx.paths:
        conventional = grouped[path, "conventional", first]
        entry: dict[str, Any] = {
            "improved": mode_entry(grouped[path, "improved", first], path, "improved"),
            "conventional": mode_entry(conventional, path, "conventional"),
            "reduction": reduction(grouped[path, "improved", first], conventional, path, False),
            "profile": first,
            "laps": max((len(r.laps) for r in conventional), default=0),
            "profiles": {},
        }
        for profile in ctx.profiles:
            improved = grouped[path, "improved", profile]
            entry["profiles"][profile] = {
                "improved": mode_entry(improved, path, "improved"),
                "reduction": reduction(improved, conventional, path, False),
                "lap1_reduction": reduction(improved, conventional, path, True),
            }
        summary[path] = entry
    return summary


def _cell(d: dict[str, Any]) -> str:
    return format_spread(Spread(**d))


def _mean(d: dict[str, Any]) -> str:
    return f"{d['mean']:.2f}"


def _reduction_text(red: dict[str, Any], axis: str) -> str:
    paired = Spread(**red[axis]["paired_percent"])
    if not math.isfinite(red[axis]["of_means_percent"]):
        return "n/a"
    text = f"{red[axis]['of_means_percent']:.0f} %"
    if paired.n > 1:
        text += f" (per seed {paired.mean:.0f} ± {paired.std:.0f} %)"
    return text


HEADER = [
    "path",
    "system",
    "x lap 1",
    "x all laps",
    "x paper",
    "y lap 1",
    "y all laps",
    "y paper",
]


def _table_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        conv = entry["conventional"]
        paper = conv.get("paper_cm")
        rows.append(
            [
                path,
                "conventional",
                _cell(conv["lap1_x_dev_cm"]),
                _cell(conv["x_dev_cm"]),
                f"{paper['x']:.1f}" if paper else "–",
                _cell(conv["lap1_y_dev_cm"]),
                _cell(conv["y_dev_cm"]),
                f"{paper['y']:.1f}" if paper else "–",
            ]
        )
        for profile, block in entry["profiles"].items():
            imp = block["improved"]
            paper = imp.get("paper_cm")
            rows.append(
                [
                    path,
                    improved_label(profile),
                    _cell(imp["lap1_x_dev_cm"]),
                    _cell(imp["x_dev_cm"]),
                    f"{paper['x']:.1f}" if paper else "–",
                    _cell(imp["lap1_y_dev_cm"]),
                    _cell(imp["y_dev_cm"]),
                    f"{paper['y']:.1f}" if paper else "–",
                ]
            )
            lap1, whole = block["lap1_reduction"], block["reduction"]
            cells = []
            for axis in ("x", "y"):
                paper_pct = whole[axis].get("paper_percent")
                cells += [
                    _reduction_text(lap1, axis),
                    _reduction_text(whole, axis),
                    f"{paper_pct:.0f} %" if paper_pct is not None else "–",
                ]
            rows.append([path, f"reduction, {profile}", *cells])
    return rows


EXTRA_HEADER = [
    "path",
    "system",
    "mean nav error, cm",
    "nav error at the end, cm",
    "max offset from plan, cm",
    "heading RMS error, °",
    "nails read / missed",
]


def _systems(entry: dict[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    systems = [("conventional", entry["conventional"])]
    systems += [(improved_label(p), b["improved"]) for p, b in entry["profiles"].items()]
    return systems


def _extra_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for label, e in _systems(entry):
            rows.append(
                [
                    path,
                    label,
                    format_spread(Spread(**e["mean_nav_error_cm"]), interval=False),
                    format_spread(Spread(**e["end_nav_error_cm"]), interval=False),
                    format_spread(Spread(**e["max_cross_track_cm"]), interval=False),
                    format_spread(Spread(**e["heading_rms_deg"]), interval=False),
                    f"{Spread(**e['nails_read']).mean:.1f} / {Spread(**e['nails_missed']).mean:.1f}",
                ]
            )
    return rows


def _lap_header(summary: dict[str, Any]) -> list[str]:
    laps = max((entry["laps"] for entry in summary.values()), default=0)
    return ["path", "system", *[f"lap {k}" for k in range(1, laps + 1)]]


def _lap_rows(summary: dict[str, Any]) -> list[list[str]]:
    width = len(_lap_header(summary)) - 2
    rows = []
    for path, entry in summary.items():
        for label, e in _systems(entry):
            cells = [f"{_mean(lap['x_dev_cm'])} / {_mean(lap['y_dev_cm'])}" for lap in e["per_lap"]]
            rows.append([path, label, *cells, *["–"] * (width - len(cells))])
    return rows


INSTRUMENT_HEADER = ["path", "system", "x true", "x measured", "y true", "y measured"]


def _instrument_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for label, e in _systems(entry):
            if "measured_x_dev_cm" not in e:
                return []
            rows.append(
                [
                    path,
                    label,
                    _cell(e["x_dev_cm"]),
                    _cell(e["measured_x_dev_cm"]),
                    _cell(e["y_dev_cm"]),
                    _cell(e["measured_y_dev_cm"]),
                ]
            )
    return rows


def stop_note(path: str, label: str, e: dict[str, Any]) -> str | None:
    """A line on the runs that stopped with the alarm raised or ran out of time, if any."""
    stop = e["stops"]
    n = e["x_dev_cm"]["n"]
    stopped = stop["stopped_by_alarm_seeds"]
    others = [seed for seed in stop["incomplete_seeds"] if seed not in stopped]
    if not stopped and not others:
        return None
    parts = []
    if stopped:
        parts.append(
            f"{len(stopped)} of {n} seeds lost the line (at {_when(stop['line_lost_at_s'])}) and "
            f"stopped with the alarm raised (the run ended at {_when(stop['stopped_at_s'])}, "
            f"when the twin reported the stall; seeds {_seed_list(stopped)})"
        )
    if others:
        parts.append(f"{len(others)} ran out of time (seeds {_seed_list(others)})")
    laps = stop["laps_completed"]
    done = "laps completed" if is_closed(path) else "runs that reached the end"
    return (
        f"{path}, {label}: {'; '.join(parts)}; {done} {laps['mean']:.1f} on average; "
        f"{stop['silent_losses']} silent losses"
    )


def _when(at: dict[str, Any]) -> str:
    if at["n"] > 1 and at["max"] - at["min"] >= 0.05:
        return f"t = {at['min']:.1f}–{at['max']:.1f} s"
    return f"t = {at['mean']:.1f} s"


def _seed_list(seeds: Sequence[int], most: int = 12) -> str:
    shown = ", ".join(str(seed) for seed in seeds[:most])
    return shown + (f" and {len(seeds) - most} more" if len(seeds) > most else "")


def stop_notes(summary: dict[str, Any]) -> list[str]:
    return [
        line
        for path, entry in summary.items()
        for label, e in _systems(entry)
        if (line := stop_note(path, label, e)) is not None
    ]


def verdicts(summary: dict[str, Any], budget: str) -> list[str]:
    """The targets, each met or not, with its numbers (first lap, as the paper measured)."""
    lines = []
    for path, entry in summary.items():
        for profile, block in entry["profiles"].items():
            lap1 = block["improved"]["lap1_x_dev_cm"]["n"]
            seeds = block["improved"]["x_dev_cm"]["n"]
            if lap1 == 0:
                none = (
                    f"{path}, {profile} profile ({budget} budget): no seed finished its first "
                    "lap (stopped with the alarm raised: see the note on stops)"
                )
                if profile == "paper":
                    low, high = PAPER_REDUCTION_PERCENT
                    lines.append(
                        verdict(False, f"{none}; target {low:.0f}–{high:.0f} %, paper ≈ 50 %")
                    )
                    if path in PAPER_CM:
                        lines.append(
                            verdict(
                                False,
                                f"{none}: no cell to compare (target: every cell within "
                                f"×{PAPER_FACTOR:g})",
                            )
                        )
                else:
                    lines.append(
                        verdict(False, f"{none}; target ≥ {EXTENDED_REDUCTION_PERCENT:.0f} %")
                    )
                continue
            red = block["lap1_reduction"]
            values = (red["x"]["of_means_percent"], red["y"]["of_means_percent"])
            text = f"{path}, {profile} profile ({budget} budget): first lap {values[0]:.0f} % (x) "
            text += f"and {values[1]:.0f} % (y) below the conventional mode"
            if lap1 < seeds:
                text += f" (the {lap1} of {seeds} seeds whose first lap ended)"
            if profile == "paper":
                low, high = PAPER_REDUCTION_PERCENT
                ok = all(low <= v <= high for v in values)
                lines.append(verdict(ok, f"{text}; target {low:.0f}–{high:.0f} %, paper ≈ 50 %"))
                if path in PAPER_CM:
                    lines.append(_cells_verdict(path, entry, block, budget))
            else:
                ok = all(v >= EXTENDED_REDUCTION_PERCENT for v in values)
                lines.append(verdict(ok, f"{text}; target ≥ {EXTENDED_REDUCTION_PERCENT:.0f} %"))
    return lines


def _cells_verdict(path: str, entry: dict[str, Any], block: dict[str, Any], budget: str) -> str:
    cells = []
    ratios = []
    for mode, e in (("improved", block["improved"]), ("conventional", entry["conventional"])):
        twin = (e["lap1_x_dev_cm"]["mean"], e["lap1_y_dev_cm"]["mean"])
        paper = PAPER_CM[path][mode]
        for t, p in zip(twin, paper, strict=True):
            ratios.append(t / p)
        cells.append(f"{mode} {twin[0]:.2f} / {twin[1]:.2f} cm (paper {paper[0]} / {paper[1]})")
    ok = all(1.0 / PAPER_FACTOR <= r <= PAPER_FACTOR for r in ratios)
    shown = ", ".join(f"×{r:.2f}" for r in ratios)
    return verdict(
        ok,
        f"{path}, paper profile ({budget} budget), first lap: {'; '.join(cells)}: {shown} "
        f"(target: every cell within ×{PAPER_FACTOR:g})",
    )


def run(ctx: Context) -> Section:
    """Run Table 3, write table3.json, table3.md and the trajectory and per-lap figures."""
    laps = ctx.laps or DEFAULT_LAPS
    modes = mode_configs()
    configs = {profile: with_profile(ctx, profile) for profile in ctx.profiles}
    first = ctx.profiles[0]
    grouped: dict[tuple[str, str, str], list[RunResult]] = {}
    for path in ctx.paths:
        variants: dict[tuple[str, str, str], TwinConfig] = {}
        for profile in ctx.profiles:
            variants[path, "improved", profile] = on_path(configs[profile], path).model_copy(
                update={"mode": modes["improved"]}
            )
        variants[path, "conventional", first] = on_path(configs[first], path).model_copy(
            update={"mode": modes["conventional"]}
        )
        grouped.update(
            run_variants(
                ctx,
                variants,
                "table3",
                laps=laps if is_closed(path) else 1,
                instrument_sigma_m=ctx.instrument_sigma_m,
            )
        )
    summary = summarise(ctx, grouped)
    data = ctx.meta("table3")
    data["paper_cm"] = PAPER_CM
    data["profiles"] = list(ctx.profiles)
    data["laps"] = laps
    data["instrument_sigma_m"] = ctx.instrument_sigma_m
    data["summary"] = summary
    data["runs"] = [
        {
            "path": path,
            "mode": mode,
            "seed": result.seed,
            **result.figures,
            "profile": profile,
            "per_lap": list(result.laps),
        }
        for (path, mode, profile), runs in grouped.items()
        for result in runs
    ]
    write_json(ctx.out / "table3.json", data)

    figure_files = []
    for path in ctx.paths:
        traces = {}
        for profile in ctx.profiles:
            trace = grouped[path, "improved", profile][0].trace
            if trace is not None:
                traces[improved_label(profile)] = trace
        trace = grouped[path, "conventional", first][0].trace
        if trace is not None:
            traces["conventional"] = trace
        seed = ctx.seeds[0]
        traj = f"trajectories_{path}.png"
        figures.trajectories(
            ctx.out / traj, f"{path}: planned, true and estimated paths (seed {seed})", traces
        )
        offset = f"offset_{path}.png"
        figures.cross_track(
            ctx.out / offset, f"{path}: true offset from the planned path (seed {seed})", traces
        )
        figure_files += [traj, offset]
        if summary[path]["laps"] > 1:
            lap_file = f"laps_{path}.png"
            figures.per_lap(
                ctx.out / lap_file,
                f"{path}: mean deviation lap by lap (mean and 95 % CI over seeds)",
                {
                    label if e["per_lap"] else f"{label} (no lap completed)": e["per_lap"]
                    for label, e in _systems(summary[path])
                },
                log=True,
            )
            figure_files.append(lap_file)

    budget = ctx.config.budget
    caption = (
        f"mean deviation from the planned path, cm, {budget} budget; twin: mean ± std [95 % CI "
        f"of the mean] over {seeds_note(ctx.seeds)}, the same seeds in every system; the "
        f"trapezoid driven {laps} laps per seed (lap 1 is what the paper measured), the open "
        "curve once"
    )
    lines = verdicts(summary, budget)
    instrument_rows = _instrument_rows(summary)
    instrument_note = (
        f"As measured by an instrument of {100.0 * ctx.instrument_sigma_m:g} cm (1σ per axis "
        "and sample; an option of the metric, not of the vehicle), whole run, cm:"
    )
    console = [
        f"Table 3: {caption}",
        text_table(HEADER, _table_rows(summary)),
        "",
        "Lap by lap, mean x / y deviation, cm (mean over seeds):",
        text_table(_lap_header(summary), _lap_rows(summary)),
        "",
        text_table(EXTRA_HEADER, _extra_rows(summary)),
        "",
    ]
    md = [
        "## Table 3: navigation error on the trapezoid and the curve",
        "",
        f"Table 3, {caption}. The reductions are 1 − improved/conventional of the means (and "
        "seed by seed), of the first lap and of the whole run.",
        "",
        markdown_table(HEADER, _table_rows(summary)),
        "",
        "Lap by lap, mean x / y deviation, cm (mean over seeds):",
        "",
        markdown_table(_lap_header(summary), _lap_rows(summary)),
        "",
        "Beside it: the navigation error (estimate against truth, averaged over the run and "
        "at its end), the largest true offset from the plan, the RMS error of the heading in "
        "use, and the nails read and missed per run (means ± std over seeds).",
        "",
        markdown_table(EXTRA_HEADER, _extra_rows(summary)),
        "",
    ]
    if instrument_rows:
        console += [instrument_note, text_table(INSTRUMENT_HEADER, instrument_rows), ""]
        md += [instrument_note, "", markdown_table(INSTRUMENT_HEADER, instrument_rows), ""]
    notes = stop_notes(summary)
    if notes:
        stop_text = (
            "Runs that did not drive all their laps (their lap-1 figure is left out: a part of "
            "a lap is not a lap's; the whole-run figures are up to the stop):"
        )
        console += [stop_text, *[f"  {line}" for line in notes], ""]
        md += [stop_text, "", *[f"- {line}" for line in notes], ""]
    console += lines
    md += [*[f"- {line}" for line in lines], "", *[f"![{name}]({name})" for name in figure_files]]
    write_text(ctx.out / "table3.md", "\n".join(md))
    return Section("table3", "Table 3", "\n".join(console), "\n".join(md), figure_files, lines)
