"""Filter consistency: the normalised estimation error squared (NEES) of the heading, and of
the position across the path where the navigation keeps a covariance of it, against the
filter's own covariance, over seeds, with the 95 % χ² bounds.

At each guidance sample of a run (the improved mode of each profile, on each path) the heading
filter's error e = ψ̂ − ψ (wrapped) and its variance P[0, 0] give ε = e²/P[0, 0]; a filter whose
covariance is honest has E[ε] = 1 (one state). Over M seeds the average ε̄ = (1/M)·Σ ε_i of a
consistent filter lies, at each instant, within the two-sided 95 % interval of χ²(M)/M (Bar-
Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, §5.4).
Above it the filter is over-confident (its covariance is too small for the errors it makes),
below it under-confident. Where the snapshot has the nail navigation's cross-path σ
(``snapshot.line.cross_sigma_m``) the estimate's cross-path error gets the same test; this
twin's position estimate otherwise carries no covariance to test.
"""

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.stats

from experiments import figures
from experiments.output import Context, Section, markdown_table, text_table, write_json, write_text
from experiments.profiles import improved_label, with_profile
from experiments.table3 import on_path
from twin import ModeConfig, Twin, TwinConfig

FloatArray = npt.NDArray[np.float64]

#: How long each run lasts, s: about one lap of either path.
DURATION_S = 28.0
CONFIDENCE = 0.95


@dataclass(frozen=True, slots=True)
class NeesRun:
    """One run's NEES series at the guidance rate (cross-path NaN where not reported)."""

    seed: int
    t_s: FloatArray
    heading: FloatArray
    heading_error_rad: FloatArray
    heading_sigma_rad: FloatArray
    cross: FloatArray


def nees_run(config: TwinConfig, seed: int, duration_s: float = DURATION_S) -> NeesRun:
    """Drive ``duration_s`` and take the NEES at every guidance sample."""
    twin = Twin(config, seed)
    chunk = config.rates.guidance_every
    steps = round(duration_s / config.rates.base_dt_s / chunk)
    path = twin.path
    t, heading, error, sigma, cross = [], [], [], [], []
    hint_true = hint_est = 0.0
    for _ in range(steps):
        snap = twin.advance(chunk)
        e = math.remainder(snap.filtered_yaw_rad - snap.true_yaw_rad, math.tau)
        p = snap.filter.p_heading_rad2
        t.append(snap.t_s)
        heading.append(e * e / p)
        error.append(e)
        sigma.append(math.sqrt(p))
        line = getattr(snap, "line", None)
        cross_sigma = getattr(line, "cross_sigma_m", None) if line is not None else None
        if cross_sigma is not None and cross_sigma > 0.0:
            true = path.nearest(snap.true_pose.x_m, snap.true_pose.y_m, hint_true, 0.5)
            est = path.nearest(snap.estimate.x_m, snap.estimate.y_m, hint_est, 0.5)
            hint_true, hint_est = true.s, est.s
            offset = est.cross_track_m - true.cross_track_m
            cross.append(offset * offset / (cross_sigma * cross_sigma))
        else:
            cross.append(math.nan)
        if snap.finished:
            break
    return NeesRun(
        seed=seed,
        t_s=np.asarray(t, dtype=float),
        heading=np.asarray(heading, dtype=float),
        heading_error_rad=np.asarray(error, dtype=float),
        heading_sigma_rad=np.asarray(sigma, dtype=float),
        cross=np.asarray(cross, dtype=float),
    )


def bounds(seeds: int) -> tuple[float, float]:
    """The two-sided 95 % interval of the average of ``seeds`` χ²(1) variables."""
    alpha = 1.0 - CONFIDENCE
    low = float(scipy.stats.chi2.ppf(alpha / 2.0, seeds)) / seeds
    high = float(scipy.stats.chi2.ppf(1.0 - alpha / 2.0, seeds)) / seeds
    return low, high


def average(runs: list[NeesRun], field: str, n: int) -> tuple[FloatArray, FloatArray]:
    """Time and the average over seeds of the first ``n`` samples."""
    values = np.vstack([getattr(r, field)[:n] for r in runs])
    return runs[0].t_s[:n], np.asarray(np.mean(values, axis=0), dtype=float)


