"""The error budget: each error source's share of the improved mode's deviation.

The realistic budget's sources (:data:`SOURCES`, each a group of configuration fields) are
switched to their ideal budget's values one at a time, two ways:

- *each off*: every source on but this one; the deviation lost is what removing it buys;
- *each alone*: this source on, the others at their ideal values; the deviation gained is what it
  costs by itself.

Beside them *all on* (the realistic budget) and *all off* (every source at its ideal value). The
gyro, the wheels' slip and the bar's own read noise and offsets are the same in every variant,
and so are the design values (the sum check's tolerance stays the configuration's): only the
sources move. The shares are of the budget's whole effect, all on − all off, for the mean of
the x and y deviation (given where that effect is a gain: where the sources together cost
nothing, a share of it means nothing); sources interact (a source that tips a run off the line costs more with
the others on), so the two columns need not agree, nor add up to 100 %. Every variant runs
under the same seeds, the improved mode of each profile, on each path.
"""

import math
from typing import Any

from experiments import figures
from experiments.drive import X_DEV, Y_DEV, RunResult
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    stopped_seeds,
    text_table,
    write_json,
    write_text,
)
from experiments.profiles import with_profile
from experiments.stats import spread
from experiments.table3 import is_closed, on_path
from twin import ModeConfig, TwinConfig
from twin.config import IDEAL_BUDGET

DEFAULT_LAPS = 1

#: The error sources, each the configuration fields it is made of (section, field).
SOURCES: dict[str, tuple[tuple[str, str], ...]] = {
    "nail placement": (("nails", "placement_sigma_m"),),
    "nail strength": (("nails", "strength_sigma"),),
    "floor height at the nails": (("nails", "floor_height_sigma_m"),),
    "drives' interference on the bar": (("magnets", "drive_noise_gauss"),),
    "wheel tolerances per vehicle": (
        ("vehicle", "wheel_diameter_ratio"),
        ("vehicle", "track_width_ratio"),
        ("vehicle", "wheel_diameter_ratio_sigma"),
        ("vehicle", "track_width_ratio_sigma"),
    ),
    "drive deadband": (("motor", "deadband_v"),),
    "gearbox backlash": (("motor", "backlash_deg"),),
    "inertial unit latency": (("gyro", "latency_s"),),
}


def with_sources_ideal(base: TwinConfig, names: tuple[str, ...]) -> TwinConfig:
    """``base`` with the named sources at their ideal budget's values."""
    update: dict[str, dict[str, Any]] = {}
    for name in names:
        for section, field in SOURCES[name]:
            update.setdefault(section, {})[field] = IDEAL_BUDGET[section][field]
    return base.model_copy(
        update={
            section: getattr(base, section).model_copy(update=fields)
            for section, fields in update.items()
        }
    )


def variants(base: TwinConfig) -> dict[str, TwinConfig]:
    """All on, all off, each off, each alone: variant name → configuration."""
    names = tuple(SOURCES)
    result = {"all on": base, "all off": with_sources_ideal(base, names)}
    for name in names:
        result[f"without {name}"] = with_sources_ideal(base, (name,))
    for name in names:
        result[f"only {name}"] = with_sources_ideal(base, tuple(n for n in names if n != name))
    return result


def _deviation(runs: list[RunResult]) -> dict[str, Any]:
    x = [100.0 * float(r.figures[X_DEV]) for r in runs]
    y = [100.0 * float(r.figures[Y_DEV]) for r in runs]
    both = [(a + b) / 2.0 for a, b in zip(x, y, strict=True)]
    return {
        "x_dev_cm": spread(x).as_dict(),
        "y_dev_cm": spread(y).as_dict(),
        "mean_dev_cm": spread(both).as_dict(),
        "seeds_that_lost_the_line": [
            r.seed for r in runs if int(r.figures["nails_without_fix_in_row_max"]) >= 3
        ],
        "stopped_by_alarm_seeds": stopped_seeds(runs),
    }


def shares(by_variant: dict[str, dict[str, Any]]) -> dict[str, dict[str, float]]:
    """Per source: the deviation removing it saves and adding it alone costs, cm and % of the
    budget's whole effect (means over seeds of the mean x/y deviation)."""
    on = by_variant["all on"]["mean_dev_cm"]["mean"]
    off = by_variant["all off"]["mean_dev_cm"]["mean"]
    whole = on - off
    result = {}
    nan = float("nan")
    for name in SOURCES:
        saved = on - by_variant[f"without {name}"]["mean_dev_cm"]["mean"]
        cost = by_variant[f"only {name}"]["mean_dev_cm"]["mean"] - off
        result[name] = {
            "removed_cm": saved,
            "alone_cm": cost,
            "removed_percent": 100.0 * saved / whole if whole > 0.0 else nan,
            "alone_percent": 100.0 * cost / whole if whole > 0.0 else nan,
        }
    return result


