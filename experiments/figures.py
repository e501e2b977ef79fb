"""The experiments' figures, drawn by matplotlib's Agg renderer into PNG files.

Each function takes plain arrays (from :mod:`experiments.drive` traces or the experiments'
summaries) and a file name and draws one figure. Figures are built with the object API
(``Figure`` on an Agg canvas), not pyplot: no global figure list to close, no backend to pick,
nothing that needs a display.
"""

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from experiments.drive import Trace
from experiments.stats import ecdf

DEG = 180.0 / math.pi
DPI = 110
MODE_COLOURS = {
    "improved": "tab:blue",
    "conventional": "tab:red",
    "improved, extended": "tab:blue",
    "improved, paper": "tab:purple",
}


def colour(name: str, index: int = 0) -> str:
    """The colour of a system (mode, or mode and profile, with or without a note in
    parentheses after it), else the cycle's ``index``-th."""
    return MODE_COLOURS.get(_system(name), f"C{(index + 2) % 10}")


def _system(label: str) -> str:
    """A figure label without the note in parentheses after the system's name."""
    return label.split(" (", 1)[0]


def _subplots(figsize: tuple[float, float], *args: Any, **kwargs: Any) -> tuple[Figure, Any]:
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*args, **kwargs)


def _save(fig: Figure, file: Path) -> None:
    file.parent.mkdir(parents=True, exist_ok=True)
    # No software tag: the same figures give the same bytes whatever matplotlib version ran.
    fig.savefig(file, dpi=DPI, bbox_inches="tight", metadata={"Software": None})


def _planned(trace: Trace) -> npt.NDArray[np.float64]:
    points = trace.planned_xy_m
    return np.vstack([points, points[:1]]) if trace.closed else points


def trajectories(file: Path, title: str, traces: Mapping[str, Trace]) -> None:
    """Planned, true and estimated paths of each mode side by side (the paper's Figs. 8, 9)."""
    fig, axes = _subplots((6.0 * len(traces), 5.0), 1, len(traces), squeeze=False)
    for ax, (mode, trace) in zip(axes[0], traces.items(), strict=True):
        planned = _planned(trace)
        ax.plot(planned[:, 0], planned[:, 1], "k--", lw=1.2, label="planned")
        ax.plot(
            trace.true_x_m,
            trace.true_y_m,
            color=colour(mode),
            lw=1.6,
            label="true",
        )
        ax.plot(
            trace.est_x_m, trace.est_y_m, color="tab:orange", lw=1.0, alpha=0.9, label="estimated"
        )
        if trace.nails_xy_m.size:
            ax.plot(
                trace.nails_xy_m[:, 0],
                trace.nails_xy_m[:, 1],
                "s",
                ms=3.5,
                color="0.5",
                label="nails",
            )
        if trace.nail_reads_xy_m.size:
            ax.plot(
                trace.nail_reads_xy_m[:, 0],
                trace.nail_reads_xy_m[:, 1],
                "s",
                ms=3.5,
                mfc="none",
                mec="tab:green",
                label="nails read",
            )
        ax.plot(planned[0, 0], planned[0, 1], "ko", ms=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x, m")
        ax.set_ylabel("y, m")
        ax.set_title(f"{mode}")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title)
    _save(fig, file)


def cross_track(file: Path, title: str, traces: Mapping[str, Trace]) -> None:
    """Signed offset of the true position from the plan along the path, both modes."""
    fig, ax = _subplots((8.0, 3.6))
    for mode, trace in traces.items():
        ax.plot(
            trace.progress_m,
            100.0 * trace.cross_track_m,
            color=colour(mode),
            lw=1.2,
            label=mode,
        )
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("distance along the path, m")
    ax.set_ylabel("true offset from the plan, cm")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, file)


