"""One drive wheel's chain: speed controller → DC motor and gearbox → wheel angle → encoder;
and the drive train, both wheels and the vehicle they move, run many base steps at a time.

Every base step dt the wheel-speed loop runs the incremental PID of eq. 10 (plain, or with its
gains tuned by the fuzzy controller) on the error between the set point and the encoder's
windowed speed, and its output voltage drives the motor (:class:`~twin.motor.DcMotor`, an exact
zero-order hold over dt). The gearbox's output turns by the trapezoidal angle
Δφ = ½(ω_before + ω_after)·dt (the speed changes smoothly within a step) and the encoder, on the
motor shaft, counts it; the wheel turns with it, less the gearbox's backlash
(:class:`~twin.motor.Backlash`) when there is any. Both
controllers are kept; a change of mode hands the output and error history over, so the switch
is bumpless.

A wheel keeps its own state, and that of its motor, controllers and backlash, in one array
(and its constants in another), laid out in :mod:`twin.kernels`: :func:`~twin.kernels.wheel_step`
steps it, and :class:`DriveTrain` steps both wheels and the vehicle's true motion
(:class:`~twin.vehicle.VehicleTruth`) for many base steps in one compiled call
(:func:`~twin.kernels.drive_steps`).
"""

import math

import numpy as np

from twin import kernels
from twin.control import FuzzyPid, IncrementalPid, SpeedControllerConfig
from twin.kernels import FloatArray
from twin.motor import Backlash, DcMotor, MotorConfig
from twin.noise import take_blocks
from twin.sensors import Encoder, EncoderConfig
from twin.snapshot import WheelState
from twin.vehicle import VehicleTruth


class WheelDrive:
    """A drive wheel with its motor, encoder and speed loop; ``setpoint_rad_s`` is its input."""

    __slots__ = ("_fuzzy", "_p", "_plain", "_play", "_s", "encoder", "motor")

    def __init__(
        self,
        motor: MotorConfig,
        load_inertia_kgm2: float,
        encoder: EncoderConfig,
        speed_control: SpeedControllerConfig,
        dt: float,
    ) -> None:
        s: FloatArray = np.zeros(kernels.WHEEL_STATE)
        p: FloatArray = np.zeros(kernels.WHEEL_PARAMS)
        p[kernels.WHEEL_DT] = dt
        self.motor = DcMotor(motor, load_inertia_kgm2, dt)
        self.motor._keep_in(p, kernels.WHEEL_P_MOTOR, s, kernels.WHEEL_MOTOR)
        self.encoder = Encoder(encoder, dt)
        self.encoder._keep_in(p, kernels.WHEEL_P_ENCODER)
        self._plain = IncrementalPid(speed_control, dt)
        self._plain._keep_in(p, kernels.WHEEL_P_PLAIN, s, kernels.WHEEL_PLAIN)
        self._fuzzy = FuzzyPid(speed_control, dt)
        self._fuzzy._keep_in(p, kernels.WHEEL_P_FUZZY_PID, s, kernels.WHEEL_FUZZY_PID)
        self._fuzzy.tuner._keep_in(p, kernels.WHEEL_P_TUNER)
        backlash = motor.backlash_deg * math.pi / 180.0
        self._play: Backlash | None = None
        if backlash > 0.0:
            self._play = Backlash(backlash)
            self._play._keep_in(p, kernels.WHEEL_P_BACKLASH, s, kernels.WHEEL_BACKLASH)
            p[kernels.WHEEL_HAS_BACKLASH] = 1.0
        self._s = s
        self._p = p

    @property
    def controller(self) -> IncrementalPid:
        """The speed controller in use: the fuzzy-tuned one or the plain one."""
        return self._fuzzy if self._s[kernels.WHEEL_FUZZY] else self._plain

    @property
    def setpoint_rad_s(self) -> float:
        """The wheel speed asked for, rad/s."""
        return float(self._s[kernels.WHEEL_SETPOINT])

    @setpoint_rad_s.setter
    def setpoint_rad_s(self, value: float) -> None:
        self._s[kernels.WHEEL_SETPOINT] = value

    @property
    def angle_rad(self) -> float:
        """The true wheel angle since the reset, rad."""
        return float(self._s[kernels.WHEEL_ANGLE])

    @property
    def output_angle_rad(self) -> float:
        """The gearbox output's angle since the reset (what the encoder counts), rad."""
        return float(self._s[kernels.WHEEL_OUTPUT_ANGLE])

    @property
    def measured_rad_s(self) -> float:
        """The encoder's windowed speed, the loop's feedback, rad/s."""
        return float(self._s[kernels.WHEEL_MEASURED])

    @property
    def voltage_v(self) -> float:
        """The voltage the speed loop asked for at the last step, V."""
        return float(self._s[kernels.WHEEL_VOLTAGE])

    def use_fuzzy(self, fuzzy: bool) -> None:
        """Run the fuzzy-tuned controller (or the plain one), continuing from the other."""
        if fuzzy:
            self._fuzzy.take_over(self._plain)
        else:
            self._plain.take_over(self._fuzzy)
        self._s[kernels.WHEEL_FUZZY] = 1.0 if fuzzy else 0.0

    def step(self) -> float:
        """One base step of the loop and the motor; the wheel's turn over it, rad."""
        return float(kernels.wheel_step(self._s, self._p, self.encoder._n, self._tables))

    @property
    def _tables(self) -> FloatArray:
        return self._fuzzy.tuner._tables

    def _keep_in(
        self,
        state: FloatArray,
        state_at: int,
        params: FloatArray,
        params_at: int,
        counts: kernels.IntArray,
        tables: FloatArray,
    ) -> None:
        """Keep this wheel's state from ``state[state_at]`` on and its constants from
        ``params[params_at]`` on, its encoder's counts in ``counts`` and its tuner's tables in
        ``tables`` (a drive train's arrays: :class:`DriveTrain`), with the values they hold
        now."""
        self._s = kernels.kept_in(state, state_at, self._s)
        self._p = kernels.kept_in(params, params_at, self._p)
        self.motor._keep_in(
            params, params_at + kernels.WHEEL_P_MOTOR, state, state_at + kernels.WHEEL_MOTOR
        )
        self.encoder._keep_in(params, params_at + kernels.WHEEL_P_ENCODER)
        self._plain._keep_in(
            params, params_at + kernels.WHEEL_P_PLAIN, state, state_at + kernels.WHEEL_PLAIN
        )
        self._fuzzy._keep_in(
            params, params_at + kernels.WHEEL_P_FUZZY_PID, state, state_at + kernels.WHEEL_FUZZY_PID
        )
        tuner = self._fuzzy.tuner
        tuner._keep_in(params, params_at + kernels.WHEEL_P_TUNER)
        if self._play is not None:
            self._play._keep_in(
                params,
                params_at + kernels.WHEEL_P_BACKLASH,
                state,
                state_at + kernels.WHEEL_BACKLASH,
            )
        counts[:] = self.encoder._n
        self.encoder._n = counts
        tables[:] = tuner._tables
        tuner._tables = tables

    def state(self) -> WheelState:
        """What the snapshot shows of this wheel."""
        s = self._s.tolist()
        controller = kernels.WHEEL_FUZZY_PID if s[kernels.WHEEL_FUZZY] else kernels.WHEEL_PLAIN
        return WheelState(
            s[kernels.WHEEL_SETPOINT],
            s[kernels.WHEEL_MEASURED],
            self.motor.wheel_speed_rad_s,
            s[kernels.WHEEL_VOLTAGE],
            s[kernels.WHEEL_MOTOR + kernels.MOTOR_I],
            s[controller + kernels.PID_KP],
            s[controller + kernels.PID_KI],
            s[controller + kernels.PID_KD],
        )


