"""Wheel encoders and the MEMS gyro of the inertial unit.

Encoder: an incremental encoder on the motor shaft, ``counts_per_wheel_rev`` counts per wheel
revolution after the gearbox. The count is the floor of the wheel angle in counts; the speed is
estimated over a window of ``speed_window`` samples,

    ω̂ = 2π/N · (c_k − c_{k−W}) / (W·dt)

because at 0.5 m/s a 1920-count encoder gives about 3 counts per millisecond: a one-sample
difference would be mostly quantisation.

Gyro (PARAMETERS.md, MPU-6050/9250 class), sampled at the navigation rate (100 Hz by default):

    ω_meas = (1 + s)·ω + b + n,          n ~ N(0, (density·√fs)²)
    b = b_turn_on + b_GM + b_injected,   b_GM,k+1 = e^{−dt/τ}·b_GM,k + σ_BI·√(1 − e^{−2dt/τ})·w

with s the scale-factor error and b_turn_on the residual bias after start-up calibration, each
drawn once per seed, and b_injected a user-injected drift: a step plus a ramp from the moment it
was set. The inertial unit's angle (the paper's observation Z_k) is the integral of ω_meas, as an
MPU's on-chip yaw would be.

The unit delivers its output a latency L late (its digital low-pass filter's group delay): ω in
the equation above is then the true rate of L earlier. The twin's true rate is the mean over
each sample period T, piecewise constant, so with L = (m + f)·T, 0 ≤ f < 1, the mean over the
period ending L ago is exactly (1 − f)·ω_{k−m} + f·ω_{k−m−1}.
"""

import math

import numpy as np
from pydantic import Field

from twin import kernels
from twin.frozen import FrozenModel
from twin.kernels import FloatArray, IntArray
from twin.noise import NormalStream
from twin.snapshot import InjectedDrift

DEG = math.pi / 180.0


class EncoderConfig(FrozenModel):
    """The wheel encoders."""

    counts_per_wheel_rev: int = Field(
        1920,
        ge=4,
        le=10_000_000,
        description="Counts per wheel revolution: 64 per motor revolution × 30:1 gear (Pololu 37D).",
    )
    speed_window: int = Field(
        10,
        ge=1,
        le=1000,
        description="Samples of the speed loop over which wheel speed is estimated (10 × 1 ms).",
    )


class Encoder(kernels.ArrayPart):
    """One wheel's incremental encoder: quantised count and windowed speed estimate.

    Its counts are an integer array and its constants a small one (laid out in
    :mod:`twin.kernels`, whose :func:`~twin.kernels.encoder_sample` reads it).
    """

    __slots__ = ("_n", "_rad_per_count")

    def __init__(self, config: EncoderConfig, dt: float) -> None:
        counts_per_rad = config.counts_per_wheel_rev / (2.0 * math.pi)
        self._rad_per_count = 1.0 / counts_per_rad
        window = config.speed_window
        c = np.zeros(kernels.ENCODER_PARAMS)
        c[kernels.ENCODER_COUNTS_PER_RAD] = counts_per_rad
        c[kernels.ENCODER_SPEED_GAIN] = self._rad_per_count / (window * dt)
        self._c: FloatArray = c
        self._n: IntArray = np.zeros(kernels.ENCODER_WINDOW + window, dtype=np.int64)

    @property
    def count(self) -> int:
        """The count at the last sample."""
        return int(self._n[kernels.ENCODER_COUNT])

    def sample(self, wheel_angle_rad: float) -> float:
        """Read the count at the current wheel angle; return the windowed speed in rad/s."""
        return float(kernels.encoder_sample(self._n, self._c, 0, float(wheel_angle_rad)))

    @property
    def angle_rad(self) -> float:
        """The wheel angle the count stands for."""
        return self.count * self._rad_per_count


