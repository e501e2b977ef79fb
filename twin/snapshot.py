"""What the twin tells the world after a step: truth, dead reckoning and estimate side by side.

Plain frozen dataclasses: the twin builds them, the server turns them into JSON schemas.
"""

from dataclasses import dataclass

from twin.metrics import Metrics
from twin.records import slot_init


@slot_init
@dataclass(frozen=True, slots=True)
class Pose:
    """A pose on the floor: metres, yaw in radians counter-clockwise from +x (wrapped)."""

    x_m: float
    y_m: float
    yaw_rad: float


@slot_init
@dataclass(frozen=True, slots=True)
class WheelState:
    """One drive wheel: what the speed loop asked, what the encoder saw, what the wheel did."""

    setpoint_rad_s: float
    measured_rad_s: float
    true_rad_s: float
    voltage_v: float
    current_a: float
    kp: float
    ki: float
    kd: float


@slot_init
@dataclass(frozen=True, slots=True)
class FilterState:
    """The heading filter's diagnostics at its last step."""

    heading_rad: float
    drift_rad: float
    innovation_rad: float
    innovation_variance_rad2: float
    p_heading_rad2: float
    p_cross_rad2: float
    p_drift_rad2: float


@slot_init
@dataclass(frozen=True, slots=True)
class NailEvent:
    """One pass of the sensor bar over a nail.

    ``kind``: ``read`` (a reading within the bar's range), ``ambiguous`` (eq. 12's reading
    only: read beyond the sensor pair's unambiguous range, where a nail farther out would read
    alike: the bar is near the edge of its reach), ``clipped`` (a channel clipped or the offset lay outside the
    calibrated range: weighed as a coarse fix, the nail on the side read and somewhere between
    the calibrated range and the bar's detection range, with the variance of that span),
    ``unmatched`` (no map nail near where it was read), or ``missed`` (the estimate passed a
    map nail and the bar read nothing). ``delta_d_m`` is the
    measured lateral offset of the nail in the bar frame (eq. 12, or the normalised
    difference with ``nail_navigation.reading`` normalised; positive to the left);
    ``correction_m`` the shift of the position estimate across the path and
    ``heading_correction_rad`` the heading fix, both zero when nothing was applied.

    A reading that could be used is weighed against the estimate (:mod:`twin.fix_filter`):
    ``decision`` is ``applied`` (within the gate, the estimate corrected by the Kalman gain),
    ``gated`` (its innovation beyond the gate: not used, the estimate untouched) or ``unused``
    (nothing to weigh: unmatched, missed). ``read``, ``ambiguous`` and ``clipped`` readings are
    each ``applied`` or ``gated``. ``innovation_m`` is how far across the
    heading the reading puts the bar from where the estimate had it, ``innovation_sigma_m``
    the σ expected of that (estimate and reading together), ``reading_sigma_m`` the reading's
    own part of it, √R (the bar, its calibration, the floor and the nail's placement), all
    zero when unused; ``cross_sigma_m`` and ``heading_sigma_rad`` are the estimate's 1σ across the heading at the
    bar and of its heading after the event.
    """

    t_s: float
    kind: str
    nail_id: int
    nail_x_m: float
    nail_y_m: float
    delta_d_m: float
    correction_m: float
    heading_correction_rad: float
    estimate_before: Pose
    estimate_after: Pose
    true_bar_offset_m: float
    decision: str = "unused"
    innovation_m: float = 0.0
    innovation_sigma_m: float = 0.0
    reading_sigma_m: float = 0.0
    cross_sigma_m: float = 0.0
    heading_sigma_rad: float = 0.0


