"""Tests of the magnetic-nail model, the HMC1022 bar, the calibration of eq. 12 and the detector."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from twin.magnets import (
    GAUSS_PER_TESLA,
    BarReading,
    Calibration,
    MagnetConfig,
    NailDetector,
    NailPass,
    SensorBar,
    calibrate,
    dipole_field_z_tesla,
    nail_offsets_in_bar,
)
from twin.noise import NormalStream

DEFAULT = MagnetConfig()
IDEAL = DEFAULT.model_copy(update={"noise_sigma_gauss": 0.0, "offset_sigma_gauss": 0.0})


def ideal_bar() -> SensorBar:
    return SensorBar(IDEAL, np.random.default_rng(0))


def differential_gauss(bar: SensorBar, d_m: float) -> float:
    fields = bar.true_fields_gauss([[0.0, d_m]])
    return float(fields[0] - fields[1])


def cylinder_bz_tesla(
    moment_am2: float, radius_m: float, height_m: float, point: tuple[float, float, float]
) -> float:
    """B_z of a uniformly magnetised cylinder (centre at the origin, axis z) by Biot–Savart.

    The magnetisation M = m/V is a surface current K = M around the side; each slice dz' is a loop
    of current K·dz'. (dl × (p − l))_z = R·(R − px·cos φ − py·sin φ)·dφ.
    """
    px, py, pz = point
    k_surface = moment_am2 / (math.pi * radius_m**2 * height_m)
    phi = np.linspace(0.0, 2.0 * math.pi, 720, endpoint=False)
    nodes, weights = np.polynomial.legendre.leggauss(24)
    z_loop = 0.5 * height_m * nodes
    w_z = 0.5 * height_m * weights
    lx, ly = radius_m * np.cos(phi), radius_m * np.sin(phi)
    wx = px - lx[np.newaxis, :]
    wy = py - ly[np.newaxis, :]
    wz = pz - z_loop[:, np.newaxis]
    dist3 = (wx * wx + wy * wy + wz * wz) ** 1.5
    cross_z = radius_m * (radius_m - px * np.cos(phi) - py * np.sin(phi))[np.newaxis, :]
    integrand = cross_z / dist3
    loop = integrand.sum(axis=1) * (2.0 * math.pi / phi.size)
    return float(1e-7 * k_surface * np.dot(w_z, loop))


# --- the dipole field -------------------------------------------------------------------------


@pytest.mark.parametrize("z_m", [0.02, 0.045, 0.1, 0.3])
def test_on_axis_field_is_the_analytic_value(z_m: float) -> None:
    expected = 2.0 * 1e-7 * 0.25 / z_m**3
    assert dipole_field_z_tesla(0.0, 0.0, z_m, 0.25) == pytest.approx(expected, rel=1e-12)


def test_field_is_vectorised_and_linear_in_moment() -> None:
    along = np.array([0.0, 0.01, -0.02])
    lateral = np.array([[0.0], [0.03]])
    b = dipole_field_z_tesla(along, lateral, 0.045, 0.25)
    assert b.shape == (2, 3)
    assert np.allclose(dipole_field_z_tesla(along, lateral, 0.045, 0.5), 2.0 * b)
    assert np.allclose(dipole_field_z_tesla(along, lateral, 0.045, -0.25), -b)


@pytest.mark.parametrize("lateral_m", [0.0, 0.01, 0.02, 0.03, 0.04])
def test_dipole_matches_the_cylinder_by_biot_savart(lateral_m: float) -> None:
    # a Ø10×10 mm nail; sensors 40 mm above its face, so 45 mm above its centre
    exact = cylinder_bz_tesla(0.25, 0.005, 0.010, (0.003, lateral_m, 0.045))
    dipole = float(dipole_field_z_tesla(0.003, lateral_m, 0.045, 0.25))
    assert dipole == pytest.approx(exact, rel=0.01)


def test_field_changes_sign_at_root_two_h() -> None:
    h = 0.045
    assert dipole_field_z_tesla(math.sqrt(2.0) * h * 0.99, 0.0, h, 0.25) > 0.0
    assert dipole_field_z_tesla(math.sqrt(2.0) * h * 1.01, 0.0, h, 0.25) < 0.0


# --- derived figures ---------------------------------------------------------------------------


def test_config_derived_values() -> None:
    assert DEFAULT.dipole_depth_m == pytest.approx(0.045)
    assert DEFAULT.output_v_per_gauss == pytest.approx(0.415)
    assert DEFAULT.adc_lsb_v == pytest.approx(5.0 / 1024)
    assert DEFAULT.sensor_lateral_m == pytest.approx((0.03, -0.03))


def test_peak_is_5_5_gauss_40_mm_above_the_face() -> None:
    bar = ideal_bar()
    # a nail directly under the left sensor
    peak = bar.true_fields_gauss([[0.0, 0.03]])[0]
    assert peak == pytest.approx(5.49, abs=0.01)
    assert float(dipole_field_z_tesla(0.0, 0.0, 0.045, 0.25)) * GAUSS_PER_TESLA == pytest.approx(
        peak
    )


def test_differential_slope_and_extremum() -> None:
    bar = ideal_bar()
    step = 1e-5
    slope = (differential_gauss(bar, step) - differential_gauss(bar, -step)) / (2 * step)
    assert slope / 1000.0 == pytest.approx(0.239, abs=0.002)  # gauss/mm
    assert 1.0 / (slope * DEFAULT.output_v_per_gauss) * 1000.0 == pytest.approx(10.07, abs=0.05)
    d = np.linspace(0.0, 0.08, 8001)
    values = [differential_gauss(bar, float(x)) for x in d]
    assert float(d[int(np.argmax(values))]) == pytest.approx(0.0309, abs=0.0003)
    assert differential_gauss(bar, -0.0309) == pytest.approx(-max(values), rel=1e-3)


def test_nail_to_the_left_makes_u1_larger_and_k_star_positive() -> None:
    bar = ideal_bar()
    reading = bar.read([[0.0, 0.01]])
    assert reading.u1_v > reading.u2_v
    assert reading.delta_u_v > 0.0
    cal = calibrate(bar, IDEAL, np.random.default_rng(1))
    assert cal.k_star_m_per_v > 0.0
    assert cal.lateral_offset(reading).delta_d_m == pytest.approx(0.01, abs=0.0005)


def test_ideal_calibration_figures() -> None:
    cal = calibrate(ideal_bar(), IDEAL, np.random.default_rng(1))
    assert cal.k_star_m_per_v * 1000.0 == pytest.approx(10.3, abs=0.1)  # mm/V
    assert cal.linear_range_m == pytest.approx(0.018, abs=0.001)
    assert cal.max_residual_m <= IDEAL.linearity_tolerance_m
    assert abs(cal.intercept_m) < 1e-4
    wide = calibrate(
        ideal_bar(),
        IDEAL.model_copy(update={"linearity_tolerance_m": 0.001}),
        np.random.default_rng(1),
    )
    assert wide.linear_range_m == pytest.approx(0.021, abs=0.001)


def test_quantisation_in_lsb_steps_and_mid_supply_at_zero_field() -> None:
    reading = ideal_bar().read(np.empty((0, 2)))
    assert reading.u1_v == pytest.approx(2.5)
    assert reading.u2_v == pytest.approx(2.5)
    noisy = SensorBar(DEFAULT, np.random.default_rng(3)).read([[0.004, 0.007]])
    for u in (noisy.u1_v, noisy.u2_v):
        assert u / DEFAULT.adc_lsb_v == pytest.approx(round(u / DEFAULT.adc_lsb_v), abs=1e-9)


# --- calibration with noise and offsets -------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_calibrated_k_star_recovers_offsets_within_1_mm(seed: int) -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(seed))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(10_000 + seed))
    assert 0.017 <= cal.linear_range_m <= 0.019
    assert cal.max_residual_m <= DEFAULT.linearity_tolerance_m
    offsets = np.linspace(-cal.linear_range_m, cal.linear_range_m, 29)
    for d in offsets:
        for along in (0.0, 0.00125):  # the detector's peak sample is within half a step
            lateral = cal.lateral_offset(bar.read([[along, float(d)]]))
            assert not lateral.clipped
            assert lateral.in_range
            assert abs(lateral.delta_d_m - d) <= 0.001


@pytest.mark.parametrize("d_mm", [-40.0, -35.0, -30.0, 30.0, 35.0, 40.0])
def test_beyond_the_linear_range_is_reported_clipped(d_mm: float) -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(7))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(8))
    lateral = cal.lateral_offset(bar.read([[0.0, d_mm / 1000.0]]))
    assert lateral.clipped
    assert not lateral.in_range


@pytest.mark.parametrize("d_mm", [-60.0, -50.0, -46.0, 46.0, 50.0, 55.0, 60.0])
def test_beyond_the_extremum_is_caught_by_the_summed_field(d_mm: float) -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(7))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(8))
    lateral = cal.lateral_offset(bar.read([[0.0, d_mm / 1000.0]]))
    # ΔU has fallen back inside the calibrated range: only the sum tells
    assert abs(lateral.delta_d_m) <= cal.linear_range_m
    assert not lateral.in_range


def test_a_strong_nail_clips_the_channel() -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(5))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(6))
    reading = bar.read([[0.0, 0.03]], moments_am2=1.0)
    assert reading.clipped_left
    assert not reading.clipped_right
    assert reading.field_left_gauss == DEFAULT.clip_gauss
    lateral = cal.lateral_offset(reading)
    assert lateral.clipped
    assert not lateral.in_range


def test_calibration_fails_loudly_when_nothing_is_linear() -> None:
    cfg = DEFAULT.model_copy(update={"linearity_tolerance_m": 1e-9, "noise_sigma_gauss": 0.5})
    with pytest.raises(ValueError, match="no linear span"):
        calibrate(SensorBar(cfg, np.random.default_rng(0)), cfg, np.random.default_rng(1))


def test_calibration_round_trips_as_json() -> None:
    cal = calibrate(ideal_bar(), IDEAL, np.random.default_rng(1))
    assert Calibration.model_validate_json(cal.model_dump_json()) == cal


# --- determinism -------------------------------------------------------------------------------


def test_same_seed_same_bar_same_readings_same_calibration() -> None:
    def run(seed: int) -> tuple[list[BarReading], Calibration]:
        bar = SensorBar(DEFAULT, np.random.default_rng(seed))
        cal = calibrate(bar, DEFAULT, np.random.default_rng([seed, 1]))
        readings = [bar.read([[x, 0.004]]) for x in np.linspace(-0.05, 0.05, 21)]
        return readings, cal

    assert run(42) == run(42)
    assert run(42) != run(43)


def test_calibration_noise_stream_does_not_touch_the_bars_stream() -> None:
    a = SensorBar(DEFAULT, np.random.default_rng(9))
    b = SensorBar(DEFAULT, np.random.default_rng(9))
    calibrate(a, DEFAULT, np.random.default_rng(1))
    assert a.read([[0.0, 0.0]]) == b.read([[0.0, 0.0]])


# --- the detector ------------------------------------------------------------------------------


def simulate_pass(
    bar: SensorBar, lateral_m: float, nails_along_m: tuple[float, ...] = (0.0,)
) -> tuple[list[BarReading], list[float]]:
    """The bar driven at 0.5 m/s past nails, sampled at 200 Hz; stamps are bar positions."""
    xs = np.arange(-0.15, max(nails_along_m) + 0.15, 0.5 / 200.0)
    readings = []
    for x in xs:
        offsets = [[n - x, lateral_m] for n in nails_along_m if abs(n - x) <= 0.15]
        readings.append(bar.read(np.array(offsets).reshape(-1, 2)))
    return readings, [float(x) for x in xs]


def feed(detector: NailDetector, readings: list[BarReading], stamps: list[float]) -> list[NailPass]:
    passes = []
    for reading, stamp in zip(readings, stamps, strict=True):
        result = detector.update(reading, stamp)
        if result is not None:
            passes.append(result)
    return passes


@pytest.mark.parametrize("lateral_m", [0.0, 0.008, -0.015])
def test_detector_reports_one_reading_per_pass_at_the_peak(lateral_m: float) -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(11))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(12))
    readings, stamps = simulate_pass(bar, lateral_m)
    detector = NailDetector.from_config(DEFAULT)
    passes = feed(detector, readings, stamps)
    assert len(passes) == 1
    sums = [r.sum_gauss for r in readings]
    peak = int(np.argmax(sums))
    assert passes[0].reading is readings[peak]
    assert passes[0].stamp == stamps[peak]
    assert abs(passes[0].stamp) <= 0.005  # the bar is over the nail
    assert passes[0].samples > 10
    assert not detector.in_pass
    lateral = cal.lateral_offset(passes[0].reading)
    assert lateral.in_range
    assert lateral.delta_d_m == pytest.approx(lateral_m, abs=0.001)


def test_detector_two_nails_two_passes_and_a_far_nail_none() -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(13))
    readings, stamps = simulate_pass(bar, 0.005, nails_along_m=(0.0, 1.0))
    passes = feed(NailDetector.from_config(DEFAULT), readings, stamps)
    assert [round(p.stamp, 2) for p in passes] == [0.0, 1.0]
    far, far_stamps = simulate_pass(bar, 0.09)
    assert feed(NailDetector.from_config(DEFAULT), far, far_stamps) == []


def test_detector_flush_and_reset() -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(14))
    readings, stamps = simulate_pass(bar, 0.0)
    half = len(readings) // 2 + 3
    detector = NailDetector.from_config(DEFAULT)
    assert feed(detector, readings[:half], stamps[:half]) == []
    assert detector.in_pass
    flushed = detector.flush()
    assert flushed is not None
    assert detector.flush() is None
    feed(detector, readings[:half], stamps[:half])
    detector.reset()
    assert not detector.in_pass
    assert detector.flush() is None
    with pytest.raises(ValueError):
        NailDetector(1.0, 2.0)


# --- geometry and configuration ----------------------------------------------------------------


def test_nail_offsets_in_bar_frame() -> None:
    # vehicle at (1, 2) heading +y: its bar is at (1, 2.15) and its left is −x
    nails = np.array([[0.99, 2.15], [1.0, 2.2], [1.0, 3.0]])
    offsets = nail_offsets_in_bar(nails, 1.0, 2.0, math.pi / 2.0, DEFAULT)
    assert offsets.shape == (2, 2)
    assert offsets[0] == pytest.approx([0.0, 0.01])
    assert offsets[1] == pytest.approx([0.05, 0.0])
    assert nail_offsets_in_bar(np.empty((0, 2)), 0.0, 0.0, 0.0, DEFAULT).shape == (0, 2)


def test_config_is_frozen_strict_and_bounded() -> None:
    with pytest.raises(ValidationError):
        MagnetConfig(detection_threshold_gauss=0.5, detection_release_gauss=0.8)
    with pytest.raises(ValidationError):
        MagnetConfig(moment_gauss=1.0)  # type: ignore[call-arg]
    with pytest.raises(ValidationError):
        MagnetConfig(moment_am2=-1.0)
    with pytest.raises(ValidationError):
        MagnetConfig(noise_sigma_gauss=float("nan"))
    with pytest.raises(ValidationError):
        DEFAULT.moment_am2 = 1.0  # type: ignore[misc]
    assert all(f.description for f in MagnetConfig.model_fields.values())


def test_read_accepts_one_nail_and_rejects_bad_shapes() -> None:
    bar = ideal_bar()
    assert bar.read([0.0, 0.01]) == bar.read([[0.0, 0.01]])
    with pytest.raises(ValueError):
        bar.read(np.zeros((2, 3)))


# --- property: the clip holds ------------------------------------------------------------------

nail = st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))


@settings(max_examples=150, deadline=None)
@given(
    nails=st.lists(nail, min_size=0, max_size=5),
    moment=st.floats(-20.0, 20.0),
    clip=st.floats(0.5, 10.0),
    noise=st.floats(0.0, 2.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_read_never_exceeds_the_clip(
    nails: list[tuple[float, float]], moment: float, clip: float, noise: float, seed: int
) -> None:
    cfg = DEFAULT.model_copy(
        update={"clip_gauss": clip, "noise_sigma_gauss": noise, "offset_sigma_gauss": 0.5}
    )
    bar = SensorBar(cfg, np.random.default_rng(seed))
    reading = bar.read(np.array(nails, dtype=float).reshape(-1, 2), moments_am2=moment)
    assert abs(reading.field_left_gauss) <= clip
    assert abs(reading.field_right_gauss) <= clip
    assert abs(reading.sum_gauss) <= 2.0 * clip
    assert 0.0 <= reading.u1_v <= cfg.adc_reference_v
    assert 0.0 <= reading.u2_v <= cfg.adc_reference_v
    truth = bar.true_fields_gauss(np.array(nails, dtype=float).reshape(-1, 2), moment)
    beyond = np.abs(truth) > clip + np.abs(bar.offsets_gauss) + 10.0 * noise
    assert not beyond[0] or reading.clipped_left
    assert not beyond[1] or reading.clipped_right


def test_read_near_equals_read() -> None:
    """The twin's scalar fast path gives the same reading as the array path."""
    config = MagnetConfig()
    noise = np.random.default_rng(5).standard_normal(2)
    nails = [(0.004, 0.012), (0.09, -0.03)]
    fast = SensorBar(config, np.random.default_rng(1)).read_near(nails, noise[0], noise[1])
    slow_bar = SensorBar(config, np.random.default_rng(1))

    class Fixed:
        def normal(self, loc: float, scale: float, size: int) -> np.ndarray:
            return loc + scale * noise[:size]

    slow = slow_bar.read(np.array(nails), rng=Fixed())  # type: ignore[arg-type]
    assert fast.u1_v == slow.u1_v and fast.u2_v == slow.u2_v
    assert fast.field_left_gauss == pytest.approx(slow.field_left_gauss, abs=1e-12)
    assert fast.clipped == slow.clipped