def verdict_of(average_nees: FloatArray, low: float, high: float) -> dict[str, Any]:
    """Where the average lies against the bounds: shares of the time above and below."""
    finite = average_nees[np.isfinite(average_nees)]
    if finite.size == 0:
        return {"reported": False}
    above = float(np.mean(finite > high))
    below = float(np.mean(finite < low))
    return {
        "reported": True,
        "time_average": float(np.mean(finite)),
        "median": float(np.median(finite)),
        "share_above_upper": above,
        "share_below_lower": below,
        "share_within": 1.0 - above - below,
        "reading": "over-confident"
        if above > 0.5
        else "under-confident"
        if below > 0.5
        else "consistent most of the time"
        if above + below < 0.5
        else "inconsistent both ways",
    }


def run(ctx: Context) -> Section:
    """Run the consistency test, write consistency.json, consistency.md and its figures."""
    low, high = bounds(len(ctx.seeds))
    summary: dict[str, Any] = {}
    figure_files = []
    rows = []
    for path in ctx.paths:
        configs = {
            profile: on_path(with_profile(ctx, profile), path).model_copy(
                update={"mode": ModeConfig.improved()}
            )
            for profile in ctx.profiles
        }
        calls = [(configs[p], seed) for p in ctx.profiles for seed in ctx.seeds]
        results = ctx.runner.map(nees_run, calls, f"consistency {path}")
        n = len(ctx.seeds)
        by_profile = {p: results[i * n : (i + 1) * n] for i, p in enumerate(ctx.profiles)}
        summary[path] = {}
        heading_curves: dict[str, FloatArray] = {}
        cross_curves: dict[str, FloatArray] = {}
        # The samples every run has (an open path ends when its vehicle arrives).
        common = min(len(r.t_s) for r in results)
        t = results[0].t_s[:common]
        for profile, runs in by_profile.items():
            _, heading = average(runs, "heading", common)
            _, cross = average(runs, "cross", common)
            label = improved_label(profile)
            heading_curves[label] = heading
            errors = np.concatenate([r.heading_error_rad for r in runs])
            sigmas = np.concatenate([r.heading_sigma_rad for r in runs])
            entry: dict[str, Any] = {
                "heading": verdict_of(heading, low, high),
                "cross_path": verdict_of(cross, low, high),
                "heading_rms_error_deg": math.degrees(float(np.sqrt(np.mean(errors**2)))),
                "heading_median_sigma_deg": math.degrees(float(np.median(sigmas))),
            }
            if entry["cross_path"]["reported"]:
                cross_curves[label] = cross
            summary[path][profile] = entry
            for state in ("heading", "cross_path"):
                v = entry[state]
                if not v["reported"]:
                    rows.append([path, label, state, "not reported", "–", "–", "–"])
                    continue
                rows.append(
                    [
                        path,
                        label,
                        state,
                        f"{v['time_average']:.3g} (median {v['median']:.3g})",
                        f"{100 * v['share_above_upper']:.0f} %",
                        f"{100 * v['share_below_lower']:.0f} %",
                        v["reading"],
                    ]
                )
        panels = [(f"{path}: heading", t, heading_curves)]
        if cross_curves:
            panels.append((f"{path}: position across the path", t, cross_curves))
        name = f"nees_{path}.png"
        figures.nees(
            ctx.out / name,
            f"{path}: average NEES over {len(ctx.seeds)} seeds (1 = consistent)",
            panels,
            (low, high),
            "average NEES",
        )
        figure_files.append(name)
    data = ctx.meta("consistency")
    data["bounds"] = {"confidence": CONFIDENCE, "low": low, "high": high, "seeds": len(ctx.seeds)}
    data["duration_s"] = DURATION_S
    data["summary"] = summary
    write_json(ctx.out / "consistency.json", data)
    header = [
        "path",
        "system",
        "state",
        "average NEES over time",
        "time above the bound",
        "time below",
        "reading",
    ]
    caption = (
        f"the average NEES of {len(ctx.seeds)} seeds over {DURATION_S:g} s, against its 95 % "
        f"bounds [{low:.3f}, {high:.3f}] (χ²({len(ctx.seeds)})/{len(ctx.seeds)}); above: "
        "over-confident, below: under-confident"
    )
    console = "\n".join([f"Consistency: {caption}", text_table(header, rows)])
    md = "\n".join(
        [
            "## Filter consistency: NEES against the filter's own covariance",
            "",
            f"Consistency, {caption}.",
            "",
            markdown_table(header, rows),
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "consistency.md", md)
    return Section("consistency", "Filter consistency", console, md, figure_files, [])