class GyroDrift(FrozenModel):
    """An injected gyro drift: a bias step plus a ramp, from the moment it is set."""

    bias_dps: float = Field(0.0, ge=-50.0, le=50.0, description="Bias step in °/s.")
    ramp_dps_per_s: float = Field(
        0.0,
        ge=-5.0,
        le=5.0,
        description="Bias ramp in °/s per second, from the moment of injection.",
    )


class GyroConfig(FrozenModel):
    """The inertial unit's yaw-rate gyro (MEMS, MPU-6050/9250 class)."""

    noise_density_dps_rt_hz: float = Field(
        0.005, ge=0.0, le=1.0, description="Rate noise density, °/s/√Hz (MPU-6050/9250 datasheets)."
    )
    bias_instability_dph: float = Field(
        4.6,
        ge=0.0,
        le=1000.0,
        description="Gauss–Markov bias instability σ in °/h (AirSim ImuSimpleParams).",
    )
    bias_correlation_time_s: float = Field(
        500.0, gt=0.0, le=1e6, description="Gauss–Markov correlation time τ (AirSim)."
    )
    turn_on_bias_sigma_dps: float = Field(
        0.3,
        ge=0.0,
        le=20.0,
        description=(
            "1σ of the bias left at start-up, drawn once per seed, °/s. The default, 0.3 °/s, is a "
            "MEMS gyro calibrated at standstill that then warms up: the MPU-6050 datasheet gives "
            "a zero-rate output that varies by ±20 °/s over −40…+85 °C (≈ 0.16 °/s per K), so a "
            "board warming by about 2 K after the calibration (drives, regulator; the 2 K is "
            "assumed) leaves ≈ 0.3 °/s. PARAMETERS.md first chose the value as the drift the "
            "paper's conventional figures imply. A gyro calibrated and kept at its temperature "
            "leaves about 0.02 °/s (the 'calibrated' profile)."
        ),
    )
    scale_factor_sigma: float = Field(
        0.01,
        ge=0.0,
        le=0.1,
        description="1σ of the scale-factor error, drawn once per seed (1 %; PARAMETERS.md: "
        "datasheets give up to ±3 %).",
    )
    latency_s: float = Field(
        0.0048,
        ge=0.0,
        le=0.5,
        description="Delay of the inertial unit's output, s. An MPU-6050 sampled at 100 Hz "
        "needs its digital low-pass below the 50 Hz Nyquist rate: DLPF_CFG = 3, 42 Hz, whose "
        "gyro delay the register map gives as 4.8 ms (register 26). The ideal budget has none "
        "(0).",
    )
    drift: GyroDrift = Field(
        default_factory=GyroDrift, description="Drift injected from the start of the run."
    )

    @classmethod
    def profile(cls, name: str) -> "GyroConfig":
        """A named gyro: ``uncalibrated`` (the default, the drift the paper's conventional
        figures imply) or ``calibrated`` (bias measured at standstill before the run)."""
        try:
            return cls.model_validate(GYRO_PROFILES[name])
        except KeyError:
            raise ValueError(
                f"unknown gyro profile {name!r}; known: {sorted(GYRO_PROFILES)}"
            ) from None


#: Named gyro configurations (PARAMETERS.md, "What decides the numbers").
GYRO_PROFILES: dict[str, dict[str, float]] = {
    "uncalibrated": {"turn_on_bias_sigma_dps": 0.3},
    "calibrated": {"turn_on_bias_sigma_dps": 0.02},
}