def heading_errors(
    file: Path, title: str, alone: Trace, with_nails: Trace, turn_rate_limits: tuple[float, float]
) -> None:
    """Heading error against the truth over time (the paper's Fig. 2), and the course's turns."""
    fig, (ax, ax_rate) = _subplots(
        (9.0, 6.0), 2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]}
    )
    ax.plot(
        alone.t_s,
        DEG * alone.inertial_error_rad,
        color="tab:red",
        lw=1.2,
        label="inertial unit alone",
    )
    ax.plot(
        alone.t_s,
        DEG * alone.odometry_error_rad,
        color="0.55",
        lw=1.0,
        label="encoder odometry alone",
    )
    ax.plot(
        alone.t_s,
        DEG * alone.filter_error_rad,
        color="tab:purple",
        lw=1.2,
        ls="--",
        label="Kalman filter (nail correction off)",
    )
    ax.plot(
        with_nails.t_s,
        DEG * with_nails.filter_error_rad,
        color="tab:blue",
        lw=1.4,
        label="Kalman filter + nails (improved mode)",
    )
    for limit in (-1.0, 1.0):
        ax.axhline(limit, color="tab:blue", lw=0.6, ls=":")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_ylabel("heading error, °")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    rate = _yaw_rate(alone)
    ax_rate.plot(alone.t_s, DEG * rate, color="k", lw=0.9)
    slow, sharp = turn_rate_limits
    ax_rate.fill_between(
        alone.t_s,
        -1,
        1,
        where=np.abs(rate) >= sharp,
        color="tab:red",
        alpha=0.25,
        transform=ax_rate.get_xaxis_transform(),
        label="sharp turn",
    )
    ax_rate.fill_between(
        alone.t_s,
        -1,
        1,
        where=(np.abs(rate) >= slow) & (np.abs(rate) < sharp),
        color="tab:orange",
        alpha=0.25,
        transform=ax_rate.get_xaxis_transform(),
        label="slow turn",
    )
    ax_rate.set_ylim(
        -1.15 * DEG * max(np.max(np.abs(rate)), 0.1), 1.15 * DEG * max(np.max(np.abs(rate)), 0.1)
    )
    ax_rate.set_ylabel("true yaw rate, °/s")
    ax_rate.set_xlabel("time, s")
    ax_rate.grid(True, alpha=0.3)
    ax_rate.legend(fontsize=8, loc="upper right")
    _save(fig, file)


def _yaw_rate(trace: Trace) -> npt.NDArray[np.float64]:
    """True yaw rate from the sampled true yaw (unwrapped), rad/s."""
    if trace.t_s.size < 2:
        return np.zeros_like(trace.t_s)
    return np.asarray(np.gradient(np.unwrap(trace.true_yaw_rad), trace.t_s), dtype=float)


def course(file: Path, title: str, trace: Trace) -> None:
    """The heading course: planned path, nails and the true path of the improved mode."""
    fig, ax = _subplots((8.0, 4.0))
    planned = _planned(trace)
    ax.plot(planned[:, 0], planned[:, 1], "k--", lw=1.2, label="planned")
    ax.plot(trace.true_x_m, trace.true_y_m, color="tab:blue", lw=1.4, label="true (improved)")
    if trace.nails_xy_m.size:
        ax.plot(
            trace.nails_xy_m[:, 0], trace.nails_xy_m[:, 1], "s", ms=3.5, color="0.5", label="nails"
        )
    ax.plot(planned[0, 0], planned[0, 1], "ko", ms=5, label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x, m")
    ax.set_ylabel("y, m")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, file)


def step_responses(
    file: Path,
    panels: Sequence[
        tuple[str, float, Mapping[str, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]]
    ],
    unit: str,
    until_s: float | None = None,
) -> None:
    """Step responses of the two speed controllers (the paper's Fig. 5), one panel per test.

    ``panels``: (title, target, {controller: (t_s, y)}) with y in ``unit``; ``until_s`` ends
    the time axis there (a fast response is lost in the whole log).
    """
    fig, axes = _subplots((6.5 * len(panels), 4.2), 1, len(panels), squeeze=False)
    colours = {"fuzzy PID": "tab:blue", "plain PID": "tab:red"}
    for ax, (title, target, curves) in zip(axes[0], panels, strict=True):
        for name, (t, y) in curves.items():
            ax.plot(1000.0 * t, y, color=colours.get(name, "tab:green"), lw=1.5, label=name)
        ax.axhline(target, color="k", lw=0.8, ls="--", label="target")
        ax.axhspan(0.98 * target, 1.02 * target, color="0.85", alpha=0.6, label="±2 % band")
        ax.set_xlabel("time, ms")
        ax.set_ylabel(unit)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        if until_s is not None:
            ax.set_xlim(0.0, 1000.0 * until_s)
    _save(fig, file)


