"""What a calibration writes into ``--out``: the scenario, the JSON record, the report, figures.

- ``scenario.yaml``: the base scenario with the fitted values, loadable as it is by
  ``PUT /api/scenario``, ``agv-twin serve --config`` and ``agv-twin experiment … --config``
  (for a table target it leaves out the path and the mode, which each experiment chooses;
  for a trajectory it keeps the base scenario's, the vehicle's known path). Nails given as a
  CSV map in the base scenario are written inline (``nails.nails``), so that the file needs no
  companion. Its ``scenario`` block names it and the fit (id, target, parameters), which the
  service reports in ``GET /api/sim`` (``scenario``). A parameter that was not identified is
  not written: it keeps the base configuration's value.
- ``calibration.json``: the fitted values with their σ and 95 % intervals, the residuals per
  target row, the correlation matrix, the identifiability warnings, the objective's history and
  the validations.
- ``report.md`` with ``objective_history.png``, ``measured_vs_fitted.png`` (and, for a
  trajectory, ``trajectory.png``) and ``validation.png``.
"""

import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from calibration.fit import CalibrationResult, Comparison
from calibration.parameters import with_value
from calibration.problem import ROW_FIELDS
from calibration.targets import TableTarget, TrajectoryTarget
from experiments.output import markdown_table, write_json, write_text

#: The key of a scenario file's block that names it (and the fit that made it).
SCENARIO_META_KEY = "scenario"
#: Keys of the base scenario not carried into the written one: the runs' seeds are the fit's.
DROPPED_KEYS = ("seed", "nail_map_csv")


