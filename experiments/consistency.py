"""Filter consistency: the normalised estimation error squared (NEES) of the navigation's
estimates against their own covariances, over seeds, with the 95 % χ² bounds.

At each guidance sample of a run (the improved mode of each profile, on each path) an error e
of n states and the covariance P the navigation holds for it give ε = eᵀ·P⁻¹·e; a filter whose
covariance is honest has E[ε] = n. Over M seeds the average ε̄ = (1/M)·Σ ε_i of a consistent
filter lies, at each instant, within the two-sided 95 % interval of χ²(n·M)/M (Bar-Shalom, Li
and Kirubarajan, *Estimation with Applications to Tracking and Navigation*, §5.4). Above it the
filter is over-confident (its covariance is too small for the errors it makes), below it
under-confident. Three estimates are tested:

- ``heading``: the heading filter of eqs. 2–9, e = ψ̂_f − ψ (wrapped) against its P[0, 0]
  (n = 1);
- ``cross_path``: the sensor bar's position across the heading in use, the quantity the line
  state is judged on: e = n̂·(p − p̂) + a·(ψ − ψ̂), with n̂ = (−sin ψ̂, cos ψ̂) and a the bar's
  distance ahead of the axle, against the line state's σ across the path at the bar
  (``snapshot.line.cross_sigma_m``; n = 1);
- ``pose``: the nail navigation's error state, the truth's position and heading beyond the
  estimate in use, e = (x − x̂, y − ŷ, ψ − ψ̂), against the 3 × 3 block of the covariance the
  nail navigation keeps (:class:`twin.fix_filter.FixFilter`; n = 3). The twin keeps that
  covariance with its nail navigation only, and it is read from there; a twin without it
  reports the test as not done.

**The readings against their own σ.** Each nail reading the navigation weighs carries its σ,
√R (``reading_sigma_m`` of the nail event: the bar, its calibration, the floor and the nail's
placement). Against the truth the reading's error is e_r = Δd − d, d the nail's true offset in
the bar frame; the placement is no part of that error, so e_r is set against
σ_r² = R − σ_p² (σ_p the map's placement σ). By |Δd| read, the readings' mean z² = e_r²/σ_r²
(1 when R is honest), and the share beyond 3σ_r (0.27 % of a Gaussian). The innovations too: the
normalised innovation squared (NIS) y²/S, S = H·P·Hᵀ + R, of every reading weighed, is what the
vehicle itself could check on line (1 on average when P and R are honest together).
"""

import itertools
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


#: Bins of |Δd| read for the readings' table, m (the last open); clipped readings apart.
READING_BINS_M = (0.0, 0.005, 0.010, 0.015, 0.020)
#: The states of each test, n of the χ²(n·M) bounds.
DOF = {"heading": 1, "cross_path": 1, "pose": 3}
#: The NeesRun series of each test.
SERIES = {"heading": "heading", "cross_path": "cross", "pose": "pose"}
LABELS = {
    "heading": "heading filter (eqs. 2–9)",
    "cross_path": "the bar across the path",
    "pose": "position and heading (nail navigation)",
}


@dataclass(frozen=True, slots=True)
class NeesRun:
    """One run's NEES series at the guidance rate (NaN where a covariance is not reported)."""

    seed: int
    t_s: FloatArray
    heading: FloatArray
    heading_error_rad: FloatArray
    heading_sigma_rad: FloatArray
    cross: FloatArray
    pose: FloatArray
    cross_error_m: FloatArray
    cross_sigma_m: FloatArray
    #: One row per reading weighed: Δd read, the true offset, √R, the innovation, its σ and
    #: whether it was clipped (1) or not (0).
    readings: FloatArray


#: The columns of :attr:`NeesRun.readings`.
READ_DELTA_D, READ_TRUE, READ_SIGMA, READ_INNOVATION, READ_INNOVATION_SIGMA, READ_CLIPPED = range(6)


def _pose_covariance(twin: Twin) -> FloatArray | None:
    """The nail navigation's covariance of (e_x, e_y, φ), where the twin keeps one."""
    fixes = getattr(getattr(twin, "_nails", None), "fixes", None)
    covariance = getattr(fixes, "P", None)
    if covariance is None:
        return None
    return np.asarray(covariance, dtype=float)[:3, :3]