class Gyro:
    """The yaw-rate gyro and the inertial unit's integrated angle."""

    __slots__ = (
        "_bias_rng",
        "_delay_fraction",
        "_delay_line",
        "_drift_bias",
        "_drift_ramp",
        "_drift_start_s",
        "_gm_decay",
        "_gm_drive",
        "_injected",
        "_white_rng",
        "_white_sigma",
        "angle_rad",
        "bias_gm",
        "drift",
        "dt",
        "last_white_rad_s",
        "rate_rad_s",
        "scale_factor_error",
        "turn_on_bias",
    )

    def __init__(
        self,
        config: GyroConfig,
        sample_rate_hz: float,
        white: NormalStream,
        bias_walk: NormalStream,
        constants: np.random.Generator,
    ) -> None:
        self.dt = 1.0 / sample_rate_hz
        self._white_rng = white
        self._bias_rng = bias_walk
        self._white_sigma = config.noise_density_dps_rt_hz * DEG * math.sqrt(sample_rate_hz)
        decay = math.exp(-self.dt / config.bias_correlation_time_s)
        sigma_bi = config.bias_instability_dph * DEG / 3600.0
        self._gm_decay = decay
        self._gm_drive = sigma_bi * math.sqrt(1.0 - decay * decay)
        # The true rates of the last m + 2 periods, newest first, for the latency (None: none).
        self._delay_line: list[float] | None = None
        self._delay_fraction = 0.0
        if config.latency_s > 0.0:
            periods = config.latency_s / self.dt
            whole = math.floor(periods)
            self._delay_fraction = periods - whole
            self._delay_line = [0.0] * (whole + 2)
        # Drawn in a fixed order from their own stream, so they never depend on anything else.
        self.turn_on_bias = float(constants.normal(0.0, config.turn_on_bias_sigma_dps * DEG))
        self.scale_factor_error = float(constants.normal(0.0, config.scale_factor_sigma))
        self.bias_gm = float(constants.normal(0.0, sigma_bi))
        self.angle_rad = 0.0
        self.rate_rad_s = 0.0
        self.last_white_rad_s = 0.0
        self._drift_bias = 0.0
        self._drift_ramp = 0.0
        self._drift_start_s = 0.0
        #: The drift injected now.
        self.drift = config.drift
        self.set_drift(config.drift, 0.0)

    def set_drift(self, drift: GyroDrift, now_s: float) -> None:
        """Inject a drift from ``now_s`` on (replacing any earlier one)."""
        self.drift = drift
        self._drift_bias = drift.bias_dps * DEG
        self._drift_ramp = drift.ramp_dps_per_s * DEG
        self._drift_start_s = now_s
        active = drift.bias_dps != 0.0 or drift.ramp_dps_per_s != 0.0
        self._injected = InjectedDrift(
            bias_dps=drift.bias_dps,
            ramp_dps_per_s=drift.ramp_dps_per_s,
            since_t_s=now_s if active else None,
        )

    def injected_drift(self) -> InjectedDrift:
        """The drift injected now, and since when (``None`` while none is)."""
        return self._injected

    def injected_bias(self, now_s: float) -> float:
        """The injected part of the bias at ``now_s``, rad/s."""
        return self._drift_bias + self._drift_ramp * (now_s - self._drift_start_s)

    def bias(self, now_s: float) -> float:
        """The whole bias at ``now_s``, rad/s (truth, for diagnostics)."""
        return self.turn_on_bias + self.bias_gm + self.injected_bias(now_s)

    def sample(self, true_rate_rad_s: float, now_s: float) -> float:
        """Measure the mean true yaw rate over the last sample period (as the unit delivers it,
        ``latency_s`` late); integrate the angle."""
        line = self._delay_line
        if line is not None:
            line.pop()
            line.insert(0, true_rate_rad_s)
            f = self._delay_fraction
            true_rate_rad_s = (1.0 - f) * line[-2] + f * line[-1]
        # self.bias(now_s), written out: this runs at every navigation step.
        bias = (
            self.turn_on_bias
            + self.bias_gm
            + (self._drift_bias + self._drift_ramp * (now_s - self._drift_start_s))
        )
        white = self._white_sigma * self._white_rng.next()
        self.last_white_rad_s = white
        rate = (1.0 + self.scale_factor_error) * true_rate_rad_s + bias + white
        self.bias_gm = self._gm_decay * self.bias_gm + self._gm_drive * self._bias_rng.next()
        self.rate_rad_s = rate
        self.angle_rad += rate * self.dt
        return rate