def sweep_curves(
    file: Path,
    title: str,
    xlabel: str,
    x: Sequence[float],
    curves: Mapping[str, tuple[Sequence[float], Sequence[float], Sequence[float]]],
    reference: Mapping[str, float] | None = None,
    notes: Sequence[str] | None = None,
) -> None:
    """Mean deviation against a swept parameter, with 95 % intervals as error bars.

    ``curves``: label → (mean, ci_low, ci_high) per x, cm; ``reference``: label → a level drawn
    as a horizontal line (a mode that does not depend on the parameter); ``notes``: a text per
    x written at the top of the axes (e.g. how many runs stopped there).
    """
    fig, ax = _subplots((7.0, 4.2))
    styles = ["o-", "s-", "^--", "v--", "D-.", "x-."]
    for (label, (mean, lo, hi)), style in zip(curves.items(), styles * 4, strict=False):
        m = np.asarray(mean, dtype=float)
        err = np.vstack([m - np.asarray(lo, dtype=float), np.asarray(hi, dtype=float) - m])
        err = np.where(np.isfinite(err), err, 0.0)
        ax.errorbar(x, m, yerr=err, fmt=style, capsize=3, lw=1.3, ms=5, label=label)
    # Reference levels in the colours of the first curves (x, then y), dotted.
    for index, (label, level) in enumerate((reference or {}).items()):
        ax.axhline(level, color=f"C{index}", lw=1.0, ls=":", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mean deviation, cm")
    ax.set_title(title)
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    for at, note in zip(x, notes or (), strict=False):
        if note:
            ax.annotate(
                note,
                (at, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, -12),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                color="0.3",
            )
    _save(fig, file)


def ablation_bars(
    file: Path,
    title: str,
    variants: Sequence[str],
    groups: Mapping[str, tuple[Sequence[float], Sequence[float]]],
) -> None:
    """Mean x and y deviation of each variant, one bar group per path.

    ``groups``: label (path and axis) → (means, 95 % half-widths) per variant, cm.
    """
    fig, ax = _subplots((max(7.0, 1.3 * len(variants) + 3.0), 4.5))
    n = len(groups)
    width = 0.8 / max(n, 1)
    positions = np.arange(len(variants), dtype=float)
    for k, (label, (mean, half)) in enumerate(groups.items()):
        err = np.where(np.isfinite(np.asarray(half, dtype=float)), half, 0.0)
        ax.bar(positions + (k - (n - 1) / 2) * width, mean, width, yerr=err, capsize=2, label=label)
    ax.set_xticks(positions)
    ax.set_xticklabels(variants, rotation=20, ha="right", fontsize=8)
    ax.set_ylabel("mean deviation, cm")
    ax.set_ylim(bottom=0.0)
    ax.set_title(title)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, file)