def nees_run(config: TwinConfig, seed: int, duration_s: float = DURATION_S) -> NeesRun:
    """Drive ``duration_s`` and take the NEES at every guidance sample."""
    twin = Twin(config, seed)
    chunk = config.rates.guidance_every
    steps = round(duration_s / config.rates.base_dt_s / chunk)
    ahead = config.magnets.bar_forward_offset_m
    columns: dict[str, list[float]] = {
        name: [] for name in ("t", "heading", "error", "sigma", "cross", "pose", "ce", "cs")
    }
    readings: list[tuple[float, float, float, float, float, float]] = []
    for _ in range(steps):
        snap = twin.advance(chunk)
        readings.extend(
            (
                event.delta_d_m,
                event.true_bar_offset_m,
                event.reading_sigma_m,
                event.innovation_m,
                event.innovation_sigma_m,
                1.0 if event.kind == "clipped" else 0.0,
            )
            for event in snap.nail_events
            if event.decision != "unused"
        )
        e = math.remainder(snap.filtered_yaw_rad - snap.true_yaw_rad, math.tau)
        p = snap.filter.p_heading_rad2
        columns["t"].append(snap.t_s)
        columns["heading"].append(e * e / p)
        columns["error"].append(e)
        columns["sigma"].append(math.sqrt(p))
        est = snap.estimate
        true = snap.true_pose
        error = np.array(
            [
                true.x_m - est.x_m,
                true.y_m - est.y_m,
                math.remainder(true.yaw_rad - est.yaw_rad, math.tau),
            ]
        )
        normal = np.array([-math.sin(est.yaw_rad), math.cos(est.yaw_rad)])
        across = float(normal @ error[:2]) + ahead * float(error[2])
        line = getattr(snap, "line", None)
        cross_sigma = getattr(line, "cross_sigma_m", None) if line is not None else None
        columns["ce"].append(across)
        if cross_sigma is not None and cross_sigma > 0.0:
            columns["cross"].append(across * across / (cross_sigma * cross_sigma))
            columns["cs"].append(float(cross_sigma))
        else:
            columns["cross"].append(math.nan)
            columns["cs"].append(math.nan)
        covariance = _pose_covariance(twin)
        nees = math.nan
        if covariance is not None:
            try:
                nees = float(error @ np.linalg.solve(covariance, error))
            except np.linalg.LinAlgError:
                nees = math.nan
        columns["pose"].append(nees)
        if snap.finished:
            break
    arrays = {name: np.asarray(values, dtype=float) for name, values in columns.items()}
    return NeesRun(
        seed=seed,
        t_s=arrays["t"],
        heading=arrays["heading"],
        heading_error_rad=arrays["error"],
        heading_sigma_rad=arrays["sigma"],
        cross=arrays["cross"],
        pose=arrays["pose"],
        cross_error_m=arrays["ce"],
        cross_sigma_m=arrays["cs"],
        readings=np.asarray(readings, dtype=float).reshape(-1, 6),
    )


