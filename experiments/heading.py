"""The paper's Fig. 2 experiment: heading error of the inertial unit alone and of the filter.

The paper drives its AGV through slow turns, sharp turns and straight runs under an
electromagnetic tracker and reports a heading error of up to 5° for the inertial unit alone and
within 1° with the Kalman filter. The twin's truth is the tracker. The course is a sequence of
commands, turned into a waypoint path (see :data:`COURSE`):

- straight runs;
- slow turns: arcs of 1–1.5 m radius sampled every 2 cm of arc like the curve preset (each
  vertex far below the follower's corner threshold, and the rounding of neighbouring vertices
  overlapping into a constant curvature), driven through at cruise speed (≈ 0.3–0.5 rad/s);
- sharp turns: single vertices of 90° and 120°, where the vehicle stops and turns on the spot
  at up to 2 rad/s.

Two runs per seed, the same seed:

- the improved mode with the nail correction off: the Kalman filter alone (eqs. 2–9) fusing the
  odometry with the inertial unit's angle; its run also gives the inertial unit's angle alone
  and the encoders' dead reckoning alone;
- the improved mode: the filter with the nails (in the twin the nails also fix the heading, from
  the chord between two consecutive readings, and remove the learnt drift: more than the
  paper's filter does by itself).

The figures are the max and RMS of |heading − true heading| over the run, per seed.
"""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from experiments import figures
from experiments.output import (
    Context,
    Section,
    markdown_table,
    run_variants,
    seeds_note,
    stopped_seeds,
    text_table,
    verdict,
    write_json,
    write_text,
)
from experiments.stats import Spread, format_spread, spread
from twin import ModeConfig, PathConfig, TwinConfig

DEG = 180.0 / math.pi

#: The course: ("straight", length m), ("arc", turn °, radius m), ("corner", turn °).
#: Positive turns are to the left. It runs roughly along +x and never crosses itself.
COURSE: tuple[tuple[Any, ...], ...] = (
    ("straight", 2.0),
    ("arc", 90.0, 1.0),
    ("straight", 1.0),
    ("arc", -90.0, 1.5),
    ("straight", 1.5),
    ("corner", -90.0),
    ("straight", 1.5),
    ("corner", 90.0),
    ("straight", 1.5),
    ("corner", -120.0),
    ("straight", 1.5),
    ("arc", 120.0, 1.0),
    ("straight", 2.4),
)
#: Arc length between two waypoints of an arc, m: as the curve preset, so that the follower's
#: rounding of each vertex (±5 cm) overlaps its neighbours' and the curvature is the arc's.
ARC_CHORD_M = 0.02
#: True yaw rates that mark a slow and a sharp turn in the figure, rad/s.
TURN_RATE_LIMITS = (0.15, 1.0)

#: The paper's Fig. 2: the inertial unit alone up to 5°, the filter within 1°.
PAPER_INERTIAL_MAX_DEG = 5.0
PAPER_FILTER_MAX_DEG = 1.0
#: A run that misses this many nails has lost the nail line: its vehicle is more than the sensor
#: bar's capture width off the path, and nothing pulls it back.
LOST_AFTER_MISSES = 3
#: "Within about 1°" and "several degrees", as the verdicts read them (mean per-seed max).
ABOUT_ONE_DEG = 1.25
SEVERAL_DEG = 2.0

SOURCES = (
    ("inertial", "inertial unit alone", "alone", "inertial"),
    ("odometry", "encoder odometry alone", "alone", "odometry"),
    ("filter", "Kalman filter, nail correction off", "alone", "filter"),
    ("filter_nails", "Kalman filter + nails (improved mode)", "nails", "filter"),
)