def ecdfs(
    file: Path,
    title: str,
    panels: Mapping[str, Mapping[str, Sequence[float]]],
    tolerance: float | None = None,
    unit: str = "cm",
) -> None:
    """Empirical distribution functions, one panel per figure, one step curve per mode.

    ``panels``: figure label → {mode: per-run values in ``unit``}; ``tolerance`` is drawn as a
    vertical line, so the height of a curve where it crosses the line is the share within it.
    """
    fig, axes = _subplots((5.0 * len(panels), 4.0), 1, len(panels), squeeze=False)
    for ax, (label, by_mode) in zip(axes[0], panels.items(), strict=True):
        for mode, values in by_mode.items():
            data, share = ecdf(values)
            if not data.size:
                continue
            ax.step(
                np.concatenate([[data[0]], data]),
                np.concatenate([[0.0], share]),
                where="post",
                color=MODE_COLOURS.get(mode, "tab:green"),
                lw=1.4,
                label=f"{mode} (n = {data.size})",
            )
        if tolerance is not None:
            ax.axvline(
                tolerance, color="k", lw=0.9, ls="--", label=f"tolerance {tolerance:g} {unit}"
            )
        if all(v > 0.0 for values in by_mode.values() for v in values if math.isfinite(v)):
            ax.set_xscale("log")  # the modes lie a decade apart
        ax.set_xlabel(f"{label}, {unit}")
        ax.set_ylabel("share of runs at or below")
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    fig.suptitle(title)
    _save(fig, file)


def per_lap(
    file: Path,
    title: str,
    systems: Mapping[str, Sequence[Mapping[str, Any]]],
    log: bool = False,
) -> None:
    """Mean x and y deviation lap by lap, each system a line with its 95 % interval as a band.

    ``systems``: label → the per-lap rows of a summary (``lap``, ``x_dev_cm``, ``y_dev_cm``,
    each a spread as a mapping).
    """
    fig, axes = _subplots((11.0, 4.0), 1, 2, sharey=True)
    for index, (label, rows) in enumerate(systems.items()):
        laps = np.asarray([row["lap"] for row in rows], dtype=float)
        for ax, key in zip(axes, ("x_dev_cm", "y_dev_cm"), strict=True):
            mean = np.asarray([row[key]["mean"] for row in rows], dtype=float)
            lo = np.asarray([row[key]["ci_low"] for row in rows], dtype=float)
            hi = np.asarray([row[key]["ci_high"] for row in rows], dtype=float)
            c = colour(label, index)
            ax.plot(laps, mean, "o-", ms=3, lw=1.3, color=c, label=label)
            ok = np.isfinite(lo) & np.isfinite(hi)
            if np.any(ok):
                ax.fill_between(laps[ok], lo[ok], hi[ok], color=c, alpha=0.15, lw=0)
    for ax, axis in zip(axes, ("x", "y"), strict=True):
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("lap")
        ax.set_title(f"mean {axis} deviation")
        ax.grid(True, alpha=0.3)
        if log:
            ax.set_yscale("log")
        else:
            ax.set_ylim(bottom=0.0)
    axes[0].set_ylabel("mean deviation, cm")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    _save(fig, file)


def histograms(
    file: Path,
    title: str,
    panels: Mapping[str, tuple[Sequence[float], Mapping[str, Sequence[int]]]],
    tolerance: float | None = None,
    unit: str = "cm",
) -> None:
    """Histograms of per-run values, one panel per figure, the modes overlaid on shared bins.

    ``panels``: figure label → (bin edges in ``unit``, {mode: counts per bin}); bins spread
    over more than a factor of 4 are drawn on a log axis (they are spaced for one).
    """
    fig, axes = _subplots((5.0 * len(panels), 4.0), 1, len(panels), squeeze=False)
    for ax, (label, (edges, by_mode)) in zip(axes[0], panels.items(), strict=True):
        bins = np.asarray(edges, dtype=float)
        for mode, counts in by_mode.items():
            ax.stairs(
                np.asarray(counts, dtype=float),
                bins,
                fill=True,
                alpha=0.35,
                color=MODE_COLOURS.get(mode, "tab:green"),
                label=mode,
            )
            ax.stairs(
                np.asarray(counts, dtype=float),
                bins,
                color=MODE_COLOURS.get(mode, "tab:green"),
                lw=1.0,
            )
        if tolerance is not None:
            ax.axvline(
                tolerance, color="k", lw=0.9, ls="--", label=f"tolerance {tolerance:g} {unit}"
            )
        if bins[0] > 0.0 and bins[-1] > 4.0 * bins[0]:
            ax.set_xscale("log")  # the bins are spaced evenly on a log scale
        ax.set_xlabel(f"{label}, {unit}")
        ax.set_ylabel("runs")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    _save(fig, file)


