"""Wheel-speed control: the paper's incremental PID (eq. 10) and its fuzzy self-tuning.

Incremental PID, at controller sample k, with e = ω_ref − ω_measured (wheel rad/s):

    u(k) = u(k−1) + kp·(e(k) − e(k−1)) + ki·e(k) + kd·(e(k) − 2·e(k−1) + e(k−2))      (10)

kp, ki, kd are per-sample gains in V per (rad/s): for a sample period T they are the continuous
gains Kp, Ki·T and Kd/T. u is clamped to ±output_limit_v (the supply) and the clamped value is
what is carried as u(k−1): in this form that is the anti-windup (see ``IncrementalPid``).

Fuzzy self-tuning (PAPER.md, PARAMETERS.md): two inputs, e and ec = (e(k) − e(k−1))/T (rad/s²),
quantised onto the universe [−n, n] with K_e = n/e_max and K_ec = n/ec_max and clipped there;
seven triangular sets {NB, NM, NS, ZO, PS, PM, PB} peaking at −n, −2n/3, …, n (spacing h = n/3),
the outer two saturating; 49 rules per gain read from 7×7 tables (rows e, columns ec); AND = min,
aggregation = max, defuzzification by maximum membership (mean of maximum on a plateau or a tie).
The crisp Δk* in [−n, n] is scaled by Δk_max/n and added to the base gain:

    kp = max(0, kp0 + (Δkp_max/n)·Δkp*),  likewise ki and kd.

With triangular sets that overlap pairwise, at most two sets of each input are non-zero, so at
most four rules fire, and the strongest rule is the one at the nearest peaks (e, ec): the
maximum-membership result is that cell's label (a table look-up after rounding, as an MCU does
it), except on the outer labels, whose plateau under the clipped set extends to the universe's
edge (mean of maximum −n + h·(1 − s)/2 for NB at strength s), and at exact midpoints, where two or
four rules tie and the mean of maximum averages their plateaus.

Design of the defaults (the paper gives none): base gains by discrete pole placement on the
motor's dominant pole (``pole_placement_pi``, ζ = 0.7), kd0 = 0; fuzzy ranges by fixed rules:
e_max = the design step, ec_max = half the plain loop's peak |de/dt| on that step, Δkp_max =
Δkd_max = kp0/2, Δki_max = ki0/2. ``SpeedControllerConfig()`` is the loaded wheel (10 kg
vehicle, ω = 30 rad/s); ``bench_speed_controller_config()`` is the paper's Table 2 bench (bare
motor, ω = 100 rad/s). The gains assume the loop order measure → ``update`` → motor step, with
the voltage held over the next period. The tables cut kp while the error is large and positive,
so the tuned loop starts more softly: overshoot and settling time drop, rise time grows.
"""

import math
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from twin import kernels
from twin.frozen import FrozenModel
from twin.kernels import FloatArray
from twin.motor import MotorConfig

LABELS: tuple[str, ...] = ("NB", "NM", "NS", "ZO", "PS", "PM", "PB")
"""The linguistic set, in order: index l has its peak at −n + l·n/3."""

Label = Literal["NB", "NM", "NS", "ZO", "PS", "PM", "PB"]
RuleTable = tuple[tuple[Label, ...], ...]

_LABEL_INDEX = {label: index for index, label in enumerate(LABELS)}

