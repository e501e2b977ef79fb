"""The one place where the paper's heading convention meets the twin's frame, and the paper's
odometry (eq. 1) and dead reckoning (eqs. 13–15) written in both.

The twin uses ROS REP-103 on the floor: x and y in metres, z up, yaw counter-clockwise from +x.
The paper measures its heading θ clockwise from +Y (its eqs. 13–14 put sin θ on X and cos θ on Y),
so

    yaw = π/2 − θ        θ = π/2 − yaw

and the paper's dead-reckoning step (eqs. 13–15)

    X_k = X_{k−1} + d·sin θ_{k−1},   Y_k = Y_{k−1} + d·cos θ_{k−1},   θ_k = θ_{k−1} + Δθ_k

is the same step as x += d·cos yaw, y += d·sin yaw, yaw += Δyaw with Δyaw = −Δθ. The paper's
eq. 1 gives Δθ = (L1 − L2)/D with wheel 1 the left one: a left wheel that runs further turns the
vehicle clockwise, i.e. increases θ and decreases yaw. In the twin's frame eq. 1 reads

    d = (L1 + L2)/2,     Δyaw = (L2 − L1)/D

with d the distance the axle's midpoint travels (the d_{k−1} of eqs. 13–14).

Angles are wrapped into (−π, π] by :func:`wrap_angle` (one number) and :func:`wrap_angles`
(arrays; the same range, a different last bit, see there).
"""

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Eq. 1 in the twin's frame, Δyaw = −Δθ of paper_heading_change bit for bit, eqs. 13–15 in
# the twin's frame, and the angle folded into (−π, π]: their expressions live with their
# compiled forms, which move the vehicle's truth at every base step, dead-reckon the odometry
# and sum the metrics.
from twin.kernels import TWO_PI as TWO_PI
from twin.kernels import advance_along_heading as advance_along_heading
from twin.kernels import dead_reckoning_step as dead_reckoning_step
from twin.kernels import odometry_increments as odometry_increments
from twin.kernels import wrap_angle as wrap_angle

FloatArray = NDArray[np.float64]


def yaw_from_paper_heading(theta_rad: float) -> float:
    """Yaw (counter-clockwise from +x) of a paper heading θ (clockwise from +Y)."""
    return wrap_angle(math.pi / 2.0 - theta_rad)


def paper_heading_from_yaw(yaw_rad: float) -> float:
    """Paper heading θ (clockwise from +Y) of a yaw (counter-clockwise from +x)."""
    return wrap_angle(math.pi / 2.0 - yaw_rad)


def wrap_angles(angles_rad: ArrayLike) -> FloatArray:
    """Angles folded into (−π, π], elementwise, as (a + π) mod 2π − π with −π taken as π.

    The same range as :func:`wrap_angle`, but not the same rounding: adding π rounds to the last
    bit of a + π (up to 4.4e-16 from the exact remainder for |a| < π). A path's turn angles
    from one segment to the next (all but a closed path's turn back onto its first segment) are
    computed this way: they feed the closed loop, which carries a change of one bit on into the
    whole run (on the curve, centimetres within 20 s; the golden outputs were recorded with it).
    """
    wrapped = np.remainder(np.asarray(angles_rad, dtype=float) + math.pi, TWO_PI) - math.pi
    return np.where(wrapped == -math.pi, math.pi, wrapped)


def paper_heading_change(left_travel_m: float, right_travel_m: float, track_m: float) -> float:
    """Eq. 1: Δθ = (L1 − L2)/D, clockwise-positive, with L1 the left wheel's travel."""
    return (left_travel_m - right_travel_m) / track_m


def paper_dead_reckoning_step(
    x: float, y: float, theta: float, distance: float, delta_theta: float
) -> tuple[float, float, float]:
    """One step of the paper's eqs. 13–15 in the paper's own convention (X, Y, θ from +Y)."""
    return x + distance * math.sin(theta), y + distance * math.cos(theta), theta + delta_theta
