"""A calibration's figures, drawn by matplotlib's Agg renderer (the object API, no pyplot).

- ``objective_history.png``: the objective at every evaluation of the search, and the best so
  far, on a log scale (χ² for a table; the RMS position error, cm, for a trajectory);
- ``measured_vs_fitted.png``: each measured number (± σ) beside the twin's at the start and
  fitted (± σ); for a trajectory the position error along the log instead;
- ``trajectory.png`` (a trajectory): the log, the fitted twin's mean path and the start's;
- ``validation.png`` (with ``--validate``): the held-out numbers, measured against predicted.
"""

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from calibration.fit import CalibrationResult, Comparison
from calibration.targets import TrajectoryTarget

DPI = 110


def _figure(size: tuple[float, float]) -> tuple[Figure, Any]:
    fig = Figure(figsize=size)
    FigureCanvasAgg(fig)
    return fig, fig.subplots()


def _save(fig: Figure, file: Path) -> None:
    fig.savefig(file, dpi=DPI, bbox_inches="tight", metadata={"Software": None})


def write(out: Path, result: CalibrationResult) -> list[str]:
    names = [objective_history(out / "objective_history.png", result)]
    target = result.problem.target
    if isinstance(target, TrajectoryTarget):
        names.append(trajectory_error(out / "measured_vs_fitted.png", result, target))
        names.append(trajectory(out / "trajectory.png", result, target))
    else:
        names.append(
            bars(
                out / "measured_vs_fitted.png",
                result.comparison,
                "measured against the twin, at the start and fitted",
                start=True,
            )
        )
    if result.validations:
        names.append(validation(out / "validation.png", result))
    return names


def objective_history(file: Path, result: CalibrationResult) -> str:
    fig, ax = _figure((7.0, 4.0))
    entries = [e for e in result.history if e.get("objective") is not None]
    index = [e["evaluation"] for e in entries]
    values = np.asarray([e["objective"] for e in entries], dtype=float)
    phases = [e["phase"] for e in entries]
    colours = {
        "start": "k",
        "screen": "tab:grey",
        "fit": "tab:blue",
        "fitted": "tab:green",
        "scan": "tab:orange",
    }
    for phase, colour in colours.items():
        picked = [i for i, p in enumerate(phases) if p == phase]
        if picked:
            ax.plot(
                [index[i] for i in picked],
                values[picked],
                "o",
                ms=4,
                color=colour,
                label={
                    "screen": "screening (bounds)",
                    "fit": "search",
                    "scan": "curvature check (±2σ)",
                }.get(phase, phase),
            )
    search = [i for i, p in enumerate(phases) if p in ("start", "fit")]
    if search:
        best = np.minimum.accumulate(values[search])
        ax.step([index[i] for i in search], best, where="post", color="tab:blue", lw=1.0)
    if np.all(values > 0):
        ax.set_yscale("log")
    ax.set_xlabel("evaluation")
    ax.set_ylabel("χ²" if result.objective_kind == "chi2" else "RMS position error, cm")
    ax.set_title("objective at each evaluation (line: best so far)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, file)
    return file.name


def bars(file: Path, comparison: Comparison, title: str, *, start: bool) -> str:
    obs = comparison.observations
    n = obs.measured.size
    fig, ax = _figure((max(6.0, 0.9 * n + 2.0), 4.5))
    x = np.arange(n)
    width = 0.27 if start else 0.38
    ax.bar(
        x - width,
        obs.measured,
        width,
        yerr=comparison.sigma_measured,
        capsize=3,
        color="tab:grey",
        label="measured",
    )
    offset = 0.0
    if start and comparison.start is not None:
        ax.bar(x, comparison.start, width, color="tab:orange", alpha=0.7, label="twin at start")
        offset = width
    ax.bar(
        x + offset if start else x,
        comparison.predicted,
        width,
        yerr=comparison.sigma_predicted,
        capsize=3,
        color="tab:blue",
        label="twin fitted" if start else "twin predicted",
    )
    ax.set_xticks(x)
    ax.set_xticklabels(obs.labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(f"mean deviation, {obs.unit}")
    ax.set_title(title)
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    _save(fig, file)
    return file.name


def _positions(values: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    return values[:points], values[points:]


def trajectory_error(file: Path, result: CalibrationResult, target: TrajectoryTarget) -> str:
    comparison = result.comparison
    points = target.t_s.size
    fig, ax = _figure((7.0, 4.0))
    for label, predicted, colour in (
        ("twin at start", comparison.start, "tab:orange"),
        ("twin fitted", comparison.predicted, "tab:blue"),
    ):
        if predicted is None:
            continue
        x, y = _positions(predicted, points)
        error = np.hypot(x - target.x_m, y - target.y_m)
        ax.plot(target.t_s, 100.0 * error, color=colour, label=label)
    ax.set_xlabel("t, s")
    ax.set_ylabel("|mean twin position − logged|, cm")
    ax.set_title("position error along the log")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, file)
    return file.name


def trajectory(file: Path, result: CalibrationResult, target: TrajectoryTarget) -> str:
    comparison = result.comparison
    points = target.t_s.size
    fig, ax = _figure((6.0, 5.0))
    ax.plot(target.x_m, target.y_m, "k.", ms=2, label="log")
    for label, predicted, colour in (
        ("twin at start", comparison.start, "tab:orange"),
        ("twin fitted (mean over seeds)", comparison.predicted, "tab:blue"),
    ):
        if predicted is None:
            continue
        x, y = _positions(predicted, points)
        ax.plot(x, y, color=colour, lw=1.2, label=label)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_title("logged trajectory and the twin's")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, file)
    return file.name


def validation(file: Path, result: CalibrationResult) -> str:
    fig, ax = _figure((5.5, 5.0))
    low, high = np.inf, -np.inf
    for index, v in enumerate(result.validations):
        c = v.comparison
        if c.observations.unit == "m":
            continue
        ax.errorbar(
            c.observations.measured,
            c.predicted,
            xerr=c.sigma_measured,
            yerr=c.sigma_predicted,
            fmt="o",
            color=f"C{index}",
            capsize=3,
            label=Path(v.source).name,
        )
        for label, mx, py in zip(
            c.observations.labels, c.observations.measured, c.predicted, strict=True
        ):
            ax.annotate(label, (mx, py), fontsize=7, xytext=(4, 4), textcoords="offset points")
        low = min(low, float(np.min(c.observations.measured)), float(np.min(c.predicted)))
        high = max(high, float(np.max(c.observations.measured)), float(np.max(c.predicted)))
    if np.isfinite(low):
        span = [0.0, 1.1 * high]
        ax.plot(span, span, "k--", lw=1, label="predicted = measured")
    units = sorted({v.comparison.observations.unit for v in result.validations} - {"m"})
    unit = f", {units[0]}" if len(units) == 1 else ""
    ax.set_xlabel(f"measured (held out){unit}")
    ax.set_ylabel(f"predicted by the fitted twin{unit}")
    ax.set_title("validation: figures not used in the fit")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    _save(fig, file)
    return file.name