class DriveTrain:
    """Both drive wheels and the vehicle's true motion, stepped together: per base step the
    left wheel, the right wheel, then the vehicle moved by their turns (each wheel's slip the
    next draw of its own stream)."""

    __slots__ = ("_counts", "_params", "_slip", "_state", "_tables", "left", "right", "truth")

    def __init__(self, left: WheelDrive, right: WheelDrive, truth: VehicleTruth) -> None:
        self.left = left
        self.right = right
        self.truth = truth
        # One array of each kind for both wheels and the vehicle (laid out in
        # :mod:`twin.kernels`), so that a compiled call takes few arguments.
        window = left.encoder._n.size
        if right.encoder._n.size != window:
            raise ValueError("the two wheels' encoders must have the same speed window")
        tables = left._tables
        if right._tables.shape != tables.shape:
            raise ValueError("the two wheels' fuzzy tuners must have tables of the same size")
        self._state: FloatArray = np.zeros(kernels.DRIVE_STATE)
        self._params: FloatArray = np.zeros(kernels.DRIVE_PARAMS)
        self._counts: kernels.IntArray = np.zeros((2, window), dtype=np.int64)
        self._tables: FloatArray = np.zeros((2, *tables.shape))
        left._keep_in(
            self._state,
            kernels.DRIVE_LEFT,
            self._params,
            kernels.DRIVE_P_LEFT,
            self._counts[0],
            self._tables[0],
        )
        right._keep_in(
            self._state,
            kernels.DRIVE_RIGHT,
            self._params,
            kernels.DRIVE_P_RIGHT,
            self._counts[1],
            self._tables[1],
        )
        truth._keep_in(self._state, kernels.DRIVE_TRUTH, self._params, kernels.DRIVE_P_TRUTH)
        self._slip = truth.slip_streams

    def counts(self) -> tuple[int, int]:
        """The two encoders' counts at the last step (left, right)."""
        counts = self._counts
        return counts.item(0, kernels.ENCODER_COUNT), counts.item(1, kernels.ENCODER_COUNT)

    def run(self, steps: int) -> None:
        """Advance ``steps`` base steps."""
        slip_left, slip_right = self._slip
        state = self._state
        params = self._params
        counts = self._counts
        tables = self._tables
        while steps > 0:
            left, left_index, right, right_index, count = take_blocks(slip_left, slip_right, steps)
            kernels.drive_steps(
                count, state, params, counts, tables, left, left_index, right, right_index
            )
            steps -= count
