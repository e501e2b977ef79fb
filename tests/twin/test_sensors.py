"""Encoders and the gyro model."""

import math

import numpy as np
import pytest

from twin.noise import NormalStream
from twin.sensors import DEG, Encoder, EncoderConfig, Gyro, GyroConfig, GyroDrift
from twin.snapshot import InjectedDrift


def test_encoder_counts_are_quantised() -> None:
    encoder = Encoder(EncoderConfig(counts_per_wheel_rev=1920), dt=0.001)
    encoder.sample(2 * math.pi * 0.5 + 1e-9)
    assert encoder.count == 960
    encoder.sample(2 * math.pi / 1920 * 10.7)
    assert encoder.count == 10


def test_encoder_windowed_speed() -> None:
    config = EncoderConfig(counts_per_wheel_rev=1920, speed_window=10)
    encoder = Encoder(config, dt=0.001)
    speed = 10.0  # rad/s: 3.06 counts per ms
    estimates = [encoder.sample(speed * 0.001 * k) for k in range(1, 200)]
    resolution = 2 * math.pi / 1920 / (10 * 0.001)
    assert all(abs(e - speed) <= resolution for e in estimates[20:])
    assert abs(np.mean(estimates[20:]) - speed) < 0.05 * resolution + 0.02


def make_gyro(config: GyroConfig, seed: int = 0) -> Gyro:
    rng = np.random.default_rng(seed)
    return Gyro(
        config, 200.0, NormalStream(rng), NormalStream(np.random.default_rng(seed + 1)), rng
    )


def test_white_noise_matches_the_density() -> None:
    config = GyroConfig(
        turn_on_bias_sigma_dps=0.0, scale_factor_sigma=0.0, bias_instability_dph=0.0
    )
    gyro = make_gyro(config)
    rates = [gyro.sample(0.0, k * 0.005) for k in range(20000)]
    expected = 0.005 * DEG * math.sqrt(200.0)
    assert math.isclose(float(np.std(rates)), expected, rel_tol=0.03)
    assert abs(float(np.mean(rates))) < 4 * expected / math.sqrt(20000)


def test_scale_factor_bias_and_injected_drift() -> None:
    config = GyroConfig(noise_density_dps_rt_hz=0.0, bias_instability_dph=0.0, latency_s=0.0)
    gyro = make_gyro(config, seed=3)
    s, b0 = gyro.scale_factor_error, gyro.turn_on_bias
    assert s != 0.0 and b0 != 0.0
    assert math.isclose(gyro.sample(1.0, 0.0), (1 + s) * 1.0 + b0, rel_tol=1e-12)
    gyro.set_drift(GyroDrift(bias_dps=0.5, ramp_dps_per_s=0.1), now_s=10.0)
    assert math.isclose(gyro.sample(0.0, 12.0), b0 + 0.5 * DEG + 0.2 * DEG, rel_tol=1e-12)
    gyro.set_drift(GyroDrift(), now_s=12.0)
    assert math.isclose(gyro.sample(0.0, 13.0), b0, rel_tol=1e-12)


def test_inertial_angle_integrates_the_measured_rate() -> None:
    gyro = make_gyro(GyroConfig(), seed=5)
    total = 0.0
    for k in range(1000):
        total += gyro.sample(0.3, k * 0.005) * 0.005
    assert math.isclose(gyro.angle_rad, total, rel_tol=1e-12)


def test_gauss_markov_bias_is_stationary_at_sigma() -> None:
    sigma_dph = 4.6
    config = GyroConfig(
        noise_density_dps_rt_hz=0.0,
        turn_on_bias_sigma_dps=0.0,
        scale_factor_sigma=0.0,
        bias_instability_dph=sigma_dph,
        bias_correlation_time_s=1.0,
    )
    finals = []
    for seed in range(400):
        gyro = make_gyro(config, seed)
        for k in range(400):  # 2 s, two correlation times
            gyro.sample(0.0, k * 0.005)
        finals.append(gyro.bias_gm)
    assert math.isclose(float(np.std(finals)), sigma_dph * DEG / 3600, rel_tol=0.15)


def test_named_gyro_profiles() -> None:
    assert GyroConfig.profile("uncalibrated") == GyroConfig()
    assert GyroConfig.profile("calibrated").turn_on_bias_sigma_dps == 0.02
    with pytest.raises(ValueError, match="unknown gyro profile"):
        GyroConfig.profile("warm")


def test_the_injected_drift_and_since_when() -> None:
    gyro = make_gyro(GyroConfig(drift=GyroDrift(ramp_dps_per_s=0.1)))
    assert gyro.injected_drift() == InjectedDrift(0.0, 0.1, 0.0)
    gyro.set_drift(GyroDrift(bias_dps=0.5), now_s=3.0)
    assert gyro.drift == GyroDrift(bias_dps=0.5)
    assert gyro.injected_drift() == InjectedDrift(0.5, 0.0, 3.0)
    gyro.set_drift(GyroDrift(), now_s=4.0)
    assert gyro.injected_drift() == InjectedDrift(0.0, 0.0, None)


@pytest.mark.parametrize("latency_s", [0.0048, 0.015])
def test_the_latency_delays_the_true_rate(latency_s: float) -> None:
    """A step of the true rate, sampled at 100 Hz, comes out as the mean over the period that
    ended ``latency_s`` ago: 4.8 ms late, the first sample after the step carries 0.52 of it;
    15 ms late, the second carries half of it."""
    config = GyroConfig(
        noise_density_dps_rt_hz=0.0,
        bias_instability_dph=0.0,
        turn_on_bias_sigma_dps=0.0,
        scale_factor_sigma=0.0,
        latency_s=latency_s,
    )
    rng = np.random.default_rng(0)
    gyro = Gyro(config, 100.0, NormalStream(rng), NormalStream(rng), rng)
    out = [gyro.sample(rate, k * 0.01) for k, rate in enumerate([0.0, 0.0, 1.0, 1.0, 1.0, 1.0])]
    periods = math.floor(latency_s / 0.01)
    # The first samples after the step weigh it by 1 − f, then fully.
    step = 2 + periods
    assert out[:step] == [0.0] * step
    assert out[step] == pytest.approx(1.0 - (latency_s / 0.01 - periods))
    assert out[step + 1] == pytest.approx(1.0)