def course_waypoints(
    commands: Sequence[tuple[Any, ...]] = COURSE, arc_chord_m: float = ARC_CHORD_M
) -> tuple[tuple[float, float], ...]:
    """The waypoints of a command sequence, from the origin heading +x."""
    x, y, heading = 0.0, 0.0, 0.0
    points = [(x, y)]
    for command in commands:
        kind = command[0]
        if kind == "straight":
            length = float(command[1])
            x += length * math.cos(heading)
            y += length * math.sin(heading)
            points.append((x, y))
        elif kind == "corner":
            heading += math.radians(float(command[1]))
        elif kind == "arc":
            turn = math.radians(float(command[1]))
            radius = float(command[2])
            steps = max(1, math.ceil(abs(turn) * radius / arc_chord_m))
            side = 1.0 if turn > 0 else -1.0
            cx = x - side * radius * math.sin(heading)
            cy = y + side * radius * math.cos(heading)
            for k in range(1, steps + 1):
                h = heading + turn * k / steps
                points.append((cx + side * radius * math.sin(h), cy - side * radius * math.cos(h)))
            heading += turn
            x, y = points[-1]
        else:
            raise ValueError(f"unknown course command {kind!r}")
    return tuple((round(px, 9), round(py, 9)) for px, py in points)


def course_config(base: TwinConfig) -> TwinConfig:
    return base.model_copy(update={"path": PathConfig(waypoints=course_waypoints())})


def variants(base: TwinConfig) -> dict[str, TwinConfig]:
    on_course = course_config(base)
    alone = ModeConfig(heading_filter=True, fuzzy_pid=True, nail_correction=False)
    return {
        "alone": on_course.model_copy(update={"mode": alone}),
        "nails": on_course.model_copy(update={"mode": ModeConfig.improved()}),
    }


def lost_the_line(figures: dict[str, Any]) -> bool:
    """The run missed enough nails in a row to lose the line (no fix for ≥ 3 nail spacings)."""
    return int(figures["nails_missed"]) >= LOST_AFTER_MISSES


def summarise(grouped: dict[str, list[Any]]) -> dict[str, Any]:
    summary: dict[str, Any] = {}
    for key, label, run, field in SOURCES:
        runs = grouped[run]
        summary[key] = {
            "label": label,
            "max_deg": spread([r.figures[f"{field}_max_error_rad"] * DEG for r in runs]).as_dict(),
            "rms_deg": spread([r.figures[f"{field}_rms_error_rad"] * DEG for r in runs]).as_dict(),
        }
    for key, _label, run, _field in SOURCES:
        summary[key]["stopped_by_alarm_seeds"] = stopped_seeds(grouped[run])
    nails = grouped["nails"]
    summary["filter_nails"]["nails_missed"] = spread(
        [r.figures["nails_missed"] for r in nails]
    ).as_dict()
    summary["filter_nails"]["seeds_that_lost_the_line"] = [
        r.seed for r in nails if lost_the_line(r.figures)
    ]
    return summary


HEADER = [
    "heading source",
    "max error, °",
    "median max, °",
    "RMS error, °",
    "median RMS, °",
    "paper",
]


def _rows(summary: dict[str, Any]) -> list[list[str]]:
    paper = {
        "inertial": f"up to {PAPER_INERTIAL_MAX_DEG:g}°",
        "filter": f"within {PAPER_FILTER_MAX_DEG:g}° (the filter)",
        "filter_nails": "–",
        "odometry": "–",
    }
    return [
        [
            entry["label"],
            format_spread(Spread(**entry["max_deg"])),
            f"{entry['max_deg']['median']:.2f}",
            format_spread(Spread(**entry["rms_deg"])),
            f"{entry['rms_deg']['median']:.2f}",
            paper[key],
        ]
        for key, entry in summary.items()
    ]


