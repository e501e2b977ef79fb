"""The one place where the paper's heading convention meets the twin's frame.

The twin uses ROS REP-103 on the floor: x and y in metres, z up, yaw counter-clockwise from +x.
The paper measures its heading θ clockwise from +Y (its eqs. 13–14 put sin θ on X and cos θ on Y),
so

    yaw = π/2 − θ        θ = π/2 − yaw

and the paper's dead-reckoning step (eqs. 13–15)

    X_k = X_{k−1} + d·sin θ_{k−1},   Y_k = Y_{k−1} + d·cos θ_{k−1},   θ_k = θ_{k−1} + Δθ_k

is the same step as x += d·cos yaw, y += d·sin yaw, yaw += Δyaw with Δyaw = −Δθ. The paper's
eq. 1 gives Δθ = (L1 − L2)/D with wheel 1 the left one: a left wheel that runs further turns the
vehicle clockwise, i.e. increases θ and decreases yaw.
"""

import math

TWO_PI = 2.0 * math.pi


def yaw_from_paper_heading(theta_rad: float) -> float:
    """Yaw (counter-clockwise from +x) of a paper heading θ (clockwise from +Y)."""
    return wrap_angle(math.pi / 2.0 - theta_rad)


def paper_heading_from_yaw(yaw_rad: float) -> float:
    """Paper heading θ (clockwise from +Y) of a yaw (counter-clockwise from +x)."""
    return wrap_angle(math.pi / 2.0 - yaw_rad)


def wrap_angle(angle_rad: float) -> float:
    """The angle folded into [−π, π)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


def paper_dead_reckoning_step(
    x: float, y: float, theta: float, distance: float, delta_theta: float
) -> tuple[float, float, float]:
    """One step of the paper's eqs. 13–15 in the paper's own convention (X, Y, θ from +Y)."""
    return x + distance * math.sin(theta), y + distance * math.cos(theta), theta + delta_theta


def dead_reckoning_step(
    x: float, y: float, yaw: float, distance: float, delta_yaw: float
) -> tuple[float, float, float]:
    """Eqs. 13–15 in the twin's frame: advance along the heading held over the step, then turn.

    The paper evaluates the heading at the start of the step (θ_{k−1}); the twin does the same so
    that its dead reckoning is the paper's, term for term.
    """
    return x + distance * math.cos(yaw), y + distance * math.sin(yaw), yaw + delta_yaw


def paper_heading_change(left_travel_m: float, right_travel_m: float, track_m: float) -> float:
    """Eq. 1: Δθ = (L1 − L2)/D, clockwise-positive, with L1 the left wheel's travel."""
    return (left_travel_m - right_travel_m) / track_m
