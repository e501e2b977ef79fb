"""The covariance of the estimate's errors: its growth, the weighted update, the gate."""

import math

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from twin.fix_filter import BIAS, EX, EY, HEADING, SCALE, FixFilter

SIGMAS = (0.002, 0.003, 0.004, 0.005, 0.02)
Q = {
    "q_along_m2_per_m": 4e-6,
    "q_across_m2_per_m": 2.5e-7,
    "q_heading_rad2_per_s": 2.5e-7,
    "q_bias_rad2_per_s3": 1e-9,
}


def correlated_filter() -> FixFilter:
    """A filter whose covariance has correlations everywhere (after some travel and turns)."""
    fixes = FixFilter(SIGMAS, **Q)
    for k in range(200):
        fixes.step(0.005, 0.01, 0.02 * math.sin(k / 20.0), 0.3 + 0.01 * k)
    fixes.flush()
    return fixes


def test_one_step_is_f_p_ft_plus_q() -> None:
    fixes = correlated_filter()
    P = fixes.P.copy()
    d, dt, turn, yaw = 0.006, 0.01, 0.03, 0.7
    fixes.step(d, dt, turn, yaw)
    fixes.flush()
    t = np.array([math.cos(yaw), math.sin(yaw)])
    n = np.array([-math.sin(yaw), math.cos(yaw)])
    F = np.eye(5)
    F[EX, HEADING], F[EY, HEADING] = d * n
    F[HEADING, BIAS] = -dt
    F[HEADING, SCALE] = -turn
    expected = F @ P @ F.T
    expected[:2, :2] += d * (Q["q_along_m2_per_m"] * np.outer(t, t))
    expected[:2, :2] += d * (Q["q_across_m2_per_m"] * np.outer(n, n))
    expected[HEADING, HEADING] += Q["q_heading_rad2_per_s"] * dt
    expected[BIAS, BIAS] += Q["q_bias_rad2_per_s3"] * dt
    np.testing.assert_allclose(fixes.P, expected, rtol=1e-12, atol=1e-18)


def test_a_heading_error_grows_a_position_error_across_the_heading() -> None:
    fixes = FixFilter((0.0, 0.0, 0.01, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    for _ in range(100):
        fixes.step(0.01, 0.01, 0.0, 0.0)  # 1 m along +x
    # A 10 mrad heading error over 1 m: 10 mm across (y), nothing along (x).
    assert fixes.across_variance(0.0, 0.0) == pytest.approx(1e-4)
    assert fixes.P[EX, EX] == pytest.approx(0.0, abs=1e-20)
    # The bar 0.15 m ahead is off by the heading error times the lever as well.
    assert math.sqrt(fixes.across_variance(0.0, 0.15)) == pytest.approx(0.0115)


def test_the_update_is_the_kalman_filters() -> None:
    """Against filterpy's KalmanFilter.update on the same P, H, R (Joseph form there too)."""
    fixes = correlated_filter()
    h = FixFilter.across_row(0.9, 0.15)
    innovation, variance = 0.004, 1.2e-6
    reference = KalmanFilter(dim_x=5, dim_z=1)
    reference.x = np.zeros((5, 1))
    reference.P = fixes.P.copy()
    reference.H = h.reshape(1, 5)
    reference.R = np.array([[variance]])
    reference.update(np.array([[innovation]]))
    result = fixes.update(h, innovation, variance, 3.0, np.ones(5))
    assert result.applied
    np.testing.assert_allclose(result.correction, reference.x.ravel(), rtol=1e-9)
    np.testing.assert_allclose(fixes.P, reference.P, rtol=1e-9, atol=1e-20)
    assert result.sigma == pytest.approx(math.sqrt(float(reference.S[0, 0])))
    assert result.distance == pytest.approx(float(reference.mahalanobis))


def test_a_scalar_state_gets_var_est_over_var_est_plus_var_meas() -> None:
    fixes = FixFilter((0.0, 0.002, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0)
    result = fixes.update(FixFilter.across_row(0.0, 0.0), 0.001, 0.002**2, 3.0, np.ones(5))
    # Equal variances: half the innovation, half the variance.
    assert result.correction[EY] == pytest.approx(0.0005)
    assert fixes.P[EY, EY] == pytest.approx(0.5 * 0.002**2)


def test_considered_states_are_not_corrected_but_their_covariance_stays_right() -> None:
    fixes = correlated_filter()
    h = FixFilter.across_row(0.9, 0.15)
    gains = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    result = fixes.update(h, 0.004, 1.2e-6, 3.0, gains)
    assert result.correction[HEADING:] == (0.0, 0.0, 0.0)
    P = fixes.P
    np.testing.assert_allclose(P, P.T)
    assert np.all(np.linalg.eigvalsh(P) > -1e-15)


def test_a_reading_beyond_the_gate_is_not_used_and_widens_the_covariance() -> None:
    fixes = correlated_filter()
    h = FixFilter.across_row(0.9, 0.15)
    P = fixes.P.copy()
    predicted = float(h @ P @ h)
    innovation = 10.0 * math.sqrt(predicted)
    result = fixes.update(h, innovation, 1e-8, 3.0, np.ones(5))
    assert not result.applied and result.correction == (0.0,) * 5
    assert result.distance > 3.0
    # Widened just so that the same innovation would lie on the gate.
    assert float(h @ fixes.P @ h) + 1e-8 == pytest.approx(innovation**2 / 9.0)
    again = fixes.update(h, innovation, 1e-8, 3.0, np.ones(5))
    assert again.applied and again.distance == pytest.approx(3.0)


def test_widening_and_forgetting() -> None:
    fixes = correlated_filter()
    fixes.widen_across(0.4, 0.15, 0.05)
    assert math.sqrt(fixes.across_variance(0.4, 0.15)) == pytest.approx(0.05)
    fixes.forget_gyro_errors(0.01, 0.03)
    P = fixes.P
    assert P[BIAS, BIAS] == 0.01**2 and P[SCALE, SCALE] == 0.03**2
    assert np.count_nonzero(P[BIAS]) == 1 and np.count_nonzero(P[:, SCALE]) == 1