def verdicts(summary: dict[str, Any]) -> list[str]:
    inertial = summary["inertial"]["max_deg"]["mean"]
    lines = []
    for key in ("filter_nails", "filter"):
        entry = summary[key]
        worst = entry["max_deg"]["mean"]
        ok = worst <= ABOUT_ONE_DEG and inertial >= SEVERAL_DEG
        lines.append(
            verdict(
                ok,
                f"{entry['label']}: max heading error {worst:.2f}° (mean over seeds; median "
                f"{entry['max_deg']['median']:.2f}°; RMS {entry['rms_deg']['mean']:.2f}°) where "
                f"the inertial unit alone reaches {inertial:.2f}° (target: within about 1° where "
                "the inertial unit reaches several degrees)",
            )
        )
    for key in ("filter_nails", "filter"):
        stopped = summary[key].get("stopped_by_alarm_seeds", [])
        if stopped:
            lines.append(
                f"NOTE: {summary[key]['label']}: {len(stopped)} of "
                f"{summary[key]['max_deg']['n']} runs lost the line and stopped with the alarm "
                "raised; their figures are of the run up to the stop"
            )
    lost = summary["filter_nails"]["seeds_that_lost_the_line"]
    if lost:
        lines.append(
            f"NOTE: the improved mode lost the nail line (missed ≥ {LOST_AFTER_MISSES} nails) on "
            f"{len(lost)} of {summary['filter_nails']['max_deg']['n']} seeds: "
            f"{', '.join(str(s) for s in lost)}"
        )
    return lines


def run(ctx: Context) -> Section:
    """Run the Fig. 2 experiment, write heading.json, heading.md and its figures."""
    grouped = run_variants(ctx, variants(ctx.config), "heading")
    summary = summarise(grouped)
    data = ctx.meta("heading")
    data["course"] = {
        "commands": [list(c) for c in COURSE],
        "waypoints": [list(p) for p in course_waypoints()],
    }
    data["paper"] = {
        "inertial_max_deg": PAPER_INERTIAL_MAX_DEG,
        "filter_max_deg": PAPER_FILTER_MAX_DEG,
    }
    data["summary"] = summary
    data["runs"] = [
        {"run": "filter alone" if key == "alone" else "filter + nails", "seed": r.seed, **r.figures}
        for key, runs in grouped.items()
        for r in runs
    ]
    write_json(ctx.out / "heading.json", data)

    alone = grouped["alone"][0].trace
    nails = grouped["nails"][0].trace
    figure_files = []
    if alone is not None and nails is not None:
        seed = ctx.seeds[0]
        figures.heading_errors(
            ctx.out / "heading_error.png",
            f"heading error against the truth (seed {seed})",
            alone,
            nails,
            TURN_RATE_LIMITS,
        )
        figures.course(ctx.out / "heading_course.png", "the heading course", nails)
        figure_files = ["heading_error.png", "heading_course.png"]
        duration = float(np.max(nails.t_s)) if nails.t_s.size else 0.0
    else:
        duration = 0.0

    caption = (
        f"heading error against the truth over the course (≈{course_length():.1f} m, "
        f"≈{duration:.0f} s); per-seed max and RMS, mean ± std [95 % CI] over "
        f"{seeds_note(ctx.seeds)}"
    )
    lines = verdicts(summary)
    console = "\n".join(
        [f"Heading (Fig. 2): {caption}", text_table(HEADER, _rows(summary)), "", *lines]
    )
    md = "\n".join(
        [
            "## Fig. 2: heading error, inertial unit alone against the Kalman filter",
            "",
            "A course of straight runs, slow turns (arcs of 1–1.5 m radius driven through) and "
            "sharp turns (90° and 120° corners turned on the spot). The Kalman filter is shown "
            "twice, clearly apart: by itself (the nail correction off), and with the nails (the "
            "improved mode, where each nail pair also fixes the heading and the learnt drift is "
            "removed).",
            "",
            f"Heading error, {caption}.",
            "",
            markdown_table(HEADER, _rows(summary)),
            "",
            *[f"- {line}" for line in lines],
            "",
            *[f"![{name}]({name})" for name in figure_files],
        ]
    )
    write_text(ctx.out / "heading.md", md)
    return Section("heading", "Fig. 2", console, md, figure_files, lines)


def course_length() -> float:
    points = np.asarray(course_waypoints(), dtype=float)
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))
