"""One drive wheel's chain: speed controller → DC motor and gearbox → wheel angle → encoder.

Every base step dt the wheel-speed loop runs the incremental PID of eq. 10 (plain, or with its
gains tuned by the fuzzy controller) on the error between the set point and the encoder's
windowed speed, and its output voltage drives the motor (:class:`~twin.motor.DcMotor`, an exact
zero-order hold over dt). The gearbox's output turns by the trapezoidal angle
Δφ = ½(ω_before + ω_after)·dt (the speed changes smoothly within a step) and the encoder, on the
motor shaft, counts it; the wheel turns with it, less the gearbox's backlash
(:class:`~twin.motor.Backlash`) when there is any. Both
controllers are kept; a change of mode hands the output and error history over, so the switch
is bumpless.
"""

import math

from twin.control import FuzzyPid, IncrementalPid, SpeedControllerConfig
from twin.motor import Backlash, DcMotor, MotorConfig
from twin.sensors import Encoder, EncoderConfig
from twin.snapshot import WheelState


class WheelDrive:
    """A drive wheel with its motor, encoder and speed loop; ``setpoint_rad_s`` is its input."""

    __slots__ = (
        "_dt",
        "_fuzzy",
        "_plain",
        "_play",
        "angle_rad",
        "controller",
        "encoder",
        "measured_rad_s",
        "motor",
        "output_angle_rad",
        "setpoint_rad_s",
        "voltage_v",
    )

    def __init__(
        self,
        motor: MotorConfig,
        load_inertia_kgm2: float,
        encoder: EncoderConfig,
        speed_control: SpeedControllerConfig,
        dt: float,
    ) -> None:
        self._dt = dt
        self.motor = DcMotor(motor, load_inertia_kgm2, dt)
        self.encoder = Encoder(encoder, dt)
        self._plain = IncrementalPid(speed_control, dt)
        self._fuzzy = FuzzyPid(speed_control, dt)
        self.controller: IncrementalPid = self._plain
        #: The true wheel angle since the reset, rad.
        self.angle_rad = 0.0
        #: The gearbox output's angle since the reset (what the encoder counts), rad.
        self.output_angle_rad = 0.0
        backlash = motor.backlash_deg * math.pi / 180.0
        self._play = Backlash(backlash) if backlash > 0.0 else None
        self.setpoint_rad_s = 0.0
        #: The encoder's windowed speed, the loop's feedback, rad/s.
        self.measured_rad_s = 0.0
        self.voltage_v = 0.0

    def use_fuzzy(self, fuzzy: bool) -> None:
        """Run the fuzzy-tuned controller (or the plain one), continuing from the other."""
        if fuzzy:
            self.controller = self._fuzzy
            self._fuzzy.take_over(self._plain)
        else:
            self.controller = self._plain
            self._plain.take_over(self._fuzzy)

    def step(self) -> float:
        """One base step of the loop and the motor; the wheel's turn over it, rad."""
        voltage = self.controller.update(self.setpoint_rad_s, self.measured_rad_s)
        self.voltage_v = voltage
        motor = self.motor
        speed_before = motor.wheel_speed_rad_s
        speed_after = motor.step(voltage)
        turn = 0.5 * (speed_before + speed_after) * self._dt
        play = self._play
        if play is None:
            self.angle_rad += turn
            self.output_angle_rad = self.angle_rad
            self.measured_rad_s = self.encoder.sample(self.angle_rad)
            return turn
        self.output_angle_rad += turn
        self.measured_rad_s = self.encoder.sample(self.output_angle_rad)
        turn = play.wheel_turn(turn)
        self.angle_rad += turn
        return turn

    def state(self) -> WheelState:
        """What the snapshot shows of this wheel."""
        kp, ki, kd = self.controller.gains
        motor = self.motor
        return WheelState(
            self.setpoint_rad_s,
            self.measured_rad_s,
            motor.wheel_speed_rad_s,
            self.voltage_v,
            motor.current_a,
            kp,
            ki,
            kd,
        )
