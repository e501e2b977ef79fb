"""The scene's words: the legend, the status line, the metrics table and the nail labels.

Every number is read from a frame of :mod:`server.schemas`; a number that is not finite (a
missed nail has no measured offset) shows as a dash. Lengths are shown in millimetres, angles
in degrees.

The navigation (a frame's ``navigation``: the guide line of nails and the stall watch) is
written as a driver's display would put it: the line's state first, flagged ⚠ when degraded and
in capitals when lost, with what the vehicle does about it (``stop``: "stopped, alarm raised",
``sweep``: "sweeping for the line"), the nails missed in a row and the estimate's σ across the
path; a stall is flagged on its own. (⚠ is in the fonts every desktop has; an emoji may not be.)
:func:`alarm_level` says how loud the scene must be.
"""

import math
from collections.abc import Iterable
from typing import Final, Literal

from server.scene.palette import (
    ALARM_RGB,
    BODY_RGB,
    COMPARE_GHOST_RGB,
    COMPARE_RGB,
    DEAD_RECKONING_RGB,
    ESTIMATE_RGB,
    FLASH_RGB,
    GHOST_RGB,
    INERTIAL_RGB,
    NAIL_RGB,
    PATH_RGB,
    TRUE_RGB,
    WARN_RGB,
    Rgb,
    hex_colour,
)
from server.schemas import NailFrame, TelemetryFrame

DASH = "—"
#: What the vehicle does about a lost or uncertain line (``LineStatus.response``), as a driver
#: reads it.
RESPONSE_TEXT: Final = {
    "stop": "stopped, alarm raised",
    "sweep": "sweeping for the line",
    "none": "driving on without it",
    "standstill": "stopped to read the gyro's drift at rest",
}
AlarmLevel = Literal["alarm", "warn"]


def mm(value_m: float | None) -> str:
    """A length in millimetres, signed, or a dash when there is none."""
    if value_m is None or not math.isfinite(value_m):
        return DASH
    return f"{value_m * 1000.0:+.1f} mm"


def _swatch(rgb: Rgb, glyph: str) -> str:
    return f'<span style="color:{hex_colour(rgb)}">{glyph}</span>'


#: The legend's rows: a swatch and what it stands for.
LEGEND_ROWS = (
    (PATH_RGB, "━━", "planned path"),
    (TRUE_RGB, "●●", "true trail · true heading arrow"),
    (ESTIMATE_RGB, "●●", "estimate trail · filtered heading arrow"),
    (DEAD_RECKONING_RGB, "●●", "wheel odometry alone (dead reckoning)"),
    (INERTIAL_RGB, "━▶", "inertial unit's heading arrow"),
    (BODY_RGB, "■", "vehicle at the true pose"),
    (GHOST_RGB, "■", "ghost at the estimated pose"),
    (NAIL_RGB, "●", "nail (flashes when read)"),
    (ALARM_RGB, "◯■", "alarm: guide line lost or vehicle stalled (ring, body red)"),
    (WARN_RGB, "◯", "guide line degraded (ring)"),
    (COMPARE_RGB, "■●", "compare twin: vehicle and true trail"),
    (COMPARE_GHOST_RGB, "■●", "compare twin: ghost and estimate trail"),
)


def legend_markdown() -> str:
    """What each colour of the scene stands for, and the colours a nail flashes."""
    rows = [f"| {_swatch(rgb, glyph)} | {meaning} |" for rgb, glyph, meaning in LEGEND_ROWS]
    flashes = " ".join(_swatch(rgb, f"● {kind}") for kind, rgb in FLASH_RGB.items())
    return "\n".join(["| | |", "|---|---|", *rows, "", f"nail readings: {flashes}"])


def alarm_level(frame: TelemetryFrame) -> AlarmLevel | None:
    """``alarm`` when the guide line is lost or the vehicle has stalled, ``warn`` when the line
    is degraded, None when nothing is wrong (or the line is off: no nails are read)."""
    navigation = frame.navigation
    if navigation.line.state == "lost" or navigation.stalled:
        return "alarm"
    if navigation.line.state == "degraded":
        return "warn"
    return None


