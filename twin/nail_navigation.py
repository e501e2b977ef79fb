"""The magnetic-nail correction: the paper's section 3 (eqs. 11–12) as a weighted, gated fix.

**Reading the bar (section 3).** At every navigation step the sensor bar, a distance a ahead of
the drive axle, is read over the nails within its reach (``active_window_m``) at their *true*
positions, in the bar frame (along, lateral); :class:`~twin.magnets.NailDetector` finds where a
pass over a nail starts and ends, and the calibration turns a reading into the nail's lateral
offset Δd ≈ k*·ΔU with ΔU = U1 − U2 (eqs. 11–12, :mod:`twin.magnets`). The estimate at each
reading is kept until the pass ends, so that the fix is worked out against the estimate as it
was when the bar was over the nail.

**Which reading of a pass.** A pass along the track is read where the bar is over the nail
(along = 0), where the summed field B1 + B2 is largest for the offset read. A pass *across* the
bar, as when the vehicle turns on the spot with a nail under the bar's arc, keeps along fixed
and moves the nail along the bar: there the summed field peaks with the nail under one sensor,
at the edge of the bar's range, so the peak would read a nail right under the bar as clipped.
A pass that reads the nail well to one side and then well to the other went across the bar: the
reading taken is the one nearest the bar's centre, where ΔU = 0 means Δd = 0 whatever the along
offset, by the symmetry of the pair. Otherwise, of the readings whose summed field agrees with
the calibration at their offset (along ≈ 0), the one taken is the one whose sum is the largest
share of the calibrated sum (the peak of a pass along the track), with a small preference for
offsets near the centre. Without any such reading the peak of the sum stands (and is reported
clipped or ambiguous as it reads).

**The normalised difference (beyond the paper; the ``extended`` profile's reading).** With
``reading: normalised`` a reading gives Δd from q = ΔU/ΣU (:meth:`~twin.magnets.Calibration.
ratio_offset`), which a nail's strength does not move and which grows with the offset out to
where the summed field reaches the detection threshold: no far branch, no ambiguity. Of a pass's
readings with a strong field, the one taken is at the peak of the sum over a pass along the
track (where they all read alike), or the one nearest the bar's centre where the nail moved
across the bar (a turn on the spot): q hardly changes with the along-track offset there. R is
the bar's noise over q's slope, the floor's height through q's curve and the placement
(:class:`_ReadingVariance`).

**The fix (section 3: "the accumulated error is removed").** With the estimated heading ψ̂ at
the reading and its left normal n, the reading is matched to the surveyed nail p nearest to where
it puts the nail (within ``association_radius_m``, else ``unmatched``); the bar's centre then
lies at b = p − Δd·n, the estimate put it at b̂ = (x̂, ŷ) + a·(cos ψ̂, sin ψ̂), and the innovation
is y = (b − b̂)·n. It is weighed by :class:`~twin.fix_filter.FixFilter`: with the estimate's
covariance P carried across the path (position, heading, the gyro's unremoved drift and scale
factor), the reading's row H = [n, a, 0, 0] and its variance R, the gain is K = P·Hᵀ/S with
S = H·P·Hᵀ + R, not 1; a reading whose |y|/√S exceeds ``gate_sigmas`` is ``gated`` (reported,
not applied).

R is the bar's and the floor's: the reading noise of both channels and the ADC step through k*
(σ_ΔU² = 2·(G·σ_n)² + 2·LSB²/12, σ = k*·σ_ΔU), the calibration fit's largest residual (as a
uniform error, σ = r_max/√3), a share of Δd for the sensors' height over an uneven floor, the
nails' placement σ, and beyond eq. 12's linear range the slope of the calibration sweep at Δd
(the same ΔU noise over a flatter curve), plus the ambiguity range for a reading beyond the
unambiguous span.

**The heading fix from the chord, and what the gyro learns (beyond the paper, switchable).**
Between two fixes the travel builds the covariance of the position across the path with the
heading (e += d·φ·n): the second reading then moves the heading by K_φ·y. On a straight chord
of length L from a fresh fix that is the chord's heading error y/L, weighed by the variance of
placement and reading at its two ends over the chord's length, 2R/L², against the heading's; over
a turn on the spot it also carries the share of the scale-factor error the turn brought in, which
a chord between two points cannot. The same gain's rows for the drift β and the scale factor s
(the gyro's errors learnt at the fixes, removed from every later gyro sample by
:meth:`NailNavigation.drift_rate`) are scaled by ``drift_learning_gain``; ``heading_fix`` off
applies only the position rows (the paper's lateral correction), ``learn_scale_factor`` off
keeps s out.

**The miss watch and the line.** A map nail that the estimated bar passes within the bar's
reach and leaves by the active window without a reading is reported ``missed``; every nail
passed without a fix counts towards the line state (:mod:`twin.line_watch`), and so does σ
across the path at the bar, against the bar's reach.
"""

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import Field

from twin import kernels
from twin.fix_filter import EX, EY, HEADING, SCALE, FixFilter, FixUpdate
from twin.frozen import FrozenModel
from twin.line_watch import STANDSTILL, LineWatch
from twin.magnets import (
    BarReading,
    Calibration,
    LateralReading,
    MagnetConfig,
    NailDetector,
    NailPass,
    SensorBar,
    dipole_field_z_tesla,
)
from twin.nails import NailMap, NailMapConfig
from twin.navigation import NavigationEstimate
from twin.noise import NormalStream
from twin.snapshot import LineEvent, LineStatus, NailEvent, Pose
from twin.vehicle import VehicleTruth

DEG = math.pi / 180.0

FloatArray = npt.NDArray[np.float64]

#: Preference for readings near the bar's centre when choosing a pass's reading: a share of
#: the calibrated sum given up per linear range of offset (small beside the sum's own fall-off
#: over a pass along the track, decisive over a pass across the bar).
CENTRE_PREFERENCE = 0.05
#: A pass reads across the bar when the nail is read beyond this share of the linear range on
#: both sides of the centre.
SWEEP_SIDE_FRACTION = 0.5
#: Without a reading over the nail, one with |Δd| within this share of the linear range and a
#: summed field of at least this share of the calibrated one is taken as the nail centred.
CENTRE_WINDOW_FRACTION = 0.15
CENTRE_MIN_SUM_FRACTION = 0.7
#: The normalised difference's reading of a pass is chosen among the readings with at least
#: this share of the pass's largest summed field (within about 12 mm along of the nail).
STRONG_SUM_FRACTION = 0.8
#: A pass whose strong readings' offsets spread more than this moved across the bar, m (a pass
#: along the track spreads by the bar's noise and by the path's slant across the bar over the
#: pass, a few tenths of a millimetre to a few millimetres on the curve).
MOVING_PASS_SPAN_M = 0.005
#: A reading is matched to a map nail this many σ of the estimate's position away, where
#: that is farther than the configured association radius.
ASSOCIATION_SIGMAS = 3.0
#: The smallest turn whose gyro and encoder angles are weighed against each other, rad.
MIN_MEASURED_TURN_RAD = 0.2
#: A window's standstill: the encoders' speed and turn rate below which the vehicle is at rest,
#: m/s and rad/s (the wheel loops hold a halted vehicle to a few millimetres a second).
REST_SPEED_M_S = 0.005
REST_TURN_RATE_RAD_S = 0.01
#: How long the vehicle must have been at rest before the gyro's output is taken, s: the
#: inertial unit's output latency and the braking's last wobble are over by then.
REST_SETTLE_S = 0.3
#: A standstill not completed within this much time past its length is given up, s (the
#: vehicle did not come to rest).
STANDSTILL_GRACE_S = 5.0
#: The flattest calibration slope a table reading is weighed with, as a share of the centre's.
MIN_SLOPE_FRACTION = 0.05

