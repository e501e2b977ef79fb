"""Ablation: the improved mode with each of the paper's three improvements switched off in turn.

On each path, under the same seeds: the improved mode, the improved mode without the heading
filter, without the fuzzy PID and without the nail correction, and the conventional mode. What
an improvement contributes is how much the mean deviation grows when it alone is switched off,
also given as a share of the whole gap between the improved and the conventional mode (the
shares need not add up to 100 %: the improvements interact).

Three more rows switch off what the twin does beyond the paper's text, so that the difference
between the twin's and the paper's figures can be traced: the nails fixing position only (no
heading fix from consecutive nails, no learnt drift rate), the heading filter as printed in
the paper (H = [1, 0], its second state unused), and the nails read by eq. 12's ΔU instead of
the normalised difference.
"""

from typing import Any

from experiments import figures
from experiments.drive import X_DEV, Y_DEV
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    stopped_cell,
    stopped_seeds,
    text_table,
    write_json,
    write_text,
)
from experiments.stats import Spread, format_spread, spread
from experiments.table3 import on_path
from twin import ModeConfig, TwinConfig


def variant_configs(base: TwinConfig) -> dict[str, tuple[str, TwinConfig]]:
    """Name → (description, configuration) of every variant, on ``base``'s path."""
    improved = base.model_copy(update={"mode": ModeConfig.improved()})

    def switched(**flags: bool) -> TwinConfig:
        return base.model_copy(update={"mode": ModeConfig(**flags)})

    return {
        "improved": ("all three improvements", improved),
        "no heading filter": (
            "the inertial unit's angle as the heading",
            switched(heading_filter=False, fuzzy_pid=True, nail_correction=True),
        ),
        "no fuzzy PID": (
            "plain incremental PID on the wheels",
            switched(heading_filter=True, fuzzy_pid=False, nail_correction=True),
        ),
        "no nail correction": (
            "the nails are not read",
            switched(heading_filter=True, fuzzy_pid=True, nail_correction=False),
        ),
        "conventional": (
            "none of the three",
            base.model_copy(update={"mode": ModeConfig.conventional()}),
        ),
        "nails fix position only": (
            "beyond the paper's switches: no heading fix or drift learning at the nails",
            improved.model_copy(
                update={"nails": improved.nails.model_copy(update={"heading_fix": False})}
            ),
        ),
        "paper's filter as printed": (
            "beyond the paper's switches: H = [1, 0], the second state unused",
            improved.model_copy(
                update={
                    "heading_filter": improved.heading_filter.model_copy(
                        update={"drift_state": False}
                    )
                }
            ),
        ),
        "nails read by eq. 12": (
            "beyond the paper's switches: Δd = k*·ΔU, not the normalised difference",
            improved.model_copy(
                update={
                    "nail_navigation": improved.nail_navigation.model_copy(
                        update={"reading": "difference"}
                    )
                }
            ),
        ),
    }


SWITCHES = ("no heading filter", "no fuzzy PID", "no nail correction")


def summarise(
    ctx: Context, grouped: dict[tuple[str, str], list[Any]], names: list[str]
) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    for path in ctx.paths:
        entry: dict[str, Any] = {}
        for name in names:
            runs = grouped[path, name]
            entry[name] = {
                axis: spread([r.figures[key] * 100.0 for r in runs]).as_dict()
                for axis, key in (
                    ("x_dev_cm", X_DEV),
                    ("y_dev_cm", Y_DEV),
                )
            }
            entry[name]["heading_rms_deg"] = spread(
                [r.figures["heading_rms_error_rad"] * 57.29577951308232 for r in runs]
            ).as_dict()
            entry[name]["stopped_by_alarm_seeds"] = stopped_seeds(runs)
        for name in names:
            for axis in ("x_dev_cm", "y_dev_cm"):
                base = entry["improved"][axis]["mean"]
                gap = entry["conventional"][axis]["mean"] - base
                grow = entry[name][axis]["mean"] - base
                entry[name][axis]["increase_over_improved_cm"] = grow
                entry[name][axis]["share_of_gap_percent"] = 100.0 * grow / gap if gap else None
        summary[path] = entry
    return summary


HEADER = [
    "path",
    "variant",
    "x dev, cm",
    "y dev, cm",
    "x: + over improved (share of gap)",
    "y: + over improved (share of gap)",
    "heading RMS, °",
    "stopped with the alarm",
]