# Table 1 of the paper: Δkp, rows e NB..PB, columns ec NB..PB.
KP_TABLE_PAPER: RuleTable = (
    ("PB", "PB", "PM", "PM", "PS", "ZO", "ZO"),
    ("PB", "PB", "PM", "PS", "PS", "ZO", "NS"),
    ("PB", "PM", "PM", "PS", "ZO", "NS", "NS"),
    ("PM", "PM", "PS", "ZO", "NS", "NM", "NM"),
    ("PS", "PS", "ZO", "NS", "NM", "NM", "NB"),
    ("PS", "ZO", "NS", "NM", "NM", "NM", "NB"),
    ("ZO", "ZO", "NM", "NM", "NB", "NB", "NB"),
)
# The classic Δki table of the fuzzy self-tuning PID literature (PARAMETERS.md).
KI_TABLE_CLASSIC: RuleTable = (
    ("NB", "NB", "NM", "NM", "NS", "ZO", "ZO"),
    ("NB", "NB", "NM", "NS", "NS", "ZO", "ZO"),
    ("NB", "NM", "NS", "NS", "ZO", "PS", "PS"),
    ("NM", "NM", "NS", "ZO", "PS", "PM", "PM"),
    ("NM", "NS", "ZO", "PS", "PS", "PM", "PB"),
    ("ZO", "ZO", "PS", "PS", "PM", "PB", "PB"),
    ("ZO", "ZO", "PS", "PM", "PM", "PB", "PB"),
)
# The classic Δkd table (PARAMETERS.md); the cell e = PM, ec = NM is disputed (NS here, PS in
# some sources).
KD_TABLE_CLASSIC: RuleTable = (
    ("PS", "NS", "NB", "NB", "NB", "NM", "PS"),
    ("PS", "NS", "NB", "NM", "NM", "NS", "ZO"),
    ("ZO", "NS", "NM", "NM", "NS", "NS", "ZO"),
    ("ZO", "NS", "NS", "NS", "NS", "NS", "ZO"),
    ("ZO", "ZO", "ZO", "ZO", "ZO", "ZO", "ZO"),
    ("PB", "NS", "PS", "PS", "PS", "PS", "PB"),
    ("PB", "PM", "PM", "PM", "PS", "PS", "PB"),
)


class PidGains(FrozenModel):
    """Per-sample gains of the incremental PID (eq. 10), V per (rad/s) of wheel speed."""

    kp: float = Field(..., ge=0.0, le=1e4, description="Proportional gain kp = Kp, V/(rad/s).")
    ki: float = Field(
        ..., ge=0.0, le=1e4, description="Integral gain per sample ki = Ki·T, V/(rad/s)."
    )
    kd: float = Field(
        ..., ge=0.0, le=1e4, description="Derivative gain per sample kd = Kd/T, V/(rad/s)."
    )


class FuzzyTables(FrozenModel):
    """The three rule tables, rows e = NB..PB, columns ec = NB..PB, cells labels of Δk."""

    kp: RuleTable = Field(KP_TABLE_PAPER, description="Δkp rules: the paper's Table 1 (PAPER.md).")
    ki: RuleTable = Field(
        KI_TABLE_CLASSIC,
        description="Δki rules: the classic table of the fuzzy self-tuning PID literature "
        "(PARAMETERS.md; the paper omits it).",
    )
    kd: RuleTable = Field(
        KD_TABLE_CLASSIC,
        description="Δkd rules: the classic table (PARAMETERS.md; the paper omits it). The cell "
        "e = PM, ec = NM is disputed: NS here, PS in some sources.",
    )

    @field_validator("kp", "ki", "kd")
    @classmethod
    def _seven_by_seven(cls, table: RuleTable) -> RuleTable:
        if len(table) != 7 or any(len(row) != 7 for row in table):
            raise ValueError("a rule table must be 7×7: rows e NB..PB, columns ec NB..PB")
        return table