@pytest.mark.parametrize("offset_mm", [19.0, 20.5, 21.5, -19.5, -21.5])
def test_sweep_table_reads_beyond_the_linear_range(offset_mm: float) -> None:
    config = MagnetConfig()
    bar = SensorBar(config, np.random.default_rng(2))
    calibration = calibrate(bar, config, np.random.default_rng(3))
    assert calibration.linear_range_m < abs(offset_mm) / 1000 < calibration.table_range_m
    reading = bar.read(np.array([[0.0, offset_mm / 1000]]))
    lateral = calibration.lateral_offset(reading)
    assert lateral.clipped and not lateral.in_range
    assert lateral.usable_delta_d_m == pytest.approx(offset_mm / 1000, abs=1.5e-3)


def test_far_ghost_is_not_read_from_the_table() -> None:
    config = MagnetConfig()
    bar = SensorBar(config, np.random.default_rng(2))
    calibration = calibrate(bar, config, np.random.default_rng(3))
    for offset in (0.045, 0.055, -0.05):
        lateral = calibration.lateral_offset(bar.read(np.array([[0.0, offset]])))
        assert math.isnan(lateral.usable_delta_d_m)


@pytest.mark.parametrize("seed", range(6))
def test_lookalikes_are_flagged_and_never_over_read(seed: int) -> None:
    """Beyond the differential's extremum a nail can mimic a nearer one. A reading that may be
    such a lookalike is flagged ambiguous and errs only short, on the right side, with the sum
    check as tight as identical nails allow (the ideal budget's; the realistic one must admit
    the nails' own spread, see the next test)."""
    config = MagnetConfig(sum_tolerance_fraction=0.05)
    bar = SensorBar(config, np.random.default_rng(seed))
    calibration = calibrate(bar, config, np.random.default_rng(seed + 50))
    assert 0.018 < calibration.unambiguous_range_m < calibration.table_range_m <= 0.031
    for offset in np.arange(-0.065, 0.065, 0.0005):
        for along in (0.0, 0.0025):
            lateral = calibration.lateral_offset(bar.read(np.array([[along, offset]])))
            usable = lateral.usable_delta_d_m
            if math.isnan(usable):
                continue
            if not lateral.ambiguous:
                assert abs(usable - offset) < 1.5e-3, (offset, usable)
            else:
                assert np.sign(usable) == np.sign(offset), (offset, usable)
                assert abs(usable) < abs(offset) + 1.5e-3, (offset, usable)


