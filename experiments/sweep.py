"""Sweeps no paper gives: the error against nail spacing and against an injected gyro drift.

- Nail spacing: the improved mode with a nail every ``s`` metres of path (the first still at
  ``nails.first_at_m``), for each ``s`` of the grid; the conventional mode, which reads no
  nails, is the reference line. Every applied reading fixes the heading too where the profile
  has the chord heading fix (``extended``): the estimate's covariance weighs the chord from the
  previous fix by the travel between them, so a longer spacing or a missed nail gives a weaker
  heading fix, not none (``nails.heading_fix_max_gap_m`` sets a limit; by default there is
  none).
- Injected drift: both modes with a constant gyro bias of ``d`` °/s added from the start
  (``gyro.drift.bias_dps``), on top of the configuration's own gyro errors (by default a
  turn-on bias of 0.3 °/s, 1σ, of random sign per seed: a MEMS gyro calibrated at standstill
  that then warms up).

Both on the command's configuration: its error budget (realistic by default) and its profile
(``extended`` by default), which the tables' captions and the figures' titles name. Every point
runs the same seeds, so neighbouring points differ by the parameter, not the noise.
"""

from collections.abc import Sequence
from typing import Any

from experiments import figures
from experiments.drive import MAX_OFFSET, X_DEV, Y_DEV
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
from twin import GyroDrift, ModeConfig, TwinConfig

AXES = (("x", X_DEV), ("y", Y_DEV))


def spacing_config(base: TwinConfig, spacing_m: float) -> TwinConfig:
    """``base`` in the improved mode with a nail every ``spacing_m`` (validated)."""
    nails = type(base.nails).model_validate({**base.nails.model_dump(), "spacing_m": spacing_m})
    return base.model_copy(update={"nails": nails, "mode": ModeConfig.improved()})


def drift_config(base: TwinConfig, drift_dps: float, mode: ModeConfig) -> TwinConfig:
    """``base`` in ``mode`` with a gyro bias of ``drift_dps`` injected from the start."""
    drift = GyroDrift.model_validate({**base.gyro.drift.model_dump(), "bias_dps": drift_dps})
    gyro = base.gyro.model_copy(update={"drift": drift})
    return base.model_copy(update={"gyro": gyro, "mode": mode})


def variants(
    base: TwinConfig, paths: Sequence[str], spacings: Sequence[float], drifts: Sequence[float]
) -> dict[tuple[str, str, str, float], TwinConfig]:
    """(path, sweep, mode, value) → configuration."""
    out: dict[tuple[str, str, str, float], TwinConfig] = {}
    for path in paths:
        on = on_path(base, path)
        for s in spacings:
            out[path, "spacing", "improved", s] = spacing_config(on, s)
        out[path, "spacing", "conventional", 0.0] = on.model_copy(
            update={"mode": ModeConfig.conventional()}
        )
        for d in drifts:
            for name, mode in (
                ("improved", ModeConfig.improved()),
                ("conventional", ModeConfig.conventional()),
            ):
                out[path, "drift", name, d] = drift_config(on, d, mode)
    return out


def _point(runs: Sequence[Any]) -> dict[str, Any]:
    point: dict[str, Any] = {
        f"{axis}_dev_cm": spread([r.figures[key] * 100.0 for r in runs]).as_dict()
        for axis, key in AXES
    }
    point["max_cross_track_cm"] = spread([r.figures[MAX_OFFSET] * 100.0 for r in runs]).as_dict()
    point["nails_read"] = spread([r.figures["nails_read"] for r in runs]).as_dict()
    point["nails_missed"] = spread([r.figures["nails_missed"] for r in runs]).as_dict()
    point["completed"] = all(bool(r.figures["completed"]) for r in runs)
    point["stopped_by_alarm_seeds"] = stopped_seeds(runs)
    return point


def summarise(
    ctx: Context, grouped: dict[tuple[str, str, str, float], list[Any]]
) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    for path in ctx.paths:
        summary[path] = {
            "spacing": {
                "improved": [
                    {"spacing_m": s, **_point(grouped[path, "spacing", "improved", s])}
                    for s in ctx.spacings_m
                ],
                "conventional": _point(grouped[path, "spacing", "conventional", 0.0]),
            },
            "drift": {
                mode: [
                    {"drift_dps": d, **_point(grouped[path, "drift", mode, d])}
                    for d in ctx.drifts_dps
                ]
                for mode in ("improved", "conventional")
            },
        }
    return summary


def _fmt(d: dict[str, Any]) -> str:
    return format_spread(Spread(**d), interval=False)


def _spacing_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for point in entry["spacing"]["improved"]:
            rows.append(
                [
                    path,
                    f"{point['spacing_m']:g} m",
                    _fmt(point["x_dev_cm"]),
                    _fmt(point["y_dev_cm"]),
                    _fmt(point["max_cross_track_cm"]),
                    f"{point['nails_read']['mean']:.1f} / {point['nails_missed']['mean']:.1f}",
                    stopped_cell(point["stopped_by_alarm_seeds"], point["x_dev_cm"]["n"]),
                ]
            )
        conv = entry["spacing"]["conventional"]
        rows.append(
            [
                path,
                "conventional (no nails)",
                _fmt(conv["x_dev_cm"]),
                _fmt(conv["y_dev_cm"]),
                _fmt(conv["max_cross_track_cm"]),
                "–",
                "–",
            ]
        )
    return rows


