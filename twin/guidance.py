"""Path following for a differential-drive vehicle: speed profile, steering law, wheel speeds.

The follower is driven by the *estimated* pose (x, y, ψ) at the guidance rate (50 Hz) and
returns the forward speed v, the yaw rate ω and the two wheel ground speeds. It sets the floor
under the navigation error of the whole twin, so it is built to track the polyline itself, not
a smoothed version of it.

Reference. The nearest path point is searched locally around the follower's own progress
(never past the next corner it has not yet turned, never back before the last one), giving the
station s, the signed cross-track offset e (positive = vehicle left of the path) and the
segment. Vertices whose turn angle |φ| is below ``corner_angle_threshold_rad`` (the 2 cm chords
of a sampled curve) are rounded over ±r around the vertex (r = min(``corner_blend_m``, half of
each adjacent segment)): there the reference heading ψ_r turns linearly with s and the
reference curvature is κ = φ/(2r); elsewhere ψ_r is the segment heading and κ = 0.

Steering (line-of-sight with feed-forward; spatially scaled so it behaves the same at any
speed). With a look-ahead ℓ = clamp(ℓ_min + g·v, ℓ_min, ℓ_max), shrinking as the vehicle slows:

    ψ_d = ψ_r − atan(e/ℓ)                                  desired heading
    ω   = v·κ·cos(ψ − ψ_r)/(1 − κe)                         path curvature (dψ_r/dt)
        − v·ℓ/(ℓ² + e²)·sin(ψ − ψ_r)                        d/dt of −atan(e/ℓ), ė = v·sin(ψ − ψ_r)
        + (c·v/ℓ)·wrap(ψ_d − ψ)                              heading error, gain c (dimensionless)

With the feed-forward terms, the heading error decays over a distance ℓ/c and then
de/ds = −e/√(e² + ℓ²): the offset decays over about ℓ of travel without overshoot.

Corners. A vertex with |φ| above the threshold (the trapezoid's 63° and 117° corners) has
infinite curvature: the vehicle brakes to a stop at the vertex, turns on the spot
(v = k_h·(p_v − p)·(cos ψ, sin ψ) holds the vertex p_v along the heading, within ± the creep
speed; ω = sign(Δψ')·min(ω_max, √(2·f_α·α·|Δψ'|), k_p·|Δψ'|) with Δψ' = Δψ − ω·τ_lag, the angle left
once the wheel loop's lag τ_lag has played out) until the heading error is below
``align_tolerance_rad``, and drives on along the next leg. On the spot the aim uses ℓ_max, so
that millimetres of offset barely move it and the driving law, once aligned, never asks for
another turn. The same turn handles a start misaligned with the path, and any heading error
above ``pivot_threshold_rad`` while driving.

Speed. The target is the least of

- the cruise speed;
- a cap over each rounded vertex: v ≤ f_ω·ω_max/|κ|, v ≤ √(a_lat/|κ|), and v ≤ √(f_α·α·r/|Δκ|)
  so that the step Δκ in curvature at the zone's ends is ramped (at α) within r of travel;
  braked back along the path at a_p = f_a·a_max: v(s)² ≤ v(s_k)² + 2·a_p·(s_k − s), a reverse
  running minimum over the breakpoints;
- the braking curve to the next stop, v = √(2·a_p·d') on the distance d' = d − v·τ_lag left
  after the lag, floored at the creep speed and capped at d'/T so the last step lands on the
  vertex;

times cos(Δψ). The command is then rate limited, |Δv| ≤ a·T, |Δω| ≤ α·T, |ω| ≤ ω_max, and v, ω
are scaled down together if a wheel would exceed its limit. A stop is reached when d is below
``stop_tolerance_m`` and v below the creep speed. An open path ends with a stop at its last
point (``finished``); a closed one is driven lap after lap (or ``laps`` times, stopping at the
start). The progress is unwrapped, so laps = progress // L.

Wheels (differential drive, track D): v_left = v − ω·D/2, v_right = v + ω·D/2.

Overrides for a lost guide line (:mod:`twin.line_watch`). :meth:`PathFollower.halt` brakes v and
ω to zero at their rate limits and holds them there ("halt") until :meth:`PathFollower.resume`.
:meth:`PathFollower.sweep` creeps (speed capped) to a station, stops there as at a corner and
turns on the spot to the path heading +θ, −θ and back (each turn like a corner's, "sweep"), so a
sensor bar ahead of the axle swings ±a·sin θ across the line; then it drives on at the capped
speed until :meth:`PathFollower.resume`.

Stall. A run whose progress has grown by less than ``stall_distance_m`` over the last
``stall_after_s`` (stopped, pinned, or turning in place) while not finished is ``stalled``: a
reported condition, the follower itself does nothing about it.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from twin import kernels
from twin.frozen import FrozenModel
from twin.paths import Path
from twin.records import slot_init

Mode = Literal["drive", "pivot", "finished", "halt", "sweep"]
#: The modes by their codes in the compiled law (twin.kernels.MODE_DRIVE …).
_MODES: tuple[Mode, ...] = ("drive", "pivot", "finished", "halt", "sweep")

#: Station tolerance when stepping from one stop to the next, m.
_S_EPS = 1e-9


class GuidanceConfig(FrozenModel):
    """The path follower's speed profile, steering law and limits."""

    period_s: float = Field(
        0.02,
        gt=0.0,
        le=1.0,
        description=(
            "Time between two command() calls, s (the guidance rate, 50 Hz). Used by the rate "
            "limiters and the last braking step; command(dt_s=...) overrides it per call."
        ),
    )
    cruise_speed_m_s: float = Field(
        0.5,
        gt=0.0,
        le=5.0,
        description="Speed on straight legs, m/s (PARAMETERS.md: 0.5 m/s).",
    )
    creep_speed_m_s: float = Field(
        0.02,
        gt=0.0,
        le=1.0,
        description=(
            "Floor of the braking curve in the last millimetres before a stop, m/s: the braking "
            "curve √(2·a·d) alone would take ever longer to cover the last millimetre."
        ),
    )
    max_accel_m_s2: float = Field(
        0.6,
        gt=0.0,
        le=10.0,
        description="Largest increase of the commanded speed, m/s², so the wheel loop can follow.",
    )
    max_decel_m_s2: float = Field(
        0.6,
        gt=0.0,
        le=10.0,
        description="Largest decrease of the commanded speed, m/s² (a hard limit per call).",
    )
    planned_decel_fraction: float = Field(
        0.8,
        gt=0.0,
        le=1.0,
        description=(
            "Braking curves are planned at this fraction of max_decel_m_s2, so that the discrete "
            "braking never hits the hard limit and the stop lands on the vertex."
        ),
    )
    max_yaw_rate_rad_s: float = Field(
        2.0,
        gt=0.0,
        le=20.0,
        description=(
            "Largest |ω|, rad/s. Also sets how fast the corners are turned on the spot "
            "(each wheel at ω·D/2 = 0.3 m/s with D = 0.3 m)."
        ),
    )
    max_yaw_accel_rad_s2: float = Field(
        6.0,
        gt=0.0,
        le=100.0,
        description="Largest change of ω per second, rad/s², so the wheel loop can follow.",
    )
    planned_yaw_decel_fraction: float = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description=(
            "An on-the-spot turn is braked along ω = √(2·f·α·|Δψ|): the margin below the yaw "
            "acceleration limit α absorbs the wheel loop's lag, which would otherwise let the "
            "turn overshoot."
        ),
    )
    wheel_lag_s: float = Field(
        0.03,
        ge=0.0,
        le=1.0,
        description=(
            "Expected lag of the wheel-speed loop, s: braking to a stop and ending a turn on "
            "the spot use the distance and angle left after v·lag and ω·lag more, so the lag "
            "does not carry the vehicle past the vertex (0 for a vehicle without lag)."
        ),
    )
    max_wheel_speed_m_s: float = Field(
        0.8,
        gt=0.0,
        le=10.0,
        description="Largest wheel ground speed; v and ω are scaled down together beyond it, m/s.",
    )
    max_lateral_accel_m_s2: float = Field(
        0.5,
        gt=0.0,
        le=10.0,
        description="Speed cap on curves, v ≤ √(a_lat/|κ|), m/s² (comfort, no wheel slip).",
    )
    curve_yaw_rate_fraction: float = Field(
        0.75,
        gt=0.0,
        le=1.0,
        description=(
            "Speed cap on curves, v ≤ f·ω_max/|κ|: the curvature feed-forward may use this "
            "fraction of the yaw-rate limit, the rest is left to the feedback."
        ),
    )
    lookahead_min_m: float = Field(
        0.05,
        gt=0.0,
        le=10.0,
        description=(
            "Look-ahead ℓ at standstill, m: the distance over which an offset is removed when "
            "slow (near corners), so short legs after a pivot are tracked tightly."
        ),
    )
    lookahead_max_m: float = Field(
        0.3,
        gt=0.0,
        le=10.0,
        description="Upper bound of the look-ahead ℓ, m (smoothness at speed, noise rejection).",
    )
    lookahead_gain_s: float = Field(
        0.4,
        ge=0.0,
        le=10.0,
        description=(
            "ℓ = ℓ_min + gain·v, s: keeps the steering's time constant ≈ gain/2 at any speed, "
            "slow enough for the wheel loop and the 50 Hz update."
        ),
    )
    heading_gain: float = Field(
        3.0,
        gt=0.0,
        le=20.0,
        description=(
            "c in ω += (c·v/ℓ)·Δψ (dimensionless): the heading error decays over ℓ/c of travel, "
            "faster than the offset (over ℓ), so the approach does not overshoot."
        ),
    )
    corner_angle_threshold_rad: float = Field(
        math.radians(15.0),
        gt=0.0,
        le=math.pi,
        description=(
            "A vertex turning more than this is a corner: stop at the vertex and turn on the "
            "spot. Gentler vertices (a sampled curve's chords) are rounded and driven through."
        ),
    )
    corner_blend_m: float = Field(
        0.05,
        gt=0.0,
        le=10.0,
        description=(
            "Half-length over which a gentle vertex is rounded, m (also at most half of each "
            "adjacent segment); the rounding cuts the vertex by about r·|φ|/4."
        ),
    )
    stop_tolerance_m: float = Field(
        0.001,
        gt=0.0,
        le=0.1,
        description="A stop (corner or end) is reached when the station is this close to it, m.",
    )
    pivot_gain_1_s: float = Field(
        6.0,
        gt=0.0,
        le=50.0,
        description=(
            "Proportional gain of the on-the-spot turn near alignment, 1/s (with the 50 Hz "
            "update and a wheel loop of some 30 ms, above ~10/s the turn rings)."
        ),
    )
    pivot_hold_gain_1_s: float = Field(
        3.0,
        ge=0.0,
        le=50.0,
        description=(
            "While turning on the spot, v = k·(distance to the pivot point along the heading), "
            "within ± the creep speed, 1/s: unequal wheel responses would otherwise walk the "
            "vehicle millimetres off the vertex during the turn (0 = plain v = 0)."
        ),
    )
    align_tolerance_rad: float = Field(
        0.005,
        gt=0.0,
        le=0.5,
        description=(
            "An on-the-spot turn ends when the heading error is below this, rad: the residual "
            "offset it leaves is about tolerance × ℓ/c."
        ),
    )
    pivot_threshold_rad: float = Field(
        0.8,
        gt=0.0,
        le=math.pi,
        description=(
            "While driving, a heading error above this (a large estimate jump) makes the "
            "vehicle stop and turn on the spot, rad."
        ),
    )
    search_margin_m: float = Field(
        0.05,
        gt=0.0,
        le=10.0,
        description=(
            "Half-window of the local nearest-point search beyond the distance travelled in "
            "three calls, m: absorbs jumps of the estimate (nail corrections)."
        ),
    )
    acquire_window_m: float = Field(
        0.5,
        gt=0.0,
        le=100.0,
        description="Window of the first search, after the start station, m.",
    )
    laps: int = Field(
        0,
        ge=0,
        le=1_000_000,
        description="Closed path: laps to drive before stopping at the start; 0 = drive forever.",
    )
    stall_after_s: float = Field(
        20.0,
        gt=0.0,
        le=1e6,
        description=(
            "A run that makes less than stall_distance_m of progress along its path in this "
            "long, unfinished, is reported stalled, s (a corner's stop and turn takes a few "
            "seconds)."
        ),
    )
    stall_distance_m: float = Field(
        0.05,
        gt=0.0,
        le=100.0,
        description="Progress that counts as moving on for the stall watch, m.",
    )

    @model_validator(mode="after")
    def _consistent(self) -> GuidanceConfig:
        if self.lookahead_min_m > self.lookahead_max_m:
            raise ValueError("lookahead_min_m must not exceed lookahead_max_m")
        if self.creep_speed_m_s > self.cruise_speed_m_s:
            raise ValueError("creep_speed_m_s must not exceed cruise_speed_m_s")
        if self.cruise_speed_m_s > self.max_wheel_speed_m_s:
            raise ValueError("cruise_speed_m_s must not exceed max_wheel_speed_m_s")
        return self


