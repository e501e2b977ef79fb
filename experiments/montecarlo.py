"""Monte Carlo: how a fleet's deviations are distributed over many seeds, against a tolerance.

The question it answers: with this gyro grade and this nail spacing (the ``--config`` file), how
many vehicles stay within X cm of the planned path? Each seed is one vehicle with its own gyro,
slip and nail noise, driven as Table 3 drives one (:func:`experiments.drive.drive`: a lap of the
closed trapezoid, the open curve to its end) in both modes, the same seeds in both. Per run, in
cm: Table 3's mean |x − x_ref| and mean |y − y_ref|, and the largest offset from the plan (max
cross-track), the figure a tolerance on the floor is about.

Over the N seeds, per path, mode and figure (:mod:`experiments.stats`):

- percentiles 50, 90, 95 and 99, the ECDF F̂(v) = #{runs ≤ v}/N and a histogram (shared bins
  for both modes, k = 2·N^⅓ bins, Rice's rule, between 5 and 50, spaced on a log scale as the
  deviations are positive and the modes' a decade apart);
- the mean with its t interval (mean ± t₀.₉₇₅(N − 1)·s/√N) and a percentile bootstrap interval
  (2000 resamples from a fixed seed, so the same runs give the same interval); the max
  cross-track is skewed, and the two intervals disagree where the t interval's symmetry misleads;
- the share of runs over the tolerance, k/N, with its Wilson score interval (95 %), which stays
  meaningful when no run, or every run, is over.

A run that did not finish its lap in time still counts, with the deviations it had; the JSON
says how many there were.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np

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
from experiments.stats import (
    PERCENTILES,
    bootstrap_mean_interval,
    finite,
    percentiles,
    proportion,
    spread,
)
from experiments.table3 import mode_configs, on_path
from twin import TwinConfig

MODES = ("improved", "conventional")
DEFAULT_SEEDS = 200
DEFAULT_TOLERANCE_CM = 2.0

#: (name in the JSON, run figure in m, label): the per-run deviations whose distributions are
#: reported; the last is the one a tolerance on the floor is about.
FIGURES = (
    ("x_dev_cm", "mean_abs_x_dev_m", "mean |x − x_ref|"),
    ("y_dev_cm", "mean_abs_y_dev_m", "mean |y − y_ref|"),
    ("max_cross_track_cm", "max_cross_track_m", "max cross-track offset"),
)
HEADLINE = "max_cross_track_cm"
MIN_BINS, MAX_BINS = 5, 50


def variants(base: TwinConfig, paths: Sequence[str]) -> dict[tuple[str, str], TwinConfig]:
    """(path, mode) → configuration: ``base`` on each path in each mode."""
    modes = mode_configs()
    return {
        (path, mode): on_path(base, path).model_copy(update={"mode": modes[mode]})
        for path in paths
        for mode in MODES
    }


def values_cm(runs: Sequence[RunResult], key: str) -> list[float]:
    return [100.0 * float(r.figures[key]) for r in runs]


def bin_edges(samples: Sequence[Sequence[float]]) -> list[float]:
    """Shared histogram bins for several samples: Rice's rule on the pooled finite values.

    Deviations are positive, and the two modes' lie a decade or more apart: the bins are then
    spaced evenly on a log scale, so that neither mode falls into a single bin.
    """
    pooled = np.concatenate([finite(s) for s in samples]) if samples else np.zeros(0)
    if pooled.size == 0:
        return [0.0, 1.0]
    k = int(np.clip(round(2.0 * pooled.size ** (1.0 / 3.0)), MIN_BINS, MAX_BINS))
    low, high = float(np.min(pooled)), float(np.max(pooled))
    if high <= low:
        edges = np.linspace(low - 0.5, high + 0.5, k + 1)
    elif low > 0.0:
        edges = np.geomspace(low, high, k + 1)
    else:
        edges = np.linspace(low, high, k + 1)
    return [float(e) for e in edges]


def describe(values: Sequence[float], tolerance_cm: float) -> dict[str, Any]:
    """A figure's distribution over the runs: spread, percentiles, intervals, share over."""
    data = finite(values)
    over = int(np.count_nonzero(data > tolerance_cm))
    low, high = bootstrap_mean_interval(values)
    return {
        "spread": spread(values).as_dict(),
        "percentiles": percentiles(values),
        "mean_bootstrap_ci": {"low": low, "high": high},
        "over_tolerance": proportion(over, int(data.size)).as_dict(),
    }


def summarise(
    ctx: Context, grouped: dict[tuple[str, str], list[RunResult]], tolerance_cm: float
) -> dict[str, Any]:
    """Per path: each mode's distributions, and the shared histograms."""
    summary: dict[str, Any] = {}
    for path in ctx.paths:
        entry: dict[str, Any] = {}
        for mode in MODES:
            runs = grouped[path, mode]
            entry[mode] = {
                name: describe(values_cm(runs, key), tolerance_cm) for name, key, _ in FIGURES
            }
            entry[mode]["runs"] = len(runs)
            entry[mode]["incomplete_seeds"] = [
                r.seed for r in runs if not bool(r.figures["completed"])
            ]
        histograms: dict[str, Any] = {}
        for name, key, _ in FIGURES:
            samples = {mode: values_cm(grouped[path, mode], key) for mode in MODES}
            edges = bin_edges(list(samples.values()))
            histograms[name] = {
                "edges": edges,
                "counts": {
                    mode: [int(c) for c in np.histogram(finite(v), bins=edges)[0]]
                    for mode, v in samples.items()
                },
            }
        entry["histograms"] = histograms
        summary[path] = entry
    return summary