#: The compiled miss watch looks up the map nails within this much more than the watch's
#: reach; the reach itself is tested in Python's own arithmetic (math.hypot) on those.
WATCH_MARGIN = 1.001

OnLost = Literal["stop", "sweep", "continue"]
ReadingMethod = Literal["difference", "normalised"]


class NailNavigationConfig(FrozenModel):
    """How nail readings are weighed, when the line counts as lost and what is done then."""

    gate_sigmas: float = Field(
        3.0,
        gt=0.0,
        le=100.0,
        description=(
            "Innovation gate: a reading further off the estimate than this many σ (estimate "
            "and reading together, Mahalanobis) is reported gated and not used."
        ),
    )
    start_position_sigma_m: float = Field(
        0.002,
        gt=0.0,
        le=1.0,
        description="1σ of the start position: the vehicle is set down on the path's start.",
    )
    start_heading_sigma_rad: float = Field(
        0.003,
        gt=0.0,
        le=1.0,
        description="1σ of the start heading, rad (set down along the first leg, ≈ 0.2°).",
    )
    gyro_bias_sigma_dps: float = Field(
        0.3,
        gt=0.0,
        le=20.0,
        description=(
            "What the navigation assumes of the gyro drift left at start-up, 1σ, °/s: the "
            "uncalibrated or warming MEMS gyro of PARAMETERS.md (0.3 °/s)."
        ),
    )
    gyro_scale_factor_sigma: float = Field(
        0.03,
        gt=0.0,
        le=0.5,
        description=(
            "What the navigation assumes of the gyro's scale-factor error, 1σ (datasheets: up "
            "to 3 %; a 5 % gyro is then within 2σ at the first turn)."
        ),
    )
    drift_change_sigma_dps: float = Field(
        0.3,
        ge=0.0,
        le=20.0,
        description=(
            "After a reading beyond the gate, the next one beyond it is taken after all if a "
            "change of the gyro drift by this much (1σ, °/s) since the last fix would explain "
            "it: a warming gyro or a fault steps the drift faster than its random walk allows, "
            "and every later reading would be refused (0: no such second look)."
        ),
    )
    gyro_bias_walk_dps_per_sqrt_s: float = Field(
        0.05,
        ge=0.0,
        le=10.0,
        description=(
            "Random walk allowed to the gyro drift, °/s per √s. The datasheets' bias instability "
            "alone is some 0.0001 °/s per √s, but a warming gyro ramps its drift and a fault "
            "steps it (the dashboard injects 0.3 °/s and 0.01 °/s²): allowing 0.07 °/s between "
            "two nails 2 s apart follows such a change within a few nails, at the price of a "
            "heading less certain between them."
        ),
    )
    heading_noise_rad_per_sqrt_s: float = Field(
        0.0005,
        ge=0.0,
        le=1.0,
        description=(
            "Wander of the heading in use, rad per √s: the gyro's angle random walk and what "
            "the heading filter takes from the odometry (assumed)."
        ),
    )
    odometry_along_sigma_m_per_sqrt_m: float = Field(
        0.002,
        ge=0.0,
        le=1.0,
        description=(
            "Odometry error along the heading, m per √m of travel: slip and the wheels' unknown "
            "diameters; a turn on the spot makes it an error across the next leg (assumed)."
        ),
    )
    odometry_across_sigma_m_per_sqrt_m: float = Field(
        0.0005,
        ge=0.0,
        le=1.0,
        description="Odometry error across the heading, m per √m of travel (sideways slip).",
    )
    learn_from_turns: bool = Field(
        True,
        description=(
            "Also weigh the gyro's angle over each turn against the encoders' (eq. 1): their "
            "difference is the gyro's scale-factor error times the angle turned (plus its drift "
            "over the turn's time), known to the encoders' own turn error. Taken while the "
            "scale factor is known worse than that, and only with the heading fix and learning "
            "on. Without it a 5 % gyro turns a 117° corner 0.1 rad wrong, and the first nail "
            "after it lies beyond the bar."
        ),
    )
    odometry_turn_sigma: float = Field(
        0.01,
        gt=0.0,
        le=1.0,
        description=(
            "Relative error of the encoders' angle of a turn: the effective track width (UMBmark "
            "E_b = 1 ± 0.01, PARAMETERS.md) and scrub on the spot."
        ),
    )
    odometry_turn_noise_rad: float = Field(
        0.003,
        ge=0.0,
        le=1.0,
        description="Absolute error of the encoders' angle of one turn, rad (slip of the wheels).",
    )
    odometry_yaw_sigma_rad_per_m: float = Field(
        0.004,
        ge=0.0,
        le=1.0,
        description=(
            "The encoders' yaw error per metre driven during a turn, rad/m: unequal wheels "
            "(E_d = 1 ± 0.002 over a 0.3 m track: 0.0067 rad/m at 2σ)."
        ),
    )
    turn_rate_threshold_rad_s: float = Field(
        0.3,
        gt=0.0,
        le=10.0,
        description="A turn is measured while the gyro turns faster than this, rad/s.",
    )
    reading: ReadingMethod = Field(
        "normalised",
        description=(
            "How a pass's reading gives the nail's offset. 'difference': eq. 12, Δd = k*·ΔU "
            "(the paper's), read off the calibration sweep beyond the linear range. "
            "'normalised' (beyond the paper): the normalised difference q = ΔU/ΣU of the "
            "channels beyond their zeros, off the sweep's table: blind to the nail's strength, "
            "half as sensitive to the floor's height, and unambiguous out to 43–58 mm "
            "(twin.magnets)."
        ),
    )
    reading_gain_sigma: float = Field(
        0.05,
        ge=0.0,
        le=1.0,
        description=(
            "Relative error of a reading's Δd: an uneven floor changes the sensors' height over "
            "the nail and so k* (a few mm at 40 mm: several per cent)."
        ),
    )
    degraded_sigma_fraction: float = Field(
        0.75,
        gt=0.0,
        le=10.0,
        description=(
            "The line is degraded when the estimate's σ across the path at the bar exceeds this "
            "share of the bar's calibrated range (about 30 mm by eq. 12, 43–58 mm by the "
            "normalised difference): at three quarters, the next nail falls beyond that range, "
            "to be read only coarsely, one time in five."
        ),
    )
    lost_sigma_fraction: float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description=(
            "The line is lost when the estimate's σ across the path at the bar exceeds this share "
            "of the bar's capture range: how far across the bar a nail is still detected (about "
            "65 mm with the default magnets), beyond which it goes by unseen."
        ),
    )
    lost_after_missed: int = Field(
        3,
        ge=1,
        le=1000,
        description="The line is lost after this many map nails in a row without a fix.",
    )
    on_lost: OnLost = Field(
        "stop",
        description=(
            "What the vehicle does when it loses the line. 'stop': brake to a standstill and "
            "raise the alarm (the line state says lost) until reset or the nail correction is "
            "switched again: what magnetic-spot AGV controllers do when they lose the guide, "
            "since a vehicle driving on without it can hit racks or people. 'sweep': creep to "
            "the next surveyed nail, stop with the bar over its station and turn on the spot "
            "±sweep_half_angle_rad, so the bar swings across the expected nail line (a real "
            "vehicle can; it finds a line lost by a few centimetres), and stop with the alarm "
            "after sweep_attempts nails without a fix. 'continue': drive on and only report it "
            "(for experiments)."
        ),
    )
    sweep_speed_m_s: float = Field(
        0.25,
        gt=0.0,
        le=2.0,
        description=(
            "Speed towards the next nail while sweeping for the line, m/s: slower than cruise so "
            "the stop at the nail is short, not so slow that the gyro's drift, which grows with "
            "time, turns the heading further between two nails."
        ),
    )
    sweep_half_angle_rad: float = Field(
        0.35,
        gt=0.0,
        le=1.2,
        description=(
            "Half angle of the turn on the spot at a nail while sweeping, rad: the bar swings "
            "±a·sin θ across the line (±51 mm at 0.35 rad with a = 0.15 m) while its along "
            "position moves by a·(1 − cos θ) (9 mm), still over the nail's field."
        ),
    )
    sweep_attempts: int = Field(
        3,
        ge=1,
        le=100,
        description="Nails swept without a fix before the vehicle stops with the alarm raised.",
    )
    window_standstill_s: float = Field(
        2.0,
        ge=0.0,
        le=60.0,
        description=(
            "When a fresh fix window opens on a switch (the correction switched on mid-run), or "
            "has its first fix (that or a search after a loss), with the heading so uncertain "
            "that the estimate's σ across the path one nail spacing ahead passes "
            "degraded_sigma_fraction of the bar's range, the vehicle stops, once per window, "
            "and weighs the gyro's output over this long at rest, s, which is its drift alone, "
            "against the encoders': a nail fixes the position, not the heading, and after a "
            "conventional drive most of the heading's error is the drift over the time driven, "
            "which the covariance carries. With the noise of heading_noise_rad_per_sqrt_s, 2 s "
            "read the drift to about 0.02 °/s. 0: drive on. Only with the heading fix on."
        ),
    )