def reading_consistency(runs: list[NeesRun], placement_sigma_m: float) -> dict[str, Any]:
    """The readings of ``runs`` against their own σ (see the module's docstring), by |Δd|
    read (clipped readings apart), and the NIS of all of them."""
    rows = np.vstack([r.readings for r in runs])
    clipped = rows[:, READ_CLIPPED] > 0.5
    error = rows[:, READ_DELTA_D] - rows[:, READ_TRUE]
    sigma2 = rows[:, READ_SIGMA] ** 2 - placement_sigma_m**2
    usable = np.isfinite(error) & (sigma2 > 0.0)
    magnitude = np.abs(rows[:, READ_DELTA_D])
    edges = [*READING_BINS_M, math.inf]
    bins: list[dict[str, Any]] = []
    groups = [
        (f"{1000 * lo:g}–{1000 * hi:g} mm" if math.isfinite(hi) else f"≥ {1000 * lo:g} mm", m)
        for lo, hi in itertools.pairwise(edges)
        for m in [usable & ~clipped & (magnitude >= lo) & (magnitude < hi)]
    ]
    groups.append(("clipped", usable & clipped))
    for label, mask in groups:
        count = int(np.count_nonzero(mask))
        entry: dict[str, Any] = {"bin": label, "readings": count}
        if count:
            z2 = error[mask] ** 2 / sigma2[mask]
            entry.update(
                rms_error_mm=1000.0 * float(np.sqrt(np.mean(error[mask] ** 2))),
                rms_sigma_mm=1000.0 * float(np.sqrt(np.mean(sigma2[mask]))),
                mean_z2=float(np.mean(z2)),
                share_beyond_3_sigma=float(np.mean(z2 > 9.0)),
            )
        bins.append(entry)
    innovation_sigma = rows[:, READ_INNOVATION_SIGMA]
    weighed = innovation_sigma > 0.0
    nis = (rows[weighed, READ_INNOVATION] / innovation_sigma[weighed]) ** 2
    return {
        "bins": bins,
        "readings": int(rows.shape[0]),
        "nis_mean": float(np.mean(nis)) if nis.size else math.nan,
        "nis_share_beyond_3_sigma": float(np.mean(nis > 9.0)) if nis.size else math.nan,
    }


