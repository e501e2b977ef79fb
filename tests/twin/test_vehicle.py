"""Analytic checks of the vehicle's true motion: a straight run, a constant-curvature arc, and
the systematic odometry errors."""

import math

import numpy as np
import pytest

from twin.noise import NormalStream
from twin.vehicle import VehicleConfig, VehicleTruth

EXACT = VehicleConfig(wheel_diameter_ratio=1.0, track_width_ratio=1.0, slip_variance_m2_per_m=0.0)


def make(config: VehicleConfig, yaw: float = 0.0) -> VehicleTruth:
    rng = np.random.default_rng(0)
    return VehicleTruth(config, NormalStream(rng), NormalStream(rng), 1.0, 2.0, yaw)


def test_straight_run() -> None:
    truth = make(EXACT, yaw=math.radians(30))
    r = EXACT.wheel_radius_m
    for _ in range(1000):
        truth.move(0.01, 0.01)
    distance = 1000 * 0.01 * r
    assert math.isclose(truth.x, 1.0 + distance * math.cos(math.radians(30)), rel_tol=1e-12)
    assert math.isclose(truth.y, 2.0 + distance * math.sin(math.radians(30)), rel_tol=1e-12)
    assert math.isclose(truth.yaw, math.radians(30), abs_tol=1e-15)
    assert math.isclose(truth.distance_m, distance, rel_tol=1e-12)


def test_constant_curvature_arc() -> None:
    # Wheel rates in the ratio of the radii of their tracks: a circle of radius ρ about the
    # point to the left of the start, ρ = (D/2)(ω_R + ω_L)/(ω_R − ω_L).
    truth = make(EXACT)
    r, D = EXACT.wheel_radius_m, EXACT.track_width_m
    dphi_left, dphi_right = 0.010, 0.012
    rho = D / 2 * (dphi_right + dphi_left) / (dphi_right - dphi_left)
    steps = 2000
    for _ in range(steps):
        truth.move(dphi_left, dphi_right)
    yaw = steps * r * (dphi_right - dphi_left) / D
    assert math.isclose(truth.yaw, yaw, rel_tol=1e-12)
    # Exact arc: centre at (1, 2 + ρ), start at angle −π/2 from it.
    assert math.isclose(truth.x, 1.0 + rho * math.sin(yaw), rel_tol=1e-6)
    assert math.isclose(truth.y, 2.0 + rho * (1.0 - math.cos(yaw)), rel_tol=1e-6)


def test_unequal_wheels_curve_a_commanded_straight_run() -> None:
    # UMBmark: E_d = D_R/D_L > 1 makes equal wheel rotations turn the vehicle left.
    config = EXACT.model_copy(update={"wheel_diameter_ratio": 1.002})
    truth = make(config)
    for _ in range(1000):
        truth.move(0.01, 0.01)
    r_l = 2 * config.wheel_radius_m / 2.002
    r_r = 2 * config.wheel_radius_m * 1.002 / 2.002
    assert math.isclose(truth.yaw, 1000 * 0.01 * (r_r - r_l) / config.track_width_m, rel_tol=1e-9)
    assert truth.y > 2.0


def test_track_error_scales_the_turns() -> None:
    config = EXACT.model_copy(update={"track_width_ratio": 1.01})
    truth = make(config)
    truth.move(-0.5, 0.5)
    nominal = 2 * 0.5 * config.wheel_radius_m / config.track_width_m
    assert math.isclose(truth.yaw, nominal / 1.01, rel_tol=1e-12)


def test_slip_variance_grows_with_distance() -> None:
    config = EXACT.model_copy(update={"slip_variance_m2_per_m": 1e-4})
    finals = []
    for seed in range(300):
        rng_l, rng_r = np.random.default_rng(seed), np.random.default_rng(seed + 10_000)
        truth = VehicleTruth(config, NormalStream(rng_l), NormalStream(rng_r), 0.0, 0.0, 0.0)
        for _ in range(200):
            truth.move(0.1, 0.1)  # 1 m per wheel
        finals.append(truth.x)
    # Each wheel's roll has variance 1e-4 m² over 1 m; x is their mean: variance 0.5e-4.
    assert math.isclose(float(np.var(finals)), 0.5e-4, rel_tol=0.25)


def test_wheel_tolerances_are_drawn_per_vehicle() -> None:
    """With σ above zero each seed's vehicle has its own E_d and E_b, spread as configured, drawn
    from the stream it is given; with σ = 0 nothing is drawn and the ratios are the means."""
    config = VehicleConfig(wheel_diameter_ratio_sigma=0.002, track_width_ratio_sigma=0.01)
    rng = np.random.default_rng(0)
    draws = [
        VehicleTruth(config, NormalStream(rng), NormalStream(rng), 0.0, 0.0, 0.0, tolerances)
        for tolerances in (np.random.default_rng(seed) for seed in range(2000))
    ]
    e_d = np.array([v.diameter_ratio for v in draws])
    e_b = np.array([v.track_ratio for v in draws])
    assert abs(float(np.mean(e_d)) - 1.0) < 2e-4 and abs(float(np.mean(e_b)) - 1.0) < 1e-3
    assert float(np.std(e_d)) == pytest.approx(0.002, rel=0.06)
    assert float(np.std(e_b)) == pytest.approx(0.01, rel=0.06)
    first = draws[0]
    assert first.r_right / first.r_left == pytest.approx(first.diameter_ratio)
    assert first.track_m == pytest.approx(config.track_width_m * first.track_ratio)
    fixed = VehicleConfig(
        wheel_diameter_ratio=1.001,
        track_width_ratio=1.005,
        wheel_diameter_ratio_sigma=0.0,
        track_width_ratio_sigma=0.0,
    )
    untouched = np.random.default_rng(5)
    truth = VehicleTruth(fixed, NormalStream(rng), NormalStream(rng), 0.0, 0.0, 0.0, untouched)
    assert (truth.diameter_ratio, truth.track_ratio) == (1.001, 1.005)
    assert untouched.standard_normal() == np.random.default_rng(5).standard_normal()