@slot_init
@dataclass(frozen=True, slots=True)
class GuidanceCommand:
    """One guidance output."""

    v_m_s: float
    """Forward speed command, m/s."""
    omega_rad_s: float
    """Yaw-rate command, rad/s (counter-clockwise positive)."""
    left_wheel_m_s: float
    """Left wheel ground speed, v − ω·D/2, m/s."""
    right_wheel_m_s: float
    """Right wheel ground speed, v + ω·D/2, m/s."""
    s_m: float
    """Station of the reference point (nearest path point to the given pose), m, in [0, L]."""
    cross_track_m: float
    """Signed offset of the given pose from the line of the reference segment, m (positive =
    left of the direction of travel)."""
    progress_m: float
    """Distance along the path since the start, never decreasing; laps = progress_m // L."""
    finished: bool
    """The vehicle has stopped at the end of the path (open path, or the last of ``laps``)."""
    heading_error_rad: float
    """Desired minus given heading, rad (the aim with ℓ_max while turning on the spot)."""
    lookahead_m: float
    """Look-ahead ℓ used, m."""
    mode: Mode
    """"drive", "pivot" (turning on the spot), "finished", "halt" (held at a standstill) or
    "sweep" (turning on the spot to swing the sensor bar across the line)."""
    stalled: bool
    """No progress for ``stall_after_s`` while not finished."""