def test_the_sum_check_admits_the_nails_own_spread() -> None:
    """A nail 2σ weaker or 2σ farther below the bar (2 % and 2 mm each, 1σ) than the one the
    bench calibrated, within ±5 mm of the bar's centre: the realistic sum check takes it, the
    ideal budget's tight one rejects it."""
    realistic = MagnetConfig()
    tight = MagnetConfig(sum_tolerance_fraction=0.05)
    for config, admitted in ((realistic, True), (tight, False)):
        bar = SensorBar(config, np.random.default_rng(4))
        calibration = calibrate(bar, config, np.random.default_rng(5))
        bar.over_nail(1.0 - 2 * 0.02, 2 * 0.002)
        for offset in (-0.005, 0.0, 0.005):
            reading = bar.read_near([(0.0, offset)], 0.0, 0.0)
            assert calibration.lateral_offset(reading).in_range is admitted


def test_over_nail_reads_the_nail_in_reach() -> None:
    """over_nail scales the moment and moves the sensors up: as a bar built that way."""
    config = MagnetConfig(noise_sigma_gauss=0.0)
    moved = config.model_copy(
        update={"moment_am2": config.moment_am2 * 1.03, "sensor_height_m": 0.042}
    )
    bar = SensorBar(config, np.random.default_rng(0))
    reference = SensorBar(moved, np.random.default_rng(0))
    nails = [(0.002, 0.011)]
    before = bar.read_near(nails, 0.0, 0.0)
    bar.over_nail(1.03, 0.002)
    after = bar.read_near(nails, 0.0, 0.0)
    expected = reference.read_near(nails, 0.0, 0.0)
    assert after.field_left_gauss == pytest.approx(expected.field_left_gauss, rel=1e-12)
    assert after.field_right_gauss == pytest.approx(expected.field_right_gauss, rel=1e-12)
    assert after.field_left_gauss != before.field_left_gauss
    bar.over_nail(1.0, 0.0)
    assert bar.read_near(nails, 0.0, 0.0) == before


