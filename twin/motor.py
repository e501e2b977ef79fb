"""The DC gearmotor of one drive wheel: armature circuit, rotor plus reflected load, exact ZOH.

Model, motor side, SI units (PARAMETERS.md, "Drive, motor, encoder"):

    L·di/dt   = u − R·i − K·ω_m                      armature circuit
    J·dω_m/dt = K·i − b·ω_m − τ_load/N                rotor and reflected load
    J = J_rotor + J_load/N²,   ω_wheel = ω_m/N

u is the terminal voltage: the command clipped to ±U_supply (the H-bridge cannot give more than
its supply), less the drive's deadband U_db, u = sign(u_cmd)·max(|u_cmd| − U_db, 0) (the
H-bridge's dead time and the brushes' threshold take the first few tenths of a volt); K is both the torque constant (N·m/A) and the back-EMF constant (V·s/rad); J_load is
the inertia seen at the wheel (for a drive wheel of a two-wheel vehicle, its share of the vehicle's
translational inertia, m/2·r²) and τ_load an external torque at the wheel opposing positive
rotation. The gearbox has no loss; its backlash is :class:`Backlash` (between the gearbox's
output and the wheel, outside this model of the motor). Transfer function and steady state:

    ω_m/U = K / [(L·s + R)(J·s + b) + K²],        ω_m,ss = K·U / (K² + R·b)

With x = [i, ω_m]ᵀ and inputs [u, τ_load]ᵀ, ẋ = A·x + B·[u, τ_load]ᵀ with

    A = [[−R/L, −K/L], [K/J, −b/J]],   B = [[1/L, 0], [0, −1/(N·J)]].

The inputs are held over each step (zero-order hold), so the exact discrete model is
x(k+1) = Φ·x(k) + Γ·[u, τ_load]ᵀ with [[Φ, Γ], [0, I]] = expm([[A, B], [0, 0]]·dt), computed once.
The electrical time constant L/R ≈ 0.45 ms is shorter than the 1 ms step: explicit Euler would be
unstable there; the exact discretisation is exact for any dt.
"""

import math

import numpy as np
import scipy.linalg
from pydantic import Field

from twin import kernels
from twin.frozen import FrozenModel
from twin.kernels import FloatArray


class MotorConfig(FrozenModel):
    """A 12 V brushed DC gearmotor of the Pololu 37D class (PARAMETERS.md)."""

    resistance_ohm: float = Field(
        2.2,
        gt=0.0,
        le=1000.0,
        description="Armature resistance R, Ω (Pololu 37D 12 V class, derived from stall data).",
    )
    inductance_h: float = Field(
        1e-3,
        gt=0.0,
        le=1.0,
        description="Armature inductance L, H (assumed; L/R ≈ 0.45 ms).",
    )
    torque_constant: float = Field(
        0.011,
        gt=0.0,
        le=10.0,
        description=(
            "Torque constant K, N·m/A, equal to the back-EMF constant in V·s/rad "
            "(Pololu 37D 12 V class, derived)."
        ),
    )
    rotor_inertia_kgm2: float = Field(
        1e-6,
        gt=0.0,
        le=1.0,
        description="Rotor inertia J_rotor, kg·m², motor side (assumed).",
    )
    viscous_friction_nms: float = Field(
        2e-6,
        ge=0.0,
        le=1.0,
        description=(
            "Viscous friction b, N·m·s/rad, motor side (assumed: Pololu's no-load current of "
            "about 0.2 A at about 10 000 r/min of the motor shaft gives K·0.2 A/1050 rad/s ≈ 2e-6; "
            "it keeps the unloaded mechanical time constant R·J/(K² + R·b) at 17.5 ms, ≈ 18 ms)."
        ),
    )
    gear_ratio: float = Field(
        30.0,
        ge=1.0,
        le=10_000.0,
        description="Gear ratio N = motor speed / wheel speed (30:1, Pololu).",
    )
    supply_v: float = Field(
        12.0,
        gt=0.0,
        le=1000.0,
        description="Supply voltage, V: the drive command saturates at ±supply_v (PARAMETERS.md).",
    )
    deadband_v: float = Field(
        0.25,
        ge=0.0,
        le=10.0,
        description="Deadband of the drive, V: the first this many volts of a command move "
        "nothing. PARAMETERS.md: motor and driver deadband of a few tenths of a volt; for "
        "instance a 1 µs dead time in each 50 µs period of a 20 kHz PWM takes 2 % of the duty, "
        "0.24 V of 12 V (assumed figures). The ideal budget has none (0).",
    )
    backlash_deg: float = Field(
        2.0,
        ge=0.0,
        le=20.0,
        description="Backlash of the gearbox at its output, degrees (PARAMETERS.md: spur "
        "gearheads have 1–3° at the output; the middle of that). The encoder sits on the motor "
        "shaft, so it counts the play the wheel does not turn through. The ideal budget has an "
        "ideal gearbox (0).",
    )