@slot_init
@dataclass(frozen=True, slots=True)
class LineStatus:
    """Whether the vehicle still has its guide line of nails.

    ``state``: ``locked`` (fixes keep coming, the estimate is known well within the bar's
    reach), ``degraded`` (nails missed, or the uncertainty across the path growing towards the
    reach, or a fix window open and no fix yet), ``lost`` (the estimate's σ across the path is
    beyond the bar's reach, or too many map nails in a row passed without a fix) or ``off``
    (the nail correction is switched off: there is no line to keep). ``missed_in_row``: map
    nails passed in a row without a fix (missed, clipped, gated, unmatched);
    ``cross_sigma_m``: the estimate's 1σ across its heading at the sensor bar; ``since_t_s``:
    when the state was entered; ``response``: what the vehicle does about a lost line
    (``none``, ``stop``: stopped with the alarm raised, ``sweep``: looking for the line at
    the next nails) or an uncertain one (``standstill``: stopped for a moment in a fresh fix
    window, the gyro's drift read at rest); ``window_open``: a fresh fix window waits for its first two fixes (the
    position, then the heading from the chord).
    """

    state: str
    missed_in_row: int
    cross_sigma_m: float
    since_t_s: float
    response: str
    window_open: bool


@slot_init
@dataclass(frozen=True, slots=True)
class LineEvent:
    """A change of the line state: from ``previous`` to ``state`` at ``t_s``, and why."""

    t_s: float
    state: str
    previous: str
    reason: str
    missed_in_row: int
    cross_sigma_m: float
    estimate: Pose


@slot_init
@dataclass(frozen=True, slots=True)
class InjectedDrift:
    """The gyro drift injected by the user: a bias step plus a ramp from ``since_t_s`` on
    (``None`` while none is injected)."""

    bias_dps: float
    ramp_dps_per_s: float
    since_t_s: float | None

    @property
    def active(self) -> bool:
        return self.bias_dps != 0.0 or self.ramp_dps_per_s != 0.0


@slot_init
@dataclass(frozen=True, slots=True)
class VehicleGeometry:
    """What a drawing of the vehicle needs: metres, in the vehicle frame (x forward)."""

    track_width_m: float
    wheel_radius_m: float
    bar_forward_offset_m: float
    sensor_spacing_m: float


@slot_init
@dataclass(frozen=True, slots=True)
class Layout:
    """What the floor and the vehicle look like for a run: the planned path (its waypoints,
    closed or not, its length and the stations of its vertices), the nails where they were
    surveyed (the map the navigation uses), and the vehicle's geometry. Fixed between resets."""

    preset: str | None
    closed: bool
    length_m: float
    waypoints: tuple[tuple[float, float], ...]
    vertex_s_m: tuple[float, ...]
    nails: tuple[tuple[float, float], ...]
    vehicle: VehicleGeometry


@slot_init
@dataclass(frozen=True, slots=True)
class Snapshot:
    """The state of the twin after a step.

    ``nail_events`` and ``line_events`` are those since the previous snapshot; ``line`` is the
    state of the guide line now, and ``stalled`` says the vehicle has made no progress along
    its path for the guidance's ``stall_after_s`` (stopped, pinned or turning in place) while
    its run is not finished.
    """

    step: int
    t_s: float
    seed: int
    mode: str
    #: The navigation method of the improved mode: ``extended`` or ``paper``.
    profile: str
    heading_filter: bool
    fuzzy_pid: bool
    nail_correction: bool
    true_pose: Pose
    dead_reckoning: Pose
    estimate: Pose
    true_yaw_rad: float
    filtered_yaw_rad: float
    inertial_yaw_rad: float
    gyro_bias_rad_s: float
    injected_drift_rad_s: float
    injected_drift: InjectedDrift
    left: WheelState
    right: WheelState
    filter: FilterState
    v_cmd_m_s: float
    omega_cmd_rad_s: float
    progress_m: float
    cross_track_m: float
    ref_x_m: float
    ref_y_m: float
    finished: bool
    metrics: Metrics
    nail_events: tuple[NailEvent, ...]
    line: LineStatus
    line_events: tuple[LineEvent, ...]
    stalled: bool