@dataclass(slots=True)
class _BarSample:
    """The estimate at the moment of one sensor-bar reading, kept until its pass ends."""

    x: float
    y: float
    yaw: float
    odometer_m: float
    true_offset_m: float
    reading: BarReading


class NailNavigation:
    """The nail correction: the bar over the nails, the weighted fixes, the gyro errors learnt
    at them, the miss watch and the line state.

    :meth:`step` runs every navigation step in every mode (the estimate's covariance grows
    whether the nails are read or not); :meth:`update` reads the bar while the correction is
    on, :meth:`watch` checks the misses and the line at the guidance rate. Events are taken with
    :meth:`take_events` and :meth:`take_line_events`.
    """

    def __init__(
        self,
        nails: NailMapConfig,
        navigation: NailNavigationConfig,
        magnets: MagnetConfig,
        nail_map: NailMap,
        bar: SensorBar,
        read_noise: NormalStream,
        calibration: Calibration,
        enabled: bool,
    ) -> None:
        self._config = nails
        self._nav = navigation
        self._nail_map = nail_map
        self._bar = bar
        self._read_noise = read_noise
        self._calibration = calibration
        self._detector = NailDetector.from_config(magnets)
        self._bar_offset = magnets.bar_forward_offset_m
        # The nails in the floor as the compiled look-up takes them, and what it finds: at most
        # the members of one grid cell.
        self._true_cells, members = nail_map.true_grid
        if nail_map.varies:
            # The bar sees the strength and the floor's height of the nail nearest to it: the
            # look-up sets the bar's field constants to that nail's (SensorBar.over_nail).
            fields = [
                bar.field_constants(*nail_map.nail_properties(int(index)))
                for index in members[:, kernels.MEMBER_INDEX].tolist()
            ]
            members = np.column_stack((members, np.array(fields, dtype=np.float64).reshape(-1, 2)))
        self._true_members: FloatArray = np.ascontiguousarray(members)
        self._bar_params = bar.params
        self._found: FloatArray = np.zeros((max(_largest_block(self._true_cells), 1), 2))
        self._near: FloatArray = np.zeros(kernels.NEAR_STATE)
        self._near[kernels.NEAR_BAR_OFFSET] = self._bar_offset
        self._near[kernels.NEAR_REACH2] = magnets.active_window_m**2
        self._active_window = magnets.active_window_m
        self._normalised = navigation.reading == "normalised" and calibration.ratio_range_m > 0.0
        self.reach_m = (
            calibration.ratio_range_m if self._normalised else calibration.difference_range_m
        )
        self._detect_range_m = _detection_range(bar, magnets, self.reach_m)
        # A map nail counts as passed, and missed if unread, when the estimated bar comes
        # within the span where ΔU still grows (about ±30 mm): every nail that close is read,
        # by either method, while a nail the bar's centre comes near only along the track
        # (inside the arc the bar swings through in a turn on the spot) never lies under it.
        self._watch_radius_m = calibration.difference_range_m
        self._samples: dict[int, _BarSample] = {}
        self._stamp = 0
        self._watched: dict[int, bool] = {}
        # The map as the compiled miss watch looks it up, and what it finds: a little beyond
        # the watch's reach (the exact test is the watch's own), at most one cell's members.
        self._surveyed_cells, self._surveyed_members = nail_map.surveyed_grid
        self._watch_near: FloatArray = np.zeros(
            kernels.WATCH_NAILS + _largest_block(self._surveyed_cells)
        )
        self._watch_near[kernels.WATCH_BAR_OFFSET] = self._bar_offset
        self._watch_near[kernels.WATCH_REACH2] = (WATCH_MARGIN * self._watch_radius_m) ** 2
        self._bias_estimate = 0.0
        self._scale_estimate = 0.0
        self._last_fix_odometer = 0.0
        self._end_turn()
        # A turn under way when the turn watch (re)starts is not measured (:meth:`turn_step`).
        self._turn_cut = False
        self._turn_rate = navigation.turn_rate_threshold_rad_s
        self._standstill_s = navigation.window_standstill_s if nails.heading_fix else 0.0
        self._standstill_wanted = False
        self._end_standstill()
        # One standstill per window: once the drift is read, a second reads nothing new.
        self._window_stood = False
        self._drift_change_sigma = navigation.drift_change_sigma_dps * DEG
        self._suspect = False
        self._learn_turns = navigation.learn_from_turns and nails.heading_fix
        self._events: list[NailEvent] = []
        self._reading_variance = _ReadingVariance(magnets, calibration, nails, navigation)
        self.fixes = FixFilter(
            (
                navigation.start_position_sigma_m,
                navigation.start_position_sigma_m,
                navigation.start_heading_sigma_rad,
                navigation.gyro_bias_sigma_dps * DEG,
                navigation.gyro_scale_factor_sigma if nails.learn_scale_factor else 0.0,
            ),
            q_along_m2_per_m=navigation.odometry_along_sigma_m_per_sqrt_m**2,
            q_across_m2_per_m=navigation.odometry_across_sigma_m_per_sqrt_m**2,
            q_heading_rad2_per_s=navigation.heading_noise_rad_per_sqrt_s**2,
            q_bias_rad2_per_s3=(navigation.gyro_bias_walk_dps_per_sqrt_s * DEG) ** 2,
        )
        # The filter's steps and constants, for the compiled step and watch (its P is taken
        # anew).
        self._fix_steps, self._fix_constants = self.fixes.arrays()
        # Both look-ups once, of a pose that is not finite (they find nothing and change
        # nothing): this loads them with the correction, not at the first nail or watch in the
        # middle of a run.
        self._nails_under_bar(math.nan, math.nan, math.nan)
        self._bar_watch(math.nan, math.nan, math.nan)
        learn = nails.drift_learning_gain if nails.heading_fix else 0.0
        scale = learn if nails.learn_scale_factor else 0.0
        heading = 1.0 if nails.heading_fix else 0.0
        self._gains_full = np.array([1.0, 1.0, heading, learn, scale])
        self._gains_position = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
        self.line = LineWatch(
            self.reach_m,
            self._detect_range_m,
            navigation.degraded_sigma_fraction,
            navigation.lost_sigma_fraction,
            navigation.lost_after_missed,
            navigation.on_lost,
            enabled,
        )

    # ------------------------------------------------------------------------- the gyro

    def drift_rate(self, gyro_rate_rad_s: float) -> float:
        """The gyro's drift rate learnt so far at this measured rate, rad/s."""
        return self._bias_estimate + self._scale_estimate * gyro_rate_rad_s

    @property
    def learnt_bias_rad_s(self) -> float:
        return self._bias_estimate

    @property
    def learnt_scale_factor(self) -> float:
        return self._scale_estimate

    # ----------------------------------------------------------------------- switching

    def forget(self, t: float, estimate: NavigationEstimate) -> None:
        """The correction is switched off: drop what was learnt and any pass in progress; the
        gyro's errors are unknown again from here on."""
        self._bias_estimate = 0.0
        self._scale_estimate = 0.0
        self._detector.reset()
        self._samples.clear()
        self._watched.clear()
        self._end_turn()
        self._end_standstill()
        self._suspect = False
        nav = self._nav
        self.fixes.forget_gyro_errors(
            nav.gyro_bias_sigma_dps * DEG,
            nav.gyro_scale_factor_sigma if self._config.learn_scale_factor else 0.0,
        )
        self.line.switch_off(t, estimate.pose())

    def open_window(
        self,
        t: float,
        estimate: NavigationEstimate,
        reason: str,
        widen_to_m: float = 0.0,
    ) -> None:
        """A fresh fix window from the current estimate: its covariance, grown since the last
        fix (and widened to ``widen_to_m`` across the path at the bar, if that is more), is what
        the first reading is weighed against, so the first nail within the bar's reach is
        taken."""
        if widen_to_m > 0.0:
            self.fixes.widen_across(estimate.yaw, self._bar_offset, widen_to_m)
        self._detector.reset()
        self._samples.clear()
        self._watched.clear()
        self._end_turn()
        self._end_standstill()
        self._window_stood = False
        self._turn_cut = True
        self._suspect = False
        self.line.open_window(t, estimate.pose(), reason)
        # Switched on (not a search, whose widened covariance says nothing of the heading).
        if widen_to_m == 0.0 and self._next_nail_uncertain(estimate):
            self._begin_standstill()

    # ------------------------------------------------------------------------- stepping

    def step(self, distance_m: float, dt_s: float, gyro_turn_rad: float, yaw_rad: float) -> None:
        """One navigation step of the estimate: its covariance grows
        (:meth:`~twin.fix_filter.FixFilter.step`, called compiled on the filter's arrays: this
        runs at every navigation step)."""
        kernels.fix_step(
            self._fix_steps, self._fix_constants, distance_m, dt_s, gyro_turn_rad, yaw_rad
        )

    def turn_step(
        self,
        estimate: NavigationEstimate,
        distance_m: float,
        odometry_turn_rad: float,
        gyro_turn_rad: float,
        drift_removed_rad: float,
        dt_s: float,
    ) -> None:
        """One navigation step of the turn watch: while the gyro turns fast the two angles are
        summed; when the turn ends, their difference is weighed as a measurement of the gyro's
        scale factor (and drift) left: z = Σ(Δψ_g − drift removed) − Σ Δψ_odo
        = s·Δψ_g + β·T + ε, H = [0, 0, 0, T, Δψ_g]. A turn already under way when a fix window
        opens (:meth:`open_window`) is not weighed: only a whole turn is.

        While a window's standstill is wanted (:attr:`standstill_wanted`) the same angles are
        summed over the time at rest and weighed as one measurement when it is long enough."""
        if self._standstill_wanted:
            self._standstill_step(
                estimate, distance_m, odometry_turn_rad, gyro_turn_rad, drift_removed_rad, dt_s
            )
        if abs(gyro_turn_rad) > self._turn_rate * dt_s:
            self._turn_gyro += gyro_turn_rad
            self._turn_odometry += odometry_turn_rad
            self._turn_time += dt_s
            self._turn_travel += abs(distance_m)
            self._turn_drift_removed += drift_removed_rad
            return
        if self._turn_cut:
            self._turn_cut = False
            if self._turn_time > 0.0:
                # The turn was under way when the window opened (the correction switched on
                # while pivoting): its sums miss the turn's start, where the gyro's output
                # latency puts it ω·τ behind the encoders (0.3° at 70 °/s), a difference a
                # whole turn cancels and a part of one does not. Weighed as a scale-factor and
                # drift error, such a part moved the heading through its covariance with the
                # drift built up since the last fix by degrees after a conventional-mode start,
                # and shrank that covariance on no evidence.
                self._end_turn()
                return
        if self._turn_time == 0.0:
            return
        turned = self._turn_gyro
        innovation = turned - self._turn_drift_removed - self._turn_odometry
        duration = self._turn_time
        travel = self._turn_travel
        self._end_turn()
        if not self._learn_turns or abs(turned) < MIN_MEASURED_TURN_RAD:
            return
        nav = self._nav
        fixes = self.fixes
        # The encoders teach the scale factor only while it is known worse than their own
        # turn error: repeated turns share that error (the same track width every time).
        if fixes.sigma(SCALE) <= nav.odometry_turn_sigma:
            return
        variance = (
            (nav.odometry_turn_sigma * turned) ** 2
            + nav.odometry_turn_noise_rad**2
            + (nav.odometry_yaw_sigma_rad_per_m * travel) ** 2
        )
        self._weigh_gyro_angle(estimate, duration, turned, innovation, variance)

    @property
    def standstill_wanted(self) -> bool:
        """A fresh window (switched on, or its first fix) left the heading uncertain: the
        vehicle is to stop, so that the gyro's drift is read at rest (``window_standstill_s``)."""
        return self._standstill_wanted

    def _next_nail_uncertain(self, estimate: NavigationEstimate) -> bool:
        """The estimate's σ across the path one nail spacing ahead of the bar, where the next
        nail will be read as far as the estimate knows its heading now, is beyond the degraded
        bound: a standstill is wanted (with ``window_standstill_s`` set, once per window)."""
        if self._standstill_s <= 0.0 or self._window_stood:
            return False
        lever = self._bar_offset + self._config.spacing_m
        ahead = math.sqrt(max(self.fixes.across_variance(estimate.yaw, lever), 0.0))
        return ahead > self.line.degraded_by_sigma_m

    def _begin_standstill(self) -> None:
        self._end_standstill()
        self._standstill_wanted = True
        self._window_stood = True
        self.line.response = STANDSTILL

    def _end_standstill(self) -> None:
        """No standstill (any more): its sums cleared, and a response that was the
        standstill's is over."""
        if self._standstill_wanted and self.line.response == STANDSTILL:
            self.line.response = "none"
        self._standstill_wanted = False
        self._still_gyro = self._still_odometry = self._still_drift_removed = 0.0
        self._still_time = self._still_travel = self._rest_time = self._waited = 0.0

    def _standstill_step(
        self,
        estimate: NavigationEstimate,
        distance_m: float,
        odometry_turn_rad: float,
        gyro_turn_rad: float,
        drift_removed_rad: float,
        dt_s: float,
    ) -> None:
        """One navigation step of a window's standstill: at rest and settled, the gyro's and
        the encoders' angles are summed; after ``window_standstill_s`` of them their difference
        is weighed as the turn's is, z = Σ(Δψ_g − drift removed) − Σ Δψ_odo = β·T + s·Δψ_g + ε,
        with ε's variance the heading's wander over T and the encoders' yaw over the travel."""
        self._waited += dt_s
        at_rest = (
            abs(distance_m) <= REST_SPEED_M_S * dt_s
            and abs(odometry_turn_rad) <= REST_TURN_RATE_RAD_S * dt_s
        )
        self._rest_time = self._rest_time + dt_s if at_rest else 0.0
        if self._rest_time > REST_SETTLE_S:
            self._still_gyro += gyro_turn_rad
            self._still_odometry += odometry_turn_rad
            self._still_drift_removed += drift_removed_rad
            self._still_travel += abs(distance_m)
            self._still_time += dt_s
        if self._still_time < self._standstill_s:
            if self._waited > self._standstill_s + REST_SETTLE_S + STANDSTILL_GRACE_S:
                self._end_standstill()
            return
        nav = self._nav
        duration = self._still_time
        turned = self._still_gyro
        innovation = turned - self._still_drift_removed - self._still_odometry
        variance = (nav.heading_noise_rad_per_sqrt_s**2) * duration + (
            nav.odometry_yaw_sigma_rad_per_m * self._still_travel
        ) ** 2
        self._end_standstill()
        self._weigh_gyro_angle(estimate, duration, turned, innovation, variance)

    def _weigh_gyro_angle(
        self,
        estimate: NavigationEstimate,
        duration_s: float,
        gyro_turn_rad: float,
        innovation_rad: float,
        variance_rad2: float,
    ) -> None:
        """Weigh the gyro's angle over ``duration_s`` against the encoders' (a turn, or a
        standstill): z = s·Δψ_g + β·T + ε, H = [0, 0, 0, T, Δψ_g]."""
        h = np.array([0.0, 0.0, 0.0, duration_s, gyro_turn_rad])
        result = self.fixes.update(
            h, innovation_rad, variance_rad2, self._nav.gate_sigmas, self._gains_full
        )
        if result.applied:
            self._apply(result, estimate)

    def _end_turn(self) -> None:
        self._turn_gyro = self._turn_odometry = self._turn_time = 0.0
        self._turn_travel = self._turn_drift_removed = 0.0

    def _apply(self, result: FixUpdate, estimate: NavigationEstimate) -> float:
        """Correct the estimate and the gyro errors learnt by an applied update (every state
        the gain moved: the covariance has been updated as if it were); the change made to
        the heading in use."""
        dx, dy, dheading, dbias, dscale = result.correction
        estimate.x += dx
        estimate.y += dy
        heading_correction = estimate.fix_heading(dheading) if dheading != 0.0 else 0.0
        self._bias_estimate += dbias
        self._scale_estimate += dscale
        return heading_correction

    def update(
        self,
        t: float,
        truth: VehicleTruth,
        estimate: NavigationEstimate,
        odometer_m: float,
    ) -> None:
        """Read the bar at the true pose; at the end of a pass, weigh it and fix ``estimate``.

        The nails within the bar's reach at the true pose are looked up in one compiled call
        (:func:`twin.kernels.nails_under_bar`): their (along, lateral) in the bar frame are the
        first rows of ``_found``, the lateral offset of the nearest (NaN without any) and the
        index of the nearest by :meth:`~twin.nails.NailMap.nail_under` (−1 without any) are in
        ``_near``, and the bar's field constants are that nail's."""
        x, y, yaw = truth.xy_yaw
        count = self._nails_under_bar(x, y, yaw)
        detector = self._detector
        if count <= 0:
            if count < 0:
                raise ValueError(f"the true pose is not finite: ({x}, {y}, {yaw})")
            finished = detector.flush()
            if finished is not None:
                self._on_pass(finished, t, estimate)
            return
        bar = self._bar
        noise = self._read_noise
        total = bar.sample_near(self._found, count, noise.next(), noise.next())
        self._stamp += 1
        in_pass = detector.in_pass
        if not in_pass and not detector.starts_pass(total):
            # Outside a pass a reading that starts none is neither kept nor looked at again.
            return
        reading = bar.last_reading()
        stamp = self._stamp
        finished = detector.update(reading, float(stamp))
        # A reading is kept while a pass lasts: the one that starts it, those within it and
        # the one that ends it (outside a pass nothing is kept).
        if in_pass or detector.in_pass:
            self._samples[stamp] = _BarSample(
                estimate.x,
                estimate.y,
                estimate.yaw,
                odometer_m,
                self._near.item(kernels.NEAR_LATERAL),
                reading,
            )
        if finished is not None:
            self._on_pass(finished, t, estimate)

    def _nails_under_bar(self, x: float, y: float, yaw: float) -> int:
        """The true nails under the bar at a pose (:func:`twin.kernels.nails_under_bar`, into
        ``_found`` and ``_near``): how many, −1 for a pose that is not finite."""
        return kernels.nails_under_bar(
            self._found,
            self._near,
            self._true_cells,
            self._true_members,
            self._bar_params,
            x,
            y,
            yaw,
        )

    def _bar_watch(self, x: float, y: float, yaw: float) -> tuple[float, int]:
        """σ_c's variance at an estimated pose and how many map nails are near the bar there,
        listed in ``_watch_near`` (:func:`twin.kernels.bar_watch`)."""
        return kernels.bar_watch(
            self._watch_near,
            self.fixes.P,
            self._fix_steps,
            self._fix_constants,
            self._surveyed_cells,
            self._surveyed_members,
            x,
            y,
            yaw,
        )

    def watch(self, t: float, estimate: NavigationEstimate, enabled: bool) -> None:
        """At the guidance rate: the covariance brought up to date, the misses (while the
        correction is on) and the line state."""
        line = self.line
        # One compiled call: σ_c's variance and the map nails the estimated bar is near
        # (:func:`twin.kernels.bar_watch`).
        variance, near = self._bar_watch(estimate.x, estimate.y, estimate.yaw)
        # max(variance, 0) written out (the same pick): this runs at every guidance step.
        line.cross_sigma_m = math.sqrt(0 if variance < 0 else variance)
        if not enabled:
            return
        if near or (self._watched and not self._detector.in_pass):
            self._watch_for_misses(t, estimate, near)
        line.judge(t, estimate.pose)

    @property
    def capture_range_m(self) -> float:
        """How far across the bar a nail is still detected, m."""
        return self._detect_range_m

    def line_status(self) -> LineStatus:
        return self.line.status()

    def take_events(self) -> tuple[NailEvent, ...]:
        """The nail events since the last call."""
        events = tuple(self._events)
        self._events.clear()
        return events

    def take_line_events(self) -> tuple[LineEvent, ...]:
        """The line-state changes since the last call."""
        return self.line.take_events()

    # --------------------------------------------------------------------- the reading

    def _choose_reading(self, nail_pass: NailPass) -> tuple[_BarSample, LateralReading] | None:
        """The reading of a pass to fix by: over the nail along the track, or at the bar's
        centre across it (see the module's docstring); the peak of the sum without either.
        With the normalised difference see :meth:`_normalised_reading`."""
        calibration = self._calibration
        if self._normalised:
            return self._normalised_reading(nail_pass)
        readings = [
            (sample, calibration.lateral_offset(sample.reading))
            for sample in self._samples.values()
        ]
        across = self._across_centre(readings)
        if across is not None:
            return across
        best: tuple[float, _BarSample, LateralReading] | None = None
        for sample, lateral in readings:
            if not lateral.in_range:
                continue
            expected = calibration.expected_sum_gauss(lateral.delta_d_m)
            if expected <= 0.0:
                continue
            score = (
                sample.reading.sum_gauss / expected
                - CENTRE_PREFERENCE * abs(lateral.delta_d_m) / calibration.linear_range_m
            )
            if best is None or score > best[0]:
                best = (score, sample, lateral)
        if best is not None:
            return best[1], best[2]
        centred = self._centred(readings)
        if centred is not None:
            return centred
        peak = self._samples.get(int(nail_pass.stamp))
        if peak is None:
            return None
        return peak, calibration.lateral_offset(nail_pass.reading)

    def _normalised_reading(self, nail_pass: NailPass) -> tuple[_BarSample, LateralReading] | None:
        """The reading of a pass by the normalised difference, of those within its table with
        at least ``STRONG_SUM_FRACTION`` of the pass's largest summed field: where the offsets
        they read agree within ``MOVING_PASS_SPAN_M`` (a pass along the track), the one at the
        peak of the sum (the bar over the nail, the least noise in q); where the nail moved
        across the bar during the pass (a turn on the spot, an oblique pass), the one read
        nearest the bar's centre, where q's slope is steepest and the along-track offset moves
        it least (under 0.5 mm within ±25 mm at 20 mm along). The peak of the sum, as read,
        without any within the table."""
        calibration = self._calibration
        samples = self._samples
        peak = samples.get(int(nail_pass.stamp))
        strongest = max((sample.reading.sum_gauss for sample in samples.values()), default=0.0)
        strong = [
            (sample, lateral)
            for sample in samples.values()
            if sample.reading.sum_gauss >= STRONG_SUM_FRACTION * strongest
            for lateral in [calibration.ratio_offset(sample.reading)]
            if lateral.in_range
        ]
        if strong:
            offsets = [lateral.delta_d_m for _sample, lateral in strong]
            if max(offsets) - min(offsets) > MOVING_PASS_SPAN_M:
                return min(strong, key=lambda item: abs(item[1].delta_d_m))
            return max(strong, key=lambda item: item[0].reading.sum_gauss)
        if peak is None:
            return None
        return peak, calibration.ratio_offset(peak.reading)

    def _across_centre(
        self, readings: list[tuple[_BarSample, LateralReading]]
    ) -> tuple[_BarSample, LateralReading] | None:
        """For a pass across the bar (the nail read well to one side, then well to the other):
        the reading nearest the bar's centre, where ΔU = 0 says Δd = 0 whatever the along
        offset (by the pair's symmetry); None for a pass along the track."""
        edge = SWEEP_SIDE_FRACTION * self._calibration.linear_range_m
        unclipped = [(s, r) for s, r in readings if not s.reading.clipped]
        if not (
            any(r.delta_d_m > edge for _s, r in unclipped)
            and any(r.delta_d_m < -edge for _s, r in unclipped)
        ):
            return None
        sample, lateral = min(unclipped, key=lambda item: abs(item[1].delta_d_m))
        return sample, LateralReading(delta_d_m=lateral.delta_d_m, clipped=False, in_range=True)

    def _centred(
        self, readings: list[tuple[_BarSample, LateralReading]]
    ) -> tuple[_BarSample, LateralReading] | None:
        """Without a reading over the nail: one with the nail at the bar's centre line, its
        field still strong (the bar a little before or past it, as at the end of a turn on the
        spot that stops short of the nail). ΔU = 0 there whatever the along offset; a weaker
        field only scales a small Δd down a little."""
        calibration = self._calibration
        window = CENTRE_WINDOW_FRACTION * calibration.linear_range_m
        best: tuple[_BarSample, LateralReading] | None = None
        for sample, lateral in readings:
            d = lateral.delta_d_m
            if sample.reading.clipped or abs(d) > window:
                continue
            if sample.reading.sum_gauss < CENTRE_MIN_SUM_FRACTION * calibration.expected_sum_gauss(
                d
            ):
                continue
            if best is None or abs(d) < abs(best[1].delta_d_m):
                best = (sample, lateral)
        if best is None:
            return None
        sample, lateral = best
        return sample, LateralReading(delta_d_m=lateral.delta_d_m, clipped=False, in_range=True)

    def _on_pass(self, nail_pass: NailPass, t: float, estimate: NavigationEstimate) -> None:
        """Match the pass's reading to a map nail and weigh it as a fix of the estimate."""
        chosen = self._choose_reading(nail_pass)
        self._samples.clear()
        if chosen is None:
            return
        sample, lateral = chosen
        c = math.cos(sample.yaw)
        s = math.sin(sample.yaw)
        a = self._bar_offset
        est_bar_x = sample.x + a * c
        est_bar_y = sample.y + a * s
        usable = lateral.usable_delta_d_m
        delta_d = usable if math.isfinite(usable) else lateral.delta_d_m
        nail_id, distance = self._nail_map.nearest_surveyed(
            est_bar_x - delta_d * s, est_bar_y + delta_d * c
        )
        before = estimate.pose()
        line = self.line
        fixes = self.fixes
        # As far as the estimate may be off (a fresh fix window's, say), but never so far
        # that the next nail along could be taken for this one.
        radius = min(
            max(
                self._config.association_radius_m,
                ASSOCIATION_SIGMAS * math.hypot(fixes.sigma(EX), fixes.sigma(EY)),
            ),
            0.5 * self._config.spacing_m,
        )
        if nail_id < 0 or distance > radius:
            self._event(
                t, "unmatched", -1, math.nan, math.nan, lateral.delta_d_m, before, estimate, sample
            )
            line.passed_without_fix(t, before, "unmatched")
            return
        nail_x, nail_y = self._nail_map.surveyed_position(nail_id)
        # Marked read whether or not the miss watch has it yet: a nail read before the estimate
        # came within the bar's reach of it (an estimate off by more than the reach, as a fresh
        # window's may be) is brought within reach by its own fix, and would otherwise be
        # watched from there and reported missed.
        self._watched[nail_id] = True
        kind = "ambiguous" if lateral.ambiguous else "read"
        if math.isfinite(usable) and self._normalised:
            variance = self._reading_variance.normalised(delta_d, sample.reading)
        elif math.isfinite(usable):
            variance = self._reading_variance(lateral, delta_d)
        else:
            # Beyond the bar's range the reading still says on which side the nail lies and
            # that it is further out than eq. 12's line reaches, but still close enough to be
            # detected: a coarse fix, uniform over that span.
            kind = "clipped"
            near = max(abs(lateral.delta_d_m), self._calibration.linear_range_m)
            far = max(self._detect_range_m, near)
            delta_d = math.copysign(0.5 * (near + far), lateral.delta_d_m)
            variance = (far - near) ** 2 / 12.0 + self._reading_variance.placement_var
        # The bar's centre lies Δd to the right of the nail: bar = nail − Δd·left, left = (−s, c).
        bar_x = nail_x + delta_d * s
        bar_y = nail_y - delta_d * c
        innovation = (bar_x - est_bar_x) * -s + (bar_y - est_bar_y) * c
        gap = self._config.heading_fix_gap_m
        gains = (
            self._gains_full
            if sample.odometer_m - self._last_fix_odometer <= gap
            else self._gains_position
        )
        result = fixes.update(
            fixes.across_row(sample.yaw, a),
            innovation,
            variance,
            self._nav.gate_sigmas,
            gains,
            self._drift_change_sigma if gains is self._gains_full else 0.0,
            # After a reading beyond the gate, a changed drift is weighed even against one
            # within it (a coarse reading far off, with a large variance of its own).
            drift_change_suspected=self._suspect,
        )
        self._suspect = not result.applied
        weighed = (t, kind, nail_id, nail_x, nail_y, delta_d, before, estimate, sample, result)
        if not result.applied:
            self._event(*weighed, variance)
            line.passed_without_fix(t, before, "gated")
            return
        dx, dy = result.correction[:2]
        heading_correction = self._apply(result, estimate)
        fixes.mark_fix()
        self._last_fix_odometer = sample.odometer_m
        line.cross_sigma_m = math.sqrt(max(fixes.across_variance(estimate.yaw, a), 0.0))
        self._event(
            *weighed,
            variance,
            correction=dx * -s + dy * c,
            heading_correction=heading_correction,
        )
        line.fixed(t, estimate.pose())
        if self._standstill_wanted:
            line.response = STANDSTILL  # a nail read while braking for it does not end it
        elif line.window_open and self._next_nail_uncertain(estimate):
            self._begin_standstill()

    # ----------------------------------------------------------------------- the misses

    def _watch_for_misses(self, t: float, estimate: NavigationEstimate, count: int) -> None:
        """Report a map nail that the estimated bar passed within the bar's reach without a
        reading (a nail it passes further off could not be read even on the estimate's line);
        the ``count`` nails near the estimated bar are those :meth:`watch` has just looked up."""
        watched = self._watched
        near = self._watch_near
        c = math.cos(estimate.yaw)
        s = math.sin(estimate.yaw)
        bar_x = estimate.x + self._bar_offset * c
        bar_y = estimate.y + self._bar_offset * s
        reach = self._watch_radius_m
        leave = self._active_window
        nail_map = self._nail_map
        for row in range(kernels.WATCH_NAILS, kernels.WATCH_NAILS + count):
            nail_id = int(near[row])
            if nail_id not in watched:
                nx, ny = nail_map.surveyed_position(nail_id)
                if math.hypot(nx - bar_x, ny - bar_y) < reach:
                    watched[nail_id] = False
        if not watched or self._detector.in_pass:
            return
        for nail_id in list(watched):
            nx, ny = nail_map.surveyed_position(nail_id)
            # pop() only once the bar has left the nail's field: its value says whether the
            # nail was read.
            if math.hypot(nx - bar_x, ny - bar_y) > leave and not watched.pop(nail_id):
                pose = estimate.pose()
                self._events.append(
                    NailEvent(
                        t_s=t,
                        kind="missed",
                        nail_id=nail_id,
                        nail_x_m=nx,
                        nail_y_m=ny,
                        delta_d_m=math.nan,
                        correction_m=0.0,
                        heading_correction_rad=0.0,
                        estimate_before=pose,
                        estimate_after=pose,
                        true_bar_offset_m=math.nan,
                        cross_sigma_m=self.line.cross_sigma_m,
                        heading_sigma_rad=self.fixes.sigma(HEADING),
                    )
                )
                self.line.passed_without_fix(t, pose, "missed")

    def _event(
        self,
        t: float,
        kind: str,
        nail_id: int,
        nail_x: float,
        nail_y: float,
        delta_d: float,
        before: Pose,
        estimate: NavigationEstimate,
        sample: _BarSample,
        result: FixUpdate | None = None,
        reading_variance: float = 0.0,
        correction: float = 0.0,
        heading_correction: float = 0.0,
    ) -> None:
        fixes = self.fixes
        self._events.append(
            NailEvent(
                t_s=t,
                kind=kind,
                nail_id=nail_id,
                nail_x_m=nail_x,
                nail_y_m=nail_y,
                delta_d_m=delta_d,
                correction_m=correction,
                heading_correction_rad=heading_correction,
                estimate_before=before,
                estimate_after=estimate.pose(),
                true_bar_offset_m=sample.true_offset_m,
                decision="unused" if result is None else "applied" if result.applied else "gated",
                innovation_m=0.0 if result is None else result.innovation,
                innovation_sigma_m=0.0 if result is None else result.sigma,
                reading_sigma_m=0.0 if result is None else math.sqrt(reading_variance),
                cross_sigma_m=math.sqrt(
                    max(fixes.across_variance(estimate.yaw, self._bar_offset), 0.0)
                ),
                heading_sigma_rad=fixes.sigma(HEADING),
            )
        )