def wheel_load_inertia_kgm2(vehicle_mass_kg: float, wheel_radius_m: float) -> float:
    """Inertia at one of two drive wheels from the vehicle's mass: m/2·r² (yaw inertia ignored)."""
    if not (vehicle_mass_kg >= 0.0 and wheel_radius_m > 0.0):
        raise ValueError("vehicle_mass_kg must be >= 0 and wheel_radius_m > 0")
    return 0.5 * vehicle_mass_kg * wheel_radius_m * wheel_radius_m


def zoh_matrices(
    config: MotorConfig, load_inertia_kgm2: float, dt: float
) -> tuple[np.ndarray, np.ndarray]:
    """The exact zero-order-hold model (Φ, Γ) of the motor, state [i, ω_m], inputs [u, τ_load]."""
    R = config.resistance_ohm
    L = config.inductance_h
    K = config.torque_constant
    b = config.viscous_friction_nms
    N = config.gear_ratio
    J = config.rotor_inertia_kgm2 + load_inertia_kgm2 / (N * N)
    M = np.zeros((4, 4))
    M[:2, :2] = [[-R / L, -K / L], [K / J, -b / J]]
    M[:2, 2:] = [[1.0 / L, 0.0], [0.0, -1.0 / (N * J)]]
    E = scipy.linalg.expm(M * dt)
    return E[:2, :2], E[:2, 2:]