def _rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for name, e in entry.items():
            cells = [path, name]
            cells += [
                format_spread(Spread(**_spread_fields(e[a])), interval=False)
                for a in ("x_dev_cm", "y_dev_cm")
            ]
            for axis in ("x_dev_cm", "y_dev_cm"):
                grow = e[axis]["increase_over_improved_cm"]
                share = e[axis]["share_of_gap_percent"]
                text = f"{grow:+.2f}"
                if share is not None and name != "improved":
                    text += f" ({share:.0f} %)"
                cells.append(text)
            cells.append(format_spread(Spread(**e["heading_rms_deg"]), interval=False))
            cells.append(stopped_cell(e["stopped_by_alarm_seeds"], e["x_dev_cm"]["n"]))
            rows.append(cells)
    return rows


def _spread_fields(d: dict[str, Any]) -> dict[str, Any]:
    return {k: d[k] for k in Spread.__dataclass_fields__}


def run(ctx: Context) -> Section:
    """Run the ablation, write ablation.json, ablation.md and its figure."""
    described = {path: variant_configs(on_path(ctx.config, path)) for path in ctx.paths}
    names = list(next(iter(described.values())))
    variants = {(path, name): described[path][name][1] for path in ctx.paths for name in names}
    grouped = run_variants(ctx, variants, "ablation")
    summary = summarise(ctx, grouped, names)
    data = ctx.meta("ablation")
    data["variants"] = {
        name: {
            "description": described[ctx.paths[0]][name][0],
            "mode": described[ctx.paths[0]][name][1].mode.model_dump(),
        }
        for name in names
    }
    data["summary"] = summary
    data["runs"] = [
        {"path": path, "variant": name, "seed": r.seed, **r.figures}
        for (path, name), runs in grouped.items()
        for r in runs
    ]
    write_json(ctx.out / "ablation.json", data)

    groups = {}
    for path in ctx.paths:
        for axis, label in (("x_dev_cm", "x"), ("y_dev_cm", "y")):
            means = [summary[path][n][axis]["mean"] for n in names]
            half = [
                summary[path][n][axis]["ci_high"] - summary[path][n][axis]["mean"] for n in names
            ]
            groups[f"{path}, {label}"] = (means, half)
    fig = "ablation.png"
    labels = []
    for name in names:
        stopped = {p: len(summary[p][name]["stopped_by_alarm_seeds"]) for p in ctx.paths}
        note = ", ".join(f"{p} {k}" for p, k in stopped.items() if k)
        labels.append(f"{name}\n(stopped: {note})" if note else name)
    figures.ablation_bars(
        ctx.out / fig,
        f"ablation: mean deviation, 95 % CI over {seeds_note(ctx.seeds)} (a stopped run's "
        "figures are up to its stop)",
        labels,
        groups,
    )

    lines = []
    for path in ctx.paths:
        ranked = sorted(
            SWITCHES,
            key=lambda n: (
                -(summary[path][n]["x_dev_cm"]["mean"] + summary[path][n]["y_dev_cm"]["mean"])
            ),
        )
        parts = [
            f"{n} {summary[path][n]['x_dev_cm']['increase_over_improved_cm']:+.2f} / "
            f"{summary[path][n]['y_dev_cm']['increase_over_improved_cm']:+.2f} cm"
            for n in ranked
        ]
        lines.append(f"{path}: switching off one improvement, x / y: " + "; ".join(parts))
        for name in names:
            stopped = summary[path][name]["stopped_by_alarm_seeds"]
            if stopped:
                lines.append(
                    f"{path}, {name}: {len(stopped)} of {summary[path][name]['x_dev_cm']['n']} "
                    "runs lost the line and stopped with the alarm raised; the variant's "
                    "figures are of the runs up to the stop, not of a lap"
                )
    caption = (
        f"mean deviation from the planned path, cm, mean ± std over {seeds_note(ctx.seeds)}; "
        "'+ over improved' is the growth of the mean when that variant replaces the improved "
        "mode, and its share of the improved–conventional gap"
    )
    console = "\n".join([f"Ablation: {caption}", text_table(HEADER, _rows(summary)), "", *lines])
    md = "\n".join(
        [
            "## Ablation: what each improvement contributes",
            "",
            "The improved mode with one improvement switched off at a time, on both paths, the "
            "same seeds throughout. The last two rows switch off what the twin does beyond the "
            "paper's text: the heading fix and drift learning at the nails, and the use of the "
            "filter's second state for the inertial unit's drift.",
            "",
            f"Ablation, {caption}.",
            "",
            markdown_table(HEADER, _rows(summary)),
            "",
            *[f"- {line}" for line in lines],
            "",
            f"![{fig}]({fig})",
        ]
    )
    write_text(ctx.out / "ablation.md", md)
    return Section("ablation", "Ablation", console, md, [fig], lines)