class PathFollower:
    """Follows a :class:`~twin.paths.Path` from the estimated pose, one call per guidance period.

    Args:
        config: gains, limits and the speed profile.
        path: the path to follow; the vehicle starts at station ``start_s_m``.
        track_width_m: distance D between the drive wheels, m.
        start_s_m: station the run starts from (progress starts there), m.

    Its state and constants are kept in arrays laid out in :mod:`twin.kernels`
    (``FOLLOWER_*``), which :func:`~twin.kernels.follower_steer` advances.
    """

    def __init__(
        self,
        config: GuidanceConfig,
        path: Path,
        track_width_m: float,
        start_s_m: float = 0.0,
    ) -> None:
        if not (track_width_m > 0.0 and math.isfinite(track_width_m)):
            raise ValueError(f"track_width_m must be positive, got {track_width_m}")
        self.config = config
        self.path = path
        self.track_width_m = float(track_width_m)
        self._precompute()
        self.reset(start_s_m)

    # ------------------------------------------------------------------ set-up

    def _precompute(self) -> None:
        cfg = self.config
        path = self.path
        n = path.waypoints.shape[0]
        m = path.n_segments
        lengths = path.segment_lengths.tolist()
        turns = path.turn_angles.tolist()
        vertex_s = path.s[:n].tolist()
        closed = path.closed
        threshold = cfg.corner_angle_threshold_rad

        stops: list[float] = []
        blend = [0.0] * n
        for i in range(n):
            interior = closed or 0 < i < n - 1
            if not interior:
                continue
            phi = turns[i]
            if abs(phi) > threshold:
                stops.append(vertex_s[i])
            elif phi != 0.0:
                l_in = lengths[(i - 1) % m]
                l_out = lengths[i % m]
                blend[i] = min(cfg.corner_blend_m, 0.5 * l_in, 0.5 * l_out)
        self._stops = stops

        r_start = [0.0] * m
        phi_start = [0.0] * m
        r_end = [0.0] * m
        phi_end = [0.0] * m
        for j in range(m):
            k = (j + 1) % n
            if blend[j] > 0.0:
                r_start[j] = blend[j]
                phi_start[j] = turns[j]
            if blend[k] > 0.0:
                r_end[j] = blend[k]
                phi_end[j] = turns[k]
        # The segments as the compiled reference takes them (twin.kernels.guide_reference).
        zones = np.zeros((kernels.ZONE_ROWS, m))
        zones[kernels.ZONE_UX] = path.segment_vectors[:, 0] / path.segment_lengths
        zones[kernels.ZONE_UY] = path.segment_vectors[:, 1] / path.segment_lengths
        zones[kernels.ZONE_HEADING] = path.segment_headings
        zones[kernels.ZONE_R_START] = r_start
        zones[kernels.ZONE_PHI_START] = phi_start
        zones[kernels.ZONE_R_END] = r_end
        zones[kernels.ZONE_PHI_END] = phi_end
        self._zones = zones
        seg_s: list[float] = path.s.tolist()

        # Speed caps, piecewise constant: over each rounded vertex (split between the end of
        # one segment and the start of the next) and cruise on the rest of each segment.
        cruise = cfg.cruise_speed_m_s
        w_ff = cfg.curve_yaw_rate_fraction * cfg.max_yaw_rate_rad_s
        alpha_plan = cfg.planned_yaw_decel_fraction * cfg.max_yaw_accel_rad_s2
        kappa_v = [turns[i] / (2.0 * blend[i]) if blend[i] > 0.0 else 0.0 for i in range(n)]

        def neighbour_kappa(i: int, k: int, gap: float) -> float:
            # The curvature next to vertex i's zone: vertex k's if the two zones touch.
            if not (closed or 0 <= k < n):
                return 0.0
            if gap > 1e-6 + 0.05 * (blend[i] + blend[k % n]):
                return 0.0
            return kappa_v[k % n]

        vertex_cap = [cruise] * n
        for i in range(n):
            if blend[i] <= 0.0:
                continue
            kappa = abs(kappa_v[i])
            gap_in = lengths[(i - 1) % m] - blend[i] - blend[(i - 1) % n]
            gap_out = lengths[i % m] - blend[i] - blend[(i + 1) % n]
            jump = max(
                abs(kappa_v[i] - neighbour_kappa(i, i - 1, gap_in)),
                abs(kappa_v[i] - neighbour_kappa(i, i + 1, gap_out)),
            )
            limit = min(cruise, w_ff / kappa, math.sqrt(cfg.max_lateral_accel_m_s2 / kappa))
            if jump > 0.0:
                # Entering the zone ω steps by v·Δκ; ramping it at α takes v²·Δκ/α of travel,
                # kept within half the zone (r).
                limit = min(limit, math.sqrt(alpha_plan * blend[i] / jump))
            vertex_cap[i] = limit

        bounds: list[float] = []
        caps: list[float] = []
        for j in range(m):
            s0 = seg_s[j]
            lj = lengths[j]
            bounds += [s0, s0 + r_start[j], s0 + lj - r_end[j]]
            caps += [vertex_cap[j], cruise, vertex_cap[(j + 1) % n]]
        b = np.array([*bounds, path.length])
        c = np.array(caps)
        if closed:  # periodic: plan over two laps, look up in the first
            b = np.concatenate((b, b[1:] + path.length))
            c = np.concatenate((c, c))
        a_plan = cfg.planned_decel_fraction * cfg.max_decel_m_s2
        cap_at = np.minimum(np.concatenate((c[:1], c)), np.concatenate((c, c[-1:])))
        reach = cap_at**2 + 2.0 * a_plan * b
        v2 = np.minimum.accumulate(reach[::-1])[::-1] - 2.0 * a_plan * b
        # The profile as the compiled law takes it (twin.kernels.follower_steer).
        profile = np.zeros((kernels.PROFILE_ROWS, b.size))
        profile[kernels.PROFILE_BOUND] = b
        profile[kernels.PROFILE_CAP2, :-1] = c**2
        profile[kernels.PROFILE_V2] = np.maximum(v2, 0.0)
        self._profile = profile

        p = np.zeros(kernels.FOLLOWER_PARAMS)
        p[kernels.FOLLOWER_P_CRUISE] = cfg.cruise_speed_m_s
        p[kernels.FOLLOWER_P_CREEP] = cfg.creep_speed_m_s
        p[kernels.FOLLOWER_P_MAX_ACCEL] = cfg.max_accel_m_s2
        p[kernels.FOLLOWER_P_MAX_DECEL] = cfg.max_decel_m_s2
        p[kernels.FOLLOWER_P_MAX_YAW_RATE] = cfg.max_yaw_rate_rad_s
        p[kernels.FOLLOWER_P_MAX_YAW_ACCEL] = cfg.max_yaw_accel_rad_s2
        p[kernels.FOLLOWER_P_YAW_DECEL_FRACTION] = cfg.planned_yaw_decel_fraction
        p[kernels.FOLLOWER_P_WHEEL_LAG] = cfg.wheel_lag_s
        p[kernels.FOLLOWER_P_MAX_WHEEL] = cfg.max_wheel_speed_m_s
        p[kernels.FOLLOWER_P_LOOKAHEAD_MIN] = cfg.lookahead_min_m
        p[kernels.FOLLOWER_P_LOOKAHEAD_MAX] = cfg.lookahead_max_m
        p[kernels.FOLLOWER_P_LOOKAHEAD_GAIN] = cfg.lookahead_gain_s
        p[kernels.FOLLOWER_P_HEADING_GAIN] = cfg.heading_gain
        p[kernels.FOLLOWER_P_STOP_TOLERANCE] = cfg.stop_tolerance_m
        p[kernels.FOLLOWER_P_PIVOT_GAIN] = cfg.pivot_gain_1_s
        p[kernels.FOLLOWER_P_PIVOT_HOLD_GAIN] = cfg.pivot_hold_gain_1_s
        p[kernels.FOLLOWER_P_ALIGN_TOLERANCE] = cfg.align_tolerance_rad
        p[kernels.FOLLOWER_P_PIVOT_THRESHOLD] = cfg.pivot_threshold_rad
        p[kernels.FOLLOWER_P_SEARCH_MARGIN] = cfg.search_margin_m
        p[kernels.FOLLOWER_P_ACQUIRE_WINDOW] = cfg.acquire_window_m
        p[kernels.FOLLOWER_P_STALL_AFTER] = cfg.stall_after_s
        p[kernels.FOLLOWER_P_STALL_DISTANCE] = cfg.stall_distance_m
        p[kernels.FOLLOWER_P_HALF_TRACK] = 0.5 * self.track_width_m
        p[kernels.FOLLOWER_P_A_PLAN] = a_plan
        closed_flag, length, segments, stations, snap = path.search_arrays
        p[kernels.FOLLOWER_P_CLOSED] = 1.0 if closed_flag else 0.0
        p[kernels.FOLLOWER_P_LENGTH] = length
        p[kernels.FOLLOWER_P_SNAP] = snap
        self._p = p
        self._segments = segments
        self._stations = stations

    def reset(self, start_s_m: float = 0.0) -> None:
        """Start again from station ``start_s_m``, at rest."""
        start = self.path.wrap_s(float(start_s_m))
        self._start_s = start
        f = np.zeros(kernels.FOLLOWER_STATE)
        f[kernels.FOLLOWER_S] = start
        f[kernels.FOLLOWER_PROGRESS] = start
        f[kernels.FOLLOWER_S_CLEAR] = start
        s_stop, final = self._next_stop(start)
        f[kernels.FOLLOWER_S_STOP] = s_stop
        f[kernels.FOLLOWER_STOP_FINAL] = final
        f[kernels.FOLLOWER_MODE] = kernels.MODE_DRIVE
        f[kernels.FOLLOWER_FIRST] = 1.0
        f[kernels.FOLLOWER_SPEED_CAP] = math.inf
        f[kernels.FOLLOWER_SWEEP_S] = math.inf
        f[kernels.FOLLOWER_MOVED_PROGRESS] = start
        # What the last command said beyond the state above (none yet: at rest).
        f[kernels.FOLLOWER_LOOKAHEAD] = self.config.lookahead_min_m
        self._f = f
        # Whether halt() or sweep() has been called since the last resume(): resume() is
        # called at every guidance call of a run and has nothing to do then.
        self._overridden = False

    # ------------------------------------------------------------------ overrides

    def halt(self) -> None:
        """Brake to a standstill and hold it (no turning either) until :meth:`resume`."""
        self._f[kernels.FOLLOWER_HALTED] = 1.0
        self._overridden = True

    def resume(self) -> None:
        """Drive on normally after :meth:`halt` or :meth:`sweep` (aligning first, on the spot,
        if the heading is off)."""
        if not self._overridden:
            return
        f = self._f
        if not (
            f[kernels.FOLLOWER_HALTED]
            or f[kernels.FOLLOWER_SWEEP_LEFT]
            or f[kernels.FOLLOWER_SPEED_CAP] < math.inf
        ):
            self._overridden = False
            return
        if f[kernels.FOLLOWER_MODE] in (kernels.MODE_HALT, kernels.MODE_SWEEP):
            f[kernels.FOLLOWER_MODE] = kernels.MODE_PIVOT
            f[kernels.FOLLOWER_HOLDING] = 0.0
        f[kernels.FOLLOWER_HALTED] = 0.0
        f[kernels.FOLLOWER_SPEED_CAP] = math.inf
        f[kernels.FOLLOWER_SWEEP_S] = math.inf
        f[kernels.FOLLOWER_SWEEP_LEFT] = 0.0
        f[kernels.FOLLOWER_SWEEP_DONE] = 0.0
        self._overridden = False

    def sweep(self, station_m: float, half_angle_rad: float, speed_m_s: float) -> None:
        """Creep at ``speed_m_s`` to the (unwrapped) station, stop there and turn on the spot
        to the path heading +θ, −θ and back; then drive on at that speed until :meth:`resume`."""
        f = self._f
        f[kernels.FOLLOWER_HALTED] = 0.0
        f[kernels.FOLLOWER_SPEED_CAP] = speed_m_s
        f[kernels.FOLLOWER_SWEEP_S] = station_m
        targets = kernels.FOLLOWER_SWEEP_TARGETS
        f[targets : targets + kernels.SWEEP_TURNS] = (half_angle_rad, -half_angle_rad, 0.0)
        f[kernels.FOLLOWER_SWEEP_LEFT] = kernels.SWEEP_TURNS
        f[kernels.FOLLOWER_SWEEP_DONE] = 0.0
        self._overridden = True

    @property
    def sweep_done(self) -> bool:
        """The turns of the last :meth:`sweep` are over."""
        return self._f.item(kernels.FOLLOWER_SWEEP_DONE) != 0.0

    @property
    def station_m(self) -> float:
        """The unwrapped station of the reference point now, m."""
        return self._f.item(kernels.FOLLOWER_S)

    def _next_stop(self, after: float) -> tuple[float, bool]:
        """The first stop beyond station ``after`` (unwrapped) and whether it ends the run."""
        path = self.path
        L = path.length
        stops = self._stops
        if not path.closed:
            k = bisect.bisect_right(stops, after + _S_EPS)
            return (stops[k], False) if k < len(stops) else (L, True)
        final = self._start_s + self.config.laps * L if self.config.laps > 0 else math.inf
        candidate = math.inf
        if stops:
            base, in_lap = path.lap_and_station(after)
            k = bisect.bisect_right(stops, in_lap + _S_EPS)
            candidate = base + stops[k] if k < len(stops) else base + L + stops[0]
        if final <= candidate + _S_EPS:
            return final, True
        return candidate, False

    # ------------------------------------------------------------------ state

    @property
    def mode(self) -> Mode:
        """What the follower is doing: "drive", "pivot", "finished", "halt" or "sweep"."""
        return _MODES[int(self._f[kernels.FOLLOWER_MODE])]

    @property
    def progress_m(self) -> float:
        """Distance along the path since the start (unwrapped on a closed path), m."""
        return self._f.item(kernels.FOLLOWER_PROGRESS)

    @property
    def laps_done(self) -> int:
        """Whole laps of a closed path driven since station 0."""
        return int(self.progress_m // self.path.length)

    @property
    def finished(self) -> bool:
        """Stopped at the end of the run."""
        return self._f.item(kernels.FOLLOWER_FINISHED) != 0.0

    @property
    def v_m_s(self) -> float:
        """The forward speed commanded last, m/s."""
        return self._f.item(kernels.FOLLOWER_V)

    @property
    def omega_rad_s(self) -> float:
        """The yaw rate commanded last, rad/s."""
        return self._f.item(kernels.FOLLOWER_OMEGA)

    @property
    def stalled(self) -> bool:
        """No progress for ``stall_after_s`` while not finished, at the last command."""
        return self._f.item(kernels.FOLLOWER_STALLED) != 0.0

    # ------------------------------------------------------------------ the law

    def command(self, x: float, y: float, yaw: float, dt_s: float | None = None) -> GuidanceCommand:
        """The command for the (estimated) pose x, y (m), yaw (rad); advances the progress."""
        self.steer(x, y, yaw, dt_s)
        return self.last_command()

    def steer(
        self, x: float, y: float, yaw: float, dt_s: float | None = None
    ) -> tuple[float, float]:
        """:meth:`command`'s wheel ground speeds (left, right), m/s; the rest of the command
        is kept for :meth:`last_command` (built only when asked).

        One compiled call (:func:`twin.kernels.follower_steer`), two where a corner is
        reached: the corner is cleared here in between."""
        dt = self.config.period_s if dt_s is None else dt_s
        while True:
            left, right, corner = kernels.follower_steer(
                self._f,
                self._p,
                self._segments,
                self._stations,
                self._zones,
                self._profile,
                x,
                y,
                yaw,
                dt,
            )
            if not corner:
                return left, right
            self._clear_corner()

    def _clear_corner(self) -> None:
        """Step past the corner reached: the next stop, the vertex as the point to hold while
        turning on the spot, and the turn begun there (the search from the vertex on)."""
        f = self._f
        s_clear = f.item(kernels.FOLLOWER_S_STOP)
        s_stop, final = self._next_stop(s_clear)
        hold_x, hold_y = self.path.point_at(s_clear)
        f[kernels.FOLLOWER_S_CLEAR] = s_clear
        f[kernels.FOLLOWER_S_STOP] = s_stop
        f[kernels.FOLLOWER_STOP_FINAL] = final
        f[kernels.FOLLOWER_HOLDING] = 1.0
        f[kernels.FOLLOWER_HOLD_X] = hold_x
        f[kernels.FOLLOWER_HOLD_Y] = hold_y
        f[kernels.FOLLOWER_S] = s_clear
        f[kernels.FOLLOWER_MODE] = kernels.MODE_PIVOT

    def last_command(self) -> GuidanceCommand:
        """The command of the last :meth:`steer` (or :meth:`command`)."""
        path = self.path
        state = self._f.tolist()
        s_u = state[kernels.FOLLOWER_S]
        return GuidanceCommand(
            v_m_s=state[kernels.FOLLOWER_V],
            omega_rad_s=state[kernels.FOLLOWER_OMEGA],
            left_wheel_m_s=state[kernels.FOLLOWER_LEFT],
            right_wheel_m_s=state[kernels.FOLLOWER_RIGHT],
            s_m=s_u % path.length if path.closed else s_u,
            cross_track_m=state[kernels.FOLLOWER_CROSS_TRACK],
            progress_m=state[kernels.FOLLOWER_PROGRESS],
            finished=state[kernels.FOLLOWER_FINISHED] != 0.0,
            heading_error_rad=state[kernels.FOLLOWER_HEADING_ERROR],
            lookahead_m=state[kernels.FOLLOWER_LOOKAHEAD],
            mode=_MODES[int(state[kernels.FOLLOWER_MODE])],
            stalled=state[kernels.FOLLOWER_STALLED] != 0.0,
        )