def _percent(value: float) -> str:
    """`` (12 %)``, or nothing where the budget's whole effect is not a gain (a share of it
    would mean nothing)."""
    return f" ({value:.0f} %)" if math.isfinite(value) else ""


def _rows(summary: dict[str, Any], profile: str) -> list[list[str]]:
    rows = []
    paths = list(summary)
    for name in ("all on", "all off"):
        cells = []
        for path in paths:
            v = summary[path][profile]["variants"][name]
            cells.append(f"{v['x_dev_cm']['mean']:.2f} / {v['y_dev_cm']['mean']:.2f}")
        rows.append([name, *cells])
    for name in SOURCES:
        cells = []
        for path in paths:
            share = summary[path][profile]["shares"][name]
            cells.append(
                f"{share['removed_cm']:+.2f}{_percent(share['removed_percent'])}, "
                f"{share['alone_cm']:+.2f}{_percent(share['alone_percent'])}"
            )
        rows.append([name, *cells])
    return rows


def _stops_note(summary: dict[str, Any], profile: str) -> list[str]:
    """A line per path on the runs that stopped with the alarm raised, if any: their figures
    are of the run up to the stop, so the shares are of that, not of a lap."""
    lines = []
    for path, by_profile in summary.items():
        variants = by_profile[profile]["variants"]
        stopped = sum(len(v["stopped_by_alarm_seeds"]) for v in variants.values())
        total = sum(v["x_dev_cm"]["n"] for v in variants.values())
        if stopped:
            lines.append(
                f"{path}: {stopped} of {total} runs of the {profile} profile lost the line and "
                "stopped with the alarm raised; their deviations are of the run up to the stop, "
                "and the shares of that, not of a lap."
            )
    return lines


def run(ctx: Context) -> Section:
    """Run the budget study, write budget.json, budget.md and a bar chart per profile."""
    laps = ctx.laps or DEFAULT_LAPS
    summary: dict[str, Any] = {}
    all_runs = []
    for path in ctx.paths:
        summary[path] = {}
        for profile in ctx.profiles:
            base = on_path(with_profile(ctx, profile), path).model_copy(
                update={"mode": ModeConfig.improved()}
            )
            grouped = run_variants(
                ctx, variants(base), f"budget {path} {profile}", laps=laps if is_closed(path) else 1
            )
            by_variant = {name: _deviation(runs) for name, runs in grouped.items()}
            summary[path][profile] = {"variants": by_variant, "shares": shares(by_variant)}
            all_runs += [
                {"path": path, "profile": profile, "variant": name, "seed": r.seed, **r.figures}
                for name, runs in grouped.items()
                for r in runs
            ]
    data = ctx.meta("budget")
    data["sources"] = {name: [".".join(f) for f in fields] for name, fields in SOURCES.items()}
    data["laps"] = laps
    data["summary"] = summary
    data["runs"] = all_runs
    write_json(ctx.out / "budget.json", data)

    header = ["variant / source", *[f"{path}: x / y cm; removed, alone (Δ cm)" for path in summary]]
    figure_files = []
    tables_console: list[str] = []
    tables_md: list[str] = []
    for profile in ctx.profiles:
        rows = _rows(summary, profile)
        stops = _stops_note(summary, profile)
        tables_console += [f"{profile} profile:", text_table(header, rows), *stops, ""]
        tables_md += [f"The {profile} profile:", "", markdown_table(header, rows), ""]
        if stops:
            tables_md += [*stops, ""]
        name = f"budget_{profile}.png"
        groups = {}
        for path in summary:
            share = summary[path][profile]["shares"]
            groups[f"{path}: removed from all"] = [share[s]["removed_cm"] for s in SOURCES]
            groups[f"{path}: alone"] = [share[s]["alone_cm"] for s in SOURCES]
        figures.share_bars(
            ctx.out / name,
            f"the error budget, {profile} profile, {seeds_note(ctx.seeds)}: each source's share",
            list(SOURCES),
            groups,
            "change of the mean x/y deviation, cm",
        )
        figure_files.append(name)
    caption = (
        f"mean x / y deviation of the improved mode, cm, means over {seeds_note(ctx.seeds)}; for "
        "each source the mean deviation ((x + y)/2) that removing it from the realistic budget "
        "saves and that adding it alone to the ideal values costs, cm and % of all on − all off"
    )
    console = "\n".join([f"Budget: {caption}", "", *tables_console])
    md = "\n".join(
        [
            "## The error budget: each source's share",
            "",
            f"Budget, {caption}.",
            "",
            *tables_md,
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "budget.md", md)
    return Section("budget", "Error budget", console, md, figure_files, [])
