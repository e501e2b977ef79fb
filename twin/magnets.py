"""Magnetic nails in the floor and the two-sensor HMC1022 bar that reads them (paper, eqs. 11–12).

**The nail.** A small permanent magnet set flush in the floor, its moment m pointing up (north
face up). Seen from 30 mm or more it is a point dipole at the magnet's *centre*, half its height
below the floor (within 1 % of the exact cylinder field there). At a point a height h above the
dipole and a horizontal distance ρ from it, r² = ρ² + h², the vertical field is

    B_z = (μ0·m / 4π) · (3h² − r²) / r⁵                                              (dipole)

On the axis (ρ = 0) this is 2·(μ0/4π)·m/h³; with m = 0.25 A·m², the sensors 40 mm above the
magnet face and a 10 mm tall magnet, h = 45 mm and the peak is 5.49 gauss. B_z changes sign at
ρ = √2·h (64 mm).

**The bar.** Two single-axis HMC1022 channels (z axis) on a bar across the vehicle, a distance
``bar_forward_offset_m`` ahead of the drive axle. In the bar frame x is forward (along), y to the
vehicle's *left* (lateral); sensor 1 sits at y = +s/2 (left), sensor 2 at y = −s/2 (right). Each
channel reads

    B_i = Σ_nails B_z(nail − sensor_i) + b_i + n_i + w_i,
    b_i ~ N(0, σ_b) once,  n_i ~ N(0, σ_n),  w_i ~ N(0, σ_w)

clipped at the sensor's field range (±6 gauss), then goes through the bridge (sensitivity ×
supply, 5 mV/gauss) and the amplifier (× 83) onto mid-supply. n_i is the read noise of the
chain; w_i the interference of the vehicle's PWM motor drives and their cabling, referred to
the bridge's output as a field: it is there on the vehicle, not on the calibration bench,
where the drives are off.

    U_i = U_mid + G·B_i,     G = 0.415 V/gauss,  U_mid = 2.5 V

and a 10-bit ADC at 5 V quantises it (LSB = 5 V / 1024 = 4.9 mV = 0.012 gauss).

**Eqs. 11–12.** ΔU = U1 − U2 (eq. 11) and Δd ≈ k*·ΔU (eq. 12). Here Δd is the lateral position
of the nail in the bar frame: the nail's y coordinate relative to the bar's centre, positive when
the nail lies to the vehicle's left, in metres, taken at the reading where the bar is over the
nail (along ≈ 0). A nail to the left is nearer sensor 1, so U1 > U2: ΔU > 0 and k* > 0. The twin
fits Δd = k*·ΔU + c; the intercept c absorbs the two channels' offsets (the paper's form has
none). k* is never typed in: :func:`calibrate` sweeps the bar across a nail on a bench jig and
fits it from the bar's own noisy, offset, quantised outputs, and finds the linear range as the
largest symmetric span where the fit's residual stays under ``linearity_tolerance_m`` and the
response is monotonic.

With the defaults (derived by this model): differential slope 0.239 gauss/mm at Δd = 0, so
k* = 10.07 mm/V for the tangent and ≈ 10.3 mm/V for the fit over ±18 mm (largest residual
0.46 mm noise-free; a 1 mm tolerance would give ±21 mm and k* ≈ 10.5 mm/V); the differential
peaks at Δd = ±30.9 mm (5.45 gauss) and then falls again, so a nail 45–60 mm off gives the same
ΔU as one 8–18 mm off. The summed field B1 + B2 tells the two
apart (3.4 gauss at Δd = 0, 4.8 at ±18 mm, but 3.9 at 45 mm and 1.6 at 60 mm), so the
calibration also records the sum over the linear range and a reading whose sum disagrees is
reported out of range.

**The normalised difference (beyond the paper).** A nail's strength and the sensors' height
over it scale both channels alike, so they move ΔU, and with it eq. 12's Δd, while the ratio

    q = (U1 − U1₀ − (U2 − U2₀)) / (U1 − U1₀ + U2 − U2₀) = (B1 − B2) / (B1 + B2),

each channel taken beyond its zero U_i₀ (its output with no nail near, read on the bench: the
channels' offsets would otherwise weigh more in q the weaker the field), does not see the
strength at all, and the height far less (the difference over the sum of a
position-sensitive pair). q grows with the offset over the whole span where the sum is above
the detection threshold (0.34 at 10 mm, 0.95 at 25 mm, 1.02 at 40 mm, 1.06 at 50 mm), with no
far branch that mimics a nearer nail, and hardly changes with the along-track offset (under
0.1 mm at 2.5 mm along). The same bench sweep gives its table (:meth:`Calibration.ratio_offset`);
it is flat beyond the extremum of ΔU (0.004 per mm at 35 mm against 0.054 at the centre), so
the bar's noise weighs more there.

**The nail in reach.** On the vehicle a nail need not be the one the bench calibrated: its moment
may be m·(1 + ε) and the sensors may pass it δh higher or lower (:mod:`twin.nails`).
:meth:`SensorBar.over_nail` sets both for the readings that follow; the field of every nail read
is then B_z at h + δh with moment m·(1 + ε). With nails at least twice the bar's reach apart only
one nail is ever in reach, so this is exact there.

**Detection.** :class:`NailDetector` watches the summed field: a pass starts when it rises above
``detection_threshold_gauss``, ends when it falls below ``detection_release_gauss``, and reports
the reading taken at the sample where the sum peaked (the bar then lies over the nail,
along ≈ 0).

All randomness comes from ``numpy.random.Generator`` objects passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Self, cast

import numpy as np
import numpy.typing as npt
from pydantic import Field, model_validator

from twin import kernels
from twin.frozen import FrozenModel
from twin.noise import NormalStream
from twin.records import slot_init

MU0_OVER_4PI = 1e-7
"""μ0/4π in T·m/A (exact to the 2019 SI's 1e-10)."""

GAUSS_PER_TESLA = 1e4

MIN_DIPOLE_DEPTH_M = 0.001
"""The least height of the sensors above a dipole that :meth:`SensorBar.over_nail` sets, m."""

FloatArray = npt.NDArray[np.float64]

RATIO_SMOOTHING_M = 0.0015
"""Half-width of the span of sweep points each value of the normalised difference's table is
fitted through, m (:func:`calibrate`)."""


class MagnetConfig(FrozenModel):
    """The nails, the HMC1022 sensor bar, its output chain, detection and the calibration jig."""

    moment_am2: float = Field(
        0.25,
        gt=0.0,
        le=100.0,
        description="Magnetic moment of a nail, A·m² (PARAMETERS: derived; a ferrite Ø10×10 mm or "
        "NdFeB Ø6×6 mm; a stronger nail saturates the HMC1022).",
    )
    magnet_height_m: float = Field(
        0.010,
        ge=0.0,
        le=0.1,
        description="Height of the magnet body, m; the dipole sits half of it below the floor "
        "(PARAMETERS: Ø10×10 mm nail).",
    )
    sensor_height_m: float = Field(
        0.040,
        gt=0.0,
        le=0.5,
        description="Height of the sensors above the magnet face (the floor), m (PARAMETERS: 40 mm, "
        "range 20–60, Götting/Naviq practice).",
    )
    sensor_spacing_m: float = Field(
        0.060,
        gt=0.0,
        le=1.0,
        description="Distance between the two HMC1022 channels across the bar, m; they sit at "
        "±s/2 (PARAMETERS: derived).",
    )
    bar_forward_offset_m: float = Field(
        0.15,
        ge=0.0,
        le=2.0,
        description="Distance of the sensor bar ahead of the drive axle, m (assumed).",
    )
    sensitivity_mv_per_v_per_gauss: float = Field(
        1.0,
        gt=0.0,
        le=10.0,
        description="HMC1022 bridge sensitivity, mV per V of supply per gauss (PARAMETERS: "
        "Honeywell datasheet, 0.8–1.25, not fully confirmed).",
    )
    bridge_supply_v: float = Field(
        5.0, gt=0.0, le=30.0, description="HMC1022 bridge supply, V (PARAMETERS: datasheet)."
    )
    amplifier_gain: float = Field(
        83.0,
        gt=0.0,
        le=1e5,
        description="Voltage gain of the amplifier after the bridge, dimensionless; 83 makes the "
        "chain 0.415 V/gauss with the default bridge (PARAMETERS: output chain, assumed).",
    )
    output_mid_v: float = Field(
        2.5,
        ge=0.0,
        le=30.0,
        description="Amplifier output at zero field (mid-supply), V (PARAMETERS: assumed).",
    )
    adc_bits: int = Field(
        10, ge=1, le=24, description="ADC resolution, bits (PARAMETERS: 10-bit, assumed)."
    )
    adc_reference_v: float = Field(
        5.0,
        gt=0.0,
        le=30.0,
        description="ADC full scale, V; LSB = reference / 2**bits (PARAMETERS: 5 V, assumed).",
    )
    clip_gauss: float = Field(
        6.0,
        gt=0.0,
        le=100.0,
        description="Field range of each HMC1022 channel, gauss; the channel is clipped there "
        "(PARAMETERS: datasheet ±6 gauss).",
    )
    offset_sigma_gauss: float = Field(
        0.05,
        ge=0.0,
        le=10.0,
        description="Residual offset of each channel, gauss, 1σ, drawn once per sensor per seed "
        "(PARAMETERS: assumed).",
    )
    noise_sigma_gauss: float = Field(
        0.01,
        ge=0.0,
        le=10.0,
        description="White read noise of each channel per sample, gauss, 1σ (assumed).",
    )
    drive_noise_gauss: float = Field(
        0.03,
        ge=0.0,
        le=10.0,
        description="Interference of the PWM motor drives and their cabling on each channel, "
        "white per sample, gauss at the bridge's output, 1σ; on the vehicle only, not on the "
        "calibration bench. The HMC1022's own noise is tiny (about 50 nV/√Hz, 10 µgauss/√Hz at "
        "5 mV/gauss: 0.1 mgauss over 100 Hz); drives switching amperes a few centimetres away "
        "add far more: a few hundredths of a gauss (assumed, PARAMETERS.md). The ideal budget "
        "has none (0).",
    )
    detection_threshold_gauss: float = Field(
        1.0,
        gt=0.0,
        le=100.0,
        description="A pass over a nail starts when the summed field B1 + B2 rises above this, "
        "gauss (assumed; the sum is 3.4 gauss over a centred nail and 1.6 at 60 mm off).",
    )
    detection_release_gauss: float = Field(
        0.8,
        gt=0.0,
        le=100.0,
        description="The pass ends when the summed field falls below this, gauss; at most the "
        "threshold (hysteresis against noise, assumed).",
    )
    active_window_m: float = Field(
        0.15,
        gt=0.0,
        le=2.0,
        description="Horizontal distance from the bar's centre within which a nail is worth "
        "reading, m; beyond it its field is below 0.05 gauss (assumed).",
    )
    calibration_span_m: float = Field(
        0.060,
        gt=0.0,
        le=0.5,
        description="The calibration jig sweeps the nail across ±this lateral offset, m "
        "(assumed; covers the differential's extremum at ±31 mm and the far branch beyond it, "
        "whose readings mimic nearer ones).",
    )
    calibration_points: int = Field(
        241,
        ge=11,
        le=100_001,
        description="Number of evenly spaced lateral offsets in the calibration sweep "
        "(assumed; 241 over ±60 mm is a 0.5 mm step).",
    )
    calibration_samples_per_point: int = Field(
        4,
        ge=1,
        le=10_000,
        description="Readings averaged at each calibration offset (assumed).",
    )
    zero_samples: int = Field(
        100,
        ge=1,
        le=100_000,
        description="Readings averaged on the bench, with no nail near, for each channel's zero "
        "output (one second at 100 Hz, assumed): the normalised difference is taken of the "
        "fields beyond it.",
    )
    linearity_tolerance_m: float = Field(
        0.0005,
        gt=0.0,
        le=0.1,
        description="Largest fit residual allowed inside the linear range, m (assumed: half of "
        "a 1 mm budget, the rest left to noise, quantisation and nail placement).",
    )
    sum_tolerance_fraction: float = Field(
        0.15,
        gt=0.0,
        le=1.0,
        description="A reading is in range only if its summed field is within this fraction of "
        "the calibrated sum at the estimated offset. It must admit the nails' own spread: "
        "their strength (2 %) and the floor's height at them (2 mm; the sum changes by "
        "2–2.5 %/mm over a nail within ±5 mm, the offsets of a vehicle on its line, and "
        "4.8 %/mm at ±18 mm) spread the sum by 5.4 % (1σ) about the bench's on the line: 3σ, "
        "rounded, 0.15 (at ±18 mm, 10 % 1σ, one reading in eight is rejected). It still "
        "rejects most nails beyond the differential's extremum, whose sum is 18 % or more too "
        "low within the linear range. The ideal budget's identical nails on a flat floor keep "
        "0.05 (noise and a 2.5 mm along-track miss move the sum by under 1 %).",
    )

    @model_validator(mode="after")
    def _release_below_threshold(self) -> Self:
        if self.detection_release_gauss > self.detection_threshold_gauss:
            raise ValueError("detection_release_gauss must not exceed detection_threshold_gauss")
        return self

    @property
    def dipole_depth_m(self) -> float:
        """Vertical distance from the dipole (magnet centre) to the sensors, m."""
        return self.sensor_height_m + 0.5 * self.magnet_height_m

    @property
    def output_v_per_gauss(self) -> float:
        """Gain of the whole chain, bridge and amplifier, V/gauss."""
        return (
            self.sensitivity_mv_per_v_per_gauss * 1e-3 * self.bridge_supply_v * self.amplifier_gain
        )

    @property
    def adc_lsb_v(self) -> float:
        """One ADC step, V."""
        return self.adc_reference_v / float(2**self.adc_bits)

    @property
    def sensor_lateral_m(self) -> tuple[float, float]:
        """Lateral positions of sensor 1 (left) and sensor 2 (right) in the bar frame, m."""
        return 0.5 * self.sensor_spacing_m, -0.5 * self.sensor_spacing_m


def dipole_field_z_tesla(
    along_m: npt.ArrayLike,
    lateral_m: npt.ArrayLike,
    height_m: npt.ArrayLike,
    moment_am2: npt.ArrayLike,
) -> FloatArray:
    """Vertical field of upright point dipoles, T, broadcast over all arguments.

    ``along_m``, ``lateral_m``: horizontal offset from the dipole to the field point; ``height_m``:
    vertical distance from the dipole up to the field point (h); ``moment_am2``: signed moment
    (positive = north up). B_z = (μ0·m/4π)·(3h² − r²)/r⁵, r² = along² + lateral² + h².
    """
    x = np.asarray(along_m, dtype=np.float64)
    y = np.asarray(lateral_m, dtype=np.float64)
    h = np.asarray(height_m, dtype=np.float64)
    m = np.asarray(moment_am2, dtype=np.float64)
    r2 = x * x + y * y + h * h
    return np.asarray(MU0_OVER_4PI * m * (3.0 * h * h - r2) / (r2 * r2 * np.sqrt(r2)))


@slot_init
@dataclass(frozen=True, slots=True)
class BarReading:
    """One sample of the bar: both channels as fields and as ADC voltages.

    Fields are what each HMC1022 channel reports (true field + offset + noise, clipped at
    ±clip_gauss); voltages are after the output chain and the ADC (multiples of one LSB).
    """

    field_left_gauss: float
    field_right_gauss: float
    u1_v: float
    u2_v: float
    clipped_left: bool
    clipped_right: bool
    sum_gauss: float

    @property
    def delta_u_v(self) -> float:
        """Eq. 11: ΔU = U1 − U2, V (positive when the nail lies to the left)."""
        return self.u1_v - self.u2_v

    @property
    def clipped(self) -> bool:
        """Either channel clipped (field range or ADC rail)."""
        return self.clipped_left or self.clipped_right


def _as_offsets(nail_offsets_body: npt.ArrayLike) -> FloatArray:
    offsets = np.asarray(nail_offsets_body, dtype=np.float64)
    if offsets.ndim == 1:
        offsets = offsets.reshape(-1, 2)
    if offsets.ndim != 2 or offsets.shape[1] != 2:
        raise ValueError("nail offsets must have shape (N, 2): columns along_m, lateral_m")
    return offsets


class SensorBar:
    """The two HMC1022 channels with their offsets (drawn once, at construction, from ``rng``).

    ``rng`` is also the stream of the white read noise unless :meth:`read` is given another.
    ``drive_noise`` is the stream of the motor drives' interference, which only the vehicle's
    readings (:meth:`read_near`) carry.
    """

    __slots__ = (
        "_depth",
        "_drive_noise",
        "_drive_sigma",
        "_noise",
        "_p",
        "_rng",
        "_sample",
        "_sensor_y",
        "config",
        "offsets_gauss",
    )

    def __init__(
        self,
        config: MagnetConfig,
        rng: np.random.Generator,
        drive_noise: NormalStream | None = None,
    ) -> None:
        self.config = config
        self._rng = rng
        self.offsets_gauss: FloatArray = rng.normal(0.0, config.offset_sigma_gauss, size=2)
        self._sensor_y = np.array(config.sensor_lateral_m, dtype=np.float64)
        self._depth = config.dipole_depth_m
        self._noise = config.noise_sigma_gauss
        self._drive_sigma = config.drive_noise_gauss if drive_noise is not None else 0.0
        self._drive_noise = drive_noise
        # The constants and the nail in reach, as the compiled reading takes them (laid out in
        # twin.kernels), and the last sample read.
        p = np.zeros(kernels.BAR_PARAMS)
        p[kernels.BAR_FIELD_K] = MU0_OVER_4PI * config.moment_am2 * GAUSS_PER_TESLA
        p[kernels.BAR_H2] = self._depth * self._depth
        p[kernels.BAR_OFFSET_LEFT] = float(self.offsets_gauss[0])
        p[kernels.BAR_OFFSET_RIGHT] = float(self.offsets_gauss[1])
        p[kernels.BAR_Y_LEFT], p[kernels.BAR_Y_RIGHT] = config.sensor_lateral_m
        p[kernels.BAR_NOISE] = self._noise
        p[kernels.BAR_DRIVE_SIGMA] = self._drive_sigma
        p[kernels.BAR_CLIP] = config.clip_gauss
        p[kernels.BAR_GAIN] = config.output_v_per_gauss
        p[kernels.BAR_MID] = config.output_mid_v
        p[kernels.BAR_LSB] = config.adc_lsb_v
        p[kernels.BAR_TOP] = float(2**config.adc_bits - 1)
        self._p: FloatArray = p
        self._sample: FloatArray = np.zeros(kernels.READ_STATE)
        # A sample of no nail and no noise: this loads the compiled reading with the bar, not
        # at the first nail in the middle of a run.
        kernels.bar_read(self._sample, p, np.zeros((0, 2)), 0, 0.0, 0.0, 0.0, 0.0)

    def over_nail(self, moment_scale: float, height_offset_m: float) -> None:
        """The nail in reach from now on: its moment over the configured one and how much
        farther than nominal the sensors pass over it, m (see the module's docstring)."""
        p = self._p
        p[kernels.BAR_FIELD_K], p[kernels.BAR_H2] = self.field_constants(
            moment_scale, height_offset_m
        )

    def field_constants(self, moment_scale: float, height_offset_m: float) -> tuple[float, float]:
        """What :meth:`over_nail` sets for such a nail: the field constant μ0·m/4π in gauss·m³
        and the squared height of the sensors over its dipole, m²."""
        depth = self._depth + height_offset_m
        if depth < MIN_DIPOLE_DEPTH_M:
            depth = MIN_DIPOLE_DEPTH_M
        field_k = MU0_OVER_4PI * (self.config.moment_am2 * moment_scale) * GAUSS_PER_TESLA
        return field_k, depth * depth

    @property
    def params(self) -> FloatArray:
        """The bar's constants and the nail in reach, as the compiled reading takes them
        (:func:`twin.kernels.bar_read`; the array is the bar's for its lifetime)."""
        return self._p

    def true_fields_gauss(
        self, nail_offsets_body: npt.ArrayLike, moments_am2: npt.ArrayLike | None = None
    ) -> FloatArray:
        """Noise-free field at sensor 1 (left) and sensor 2 (right), gauss, shape (2,)."""
        offsets = _as_offsets(nail_offsets_body)
        if offsets.shape[0] == 0:
            return np.zeros(2)
        moments = self.config.moment_am2 if moments_am2 is None else np.asarray(moments_am2)
        along = offsets[:, 0]
        # lateral distance from each sensor to each nail: rows sensors, columns nails
        lateral = offsets[np.newaxis, :, 1] - self._sensor_y[:, np.newaxis]
        bz = dipole_field_z_tesla(along[np.newaxis, :], lateral, self._depth, moments)
        return np.asarray(bz.sum(axis=1) * GAUSS_PER_TESLA)

    def read(
        self,
        nail_offsets_body: npt.ArrayLike,
        moments_am2: npt.ArrayLike | None = None,
        *,
        rng: np.random.Generator | None = None,
    ) -> BarReading:
        """One sample of the bar.

        ``nail_offsets_body``: shape (N, 2) (or (2,) for one nail), the nails' positions relative
        to the bar's centre in the bar frame: column 0 along (x, forward), column 1 lateral (y, to
        the vehicle's left), metres. N = 0 reads offsets and noise only. ``moments_am2``: per-nail
        moments (scalar or shape (N,)); default the configured one. ``rng``: the noise stream for
        this sample (the calibration jig passes its own); default the bar's.
        """
        fields = self.true_fields_gauss(nail_offsets_body, moments_am2) + self.offsets_gauss
        if self._noise > 0.0:
            fields = fields + (self._rng if rng is None else rng).normal(0.0, self._noise, size=2)
        return self._output(float(fields[0]), float(fields[1]))

    def read_near(
        self, nails: list[tuple[float, float]], noise_left: float, noise_right: float
    ) -> BarReading:
        """One sample on the vehicle, as :meth:`read` on the bench, in plain floats.

        ``nails``: (along, lateral) of each nail in the bar frame, m, all of the nail in reach's
        strength and height (:meth:`over_nail`; the configured ones until it is called).
        ``noise_left`` and ``noise_right``: standard normal draws for the two channels' read
        noise; the drives' interference is drawn from the bar's own stream.
        """
        offsets = np.array(nails, dtype=np.float64).reshape(-1, 2)
        self.sample_near(offsets, len(nails), noise_left, noise_right)
        return self.last_reading()

    def sample_near(
        self, nails: FloatArray, count: int, noise_left: float, noise_right: float
    ) -> float:
        """:meth:`read_near` of the first ``count`` rows (along, lateral) of ``nails``, kept
        for :meth:`last_reading` (:func:`twin.kernels.bar_read`); the summed field, gauss. The
        twin reads at the navigation rate while a nail is near, and most of those readings
        start no pass: they need no :class:`BarReading`."""
        drive = self._drive_noise
        if self._drive_sigma > 0.0 and drive is not None:
            drive_left = drive.next()
            drive_right = drive.next()
        else:
            drive_left = drive_right = 0.0
        return kernels.bar_read(
            self._sample, self._p, nails, count, noise_left, noise_right, drive_left, drive_right
        )

    def last_reading(self) -> BarReading:
        """The last sample read, as a :class:`BarReading`."""
        f1, f2, u1, u2, clipped_1, clipped_2, total = self._sample.tolist()
        # In the order of BarReading's fields (positional arguments are the cheaper call).
        return BarReading(f1, f2, u1, u2, clipped_1 != 0.0, clipped_2 != 0.0, total)

    def _output(self, f1: float, f2: float) -> BarReading:
        """Clip each channel at the field range, then the output chain and the ADC
        (:func:`twin.kernels.bar_output`)."""
        kernels.bar_output(self._sample, self._p, f1, f2)
        return self.last_reading()


def nail_offsets_in_bar(
    nails_xy_m: npt.ArrayLike,
    x_m: float,
    y_m: float,
    yaw_rad: float,
    config: MagnetConfig,
) -> FloatArray:
    """Positions of the nails within ``active_window_m`` of the bar, in the bar frame, shape (K, 2).

    ``nails_xy_m``: shape (N, 2), world positions (REP-103: x, y on the floor); (x_m, y_m, yaw_rad)
    the vehicle's drive-axle centre and yaw (counter-clockwise from +x). The bar sits
    ``bar_forward_offset_m`` ahead of the axle; the result's columns are along (forward) and
    lateral (to the left), ready for :meth:`SensorBar.read`.
    """
    nails = _as_offsets(nails_xy_m)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    dx = nails[:, 0] - (x_m + config.bar_forward_offset_m * c)
    dy = nails[:, 1] - (y_m + config.bar_forward_offset_m * s)
    along = c * dx + s * dy
    lateral = -s * dx + c * dy
    near = along * along + lateral * lateral <= config.active_window_m**2
    return np.column_stack((along[near], lateral[near]))


@slot_init
@dataclass(frozen=True, slots=True)
class LateralReading:
    """Eq. 12 (:meth:`Calibration.lateral_offset`) or the normalised difference
    (:meth:`Calibration.ratio_offset`) applied to one reading.

    ``delta_d_m``: estimated lateral position of the nail in the bar frame, m, positive to the
    vehicle's left. ``clipped``: a channel clipped, or ΔU lies beyond the calibrated linear
    range. ``in_range``: the estimate can be trusted: not clipped, and the summed field agrees
    with the calibration at that offset (a nail beyond the differential's extremum fails this).
    ``table_delta_d_m``: beyond the linear range but short of the differential's extremum, where
    ΔU still grows with the offset, the offset read off the calibration sweep itself (the
    curve, not eq. 12's line), when no channel clipped and the summed field agrees; NaN
    otherwise. It widens the bar's capture range from the linear ±18 mm to about ±30 mm.
    ``ambiguous``: the table reading lies beyond the calibration's unambiguous range (about
    ±22 mm), where a nail beyond the extremum (31–40 mm) can read the same: the true offset is
    at least this large, on this side, but may be larger.
    """

    delta_d_m: float
    clipped: bool
    in_range: bool
    table_delta_d_m: float = math.nan
    ambiguous: bool = False

    @property
    def usable_delta_d_m(self) -> float:
        """The offset to use: eq. 12's inside the linear range, the sweep's beyond it, or NaN."""
        return self.delta_d_m if self.in_range else self.table_delta_d_m


class Calibration(FrozenModel):
    """The result of :func:`calibrate`: eq. 12's k* with its intercept and linear range."""

    # The normalised difference's table as arrays, made on its first reading: np.interp would
    # convert the tuples at every one. A slot, not a field: a copy, a pickle or a comparison
    # leaves it out (and a copy with other values makes its own).
    __slots__ = ("_ratio_arrays",)

    k_star_m_per_v: float = Field(
        description="k* of eq. 12, m of lateral offset per V of ΔU (fitted)."
    )
    intercept_m: float = Field(
        description="Intercept c of Δd = k*·ΔU + c, m; absorbs the channels' offsets (fitted)."
    )
    linear_range_m: float = Field(
        gt=0.0, description="Half-width of the symmetric span where the fit holds, m."
    )
    max_residual_m: float = Field(
        ge=0.0, description="Largest |Δd_true − Δd_fit| over the linear range in the sweep, m."
    )
    sum_profile_offsets_m: tuple[float, ...] = Field(
        description="Lateral offsets of the sweep inside the linear range, m, increasing."
    )
    sum_profile_gauss: tuple[float, ...] = Field(
        description="Summed field B1 + B2 measured at those offsets, gauss."
    )
    sum_tolerance_fraction: float = Field(
        0.1, gt=0.0, le=1.0, description="Allowed relative disagreement of the summed field."
    )
    unambiguous_range_m: float = Field(
        0.0,
        ge=0.0,
        description=(
            "Half-width of the span where no nail beyond the differential's extremum reads like "
            "a nail inside it, m; a table reading beyond it is ambiguous."
        ),
    )
    sweep_offsets_m: tuple[float, ...] = Field(
        (),
        description="Offsets of the sweep over the monotonic span of ΔU (to the extremum), m.",
    )
    sweep_delta_u_v: tuple[float, ...] = Field(
        (), description="ΔU measured at those offsets, V, strictly monotonic."
    )
    sweep_sum_gauss: tuple[float, ...] = Field(
        (), description="Summed field measured at those offsets, gauss."
    )
    zero_u1_v: float = Field(
        2.5, description="Channel 1's output with no nail near (its zero), V, on the bench."
    )
    zero_u2_v: float = Field(
        2.5, description="Channel 2's output with no nail near (its zero), V, on the bench."
    )
    ratio_offsets_m: tuple[float, ...] = Field(
        (),
        description=(
            "Offsets of the sweep where the summed field is above the detection threshold and "
            "the normalised difference q grows with the offset, m."
        ),
    )
    ratio_values: tuple[float, ...] = Field(
        (),
        description="q = (U1 − U1₀ − U2 + U2₀) / (U1 − U1₀ + U2 − U2₀), each channel beyond its "
        "zero, measured at those offsets, increasing.",
    )

    @model_validator(mode="after")
    def _profile_matches(self) -> Self:
        if len(self.sum_profile_offsets_m) != len(self.sum_profile_gauss):
            raise ValueError("sum profile offsets and values differ in length")
        if len(self.sum_profile_offsets_m) < 2:
            raise ValueError("sum profile needs at least two points")
        if not len(self.sweep_offsets_m) == len(self.sweep_delta_u_v) == len(self.sweep_sum_gauss):
            raise ValueError("sweep offsets, ΔU and sums differ in length")
        if len(self.ratio_offsets_m) != len(self.ratio_values):
            raise ValueError("ratio offsets and values differ in length")
        return self

    @property
    def ratio_range_m(self) -> float:
        """How far to either side the normalised difference's table reaches (the nearer of its
        two ends; 0 without a table), m."""
        if not self.ratio_offsets_m:
            return 0.0
        return min(abs(self.ratio_offsets_m[0]), abs(self.ratio_offsets_m[-1]))

    def normalised_difference(self, reading: BarReading) -> tuple[float, float]:
        """q of one reading and the sum ΣU it divides by, both channels beyond their zeros
        (q = 0 where ΣU is not positive: there is nothing to divide by), V for ΣU."""
        u1 = reading.u1_v - self.zero_u1_v
        u2 = reading.u2_v - self.zero_u2_v
        total = u1 + u2
        return ((u1 - u2) / total if total > 0.0 else 0.0), total

    def ratio_offset(self, reading: BarReading) -> LateralReading:
        """Δd from the normalised difference q of one reading, off the sweep's table.

        ``in_range`` when no channel clipped and q lies within the table; otherwise
        ``clipped`` (the nail beyond the table on the side q says), never ambiguous.
        """
        q, total = self.normalised_difference(reading)
        ratios = self.ratio_values
        if len(ratios) < 2 or total <= 0.0:
            # No sum to divide by: eq. 12's reading still says on which side the nail lies.
            return LateralReading(
                delta_d_m=self.delta_d_m(reading.delta_u_v), clipped=True, in_range=False
            )
        values, offsets = self._ratio_table()
        d = float(np.interp(q, values, offsets))
        inside = ratios[0] <= q <= ratios[-1]
        clipped = reading.clipped or not inside
        return LateralReading(delta_d_m=d, clipped=clipped, in_range=not clipped)

    def _ratio_table(self) -> tuple[FloatArray, FloatArray]:
        """q's values and their offsets as arrays (made once)."""
        arrays = getattr(self, "_ratio_arrays", None)
        if arrays is None:
            arrays = (
                np.asarray(self.ratio_values, dtype=np.float64),
                np.asarray(self.ratio_offsets_m, dtype=np.float64),
            )
            object.__setattr__(self, "_ratio_arrays", arrays)
        return cast(tuple[FloatArray, FloatArray], arrays)

    @property
    def table_range_m(self) -> float:
        """Half-width of the span the sweep table covers (0 without a table), m."""
        return max((abs(v) for v in self.sweep_offsets_m), default=0.0)

    @property
    def difference_range_m(self) -> float:
        """How far to either side eq. 12 reads a nail: its sweep table's span, or its linear
        range without a table, m."""
        return self.table_range_m or self.linear_range_m

    def delta_d_m(self, delta_u_v: float) -> float:
        """Eq. 12: Δd = k*·ΔU + c, m."""
        return self.k_star_m_per_v * delta_u_v + self.intercept_m

    def expected_sum_gauss(self, delta_d_m: float) -> float:
        """Summed field the calibration measured at this lateral offset, gauss (interpolated)."""
        return float(np.interp(delta_d_m, self.sum_profile_offsets_m, self.sum_profile_gauss))

    def lateral_offset(self, reading: BarReading) -> LateralReading:
        """Δd from one reading (normally the one at the peak of a pass), with its validity."""
        d = self.delta_d_m(reading.delta_u_v)
        clipped = reading.clipped or abs(d) > self.linear_range_m
        expected = self.expected_sum_gauss(d)
        consistent = abs(reading.sum_gauss - expected) <= self.sum_tolerance_fraction * abs(
            expected
        )
        table_d = math.nan
        if clipped and not reading.clipped and len(self.sweep_delta_u_v) >= 2:
            du = reading.delta_u_v
            sweep_du = self.sweep_delta_u_v
            lo, hi = min(sweep_du[0], sweep_du[-1]), max(sweep_du[0], sweep_du[-1])
            if lo <= du <= hi:
                ascending = sweep_du[-1] > sweep_du[0]
                xs = sweep_du if ascending else sweep_du[::-1]
                ys = self.sweep_offsets_m if ascending else self.sweep_offsets_m[::-1]
                candidate = float(np.interp(du, xs, ys))
                sums = float(np.interp(candidate, self.sweep_offsets_m, self.sweep_sum_gauss))
                if abs(reading.sum_gauss - sums) <= self.sum_tolerance_fraction * abs(sums):
                    table_d = candidate
        return LateralReading(
            delta_d_m=d,
            clipped=clipped,
            in_range=not clipped and consistent,
            table_delta_d_m=table_d,
            ambiguous=abs(table_d) > self.unambiguous_range_m,
        )


def calibrate(bar: SensorBar, config: MagnetConfig, rng: np.random.Generator) -> Calibration:
    """Find k* of eq. 12 as a bench jig would: sweep the bar across one nail and fit.

    The nail (moment ``config.moment_am2``) sits directly under the bar's centre line
    (along = 0) at ``calibration_points`` lateral offsets evenly spread over
    ±``calibration_span_m``; at each the bar's own outputs (its offsets, noise drawn from ``rng``,
    quantisation) are averaged over ``calibration_samples_per_point`` readings. Δd = k*·ΔU + c is
    fitted by least squares over a symmetric span ±a, and a grows over the sweep's points while
    the largest residual stays under ``linearity_tolerance_m`` and ΔU keeps increasing with Δd;
    the last span that passes is the linear range. The sweep and fit settings come from
    ``config``; the physics is the bar's own.
    """
    offsets_m = np.linspace(
        -config.calibration_span_m, config.calibration_span_m, config.calibration_points
    )
    n = config.calibration_samples_per_point
    du = np.empty_like(offsets_m)
    total = np.empty_like(offsets_m)
    u_sum = np.empty_like(offsets_m)
    for i, d in enumerate(offsets_m):
        nail = np.array([[0.0, d]])
        readings = [bar.read(nail, config.moment_am2, rng=rng) for _ in range(n)]
        du[i] = sum(r.delta_u_v for r in readings) / n
        total[i] = sum(r.sum_gauss for r in readings) / n
        u_sum[i] = sum(r.u1_v + r.u2_v for r in readings) / n
    # Each channel's zero, with the nail taken away.
    zeros = [bar.read(np.zeros((0, 2)), rng=rng) for _ in range(config.zero_samples)]
    zero_u1 = sum(r.u1_v for r in zeros) / len(zeros)
    zero_u2 = sum(r.u2_v for r in zeros) / len(zeros)
    du_beyond = du - (zero_u1 - zero_u2)
    sum_v = u_sum - (zero_u1 + zero_u2)

    best: tuple[float, float, float, float] | None = None
    half_widths = np.unique(np.abs(offsets_m))
    for a in half_widths:
        inside = np.abs(offsets_m) <= a + 1e-12
        if np.count_nonzero(inside) < 3:
            continue
        x, y = du[inside], offsets_m[inside]
        if not np.all(np.diff(x) > 0.0) and not np.all(np.diff(x) < 0.0):
            break
        design = np.column_stack((x, np.ones_like(x)))
        (k, c), *_ = np.linalg.lstsq(design, y, rcond=None)
        worst = float(np.max(np.abs(y - design @ np.array([k, c]))))
        if worst > config.linearity_tolerance_m:
            break
        best = (float(k), float(c), float(a), worst)
    if best is None:
        raise ValueError("calibration found no linear span: check the sweep and the tolerance")
    k, c, a, worst = best
    inside = np.abs(offsets_m) <= a + 1e-12
    # The table: grow symmetrically from the centre while ΔU keeps its direction (up to the
    # extremum). Its unambiguous part ends where an offset on the far branch beyond the
    # extremum gives the same ΔU with a summed field the sum check could take for this one's.
    sign = 1.0 if du[-1] > du[0] else -1.0
    monotonic = inside.copy()
    unambiguous = a
    lookalike_seen = False
    for width in half_widths:
        span = np.abs(offsets_m) <= width + 1e-12
        if np.count_nonzero(span) < 3 or not np.all(sign * np.diff(du[span]) > 0.0):
            if width > a:
                break
            continue
        monotonic = span
        if width > a and not lookalike_seen:
            lookalike_seen = _has_lookalike(
                offsets_m, du, total, width, 2.0 * config.sum_tolerance_fraction
            )
            if not lookalike_seen:
                unambiguous = float(width)
    ratio_offsets, ratios = _ratio_table(offsets_m, du_beyond, sum_v, total, config)
    return Calibration(
        zero_u1_v=zero_u1,
        zero_u2_v=zero_u2,
        ratio_offsets_m=tuple(float(v) for v in ratio_offsets),
        ratio_values=tuple(float(v) for v in ratios),
        unambiguous_range_m=unambiguous,
        sweep_offsets_m=tuple(float(v) for v in offsets_m[monotonic]),
        sweep_delta_u_v=tuple(float(v) for v in du[monotonic]),
        sweep_sum_gauss=tuple(float(v) for v in total[monotonic]),
        k_star_m_per_v=k,
        intercept_m=c,
        linear_range_m=a,
        max_residual_m=worst,
        sum_profile_offsets_m=tuple(float(v) for v in offsets_m[inside]),
        sum_profile_gauss=tuple(float(v) for v in total[inside]),
        sum_tolerance_fraction=config.sum_tolerance_fraction,
    )


def _ratio_table(
    offsets_m: FloatArray,
    du: FloatArray,
    sum_v: FloatArray,
    total: FloatArray,
    config: MagnetConfig,
) -> tuple[FloatArray, FloatArray]:
    """The normalised difference's table: the sweep's offsets and q = ΔU/ΣU, each the value at
    that offset of a straight line fitted through the sweep's points within
    ``RATIO_SMOOTHING_M`` of it (beyond the extremum of ΔU, q grows by about one ADC step per
    sweep step: single points would not rise steadily); grown from the centre while the summed
    field stays above the detection threshold and q keeps growing."""
    step = float(offsets_m[1] - offsets_m[0]) if offsets_m.size > 1 else 0.0
    half = max(round(RATIO_SMOOTHING_M / step), 1) if step > 0.0 else 1
    detected = total > config.detection_threshold_gauss
    centre = int(np.argmin(np.abs(offsets_m)))
    empty = np.zeros(0)
    if offsets_m.size < 2 * half + 3 or not detected[centre]:
        return empty, empty
    q = np.full(offsets_m.size, np.nan)
    for i in range(half, offsets_m.size - half):
        window = slice(i - half, i + half + 1)
        if np.all(detected[window]) and np.all(sum_v[window] > 0.0):
            x = offsets_m[window] - offsets_m[i]
            y = du[window] / sum_v[window]
            # The fitted line's value at x = 0: the mean of y less the slope times the mean of x.
            slope = float(np.dot(x - x.mean(), y - y.mean()) / np.dot(x - x.mean(), x - x.mean()))
            q[i] = float(y.mean() - slope * x.mean())
    if not np.isfinite(q[centre]):
        return empty, empty
    sign = 1.0 if du[-1] > du[0] else -1.0
    lo = hi = centre
    while hi + 1 < q.size and np.isfinite(q[hi + 1]) and sign * (q[hi + 1] - q[hi]) > 0.0:
        hi += 1
    while lo > 0 and np.isfinite(q[lo - 1]) and sign * (q[lo] - q[lo - 1]) > 0.0:
        lo -= 1
    values, offsets = q[lo : hi + 1], offsets_m[lo : hi + 1]
    if sign < 0.0:
        values, offsets = values[::-1], offsets[::-1]
    return offsets, values


def _has_lookalike(
    offsets_m: FloatArray, du: FloatArray, total: FloatArray, width: float, margin: float
) -> bool:
    """Whether a far offset (beyond all with |d| <= width) mimics the edge of ±width.

    A far offset mimics an edge point when its ΔU lies between the edge point's and the next
    sweep point's inward, and its summed field is within ``margin`` of the edge point's.
    """
    for edge in (width, -width):
        i = int(np.argmin(np.abs(offsets_m - edge)))
        inward = i - 1 if edge > 0 else i + 1
        lo, hi = sorted((du[i], du[inward]))
        far = (np.abs(offsets_m) > width + 1e-12) & (np.sign(offsets_m) == np.sign(edge))
        same = far & (du >= lo - 1e-12) & (du <= hi + 1e-12)
        if np.any(np.abs(total[same] - total[i]) <= margin * abs(total[i])):
            return True
    return False


@slot_init
@dataclass(frozen=True, slots=True)
class NailPass:
    """One pass over a nail: the reading at the peak of the summed field, and when it was taken.

    ``stamp``: the value the caller passed with that reading (its time, or a sample index);
    ``samples``: how many readings the pass lasted.
    """

    reading: BarReading
    stamp: float
    samples: int


class NailDetector:
    """Finds the peak of the summed field over one pass (a small state machine).

    Feed every reading while a nail is near with :meth:`update`; it returns a :class:`NailPass`
    on the sample where the sum falls below the release level, else None. :meth:`flush` ends a
    pass early (the caller stopped reading); :meth:`reset` forgets everything.
    """

    __slots__ = ("_count", "_peak", "_peak_stamp", "release_gauss", "threshold_gauss")

    def __init__(self, threshold_gauss: float, release_gauss: float | None = None) -> None:
        release = threshold_gauss if release_gauss is None else release_gauss
        if not 0.0 < release <= threshold_gauss:
            raise ValueError("need 0 < release_gauss <= threshold_gauss")
        self.threshold_gauss = threshold_gauss
        self.release_gauss = release
        self._peak: BarReading | None = None
        self._peak_stamp = 0.0
        self._count = 0

    @classmethod
    def from_config(cls, config: MagnetConfig) -> NailDetector:
        """A detector with the configured threshold and release levels."""
        return cls(config.detection_threshold_gauss, config.detection_release_gauss)

    @property
    def in_pass(self) -> bool:
        """A pass has started and not yet ended."""
        return self._peak is not None

    def reset(self) -> None:
        """Forget any pass in progress."""
        self._peak = None
        self._peak_stamp = 0.0
        self._count = 0

    def starts_pass(self, sum_gauss: float) -> bool:
        """Whether a reading of this summed field starts a pass, outside one."""
        return sum_gauss > self.threshold_gauss

    def update(self, reading: BarReading, stamp: float = 0.0) -> NailPass | None:
        """Take one reading; the finished pass when this reading ends one, else None."""
        if self._peak is None:
            if self.starts_pass(reading.sum_gauss):
                self._peak, self._peak_stamp, self._count = reading, stamp, 1
            return None
        if reading.sum_gauss < self.release_gauss:
            return self.flush()
        self._count += 1
        if reading.sum_gauss > self._peak.sum_gauss:
            self._peak, self._peak_stamp = reading, stamp
        return None

    def flush(self) -> NailPass | None:
        """End the pass in progress now and return it (None when there is none)."""
        if self._peak is None:
            return None
        result = NailPass(reading=self._peak, stamp=self._peak_stamp, samples=self._count)
        self.reset()
        return result