def _pct(p: dict[str, Any]) -> str:
    return f"{100.0 * p['share']:.1f} % [{100.0 * p['ci_low']:.1f}, {100.0 * p['ci_high']:.1f}]"


def _mean(d: dict[str, Any]) -> str:
    s = d["spread"]
    boot = d["mean_bootstrap_ci"]
    if s["n"] < 2:
        return f"{s['mean']:.2f}"
    return (
        f"{s['mean']:.2f} [t {s['ci_low']:.2f}, {s['ci_high']:.2f}; "
        f"boot {boot['low']:.2f}, {boot['high']:.2f}]"
    )


HEADER = [
    "path",
    "system",
    "figure",
    "mean, cm [95 % CI]",
    *[f"p{q}, cm" for q in PERCENTILES],
    "over tolerance [Wilson 95 %]",
]


def _rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for mode in MODES:
            for name, _, label in FIGURES:
                d = entry[mode][name]
                rows.append(
                    [
                        path,
                        mode,
                        label,
                        _mean(d),
                        *[f"{d['percentiles'][str(q)]:.2f}" for q in PERCENTILES],
                        _pct(d["over_tolerance"]),
                    ]
                )
    return rows


def findings(summary: dict[str, Any], tolerance_cm: float) -> list[str]:
    """Per path and mode: the share of runs whose max cross-track exceeds the tolerance."""
    lines = []
    for path, entry in summary.items():
        for mode in MODES:
            d = entry[mode][HEADLINE]
            over = d["over_tolerance"]
            lines.append(
                f"{path} {mode}: {over['count']} of {over['n']} runs off the plan by more than "
                f"{tolerance_cm:g} cm, {_pct(over)}; p95 {d['percentiles']['95']:.2f} cm, "
                f"p99 {d['percentiles']['99']:.2f} cm"
            )
            incomplete = entry[mode]["incomplete_seeds"]
            if incomplete:
                lines.append(
                    f"NOTE: {path} {mode}: {len(incomplete)} runs did not finish in time "
                    f"(seeds {', '.join(str(s) for s in incomplete[:10])}"
                    f"{', …' if len(incomplete) > 10 else ''})"
                )
    return lines


def run(ctx: Context) -> Section:
    """Run the Monte Carlo, write montecarlo.json, montecarlo.md and its figures."""
    tolerance = ctx.tolerance_cm
    grouped = run_variants(ctx, variants(ctx.config, ctx.paths), "montecarlo", traces=False)
    summary = summarise(ctx, grouped, tolerance)
    data = ctx.meta("montecarlo")
    data["tolerance_cm"] = tolerance
    data["percentiles"] = list(PERCENTILES)
    data["summary"] = summary
    data["runs"] = [
        {"path": path, "mode": mode, "seed": result.seed, **result.figures}
        for (path, mode), runs in grouped.items()
        for result in runs
    ]
    write_json(ctx.out / "montecarlo.json", data)

    figure_files = []
    for path in ctx.paths:
        samples = {
            label: {mode: values_cm(grouped[path, mode], key) for mode in MODES}
            for _, key, label in FIGURES
        }
        name = f"montecarlo_ecdf_{path}.png"
        figures.ecdfs(
            ctx.out / name,
            f"{path}: distribution over {seeds_note(ctx.seeds)}",
            samples,
            tolerance,
        )
        figure_files.append(name)
        name = f"montecarlo_hist_{path}.png"
        histograms = summary[path]["histograms"]
        figures.histograms(
            ctx.out / name,
            f"{path}: histograms over {seeds_note(ctx.seeds)}",
            {
                label: (histograms[key]["edges"], histograms[key]["counts"])
                for key, _, label in FIGURES
            },
            tolerance,
        )
        figure_files.append(name)

    caption = (
        f"per-run deviations over {seeds_note(ctx.seeds)}, the same seeds in both modes; "
        f"tolerance {tolerance:g} cm"
    )
    lines = findings(summary, tolerance)
    console = "\n".join([f"Monte Carlo: {caption}", text_table(HEADER, _rows(summary)), "", *lines])
    md = "\n".join(
        [
            "## Monte Carlo: the distribution of the deviations over the fleet",
            "",
            f"Monte Carlo, {caption}. Each seed is one vehicle (its own gyro, slip and nail "
            "noise) driving the path once, as in Table 3. The mean comes with its t interval and "
            "a percentile bootstrap interval (2000 resamples); the share of runs over the "
            "tolerance with its Wilson score interval (95 %).",
            "",
            markdown_table(HEADER, _rows(summary)),
            "",
            *[f"- {line}" for line in lines],
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "montecarlo.md", md)
    return Section("montecarlo", "Monte Carlo", console, md, figure_files, lines)