class _ReadingVariance:
    """R of a reading: bar noise and ADC step through k*, the calibration's residual, the
    nails' placement, the error of k* and of the sweep's table for the nail and the floor as
    they are, and beyond the linear range the sweep's slope.

    R is the sum of

    - the ΔU noise through k*: σ_ΔU² = 2·G²·(σ_n² + σ_w²) + 2·LSB²/12 (the read noise and the
      drives' interference of both channels, and the ADC step), (k*·σ_ΔU)²;
    - the calibration fit's largest residual as a uniform error, r_max²/3;
    - the nails' placement, σ_p²;
    - the error of k* and of the sweep's table for a nail and a floor that are not the bench's:
      the larger of (``reading_gain_sigma``·Δd)² (the gain error the navigation assumes of
      every reading) and σ_table²(Δd), below, derived from the budget's tolerances;
    - for a table reading (beyond the linear range, read off the calibration sweep) the ΔU
      noise over the sweep's flatter slope, (σ_ΔU / |dΔU/dd|)², and for an ambiguous one the
      ambiguity range.

    **σ_table.** Eq. 12's line and the sweep's table are ΔU_0(d), the bench nail (moment m) at
    the nominal height h_0; a nail in the floor has ΔU(d; m·(1 + ε), h_0 + δh) with
    ε ~ N(0, σ_m²) (the nails' strength tolerance, ``strength_sigma``) and δh ~ N(0, σ_h²) (the
    floor's height at the nail, ``floor_height_sigma_m``), and a reading d_r = ΔU_0⁻¹(ΔU) comes
    from the true offset d_t that solves ΔU(d_t; ε, δh) = ΔU_0(d_r). Near the centre that is
    k*'s error: ΔU ∝ m·(1 + ε) and, for a dipole at h ≈ 45 mm, ∝ h⁻³ or steeper, so
    d_t/d_r ≈ 1 − ε + 3·δh/h (about 13 % per 2 mm). Towards the differential's extremum (31 mm)
    the curve flattens and the same few per cent of ΔU move d_t by centimetres: with the
    sensors 2 mm higher the extremum's ΔU is reached by no nail, and one at 30.8 mm reads
    21.8 mm. Each source is taken at ±1σ alone (the other
    nominal), d_t solved on the monotonic side of its curve (at its extremum where the reading
    is beyond what that curve reaches), and the half-spreads add in quadrature:

        σ_table²(d_r) = ((d_t(+σ_h) − d_t(−σ_h)) / 2)² + ((d_t(+σ_m) − d_t(−σ_m)) / 2)²

    (0.6 mm at 5 mm, 1.3 mm at 10 mm, 3.0 mm at 18 mm, 6.0 mm at 23 mm with the realistic
    budget's 2 mm and 2 %), computed once on a grid of |d_r| from the bar's own dipole model (the
    sensors' spacing and depth, :mod:`twin.magnets`) and interpolated. The ideal budget
    (identical nails, a flat floor) gives 0, leaving ``reading_gain_sigma`` alone.

    **The normalised difference** (:meth:`normalised`). q = ΔU/ΣU, both beyond the channels'
    zeros (:meth:`~twin.magnets.Calibration.normalised_difference`); the
    two channels' noises are alike and independent, so ΔU's and ΣU's are uncorrelated, each of
    variance σ_ΔU², and σ_q² = σ_ΔU²·(1 + q²)/ΣU². R is the nails' placement σ_p², the noise
    over the table's slope (σ_q/|dq/dd|)², and the larger of (``reading_gain_sigma``·Δd)² and
    σ_table²(Δd) worked out as above on q's curve: the strength cancels in q, the floor's
    height does not (0.4 mm at 5 mm, 1.7 mm at 20 mm, 2.8 mm at 35 mm, 1.4 mm at 55 mm with
    2 mm).
    """

    __slots__ = (
        "_ambiguous_var",
        "_base_var",
        "_calibration",
        "_centre_slope",
        "_du_noise",
        "_gain_var",
        "_offsets",
        "_ratio_centre_slope",
        "_ratio_offsets",
        "_ratio_slopes",
        "_ratio_table_offsets",
        "_ratio_table_var",
        "_slopes",
        "_table_offsets",
        "_table_var",
        "placement_var",
    )

    def __init__(
        self,
        magnets: MagnetConfig,
        calibration: Calibration,
        nails: NailMapConfig,
        navigation: NailNavigationConfig,
    ) -> None:
        g = magnets.output_v_per_gauss
        lsb = magnets.adc_lsb_v
        self._du_noise = math.sqrt(
            2.0 * g * g * (magnets.noise_sigma_gauss**2 + magnets.drive_noise_gauss**2)
            + 2.0 * lsb * lsb / 12.0
        )
        k = abs(calibration.k_star_m_per_v)
        self._base_var = (
            (k * self._du_noise) ** 2
            + calibration.max_residual_m**2 / 3.0
            + nails.placement_sigma_m**2
        )
        self._gain_var = navigation.reading_gain_sigma**2
        self._centre_slope = 1.0 / k if k > 0.0 else 1.0
        self._offsets, self._slopes = _slope_table(
            calibration.sweep_offsets_m, calibration.sweep_delta_u_v, self._centre_slope
        )
        self.placement_var = nails.placement_sigma_m**2
        span = calibration.table_range_m - calibration.unambiguous_range_m
        self._ambiguous_var = max(span, 0.0) ** 2
        self._table_offsets, self._table_var = _table_error_variance(
            magnets, nails.strength_sigma, nails.floor_height_sigma_m
        )
        self._calibration = calibration
        self._ratio_offsets, self._ratio_slopes = _slope_table(
            calibration.ratio_offsets_m, calibration.ratio_values, 1.0
        )
        self._ratio_centre_slope = float(np.interp(0.0, self._ratio_offsets, self._ratio_slopes))
        self._ratio_table_offsets, self._ratio_table_var = _table_error_variance(
            magnets, nails.strength_sigma, nails.floor_height_sigma_m, normalised=True
        )

    def table_error_sigma_m(self, delta_d_m: float) -> float:
        """σ_table of a table reading at ``delta_d_m`` (see the class's docstring), m."""
        return math.sqrt(float(np.interp(abs(delta_d_m), self._table_offsets, self._table_var)))

    def normalised(self, delta_d_m: float, reading: BarReading) -> float:
        """R of a reading of the normalised difference at ``delta_d_m`` (within its table)."""
        q, total = self._calibration.normalised_difference(reading)
        slope = max(
            float(np.interp(delta_d_m, self._ratio_offsets, self._ratio_slopes)),
            MIN_SLOPE_FRACTION * self._ratio_centre_slope,
        )
        noise = self._du_noise * math.sqrt(1.0 + q * q) / max(total, self._du_noise)
        table_var = float(
            np.interp(abs(delta_d_m), self._ratio_table_offsets, self._ratio_table_var)
        )
        gain_var = self._gain_var * delta_d_m * delta_d_m
        return self.placement_var + (noise / slope) ** 2 + max(gain_var, table_var)

    def __call__(self, lateral: LateralReading, delta_d_m: float) -> float:
        gain_var = self._gain_var * delta_d_m * delta_d_m
        table_var = float(np.interp(abs(delta_d_m), self._table_offsets, self._table_var))
        variance = self._base_var + max(gain_var, table_var)
        if not lateral.in_range:
            # A table reading: the same ΔU noise over the sweep's flatter slope.
            slope = float(np.interp(delta_d_m, self._offsets, self._slopes))
            slope = max(slope, MIN_SLOPE_FRACTION * self._centre_slope)
            variance += (self._du_noise / slope) ** 2
            if lateral.ambiguous:
                variance += self._ambiguous_var
        return variance


