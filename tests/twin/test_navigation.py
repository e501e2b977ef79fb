"""The encoders' odometry and dead reckoning, and the navigation estimate's heading in use."""

import math

import numpy as np
import pytest

from twin.frames import dead_reckoning_step, odometry_increments, wrap_angle
from twin.heading_filter import HeadingFilter, HeadingFilterConfig
from twin.navigation import NavigationEstimate
from twin.noise import NormalStream
from twin.odometry import WheelOdometry
from twin.sensors import Gyro, GyroConfig

STEP_S = 0.01
M_PER_COUNT = 1e-4
TRACK_M = 0.3


def test_odometry_counts_to_eq_1_and_eqs_13_to_15() -> None:
    odometry = WheelOdometry(M_PER_COUNT, TRACK_M, 1.0, 2.0, 0.5)
    counts = [(100, 100), (250, 260), (240, 400), (240, 400)]
    x, y, yaw, odometer, last = 1.0, 2.0, 0.5, 0.0, (0, 0)
    for left, right in counts:
        d_left = (left - last[0]) * M_PER_COUNT
        d_right = (right - last[1]) * M_PER_COUNT
        ds, dyaw = odometry_increments(d_left, d_right, TRACK_M)
        assert odometry.update(left, right) == (ds, dyaw)
        x, y, yaw = dead_reckoning_step(x, y, yaw, ds, dyaw)
        odometer += abs(ds)
        last = (left, right)
        assert (odometry.x, odometry.y, odometry.yaw) == (x, y, yaw)
        assert odometry.odometer_m == odometer
    # Backwards travel counts on the odometer too.
    ds, _ = odometry.update(0, 0)
    assert ds < 0.0 and odometry.odometer_m == pytest.approx(odometer - ds)


def test_odometry_straight_and_on_the_spot() -> None:
    odometry = WheelOdometry(M_PER_COUNT, TRACK_M, 0.0, 0.0, 0.0)
    assert odometry.update(1000, 1000) == pytest.approx((0.1, 0.0))
    assert (odometry.x, odometry.y) == pytest.approx((0.1, 0.0))
    ds, dyaw = odometry.update(1000 - 2356, 1000 + 2356)  # a quarter turn, counter-clockwise
    assert ds == pytest.approx(0.0, abs=1e-12)
    assert dyaw == pytest.approx(math.pi / 2, rel=1e-3)
    assert odometry.x == pytest.approx(0.1) and odometry.yaw == dyaw


def quiet_gyro(sample_rate_hz: float) -> Gyro:
    config = GyroConfig(
        noise_density_dps_rt_hz=0.0,
        bias_instability_dph=0.0,
        turn_on_bias_sigma_dps=0.0,
        scale_factor_sigma=0.0,
        latency_s=0.0,
    )
    rng = np.random.default_rng(0)
    return Gyro(config, sample_rate_hz, NormalStream(rng), NormalStream(rng), rng)


def make_estimate(yaw0: float = 0.3) -> tuple[NavigationEstimate, HeadingFilter, Gyro]:
    heading_filter = HeadingFilter(HeadingFilterConfig(), STEP_S, yaw0)
    gyro = quiet_gyro(1.0 / STEP_S)
    return NavigationEstimate(heading_filter, gyro, STEP_S, 0.0, 0.0, yaw0), heading_filter, gyro


def test_position_advances_along_the_old_heading() -> None:
    estimate, heading_filter, gyro = make_estimate(yaw0=0.3)
    gyro.sample(1.0, 0.0)  # the gyro turns by 0.01 rad
    heading_filter.predict(0.0)
    heading_filter.update_gyro(estimate.inertial_yaw_rad)
    estimate.advance(0.1, 0.0)
    assert (estimate.x, estimate.y) == (0.1 * math.cos(0.3), 0.1 * math.sin(0.3))
    assert estimate.yaw == heading_filter.heading_rad != 0.3


def test_without_the_filter_the_inertial_angle_less_the_learnt_drift() -> None:
    estimate, _, gyro = make_estimate(yaw0=0.3)
    estimate.filter_in_use = False
    for k in range(100):
        gyro.sample(0.5, k * STEP_S)
        estimate.advance(0.0, 0.2)
    assert estimate.inertial_yaw_rad == pytest.approx(0.3 + 0.5)
    # The drift rate 0.2 rad/s was removed over the second.
    assert estimate.yaw == pytest.approx(0.3 + 0.5 - 0.2)


@pytest.mark.parametrize("filter_in_use", [True, False])
def test_a_heading_fix_goes_to_the_heading_in_use_and_stays(filter_in_use: bool) -> None:
    estimate, heading_filter, gyro = make_estimate(yaw0=0.0)
    estimate.filter_in_use = filter_in_use
    assert estimate.fix_heading(0.05) == pytest.approx(0.05)
    assert estimate.yaw == pytest.approx(0.05)
    for k in range(50):
        gyro.sample(0.0, k * STEP_S)
        heading_filter.predict(0.0)
        heading_filter.update_gyro(estimate.inertial_yaw_rad)
        estimate.advance(0.0, 0.0)
    # The next readings of the (unturned) gyro do not pull the fix back.
    assert estimate.yaw == pytest.approx(0.05, abs=1e-9)


def test_pose_is_wrapped() -> None:
    estimate, _, _ = make_estimate(yaw0=3.0)
    estimate.filter_in_use = False
    estimate.fix_heading(0.5)
    pose = estimate.pose()
    assert estimate.yaw == 3.5
    assert pose.yaw_rad == wrap_angle(3.5) == pytest.approx(3.5 - 2 * math.pi)