def share_bars(
    file: Path,
    title: str,
    sources: Sequence[str],
    groups: Mapping[str, Sequence[float]],
    xlabel: str,
) -> None:
    """Horizontal bars, one row per error source, one bar per group (e.g. removed from all,
    added alone), in cm."""
    fig, ax = _subplots((8.0, 0.2 * len(sources) * max(len(groups), 1) + 1.6))
    n = len(groups)
    height = 0.8 / max(n, 1)
    positions = np.arange(len(sources), dtype=float)
    for k, (label, values) in enumerate(groups.items()):
        ax.barh(positions + (k - (n - 1) / 2) * height, values, height, label=label)
    ax.set_yticks(positions)
    ax.set_yticklabels(sources, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_xlabel(xlabel)
    ax.set_title(title)
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, file)


def nees(
    file: Path,
    title: str,
    panels: Sequence[
        tuple[
            str,
            npt.NDArray[np.float64],
            Mapping[str, npt.NDArray[np.float64]],
            tuple[float, float],
        ]
    ],
    ylabel: str,
) -> None:
    """The average NEES over seeds against time, one panel per estimate, with its 95 % χ²
    bounds.

    ``panels``: (title, t_s, {label: average NEES per sample}, (low, high) bounds), the NEES
    and its bounds divided by the number of states, so that 1 is consistent in every panel.
    """
    fig, axes = _subplots((9.0, 3.2 * len(panels)), len(panels), 1, squeeze=False, sharex=True)
    for ax, (panel_title, t, curves, (lo, hi)) in zip(axes[:, 0], panels, strict=True):
        for index, (label, values) in enumerate(curves.items()):
            ax.plot(t, values, lw=1.0, color=colour(label, index), label=label)
        ax.axhline(lo, color="k", lw=0.8, ls="--", label="95 % bounds")
        ax.axhline(hi, color="k", lw=0.8, ls="--")
        ax.axhline(1.0, color="0.5", lw=0.6, ls=":")
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.set_title(panel_title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="upper left")
    axes[-1, 0].set_xlabel("time, s")
    height = 3.2 * len(panels)
    fig.subplots_adjust(top=1.0 - 0.85 / height, hspace=0.3)
    fig.suptitle(title, y=1.0 - 0.12 / height)
    _save(fig, file)


def switch_scatter(
    file: Path,
    title: str,
    systems: Mapping[str, Sequence[tuple[float, float, bool, float, bool]]],
    target: float,
) -> None:
    """The largest offset after switching the correction on, against the time of the switch.

    ``systems``: label → (switch time s, largest offset cm, within the bar's reach, the
    vehicle's offset at the switch cm, the line lost) per run. Left: the runs switched within
    the bar's reach, against the time; right: every run, against the offset at the switch
    (hollow: beyond the bar's reach). A cross is a run that lost its line (and stopped with
    the alarm raised): its offset is the largest until then.
    """
    fig, axes = _subplots((11.0, 4.4), 1, 2, sharey=True)
    count = max(len(systems), 1)
    for index, (label, runs) in enumerate(systems.items()):
        c = colour(label, index)
        shift = 0.25 * (index - (count - 1) / 2)
        drawn = [r for r in runs if math.isfinite(r[1])]
        for lost in (False, True):
            kind = [r for r in drawn if r[4] == lost]
            marker = "x" if lost else "o"
            suffix = ", line lost" if lost else ", line kept"
            inside = [r for r in kind if r[2]]
            if inside:
                axes[0].plot(
                    [r[0] + shift for r in inside],
                    [r[1] for r in inside],
                    marker,
                    ms=4,
                    ls="none",
                    color=c,
                    alpha=0.7,
                    label=label + suffix,
                )
            for within in (True, False):
                part = [r for r in kind if r[2] == within]
                if not part:
                    continue
                axes[1].plot(
                    [r[3] for r in part],
                    [r[1] for r in part],
                    marker,
                    ms=4,
                    ls="none",
                    color=c,
                    mfc=c if within or lost else "none",
                    alpha=0.7 if within else 0.45,
                    label=label + suffix + ("" if within else ", beyond the bar's reach"),
                )
    for ax in axes:
        ax.axhline(target, color="k", lw=0.9, ls="--", label=f"target {target:g} cm")
        ax.set_yscale("log")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    axes[0].set_xlabel("switched on at, s")
    axes[0].set_ylabel("largest offset from the plan, lap from the first fix, cm")
    axes[0].set_title("switched within the bar's reach", fontsize=10)
    axes[1].set_xlabel("the vehicle's offset from the plan at the switch, cm")
    axes[1].set_title("every switch, against the offset at it", fontsize=10)
    fig.suptitle(title, fontsize=10, y=1.03)
    _save(fig, file)