def _slope_table(
    offsets_m: tuple[float, ...], values: tuple[float, ...], fallback: float
) -> tuple[FloatArray, FloatArray]:
    """A calibration curve's offsets and its slope |d value / d offset| at each, to interpolate;
    ``fallback`` everywhere for a curve of fewer than three points."""
    offsets = np.asarray(offsets_m, dtype=float)
    if offsets.size < 3:
        return np.array([-1.0, 1.0]), np.full(2, fallback)
    return offsets, np.abs(np.gradient(np.asarray(values, dtype=float), offsets))


#: The grid of |Δd| the table's error is computed on, m (to beyond the differential's extremum).
TABLE_ERROR_GRID_M = np.linspace(0.0, 0.06, 601)


def _table_error_variance(
    magnets: MagnetConfig,
    strength_sigma: float,
    height_sigma_m: float,
    normalised: bool = False,
) -> tuple[FloatArray, FloatArray]:
    """σ_table² of a table reading on a grid of |Δd| (:class:`_ReadingVariance`): the grid, up
    to the nominal curve's extremum, and the variance at each point, m²; of ΔU, or with
    ``normalised`` of q = ΔU/ΣU."""

    def delta_u(d: FloatArray, moment_scale: float, height_offset_m: float) -> FloatArray:
        depth = magnets.dipole_depth_m + height_offset_m
        left, right = magnets.sensor_lateral_m
        moment = magnets.moment_am2 * moment_scale
        b1 = dipole_field_z_tesla(0.0, d - left, depth, moment)
        b2 = dipole_field_z_tesla(0.0, d - right, depth, moment)
        if normalised:
            return np.asarray((b1 - b2) / (b1 + b2), dtype=float)
        return np.asarray(b1 - b2, dtype=float)

    grid = TABLE_ERROR_GRID_M
    nominal = delta_u(grid, 1.0, 0.0)
    top = int(np.argmax(nominal))
    offsets = grid[: top + 1]
    readings = nominal[: top + 1]

    def true_offsets(moment_scale: float, height_offset_m: float) -> FloatArray:
        # The true offsets whose ΔU on this nail's curve is the table's at each reading; the
        # curve's extremum where the reading is beyond what it reaches.
        curve = delta_u(grid, moment_scale, height_offset_m)
        peak = int(np.argmax(curve))
        return np.asarray(np.interp(readings, curve[: peak + 1], grid[: peak + 1]), dtype=float)

    variance = np.zeros(offsets.size)
    if strength_sigma > 0.0:
        spread = true_offsets(1.0 - strength_sigma, 0.0) - true_offsets(1.0 + strength_sigma, 0.0)
        variance += (0.5 * spread) ** 2
    if height_sigma_m > 0.0:
        spread = true_offsets(1.0, height_sigma_m) - true_offsets(1.0, -height_sigma_m)
        variance += (0.5 * spread) ** 2
    return offsets, variance


def _largest_block(cells: npt.NDArray[np.int64]) -> int:
    """The most members any cell of a nail grid has (:func:`twin.kernels.grid_block`)."""
    if cells.shape[0] < 2:
        return 0
    return int(np.max(np.diff(cells[:, kernels.GRID_FIRST])))


def _detection_range(bar: SensorBar, magnets: MagnetConfig, start_m: float) -> float:
    """How far across the bar a nail is still detected (its summed field above the detection
    threshold with the bar over it), m: the far edge of what a clipped reading can mean."""
    step = 0.0005
    offset = start_m
    while offset < 0.5:
        fields = bar.true_fields_gauss(np.array([[0.0, offset + step]]))
        if float(fields.sum()) < magnets.detection_threshold_gauss:
            break
        offset += step
    return offset