class DcMotor(kernels.ArrayPart):
    """One drive wheel's motor, advanced by ``step(voltage)`` every ``dt`` seconds.

    Its state and the precomputed ZOH coefficients are small arrays (laid out in
    :mod:`twin.kernels`, whose :func:`~twin.kernels.motor_step` steps them).
    """

    __slots__ = ("_k", "_n", "config", "dt", "load_inertia_kgm2")

    def __init__(self, config: MotorConfig, load_inertia_kgm2: float, dt: float) -> None:
        if not (math.isfinite(load_inertia_kgm2) and load_inertia_kgm2 >= 0.0):
            raise ValueError("load_inertia_kgm2 must be finite and >= 0")
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError("dt must be finite and > 0")
        self.config = config
        self.load_inertia_kgm2 = float(load_inertia_kgm2)
        self.dt = float(dt)
        phi, gamma = zoh_matrices(config, self.load_inertia_kgm2, self.dt)
        self._n = float(config.gear_ratio)
        self._k = float(config.torque_constant)
        c = np.zeros(kernels.MOTOR_PARAMS)
        c[kernels.MOTOR_P00], c[kernels.MOTOR_P01] = float(phi[0, 0]), float(phi[0, 1])
        c[kernels.MOTOR_P10], c[kernels.MOTOR_P11] = float(phi[1, 0]), float(phi[1, 1])
        c[kernels.MOTOR_G00], c[kernels.MOTOR_G01] = float(gamma[0, 0]), float(gamma[0, 1])
        c[kernels.MOTOR_G10], c[kernels.MOTOR_G11] = float(gamma[1, 0]), float(gamma[1, 1])
        c[kernels.MOTOR_SUPPLY] = float(config.supply_v)
        c[kernels.MOTOR_DEADBAND] = float(config.deadband_v)
        c[kernels.MOTOR_INV_N] = 1.0 / self._n
        self._c: FloatArray = c
        self._x: FloatArray = np.zeros(kernels.MOTOR_STATE)

    @property
    def total_inertia_kgm2(self) -> float:
        """J = J_rotor + J_load/N², motor side."""
        return self.config.rotor_inertia_kgm2 + self.load_inertia_kgm2 / (self._n * self._n)

    def reset(self) -> None:
        """At rest, no current, no voltage applied."""
        self._x[:] = 0.0

    def step(self, voltage: float, load_torque_nm: float = 0.0) -> float:
        """Apply ``voltage`` (clipped to ±supply) for one dt; return the new wheel speed, rad/s.

        ``load_torque_nm`` is an external torque at the wheel opposing positive rotation, held
        over the step like the voltage.
        """
        return float(
            kernels.motor_step(self._x, 0, self._c, 0, float(voltage), float(load_torque_nm))
        )

    @property
    def current_a(self) -> float:
        """Armature current i, A."""
        return float(self._x[kernels.MOTOR_I])

    @property
    def motor_speed_rad_s(self) -> float:
        """Motor shaft speed ω_m, rad/s."""
        return float(self._x[kernels.MOTOR_W])

    @property
    def wheel_speed_rad_s(self) -> float:
        """Wheel (gearbox output) speed ω_m/N, rad/s."""
        return float(self._x[kernels.MOTOR_W] * self._c[kernels.MOTOR_INV_N])

    @property
    def wheel_torque_nm(self) -> float:
        """Motor torque delivered at the wheel, N·K·i, N·m (ideal gearbox)."""
        return self._n * self._k * float(self._x[kernels.MOTOR_I])

    @property
    def applied_voltage_v(self) -> float:
        """Terminal voltage applied over the last step (the clipped command less the
        deadband), V."""
        return float(self._x[kernels.MOTOR_U])

    @property
    def saturated(self) -> bool:
        """True when the last command was at or beyond the supply rail (drive saturated)."""
        return bool(self._x[kernels.MOTOR_SATURATED])


class Backlash(kernels.ArrayPart):
    """The play between a gearbox's output and the wheel it drives (kinematic backlash).

    The wheel's angle θ_w stays within ±b/2 of the output's θ_g and moves only when the output
    pushes it: θ_w ← clamp(θ_w, θ_g − b/2, θ_g + b/2). Reversing the output turns it through
    the gap, 2·(b/2) = b, before the wheel moves again; the encoder on the motor shaft counts
    that turn all the same. The wheel starts against the forward flank (as after driving
    forward), so a start forward has no play to cross. (:func:`twin.kernels.backlash_turn`.)
    """

    __slots__ = ()

    def __init__(self, backlash_rad: float) -> None:
        if not (math.isfinite(backlash_rad) and backlash_rad >= 0.0):
            raise ValueError("backlash_rad must be finite and >= 0")
        half = 0.5 * backlash_rad
        self._c: FloatArray = np.array([half])
        # θ_w − θ_g, within ±b/2.
        self._x: FloatArray = np.array([-half])

    @property
    def lead_rad(self) -> float:
        """How far the wheel is ahead of the gearbox's output, rad (within ±b/2)."""
        return float(self._x[kernels.BACKLASH_LEAD])

    def wheel_turn(self, output_turn_rad: float) -> float:
        """The wheel's turn when the gearbox's output turns by ``output_turn_rad``."""
        return float(kernels.backlash_turn(self._x, 0, self._c, 0, float(output_turn_rad)))