def line_markdown(frame: TelemetryFrame) -> str:
    """The guide line and the stall watch of a frame, alarms first."""
    navigation = frame.navigation
    line = navigation.line
    parts: list[str] = []
    if line.state == "lost":
        response = RESPONSE_TEXT.get(line.response, line.response)
        parts.append(f"⚠ line **LOST** — {response}")
        parts.append(f"since t = {line.since_t_s:.1f} s")
    elif line.state == "degraded" and line.response == "standstill":
        parts.append(f"⚠ line **degraded** — {RESPONSE_TEXT['standstill']}")
    elif line.state == "degraded":
        parts.append("⚠ line **degraded**")
    elif line.state == "off":
        parts.append("line **off** (no nail correction)")
    else:
        parts.append(f"line **{line.state}**")
    if line.state != "off":
        if line.missed_in_row:
            nails = "nail" if line.missed_in_row == 1 else "nails"
            parts.append(f"{line.missed_in_row} {nails} missed in a row")
        parts.append(f"σ across the path {_unsigned_mm(line.cross_sigma_m)}")
    if navigation.stalled:
        parts.append("⚠ **STALLED**: no progress along the path")
    return " · ".join(parts)


def _unsigned_mm(value_m: float) -> str:
    return f"{value_m * 1000.0:.1f} mm" if math.isfinite(value_m) else DASH


def status_markdown(frame: TelemetryFrame, compare: TelemetryFrame | None = None) -> str:
    """The loop's state, the simulated time, the speed, the mode, the guide line and the stall
    watch, any injected drift, and the compare twin's mode and line."""
    parts = [
        f"**{frame.state}**",
        f"t = {frame.t_s:.2f} s",
        f"speed ×{frame.speed:g}",
        f"mode {frame.mode.name}",
    ]
    lines = [" · ".join(parts), line_markdown(frame)]
    drift = frame.faults.gyro_drift
    if drift.active:
        lines.append(f"gyro drift: {drift.bias_dps:+g} °/s, ramp {drift.ramp_dps_per_s:+g} °/s²")
    if compare is not None:
        lines.append(f"{_swatch(COMPARE_RGB, '■')} compare twin: mode {compare.mode.name}")
        lines.append(f"compare twin: {line_markdown(compare)}")
    return "\n\n".join(lines)


#: The rows of the metrics table: field of :class:`twin.Metrics`, label, scale, unit, digits.
METRIC_ROWS = (
    ("mean_abs_x_dev_m", "mean \\|x deviation\\|", 1000.0, "mm", 1),
    ("mean_abs_y_dev_m", "mean \\|y deviation\\|", 1000.0, "mm", 1),
    ("heading_rms_error_rad", "heading RMS error", 180.0 / math.pi, "°", 3),
    ("inertial_heading_rms_error_rad", "inertial unit RMS error", 180.0 / math.pi, "°", 3),
    ("max_cross_track_m", "max cross-track", 1000.0, "mm", 1),
    ("distance_m", "distance", 1.0, "m", 2),
)


def _metric(frame: TelemetryFrame, key: str, scale: float, unit: str, digits: int) -> str | None:
    value = float(getattr(frame.metrics, key))
    return f"{value * scale:.{digits}f} {unit}" if math.isfinite(value) else None


def metrics_markdown(frame: TelemetryFrame, compare: TelemetryFrame | None = None) -> str:
    """The running metrics as a table; with a compare twin, a column for it."""
    frames: Iterable[TelemetryFrame] = (frame,) if compare is None else (frame, compare)
    rows: list[list[str]] = []
    for key, label, scale, unit, digits in METRIC_ROWS:
        cells = [_metric(f, key, scale, unit, digits) for f in frames]
        if any(cell is not None for cell in cells):
            rows.append([label, *(cell or DASH for cell in cells)])
    rows.append(["laps", *(f"{f.metrics.laps:g}" for f in frames)])
    if compare is None:
        head = ["| metric | value |", "|---|---:|"]
    else:
        head = [
            f"| metric | {frame.mode.name} | compare: {compare.mode.name} |",
            "|---|---:|---:|",
        ]
    return "\n".join([*head, *("| " + " | ".join(row) + " |" for row in rows)])


def nail_label(event: NailFrame) -> str:
    """What a nail's label says about a reading: its kind, Δd and the correction."""
    return (
        f"nail {event.nail_id} {event.kind}: Δd {mm(event.delta_d_m)}, "
        f"correction {mm(event.correction_m)}"
    )