def fit_id(identity: Mapping[str, Any]) -> str:
    """A short, stable id of a fit: the SHA-256 of what it was (target, parameters, seeds…)."""
    text = json.dumps(identity, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def scenario_tree(
    result: CalibrationResult, base_tree: Mapping[str, Any], name: str, fit: Mapping[str, Any]
) -> dict[str, Any]:
    """The scenario file's mapping: the name block first, then the configuration."""
    tree = {k: v for k, v in base_tree.items() if k not in DROPPED_KEYS}
    if isinstance(result.problem.target, TableTarget):
        tree = {k: v for k, v in tree.items() if k not in ROW_FIELDS}
    for parameter in result.parameters:
        if parameter.identified:
            tree = with_value(tree, parameter.name, parameter.value)
    return {SCENARIO_META_KEY: {"name": name, "fit": dict(fit)}, **plain(tree)}


def plain(value: Any) -> Any:
    """``value`` with tuples as lists and numpy scalars as Python numbers (for YAML)."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_scenario(file: Path, tree: Mapping[str, Any], header: Sequence[str]) -> None:
    text = yaml.safe_dump(
        dict(tree), sort_keys=False, allow_unicode=True, width=100, default_flow_style=None
    )
    comment = "".join(f"# {line}\n" if line else "#\n" for line in header)
    write_text(file, comment + text)


def _fmt(value: float | None, digits: int = 4) -> str:
    if value is None or not np.isfinite(value):
        return "–"
    return f"{value:.{digits}g}"


def parameter_rows(result: CalibrationResult) -> list[list[str]]:
    rows = []
    for p in result.parameters:
        q = p.parameter
        if p.identified:
            value = f"{_fmt(p.value)} ± {_fmt(p.sigma, 2)}"
            interval = f"{_fmt(p.interval[0])} – {_fmt(p.interval[1])}" if p.interval else "–"
        else:
            value = f"{_fmt(p.value)} (not fitted)"
            interval = "–"
        rows.append(
            [
                f"`{q.name}`",
                value,
                interval,
                f"{_fmt(q.low)} – {_fmt(q.high)} ({'log' if q.log else 'linear'}, {q.bounds_from})",
                _fmt(q.start),
                f"{p.effect_sigma:.2f}",
                "yes" if p.identified else "**no**",
            ]
        )
    return rows


PARAMETER_HEADER = [
    "parameter",
    "fitted ± σ",
    "95 % interval",
    "bounds",
    "start",
    "effect across bounds, σ",
    "identified",
]


def comparison_rows(comparison: Comparison, limit: int | None = None) -> list[list[str]]:
    rows = []
    for index, row in enumerate(comparison.rows()):
        if limit is not None and index >= limit:
            break
        cells = [
            row["label"],
            f"{row['measured']:.4g} ± {row['sigma_measured']:.2g}",
        ]
        if "start" in row:
            cells.append(f"{row['start']:.4g}")
        cells += [
            f"{row['predicted']:.4g} ± {row['sigma_predicted']:.2g}",
            f"{row['sd_over_seeds']:.2g}",
            f"{row['residual']:+.3g}",
            f"{row['z']:+.2f}",
        ]
        rows.append(cells)
    return rows


def comparison_header(unit: str, with_start: bool, predicted: str = "fitted") -> list[str]:
    header = ["figure", f"measured ± σ, {unit}"]
    if with_start:
        header.append(f"start, {unit}")
    header += [f"{predicted} ± σ, {unit}", "sd over seeds", "residual", "z"]
    return header


def correlation_table(result: CalibrationResult) -> str:
    if result.correlation is None or not result.identified_names:
        return "(no parameter fitted)"
    names = result.identified_names
    rows = [
        [f"`{n}`", *[f"{result.correlation[i, j]:+.2f}" for j in range(len(names))]]
        for i, n in enumerate(names)
    ]
    return markdown_table(["", *[f"`{n}`" for n in names]], rows)


def stopped_section(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The runs that stopped before the end of their lap or path, the target's and the
    twin's, row by row (their figures are left out of the means on both sides)."""
    return [
        "Runs that stopped before the end of their lap or path (the vehicle lost its line and "
        "stopped with the alarm raised, or stalled); the figures above are of the runs that "
        "finished, on both sides:",
        "",
        markdown_table(
            ["row", "target: stopped of runs", "twin: stopped of seeds", "Fisher p"],
            [
                [
                    str(r["label"]),
                    f"{r['stopped']} of {r['runs']}",
                    f"{r['predicted_stopped']} of {r['seeds']}",
                    f"{r['p_value']:.2g}",
                ]
                for r in rows
            ],
        ),
        "",
    ]


def to_json(result: CalibrationResult, meta: Mapping[str, Any]) -> dict[str, Any]:
    problem = result.problem
    data: dict[str, Any] = {
        **meta,
        "target": problem.target.describe(),
        "seeds": list(problem.seeds),
        "laps": problem.laps,
        "settings": result.settings.as_dict(),
        "optimiser": result.optimiser,
        "uncertainty_method": (
            "curvature: sandwich (Gauss-Newton) estimate from a forward-difference Jacobian at "
            "the result (paired over the seeds finished at both points): the target's means' "
            "error (its spreads, else the twin's, correlated as the twin's figures of one seed "
            "are, over the runs that finished) through the gain, plus the fit seeds' error by "
            "the jackknife over the seeds of the Gauss-Newton step from the result; the "
            "optimiser's last step added as a uniform error"
        ),
        "objective": {
            "kind": result.objective_kind,
            "start": result.start_objective,
            "fitted": result.fitted_objective,
        },
        "parameters": [p.as_dict() for p in result.parameters],
        "fitted_values": {p.name: p.value for p in result.parameters if p.identified},
        "correlation": {
            "parameters": result.identified_names,
            "matrix": None if result.correlation is None else result.correlation.tolist(),
        },
        "covariance_scaled": None if result.covariance_u is None else result.covariance_u.tolist(),
        "covariance_parts_scaled": result.uncertainty_parts,
        "residuals": result.comparison.rows(),
        "stopped": result.stopped,
        "warnings": list(result.warnings),
        "history": result.history,
        "validation": [
            {
                "source": v.source,
                "summary": v.summary,
                "rows": v.comparison.rows(),
                "stopped": v.stopped,
            }
            for v in result.validations
        ],
    }
    return data


def write_all(
    out: Path,
    result: CalibrationResult,
    meta: Mapping[str, Any],
    scenario: Mapping[str, Any],
    header: Sequence[str],
) -> list[str]:
    """Write the scenario, the JSON, the figures and the report; the names written."""
    from calibration import figures

    out.mkdir(parents=True, exist_ok=True)
    write_scenario(out / "scenario.yaml", scenario, header)
    write_json(out / "calibration.json", to_json(result, meta))
    names = figures.write(out, result)
    write_text(out / "report.md", report(result, meta, names))
    return ["scenario.yaml", "calibration.json", "report.md", *names]


def report(result: CalibrationResult, meta: Mapping[str, Any], figure_names: Sequence[str]) -> str:
    problem = result.problem
    target = problem.target
    obs = problem.observations
    kind = "χ²" if result.objective_kind == "chi2" else "RMS position error, cm"
    lines = [
        f"# Calibration {meta['id']}: {meta['name']}",
        "",
        f"`{meta['command']}`",
        "",
        f"- target: `{target.source}` ({target.kind}, {obs.measured.size} numbers"
        + (
            f", {len(target.rows)} row{'' if len(target.rows) == 1 else 's'})"
            if isinstance(target, TableTarget)
            else f" at {target.t_s.size} times of {target.logged_rows} logged)"
        ),
        f"- seeds: {len(problem.seeds)} ({problem.seeds[0]}–{problem.seeds[-1]}), the same at "
        f"every evaluation (common random numbers); laps of a closed path: {problem.laps}",
        f"- profile: {meta['profile']}, budget: {meta['budget']}",
        f"- optimiser: {result.optimiser.get('method')} (scipy.optimize), "
        f"{result.optimiser.get('evaluations', 0)} evaluations"
        + ("" if result.optimiser.get("converged", True) else " (not converged)"),
        f"- objective ({kind}): {result.start_objective:.4g} at the start, "
        f"{result.fitted_objective:.4g} fitted",
        f"- runs: {meta['runs_computed']} computed, {meta['runs_reused']} read from the store",
        "",
        "## Fitted parameters",
        "",
        "σ and the 95 % interval (±t₀.₉₇₅(N − 1)·σ over N seeds, mapped through the "
        "parameter's scale) come from the "
        "objective's curvature: a sandwich estimate from the Jacobian at the result, with the "
        "residuals' covariance from the target's spreads (or, where it gives none, the twin's "
        "own seed-to-seed spread: a measured run varies as the twin's runs do), correlated as "
        "the twin's figures of one seed are, and the common seeds' own error; the optimiser's "
        "last step is added as a uniform error. The effect is the largest change of a predicted number, in σ, when "
        "the parameter alone goes from one bound to the other.",
        "",
        markdown_table(PARAMETER_HEADER, parameter_rows(result)),
        "",
    ]
    if result.warnings:
        lines += ["## Warnings", "", *[f"- {w}" for w in result.warnings], ""]
    lines += ["## Correlation of the fitted parameters", "", correlation_table(result), ""]
    lines += ["## Residuals", ""]
    limit = None if isinstance(target, TableTarget) else 10
    lines += [
        markdown_table(
            comparison_header(obs.unit, True),
            comparison_rows(result.comparison, limit),
        ),
        "",
    ]
    if isinstance(target, TrajectoryTarget):
        lines += [
            f"(the first {limit} of {obs.measured.size}; all of them are in calibration.json)",
            "",
        ]
    if result.stopped:
        lines += stopped_section(result.stopped)
    lines += [
        "σ of a measured number: its spread over runs / √runs where the target gives one, else "
        "the twin's seed-to-seed spread (one run); σ of a prediction: the fitted parameters' "
        "uncertainty through the Jacobian and the seeds' own error. z = residual / √(σ² + σ²).",
        "",
    ]
    for validation in result.validations:
        v_obs = validation.comparison.observations
        s = validation.summary
        lines += [
            f"## Validation on `{validation.source}` (not used in the fit)",
            "",
            f"Mean |error| {s['mean_abs_error']:.3g} {v_obs.unit}, RMS {s['rms_error']:.3g} "
            f"{v_obs.unit}, mean relative error {100 * s['mean_abs_relative_error']:.0f} %, "
            f"{100 * s['within_2_sigma']:.0f} % of the numbers within 2σ.",
            "",
            markdown_table(
                comparison_header(v_obs.unit, False, "predicted"),
                comparison_rows(validation.comparison, 10 if v_obs.unit == "m" else None),
            ),
            "",
        ]
        if validation.stopped:
            lines += stopped_section(validation.stopped)
    lines += [f"![{name}]({name})" for name in figure_names]
    return "\n".join(lines)
