"""Analytic checks of the vehicle's true motion: a straight run, a constant-curvature arc, and
the systematic odometry errors."""

import math

import numpy as np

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