def step_outcomes(
    file: Path,
    title: str,
    systems: Mapping[str, Sequence[tuple[int, float, bool, bool]]],
    reach: Mapping[str, float],
) -> None:
    """Per seed, the largest offset after a disturbance; seeds that lost the line marked.

    ``systems``: label → (seed, largest offset cm, line lost after the disturbance, line lost
    before it) per run; ``reach``: label → the bar's reach, cm, drawn as a line.
    """
    fig, ax = _subplots((9.0, 4.6))
    count = max(len(systems), 1)
    width = 0.8 / count
    for index, (label, runs) in enumerate(systems.items()):
        c = colour(label, index)
        x = np.asarray([r[0] for r in runs], dtype=float) + (index - (count - 1) / 2) * width
        values = np.asarray([r[1] for r in runs], dtype=float)
        lost = np.asarray([r[2] for r in runs], dtype=bool)
        before = np.asarray([r[3] for r in runs], dtype=bool)
        groups = (
            (~lost & ~before, {"color": c}, "line kept"),
            (lost & ~before, {"color": "none", "edgecolor": c, "hatch": "//"}, "line lost"),
            (before, {"color": "0.85", "edgecolor": c}, "line lost before the step"),
        )
        for mask, style, text in groups:
            if np.any(mask):
                ax.bar(x[mask], values[mask], width, label=f"{label}: {text}", **style)
        if label in reach:
            ax.axhline(reach[label], color=c, lw=0.8, ls=":", label=f"the bar's reach ({label})")
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("seed")
    ax.set_ylabel("largest offset from the plan, cm")
    ax.set_title(title, fontsize=10)
    ax.grid(True, axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2)
    _save(fig, file)


def per_lap_max_offset(
    file: Path,
    title: str,
    paths: Mapping[str, Mapping[str, Sequence[Mapping[str, Any]]]],
    limits: Mapping[str, float],
) -> None:
    """The largest offset from the plan in each lap, the worst seed's, one panel per path and a
    line per system, with each system's limit dashed.

    ``paths``: path → system → the per-lap rows of a summary (``lap``, ``max_cross_track_cm``
    as a spread); ``limits``: system → its limit, cm.
    """
    fig, axes = _subplots((5.0 * len(paths), 4.0), 1, len(paths), squeeze=False, sharey=True)
    for ax, (path, systems) in zip(axes[0], paths.items(), strict=True):
        for index, (label, rows) in enumerate(systems.items()):
            laps = np.asarray([row["lap"] for row in rows], dtype=float)
            worst = np.asarray([row["max_cross_track_cm"]["max"] for row in rows], dtype=float)
            c = colour(label, index)
            ax.plot(laps, worst, "o-", ms=2.5, lw=1.1, color=c, label=label)
            system = _system(label)
            if system in limits:
                ax.axhline(limits[system], color=c, lw=0.9, ls="--", label=f"limit, {system}")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_yscale("log")
        ax.set_xlabel("lap")
        ax.set_title(path)
        ax.grid(True, alpha=0.3)
    axes[0, 0].set_ylabel("largest offset from the plan in the lap, worst seed, cm")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title)
    _save(fig, file)
