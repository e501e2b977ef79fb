"""The runs a calibration asks of the twin, each a pure function of a configuration and a seed.

A table's rows are driven by the experiments' own :func:`experiments.drive.drive` (a lap of a
closed path, or an open path to its end), so a calibration and ``agv-twin experiment`` share
their runs in the store. A logged trajectory asks for :func:`trajectory_run`: the twin's true
pose at the log's times.

The true pose is sampled at the guidance rate (50 Hz by default) and interpolated linearly to
each asked time, the yaw unwrapped first; after an open path is finished the vehicle stands
where it stopped. The result is a mapping of float64 arrays, which the run store keeps exactly.
"""

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from twin import Twin, TwinConfig


def trajectory_run(config: TwinConfig, seed: int, times_s: Sequence[float]) -> dict[str, Any]:
    """The true pose (``x_m``, ``y_m``, ``yaw_rad``) at ``times_s`` of a run of ``config``."""
    twin = Twin(config, seed)
    chunk = config.rates.guidance_every
    end_s = float(max(times_s))
    snap = twin.snapshot()
    t = [snap.t_s]
    x = [snap.true_pose.x_m]
    y = [snap.true_pose.y_m]
    yaw = [snap.true_yaw_rad]
    while snap.t_s < end_s:
        snap = twin.advance(chunk)
        t.append(snap.t_s)
        x.append(snap.true_pose.x_m)
        y.append(snap.true_pose.y_m)
        yaw.append(snap.true_yaw_rad)
        if snap.finished:
            break
    sampled_t = np.asarray(t, dtype=float)
    asked = np.asarray(times_s, dtype=float)
    unwrapped = np.unwrap(np.asarray(yaw, dtype=float))
    # np.interp holds the last value past the end: the vehicle stands where an open path ended.
    return {
        "x_m": np.interp(asked, sampled_t, np.asarray(x, dtype=float)),
        "y_m": np.interp(asked, sampled_t, np.asarray(y, dtype=float)),
        "yaw_rad": np.interp(asked, sampled_t, unwrapped),
        "finished_at_s": float(sampled_t[-1]) if snap.finished else math.nan,
    }