class FuzzyConfig(FrozenModel):
    """The fuzzy tuner: universe, input scaling, output ranges, rules, how often it runs."""

    universe_n: Literal[3, 6] = Field(
        3,
        description="Universe [−n, n] of inputs and outputs (3 or 6; PARAMETERS.md). With seven "
        "sets spaced n/3 and the scalings n/e_max and Δk_max/n, the result does not depend on n.",
    )
    e_max_rad_s: float = Field(
        2.0,
        gt=0.0,
        le=1e4,
        description="Speed error at the edge of the universe, wheel rad/s: K_e = n/e_max. "
        "Design rule (assumed): the design step, here 2 rad/s (0.1 m/s) on the loaded wheel.",
    )
    ec_max_rad_s2: float = Field(
        40.0,
        gt=0.0,
        le=1e7,
        description="Rate of change of the error at the edge of the universe, wheel rad/s per "
        "second (ec = (e(k) − e(k−1))/T): K_ec = n/ec_max. Design rule (assumed): half the peak "
        "|de/dt| of the plain loop on the design step (75 rad/s² on the loaded wheel).",
    )
    dkp_max: float = Field(
        1.67,
        ge=0.0,
        le=1e4,
        description="Δkp at the edge of the output universe, V/(rad/s). Design rule (assumed): "
        "half the base kp (loaded wheel: 3.33).",
    )
    dki_max: float = Field(
        0.039,
        ge=0.0,
        le=1e4,
        description="Δki at the edge of the output universe, V/(rad/s). Design rule (assumed): "
        "half the base ki (loaded wheel: 0.0787).",
    )
    dkd_max: float = Field(
        1.67,
        ge=0.0,
        le=1e4,
        description="Δkd at the edge of the output universe, V/(rad/s). Design rule (assumed): "
        "half the base kp, the base kd being 0; negative Δkd is clipped there (gains ≥ 0).",
    )
    tables: FuzzyTables = Field(
        default_factory=FuzzyTables, description="The Δkp, Δki, Δkd rule tables."
    )
    tuning_period: int = Field(
        1,
        ge=1,
        le=10_000,
        description="Re-tune the gains every this many controller samples (1 = every sample, "
        "as in the paper); the gains are held in between.",
    )


def pole_placement_pi(
    motor: MotorConfig,
    load_inertia_kgm2: float,
    sample_period_s: float,
    damping: float,
    natural_frequency_rad_s: float,
) -> PidGains:
    """Per-sample PI gains (kd = 0) placing the closed-loop poles of the motor's dominant pole.

    Design model, wheel speed y per volt: the dominant (mechanical) root −1/τ of
    (L·s + R)(J·s + b) + K² with the exact DC gain G0 = K/(N·(R·b + K²)); the electrical root
    (≈ −2100 rad/s) is left out, which is why the design stays well below it. Under a zero-order
    hold, y(k+1) = a·y(k) + β·u(k) with a = e^{−T/τ}, β = G0·(1 − a); closed with eq. 10 (kd = 0)
    the characteristic polynomial is z² + (β·(kp + ki) − 1 − a)·z + (a − β·kp), matched to the
    poles z = e^{sT} of s² + 2ζω·s + ω².
    """
    if not (damping > 0.0 and natural_frequency_rad_s > 0.0 and sample_period_s > 0.0):
        raise ValueError("damping, natural frequency and sample period must be > 0")
    R = motor.resistance_ohm
    L = motor.inductance_h
    K = motor.torque_constant
    b = motor.viscous_friction_nms
    N = motor.gear_ratio
    J = motor.rotor_inertia_kgm2 + load_inertia_kgm2 / (N * N)
    # Roots of L·J·s² + (L·b + R·J)·s + (R·b + K²): the one nearer zero is the dominant one.
    q1 = L * b + R * J
    q0 = R * b + K * K
    dominant = (-q1 + math.sqrt(q1 * q1 - 4.0 * L * J * q0)) / (2.0 * L * J)
    a = math.exp(dominant * sample_period_s)
    beta = K / (N * q0) * (1.0 - a)
    T = sample_period_s
    sigma = damping * natural_frequency_rad_s
    if damping < 1.0:
        cos_term = math.cos(natural_frequency_rad_s * math.sqrt(1.0 - damping**2) * T)
    else:
        cos_term = math.cosh(natural_frequency_rad_s * math.sqrt(damping**2 - 1.0) * T)
    c1 = -2.0 * math.exp(-sigma * T) * cos_term
    c0 = math.exp(-2.0 * sigma * T)
    kp = (a - c0) / beta
    ki = (1.0 + a + c1) / beta - kp
    return PidGains(kp=kp, ki=ki, kd=0.0)


# Loaded wheel (10 kg vehicle, 50 mm wheels, 30:1, T = 1 ms): pole_placement_pi with ζ = 0.7 (the
# textbook damping) and ω = 30 rad/s: eight times the open-loop pole (1/0.26 s), a decade below
# the electrical pole and what a 10 ms speed window allows (its ≈5 ms lag costs 9° at 30 rad/s),
# and a 2 rad/s step stays inside the 12 V supply (initial kick ≈ 6.8 V). Rounded to 3 digits.
_LOADED_BASE_GAINS = PidGains(kp=3.33, ki=0.0787, kd=0.0)