def test_the_drives_interference_is_on_the_vehicle_only() -> None:
    """read_near (the vehicle) adds the drives' noise from its own stream; read (the bench)
    does not, and without a stream (or with σ = 0) read_near draws nothing."""
    config = MagnetConfig(noise_sigma_gauss=0.0, drive_noise_gauss=0.03)
    stream = NormalStream(np.random.default_rng(9))
    bar = SensorBar(config, np.random.default_rng(0), stream)
    quiet = SensorBar(config, np.random.default_rng(0))
    fields = np.array([bar.read_near([(0.0, 0.0)], 0.0, 0.0).field_left_gauss for _ in range(4000)])
    centre = quiet.read_near([(0.0, 0.0)], 0.0, 0.0).field_left_gauss
    assert float(np.std(fields)) == pytest.approx(0.03, rel=0.06)
    assert float(np.mean(fields)) == pytest.approx(centre, abs=0.003)
    bench = bar.read([[0.0, 0.0]])
    assert bench.field_left_gauss == quiet.read([[0.0, 0.0]]).field_left_gauss
    off = SensorBar(config.model_copy(update={"drive_noise_gauss": 0.0}), np.random.default_rng(0))
    assert off.read_near([(0.0, 0.0)], 0.0, 0.0).field_left_gauss == centre