def bounds(seeds: int, states: int = 1) -> tuple[float, float]:
    """The two-sided 95 % interval of the average of ``seeds`` χ²(``states``) variables."""
    alpha = 1.0 - CONFIDENCE
    dof = seeds * states
    low = float(scipy.stats.chi2.ppf(alpha / 2.0, dof)) / seeds
    high = float(scipy.stats.chi2.ppf(1.0 - alpha / 2.0, dof)) / seeds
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
    m = len(ctx.seeds)
    limits = {state: bounds(m, dof) for state, dof in DOF.items()}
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
        curves: dict[str, dict[str, FloatArray]] = {state: {} for state in DOF}
        # The samples every run has (an open path ends when its vehicle arrives).
        common = min(len(r.t_s) for r in results)
        t = results[0].t_s[:common]
        for profile, runs in by_profile.items():
            label = improved_label(profile)
            errors = np.concatenate([r.heading_error_rad for r in runs])
            sigmas = np.concatenate([r.heading_sigma_rad for r in runs])
            cross_errors = np.concatenate([r.cross_error_m for r in runs])
            cross_sigmas = np.concatenate([r.cross_sigma_m for r in runs])
            entry: dict[str, Any] = {
                "heading_rms_error_deg": math.degrees(float(np.sqrt(np.mean(errors**2)))),
                "heading_median_sigma_deg": math.degrees(float(np.median(sigmas))),
                "cross_rms_error_mm": 1000.0 * float(np.sqrt(np.mean(cross_errors**2))),
                "cross_median_sigma_mm": 1000.0 * float(np.nanmedian(cross_sigmas))
                if np.any(np.isfinite(cross_sigmas))
                else math.nan,
            }
            for state, dof in DOF.items():
                _, average_nees = average(runs, SERIES[state], common)
                low, high = limits[state]
                entry[state] = {**verdict_of(average_nees, low, high), "states": dof}
                if entry[state]["reported"]:
                    curves[state][label] = average_nees / dof
            entry["readings"] = reading_consistency(runs, configs[profile].nails.placement_sigma_m)
            summary[path][profile] = entry
            for state in DOF:
                v = entry[state]
                if not v["reported"]:
                    rows.append([path, label, LABELS[state], "not reported", "–", "–", "–"])
                    continue
                rows.append(
                    [
                        path,
                        label,
                        f"{LABELS[state]} (n = {DOF[state]})",
                        f"{v['time_average']:.3g} (median {v['median']:.3g})",
                        f"{100 * v['share_above_upper']:.0f} %",
                        f"{100 * v['share_below_lower']:.0f} %",
                        v["reading"],
                    ]
                )
        panels = [
            (
                f"{path}: {LABELS[state]}",
                t,
                curves[state],
                (limits[state][0] / DOF[state], limits[state][1] / DOF[state]),
            )
            for state in DOF
            if curves[state]
        ]
        name = f"nees_{path}.png"
        figures.nees(
            ctx.out / name,
            f"{path}: average NEES over {m} seeds, per state (1 = consistent)",
            panels,
            "average NEES / states",
        )
        figure_files.append(name)
    data = ctx.meta("consistency")
    low, high = limits["heading"]
    data["bounds"] = {
        "confidence": CONFIDENCE,
        "low": low,
        "high": high,
        "seeds": m,
        "by_state": {
            state: {"states": DOF[state], "low": lo, "high": hi}
            for state, (lo, hi) in limits.items()
        },
    }
    data["duration_s"] = DURATION_S
    data["summary"] = summary
    write_json(ctx.out / "consistency.json", data)
    header = [
        "path",
        "system",
        "estimate",
        "average NEES over time",
        "time above the bound",
        "time below",
        "reading",
    ]
    bounds_text = "; ".join(
        f"n = {DOF[state]}: [{lo:.3f}, {hi:.3f}]"
        for state, (lo, hi) in limits.items()
        if state != "cross_path"
    )
    caption = (
        f"the average NEES of {m} seeds over {DURATION_S:g} s (a consistent filter averages n, "
        f"the number of states), against its 95 % bounds χ²(n·{m})/{m} ({bounds_text}); "
        "above: over-confident, below: under-confident"
    )
    size_header = [
        "path",
        "system",
        "heading filter: RMS error / median σ, °",
        "the bar across the path: RMS error / median σ, mm",
    ]
    size_rows = [
        [
            path,
            improved_label(profile),
            f"{e['heading_rms_error_deg']:.2f} / {e['heading_median_sigma_deg']:.2f}",
            f"{e['cross_rms_error_mm']:.1f} / {e['cross_median_sigma_mm']:.1f}",
        ]
        for path, by_profile_entry in summary.items()
        for profile, e in by_profile_entry.items()
    ]
    reading_header = [
        "path",
        "system",
        "|Δd| read",
        "readings",
        "RMS error / RMS σ, mm",
        "mean z²",
        "beyond 3σ",
    ]
    reading_rows = [
        [
            path,
            improved_label(profile),
            b["bin"],
            str(b["readings"]),
            f"{b['rms_error_mm']:.2f} / {b['rms_sigma_mm']:.2f}" if b["readings"] else "–",
            f"{b['mean_z2']:.2f}" if b["readings"] else "–",
            f"{100 * b['share_beyond_3_sigma']:.1f} %" if b["readings"] else "–",
        ]
        for path, by_profile_entry in summary.items()
        for profile, e in by_profile_entry.items()
        for b in e["readings"]["bins"]
    ]
    nis_rows = [
        [
            path,
            improved_label(profile),
            str(e["readings"]["readings"]),
            f"{e['readings']['nis_mean']:.2f}",
            f"{100 * e['readings']['nis_share_beyond_3_sigma']:.1f} %",
        ]
        for path, by_profile_entry in summary.items()
        for profile, e in by_profile_entry.items()
    ]
    nis_header = ["path", "system", "readings weighed", "mean NIS", "beyond 3σ (gated)"]
    reading_caption = (
        "each reading's error against the truth over its own σ without the placement "
        "(z² = e²/(R − σ_p²), 1 when honest), by |Δd| read; and the innovations' NIS y²/S"
    )
    console = "\n".join(
        [
            f"Consistency: {caption}",
            text_table(header, rows),
            "",
            text_table(size_header, size_rows),
            "",
            f"The readings: {reading_caption}",
            text_table(reading_header, reading_rows),
            "",
            text_table(nis_header, nis_rows),
        ]
    )
    md = "\n".join(
        [
            "## Filter consistency: NEES against the filter's own covariance",
            "",
            f"Consistency, {caption}.",
            "",
            markdown_table(header, rows),
            "",
            "The sizes behind it, over all samples of all seeds:",
            "",
            markdown_table(size_header, size_rows),
            "",
            f"The readings, {reading_caption}:",
            "",
            markdown_table(reading_header, reading_rows),
            "",
            markdown_table(nis_header, nis_rows),
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "consistency.md", md)
    return Section("consistency", "Filter consistency", console, md, figure_files, [])