class SpeedControllerConfig(FrozenModel):
    """A wheel-speed controller: base gains, output limit, period, fuzzy tuner.

    The conventional mode is a plain ``IncrementalPid(config, dt)`` with exactly ``base_gains``;
    the fuzzy mode, ``FuzzyPid(config, dt)``, tunes around them. The defaults are designed for the
    loaded wheel.
    """

    base_gains: PidGains = Field(
        _LOADED_BASE_GAINS,
        description="Base gains kp0, ki0, kd0 (per sample, V per wheel rad/s): pole placement "
        "on the loaded wheel's dominant pole, ζ = 0.7, ω = 30 rad/s (pole_placement_pi).",
    )
    output_limit_v: float = Field(
        12.0, gt=0.0, le=1000.0, description="Output clamp ±V: the supply (PARAMETERS.md)."
    )
    sample_period_s: float = Field(
        1e-3,
        gt=0.0,
        le=1.0,
        description="Period T the per-sample gains (and Δki_max, Δkd_max) are given for, s "
        "(1 ms). A controller run at another period dt keeps their continuous equivalents: "
        "ki·dt/T, kd·T/dt.",
    )
    fuzzy: FuzzyConfig = Field(
        FuzzyConfig(tuning_period=10),
        description="The fuzzy tuner. The loaded default re-tunes every 10 samples: with a "
        "quantised 10 ms encoder speed, one-sample ec is mostly quantisation, and gains switched "
        "every sample by it bias the incremental form (a steady speed error of several %).",
    )


def _gains_at(config: SpeedControllerConfig, dt: float) -> tuple[float, float, float]:
    """The base gains per sample of ``dt``, keeping their continuous equivalents Kp, Ki, Kd."""
    gains = config.base_gains
    ratio = dt / config.sample_period_s
    if ratio == 1.0:
        return gains.kp, gains.ki, gains.kd
    return gains.kp, gains.ki * ratio, gains.kd / ratio


class FuzzyTuner(kernels.ArrayPart):
    """Fuzzy inference of (Δkp, Δki, Δkd) from (e, ec); ``tune`` is the hot path
    (:func:`twin.kernels.fuzzy_tune`, on the constants and tables laid out there)."""

    __slots__ = ("_h", "_inv_h", "_ke", "_kec", "_n", "_tables", "config")

    def __init__(self, config: FuzzyConfig) -> None:
        self.config = config
        n = float(config.universe_n)
        self._n = n
        self._h = n / 3.0
        self._inv_h = 3.0 / n
        self._ke = n / config.e_max_rad_s
        self._kec = n / config.ec_max_rad_s2
        scales = (config.dkp_max / n, config.dki_max / n, config.dkd_max / n)
        c = np.zeros(kernels.TUNER_PARAMS)
        c[kernels.TUNER_N] = n
        c[kernels.TUNER_H] = self._h
        c[kernels.TUNER_INV_H] = self._inv_h
        c[kernels.TUNER_KE] = self._ke
        c[kernels.TUNER_KEC] = self._kec
        c[kernels.TUNER_SCALE_P : kernels.TUNER_SCALE_D + 1] = scales
        self._c: FloatArray = c
        tables = config.tables
        labels = [
            [_LABEL_INDEX[cell] for row in table for cell in row]
            for table in (tables.kp, tables.ki, tables.kd)
        ]
        # The output of the strongest rule, at strength s, is base + slope·(1 − s), already
        # scaled to gain units: the label's peak for an inner label, the middle of the plateau
        # [−n, −n + h·(1 − s)] for NB (and its mirror for PB).
        h = self._h
        rows: list[list[float]] = []
        for table, scale in zip(labels, scales, strict=True):
            rows.append([(-n + index * h) * scale for index in table])
            rows.append(
                [
                    (0.5 * h if index == 0 else -0.5 * h if index == 6 else 0.0) * scale
                    for index in table
                ]
            )
        rows += [[float(index) for index in table] for table in labels]
        self._tables: FloatArray = np.array(rows)

    @property
    def input_gains(self) -> tuple[float, float]:
        """(K_e, K_ec): universe units per rad/s of error and per rad/s² of its rate."""
        return self._ke, self._kec

    def memberships(self, x: float) -> tuple[float, float, float, float, float, float, float]:
        """Memberships of NB..PB at ``x`` in universe units (clipped to ±n: shoulders)."""
        p = (min(max(x, -self._n), self._n) + self._n) * self._inv_h
        index = min(int(p), 5)
        frac = p - index
        mu = [0.0] * 7
        mu[index] = 1.0 - frac
        mu[index + 1] = frac
        return (mu[0], mu[1], mu[2], mu[3], mu[4], mu[5], mu[6])

    def tune(self, e: float, ec: float) -> tuple[float, float, float]:
        """(Δkp, Δki, Δkd) for error ``e`` (rad/s) and its rate ``ec`` (rad/s²).

        The strongest rule is the one at the nearest peaks, its strength the min of the two
        memberships; an input exactly midway between two peaks fires four rules, and the
        result is the mean of maximum (the centroid of the union of the plateaus of the labels
        at the top strength).
        """
        dkp, dki, dkd = kernels.fuzzy_tune(self._c, 0, self._tables, float(e), float(ec))
        return float(dkp), float(dki), float(dkd)