# --- the normalised difference ----------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_the_ratio_table_grows_and_reaches_past_the_extremum(seed: int) -> None:
    bar = SensorBar(DEFAULT, np.random.default_rng(seed))
    cal = calibrate(bar, DEFAULT, np.random.default_rng(10_000 + seed))
    assert np.all(np.diff(cal.ratio_values) > 0.0)
    assert np.all(np.diff(cal.ratio_offsets_m) > 0.0)
    # Past the differential's extremum (31 mm), to where the sum nears the threshold.
    assert cal.ratio_range_m > 0.04
    assert cal.ratio_range_m > cal.table_range_m + 0.01


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(
    ("d_mm", "error_mm", "spread_mm"),
    # Where q is flat (beyond the extremum) one ADC step is most of a millimetre of offset.
    [
        (-45.0, 1.2, 1.8),
        (-35.0, 0.8, 0.4),
        (-20.0, 0.5, 0.4),
        (-5.0, 0.5, 0.4),
        (0.0, 0.5, 0.4),
        (5.0, 0.5, 0.4),
        (20.0, 0.5, 0.4),
        (35.0, 0.8, 0.4),
        (45.0, 1.2, 1.8),
    ],
)
def test_the_normalised_difference_reads_any_nail_strength_alike(
    seed: int, d_mm: float, error_mm: float, spread_mm: float
) -> None:
    """A nail 6 % weaker or stronger than the bench's (3σ of the strength tolerance) moves ΔU,
    and eq. 12's reading with it, by 6 %; q is a ratio of the two channels and does not see it.
    Beyond the extremum (35, 45 mm) eq. 12 and its table cannot read the nail at all."""
    d = d_mm / 1000.0
    readings = []
    eq12 = []
    for scale in (0.94, 1.0, 1.06):
        bar = SensorBar(DEFAULT, np.random.default_rng(seed))
        cal = calibrate(bar, DEFAULT, np.random.default_rng(10_000 + seed))
        bar.over_nail(scale, 0.0)
        reading = bar.read_near([(0.0, d)], 0.0, 0.0)
        lateral = cal.ratio_offset(reading)
        assert lateral.in_range and not lateral.ambiguous
        readings.append(lateral.delta_d_m)
        eq12.append(cal.lateral_offset(reading))
        if abs(d) > 0.031:
            assert not eq12[-1].in_range
    assert max(abs(r - d) for r in readings) < error_mm / 1000.0
    assert max(readings) - min(readings) < spread_mm / 1000.0
    if 0.0 < abs(d) <= cal.linear_range_m:
        # Eq. 12 reads the strength's share of the offset: 12 % of it from 0.94 to 1.06.
        assert abs(eq12[2].delta_d_m - eq12[0].delta_d_m) > 0.09 * abs(d)


