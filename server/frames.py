"""Snapshots into frames: the JSON the clients get.

Frames are built as plain dicts (the shape of :mod:`server.schemas`' frame models, which the
tests check them against) and serialised once per publication, however many clients there are.
Only this module turns a twin's snapshot into JSON, and only at the stream rate. JSON has no
NaN: a non-finite number (a nail missed has no measured offset) is written as ``null``.
"""

import dataclasses
import math
from typing import Any

import pydantic_core

from twin import GyroDrift, ModeConfig, NailEvent, Snapshot
from twin.snapshot import Pose


def dumps(frame: Any) -> str:
    """One frame as JSON text (NaN and infinities as null)."""
    return pydantic_core.to_json(frame, inf_nan_mode="null").decode()


def pose(p: Pose) -> dict[str, float]:
    return {"x_m": p.x_m, "y_m": p.y_m, "yaw_rad": p.yaw_rad}


def mode_info(mode: ModeConfig) -> dict[str, Any]:
    return {
        "name": mode.name,
        "heading_filter": mode.heading_filter,
        "fuzzy_pid": mode.fuzzy_pid,
        "nail_correction": mode.nail_correction,
    }


def drift_info(drift: GyroDrift, since_t_s: float | None) -> dict[str, Any]:
    active = drift.bias_dps != 0.0 or drift.ramp_dps_per_s != 0.0
    return {
        "bias_dps": drift.bias_dps,
        "ramp_dps_per_s": drift.ramp_dps_per_s,
        "active": active,
        "since_t_s": since_t_s if active else None,
    }


def _finite_or_none(value: float) -> float | None:
    return value if math.isfinite(value) else None


def telemetry_frame(
    snap: Snapshot,
    *,
    seq: int,
    twin: str,
    wall_time: float,
    run: int,
    state: str,
    speed: float,
    path_rev: int,
    drift: dict[str, Any],
) -> dict[str, Any]:
    """A ``telemetry`` frame (schema: :class:`server.schemas.TelemetryFrame`)."""
    left, right = snap.left, snap.right
    flt = snap.filter
    m = snap.metrics
    return {
        "type": "telemetry",
        "seq": seq,
        "twin": twin,
        "wall_time": wall_time,
        "t_s": snap.t_s,
        "step": snap.step,
        "run": run,
        "seed": snap.seed,
        "state": state,
        "speed": speed,
        "path_rev": path_rev,
        "mode": {
            "name": snap.mode,
            "heading_filter": snap.heading_filter,
            "fuzzy_pid": snap.fuzzy_pid,
            "nail_correction": snap.nail_correction,
        },
        "true_pose": pose(snap.true_pose),
        "estimate": pose(snap.estimate),
        "dead_reckoning": pose(snap.dead_reckoning),
        "headings": {
            "true_rad": snap.true_yaw_rad,
            "filtered_rad": snap.filtered_yaw_rad,
            "inertial_rad": snap.inertial_yaw_rad,
        },
        "wheels": {
            "left": {
                "setpoint_rad_s": left.setpoint_rad_s,
                "measured_rad_s": left.measured_rad_s,
                "true_rad_s": left.true_rad_s,
                "voltage_v": left.voltage_v,
                "current_a": left.current_a,
            },
            "right": {
                "setpoint_rad_s": right.setpoint_rad_s,
                "measured_rad_s": right.measured_rad_s,
                "true_rad_s": right.true_rad_s,
                "voltage_v": right.voltage_v,
                "current_a": right.current_a,
            },
        },
        "gains": {
            "left": {"kp": left.kp, "ki": left.ki, "kd": left.kd},
            "right": {"kp": right.kp, "ki": right.ki, "kd": right.kd},
        },
        "faults": {
            "gyro_drift": drift,
            "gyro_bias_rad_s": snap.gyro_bias_rad_s,
            "injected_drift_rad_s": snap.injected_drift_rad_s,
        },
        "guidance": {
            "v_cmd_m_s": snap.v_cmd_m_s,
            "omega_cmd_rad_s": snap.omega_cmd_rad_s,
            "progress_m": snap.progress_m,
            "cross_track_m": snap.cross_track_m,
            "ref_x_m": snap.ref_x_m,
            "ref_y_m": snap.ref_y_m,
            "finished": snap.finished,
        },
        "filter": {
            "heading_rad": flt.heading_rad,
            "drift_rad": flt.drift_rad,
            "innovation_rad": _finite_or_none(flt.innovation_rad),
            "innovation_variance_rad2": _finite_or_none(flt.innovation_variance_rad2),
            "p_heading_rad2": flt.p_heading_rad2,
            "p_cross_rad2": flt.p_cross_rad2,
            "p_drift_rad2": flt.p_drift_rad2,
        },
        # The twin's Metrics record, field for field (schema: server.schemas.Metrics).
        "metrics": dataclasses.asdict(m),
    }


def nail_frame(event: NailEvent, *, twin: str, wall_time: float, run: int) -> dict[str, Any]:
    """A ``nail`` frame without its id (the event log gives it one)."""
    return {
        "type": "nail",
        "id": 0,
        "twin": twin,
        "wall_time": wall_time,
        "t_s": event.t_s,
        "run": run,
        "kind": event.kind,
        "nail_id": event.nail_id,
        "nail_x_m": event.nail_x_m,
        "nail_y_m": event.nail_y_m,
        "delta_d_m": _finite_or_none(event.delta_d_m),
        "correction_m": event.correction_m,
        "heading_correction_rad": event.heading_correction_rad,
        "estimate_before": pose(event.estimate_before),
        "estimate_after": pose(event.estimate_after),
        "true_bar_offset_m": _finite_or_none(event.true_bar_offset_m),
    }


def event_frame(
    kind: str, data: dict[str, Any], *, twin: str, wall_time: float, t_s: float, run: int
) -> dict[str, Any]:
    """An ``event`` frame without its id (the event log gives it one)."""
    return {
        "type": "event",
        "id": 0,
        "twin": twin,
        "wall_time": wall_time,
        "t_s": t_s,
        "run": run,
        "kind": kind,
        "data": data,
    }