class IncrementalPid(kernels.ArrayPart):
    """The incremental PID of eq. 10 with output limits; ``update`` is the hot path
    (:func:`twin.kernels.pid_update`, on the state laid out there).

    The plain controller runs with the configuration's base gains (rescaled if ``dt`` differs
    from ``config.sample_period_s``). Gains are plain attributes ``kp``, ``ki``, ``kd``
    (per-sample, V per rad/s) and may be changed between calls (``set_gains``): the incremental
    form changes gain without a bump.
    """

    __slots__ = ("config", "dt")

    _STATE = kernels.PID_STATE
    _PARAMS = kernels.PID_PARAMS

    def __init__(self, config: SpeedControllerConfig, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError("dt must be finite and > 0")
        self.config = config
        self.dt = float(dt)
        self._x: FloatArray = np.zeros(self._STATE)
        self._c: FloatArray = np.zeros(self._PARAMS)
        self._c[kernels.PID_LIMIT] = float(config.output_limit_v)
        self.set_gains(*_gains_at(config, self.dt))

    @property
    def kp(self) -> float:
        return float(self._x[kernels.PID_KP])

    @kp.setter
    def kp(self, value: float) -> None:
        self._x[kernels.PID_KP] = value

    @property
    def ki(self) -> float:
        return float(self._x[kernels.PID_KI])

    @ki.setter
    def ki(self, value: float) -> None:
        self._x[kernels.PID_KI] = value

    @property
    def kd(self) -> float:
        return float(self._x[kernels.PID_KD])

    @kd.setter
    def kd(self, value: float) -> None:
        self._x[kernels.PID_KD] = value

    def reset(self) -> None:
        """Zero output, zero error history (as at rest with the set point met)."""
        self._x[kernels.PID_E1] = 0.0
        self._x[kernels.PID_E2] = 0.0
        self._x[kernels.PID_U] = 0.0

    def take_over(self, other: "IncrementalPid") -> None:
        """Continue from ``other``'s output and error history (a bumpless change of controller)."""
        for index in (kernels.PID_U, kernels.PID_E1, kernels.PID_E2):
            self._x[index] = other._x[index]

    def set_gains(self, kp: float, ki: float, kd: float) -> None:
        """Change the gains from the next update on."""
        self.kp = kp
        self.ki = ki
        self.kd = kd

    @property
    def gains(self) -> tuple[float, float, float]:
        """The gains (kp, ki, kd) in use."""
        return self.kp, self.ki, self.kd

    @property
    def output(self) -> float:
        """The last (clamped) output u(k), V."""
        return float(self._x[kernels.PID_U])

    def update(self, setpoint: float, measurement: float) -> float:
        """One controller sample: the new output u(k), V (clamped, and carried clamped as
        u(k−1): the anti-windup, see :func:`twin.kernels.pid_step`)."""
        return float(
            kernels.pid_update(self._x, 0, self._c, 0, float(setpoint), float(measurement))
        )


class FuzzyPid(IncrementalPid):
    """An incremental PID whose gains are the base gains plus the fuzzy tuner's Δk (≥ 0).

    ``kp``, ``ki``, ``kd`` (and ``gains``) are the gains in use, overwritten at each tuning;
    ``base_gains`` are the ones tuned around (``config.base_gains`` at the controller's dt).
    (:func:`twin.kernels.fuzzy_pid_update`.)
    """

    __slots__ = ("tuner",)

    _STATE = kernels.FUZZY_PID_STATE
    _PARAMS = kernels.FUZZY_PID_PARAMS

    def __init__(self, config: SpeedControllerConfig, dt: float) -> None:
        super().__init__(config, dt)
        c = self._c
        c[kernels.FUZZY_KP0], c[kernels.FUZZY_KI0], c[kernels.FUZZY_KD0] = self.gains
        fuzzy = config.fuzzy
        ratio = self.dt / config.sample_period_s
        if ratio != 1.0:
            fuzzy = fuzzy.model_copy(
                update={"dki_max": fuzzy.dki_max * ratio, "dkd_max": fuzzy.dkd_max / ratio}
            )
        self.tuner = FuzzyTuner(fuzzy)
        c[kernels.FUZZY_INV_DT] = 1.0 / self.dt
        c[kernels.FUZZY_PERIOD] = fuzzy.tuning_period

    def reset(self) -> None:
        """Zero output and history; gains back to the base gains."""
        super().reset()
        self.set_gains(*self.base_gains)
        self._x[kernels.PID_COUNT] = 0.0

    @property
    def base_gains(self) -> tuple[float, float, float]:
        """The gains tuned around (kp0, ki0, kd0), per sample of this controller's dt."""
        c = self._c
        return float(c[kernels.FUZZY_KP0]), float(c[kernels.FUZZY_KI0]), float(c[kernels.FUZZY_KD0])

    def take_over(self, other: IncrementalPid) -> None:
        """Continue from ``other``'s output and history; re-tune on the next update."""
        super().take_over(other)
        self._x[kernels.PID_COUNT] = 0.0

    def update(self, setpoint: float, measurement: float) -> float:
        """Tune the gains (every ``tuning_period`` samples), then one PID sample."""
        tuner = self.tuner
        return float(
            kernels.fuzzy_pid_update(
                self._x,
                0,
                self._c,
                0,
                tuner._c,
                0,
                tuner._tables,
                float(setpoint),
                float(measurement),
            )
        )


BENCH_TARGET_MOTOR_RPM = 1000.0
"""The paper's Table 2 step: 1000 r/min of the bare motor shaft."""

BENCH_TARGET_WHEEL_RAD_S = BENCH_TARGET_MOTOR_RPM * 2.0 * math.pi / 60.0 / MotorConfig().gear_ratio
"""The same step at the gearbox output (30:1), where the controller's units are: 3.49 rad/s."""


def bench_speed_controller_config() -> SpeedControllerConfig:
    """The paper's Table 2 bench test: the motor alone (load inertia 0), T = 1 ms, true speed.

    Base gains: pole_placement_pi(MotorConfig(), 0, 1e-3, ζ = 0.7, ω = 100 rad/s), rounded; ω is
    a round value about 1.7× the open-loop pole (58 rad/s), twenty times below the electrical pole,
    chosen so the plain loop's rise time is of the order of the paper's plain PID. The fuzzy
    ranges follow the same rules as the loaded default: e_max = the step (3.49 rad/s), ec_max =
    half the plain loop's peak |de/dt| (285 rad/s²), Δkp_max = Δkd_max = kp0/2, Δki_max = ki0/2.
    """
    return SpeedControllerConfig(
        base_gains=PidGains(kp=0.444, ki=0.0561, kd=0.0),
        fuzzy=FuzzyConfig(
            e_max_rad_s=3.49,
            ec_max_rad_s2=150.0,
            dkp_max=0.222,
            dki_max=0.028,
            dkd_max=0.222,
        ),
    )