def _drift_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for path, entry in summary.items():
        for imp, conv in zip(
            entry["drift"]["improved"], entry["drift"]["conventional"], strict=True
        ):
            rows.append(
                [
                    path,
                    f"{imp['drift_dps']:g} °/s",
                    _fmt(imp["x_dev_cm"]),
                    _fmt(imp["y_dev_cm"]),
                    _fmt(conv["x_dev_cm"]),
                    _fmt(conv["y_dev_cm"]),
                    stopped_cell(imp["stopped_by_alarm_seeds"], imp["x_dev_cm"]["n"]),
                ]
            )
    return rows


SPACING_HEADER = [
    "path",
    "nail spacing",
    "x dev, cm",
    "y dev, cm",
    "max offset, cm",
    "nails read / missed",
    "stopped with the alarm",
]
DRIFT_HEADER = [
    "path",
    "injected drift",
    "improved x, cm",
    "improved y, cm",
    "conventional x, cm",
    "conventional y, cm",
    "improved: stopped with the alarm",
]


def _curve(
    points: Sequence[dict[str, Any]], key: str
) -> tuple[list[float], list[float], list[float]]:
    return (
        [p[key]["mean"] for p in points],
        [p[key]["ci_low"] for p in points],
        [p[key]["ci_high"] for p in points],
    )


def _stop_notes(points: Sequence[dict[str, Any]]) -> list[str]:
    """Per point, how many improved runs stopped with the alarm raised (their figures are up
    to the stop), for the figures."""
    return [
        f"{len(p['stopped_by_alarm_seeds'])}/{p['x_dev_cm']['n']} stopped"
        if p["stopped_by_alarm_seeds"]
        else ""
        for p in points
    ]


def run(ctx: Context) -> Section:
    """Run both sweeps, write sweep.json, sweep.md and the curves."""
    grouped = run_variants(
        ctx, variants(ctx.config, ctx.paths, ctx.spacings_m, ctx.drifts_dps), "sweep"
    )
    summary = summarise(ctx, grouped)
    data = ctx.meta("sweep")
    data["spacings_m"] = list(ctx.spacings_m)
    data["drifts_dps"] = list(ctx.drifts_dps)
    data["summary"] = summary
    data["runs"] = [
        {"path": path, "sweep": sweep, "mode": mode, "value": value, "seed": r.seed, **r.figures}
        for (path, sweep, mode, value), runs in grouped.items()
        for r in runs
    ]
    write_json(ctx.out / "sweep.json", data)

    setting = f"{ctx.config.budget} budget, {ctx.config.profile} profile"
    figure_files = []
    for path in ctx.paths:
        entry = summary[path]
        improved = entry["spacing"]["improved"]
        conv = entry["spacing"]["conventional"]
        name = f"sweep_spacing_{path}.png"
        figures.sweep_curves(
            ctx.out / name,
            f"{path}: improved mode against nail spacing ({setting})",
            "nail spacing, m",
            list(ctx.spacings_m),
            {f"improved, {axis}": _curve(improved, f"{axis}_dev_cm") for axis in ("x", "y")},
            {f"conventional, {axis}": conv[f"{axis}_dev_cm"]["mean"] for axis in ("x", "y")},
            _stop_notes(improved),
        )
        figure_files.append(name)
        name = f"sweep_drift_{path}.png"
        figures.sweep_curves(
            ctx.out / name,
            f"{path}: both modes against an injected gyro drift ({setting})",
            "injected gyro bias, °/s",
            list(ctx.drifts_dps),
            {
                f"{mode}, {axis}": _curve(entry["drift"][mode], f"{axis}_dev_cm")
                for mode in ("improved", "conventional")
                for axis in ("x", "y")
            },
            notes=_stop_notes(entry["drift"]["improved"]),
        )
        figure_files.append(name)

    caption = f"mean ± std over {seeds_note(ctx.seeds)}, {setting}"
    console = "\n".join(
        [
            f"Sweep over nail spacing (improved mode), {caption}",
            text_table(SPACING_HEADER, _spacing_rows(summary)),
            "",
            f"Sweep over injected gyro drift, {caption}",
            text_table(DRIFT_HEADER, _drift_rows(summary)),
        ]
    )
    md = "\n".join(
        [
            "## Sweeps: nail spacing and injected gyro drift",
            "",
            "The improved mode's mean deviation against the nail spacing (the conventional mode "
            "reads no nails: its row is the reference), and both modes against a constant gyro "
            "bias injected from the start on top of the configured gyro. With the extended "
            "profile every applied reading also fixes the heading, weighed by the chord from "
            "the previous fix: a longer spacing or a missed nail makes that fix weaker. Where "
            "runs lost the line and stopped with the alarm raised, their figures are of the "
            "run up to the stop (the last column, and the note in the figures). Mean "
            f"deviation from the plan in cm, {caption}.",
            "",
            markdown_table(SPACING_HEADER, _spacing_rows(summary)),
            "",
            markdown_table(DRIFT_HEADER, _drift_rows(summary)),
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "sweep.md", md)
    return Section("sweep", "Sweeps", console, md, figure_files, [])
