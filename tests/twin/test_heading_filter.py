"""The heading filter against filterpy's procedural form and against eqs. 2–9 written out."""

import math

import numpy as np
import pytest
from filterpy.kalman import predict, update

from twin.heading_filter import HeadingFilter, HeadingFilterConfig

T = 0.005


@pytest.mark.parametrize("drift_state", [True, False])
def test_equals_filterpy_procedural_form(drift_state: bool) -> None:
    config = HeadingFilterConfig(drift_state=drift_state)
    wrapped = HeadingFilter(config, T, initial_yaw_rad=0.3)
    x = np.array([[0.3], [0.0]])
    P = np.diag([config.p0_heading_rad2, config.p0_drift_rad2])
    F = np.eye(2)
    B = np.array([[T, 0.0], [0.0, T if drift_state else 0.0]])
    Q = np.diag([config.q_heading_rad2, config.q_drift_rad2])
    H = np.array([[1.0, 1.0 if drift_state else 0.0]])
    R = np.array([[config.r_gyro_angle_rad2]])
    rng = np.random.default_rng(7)
    for _ in range(500):
        rate, drift_rate, z = rng.normal(0, 0.5), rng.normal(0, 0.01), rng.normal(0.3, 0.05)
        wrapped.predict(rate, drift_rate)
        wrapped.update_gyro(z)
        x, P = predict(x, P, F, Q, np.array([[rate], [drift_rate]]), B)
        x, P = update(x, P, np.array([[z]]), R, H)
        np.testing.assert_allclose(wrapped.kf.x, x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(wrapped.kf.P, P, rtol=0, atol=1e-15)


def test_paper_filter_written_out() -> None:
    """Eqs. 2–9 with the paper's A, B, U and a scalar observation of the heading."""
    config = HeadingFilterConfig(drift_state=False)
    wrapped = HeadingFilter(config, T, initial_yaw_rad=0.0)
    X = np.zeros(2)
    P = np.diag([config.p0_heading_rad2, config.p0_drift_rad2])
    A = np.eye(2)  # eq. 3
    Bm = np.array([[T, 0.0], [0.0, 0.0]])  # eq. 4
    Q = np.diag([config.q_heading_rad2, config.q_drift_rad2])
    H = np.array([1.0, 0.0])
    rng = np.random.default_rng(1)
    for _ in range(200):
        odo_rate = rng.normal(0, 1.0)  # (R/D)(ω_R − ω_L)
        Z = rng.normal(0, 0.1)
        U = np.array([odo_rate, 0.0])  # eq. 5
        X = A @ X + Bm @ U  # eq. 2
        P = A @ P @ A.T + Q  # eq. 6
        K = P @ H / (H @ P @ H + config.r_gyro_angle_rad2)  # eq. 7
        X = X + K * (Z - H @ X)  # eq. 8
        P = (np.eye(2) - np.outer(K, H)) @ P  # eq. 9
        wrapped.predict(odo_rate)
        wrapped.update_gyro(Z)
        assert math.isclose(wrapped.heading_rad, X[0], abs_tol=1e-12)
        assert math.isclose(wrapped.heading_variance_rad2, P[0, 0], abs_tol=1e-15)


def test_innovation_and_covariance_are_exposed() -> None:
    config = HeadingFilterConfig()
    wrapped = HeadingFilter(config, T, initial_yaw_rad=0.0)
    wrapped.predict(0.0)
    wrapped.update_gyro(0.01)
    assert math.isclose(wrapped.last_innovation_rad, 0.01)
    # S = H·P⁻·Hᵀ + R with H = [1, 1] and the prior P⁻ = P0 + Q (diagonal).
    prior = (
        config.p0_heading_rad2 + config.q_heading_rad2 + config.p0_drift_rad2 + config.q_drift_rad2
    )
    assert math.isclose(wrapped.last_innovation_var_rad2, prior + config.r_gyro_angle_rad2)
    p00, p01, p11 = wrapped.covariance
    assert p00 > 0 and p11 > 0 and p01 < 0


def test_reset_heading_moves_the_correction_into_the_drift() -> None:
    wrapped = HeadingFilter(HeadingFilterConfig(), T, initial_yaw_rad=0.0)
    for _ in range(100):
        wrapped.predict(0.0)
        wrapped.update_gyro(0.02)  # a gyro angle that drifted while the odometry stood still
    before_sum = wrapped.heading_rad + wrapped.drift_rad
    wrapped.reset_heading(0.0)
    assert wrapped.heading_rad == 0.0
    assert math.isclose(wrapped.heading_rad + wrapped.drift_rad, before_sum, abs_tol=1e-15)
    # The next gyro reading agrees with heading + drift: the heading is not pulled back.
    wrapped.predict(0.0)
    wrapped.update_gyro(0.02)
    assert abs(wrapped.heading_rad) < 1e-3