@pytest.mark.parametrize("d_mm", [-20.0, 5.0, 20.0])
def test_the_channels_zeros_keep_q_right_in_a_weak_field(d_mm: float) -> None:
    """10–15 mm along the track the field is 10–20 % weaker: the channels' offsets (0.05 gauss,
    1σ) would move q by their share of it, if they were not taken away first."""
    d = d_mm / 1000.0
    bar = SensorBar(
        DEFAULT.model_copy(update={"offset_sigma_gauss": 0.15}), np.random.default_rng(3)
    )
    cal = calibrate(bar, bar.config, np.random.default_rng(4))
    for along in (0.0, 0.010, 0.015):
        reading = bar.read_near([(along, d)], 0.0, 0.0)
        assert abs(cal.ratio_offset(reading).delta_d_m - d) < 0.0006


def test_the_output_chain_clips_each_channel_at_the_field_range_and_the_adc_rails() -> None:
    """Fields inside, at and beyond ±clip, and an output chain pushed past both ADC rails, read
    as clip(f) and clip(round((mid + gain·f)/lsb), 0, 2ⁿ − 1)·lsb, each channel flagged clipped
    when either bound was reached."""
    for config in (DEFAULT, DEFAULT.model_copy(update={"output_mid_v": 0.01})):
        bar = SensorBar(config, np.random.default_rng(0))
        clip = config.clip_gauss
        top = float(2**config.adc_bits - 1)
        lsb = config.adc_lsb_v
        for f1, f2 in ((0.3, -0.2), (clip, -clip), (2.0 * clip, -3.0 * clip), (-0.9, 1e9)):
            reading = bar._output(f1, f2)
            for field, u, clipped, got in (
                (f1, reading.u1_v, reading.clipped_left, reading.field_left_gauss),
                (f2, reading.u2_v, reading.clipped_right, reading.field_right_gauss),
            ):
                held = min(max(field, -clip), clip)
                code = round((config.output_mid_v + config.output_v_per_gauss * held) / lsb)
                assert got == held
                assert u == min(max(code, 0), top) * lsb
                assert clipped == (abs(field) > clip or code <= 0 or code >= top)
            assert reading.sum_gauss == reading.field_left_gauss + reading.field_right_gauss
