"""The paper's heading convention against the twin's frame (eqs. 1 and 13–15)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from twin.frames import (
    advance_along_heading,
    dead_reckoning_step,
    odometry_increments,
    paper_dead_reckoning_step,
    paper_heading_change,
    paper_heading_from_yaw,
    wrap_angle,
    wrap_angles,
    yaw_from_paper_heading,
)
from twin.noise import NormalStream
from twin.vehicle import VehicleConfig, VehicleTruth

angles = st.floats(-10.0, 10.0, allow_nan=False)


def test_cardinal_directions() -> None:
    # θ = 0 points along +Y (north), θ = π/2 along +X (east): yaw π/2 and 0.
    assert math.isclose(yaw_from_paper_heading(0.0), math.pi / 2)
    assert math.isclose(yaw_from_paper_heading(math.pi / 2), 0.0, abs_tol=1e-12)
    assert math.isclose(abs(yaw_from_paper_heading(math.pi * 3 / 2)), math.pi)
    assert math.isclose(paper_heading_from_yaw(0.0), math.pi / 2)


@given(angles)
def test_mapping_round_trip(theta: float) -> None:
    back = paper_heading_from_yaw(yaw_from_paper_heading(theta))
    assert math.isclose(wrap_angle(back - theta), 0.0, abs_tol=1e-9)


@given(
    st.floats(-100, 100),
    st.floats(-100, 100),
    angles,
    st.floats(0.0, 1.0),
    st.floats(-0.5, 0.5),
)
def test_eqs_13_to_15_agree_in_both_frames(
    x: float, y: float, theta: float, d: float, dtheta: float
) -> None:
    px, py, ptheta = paper_dead_reckoning_step(x, y, theta, d, dtheta)
    tx, ty, tyaw = dead_reckoning_step(x, y, yaw_from_paper_heading(theta), d, -dtheta)
    assert math.isclose(px, tx, abs_tol=1e-9)
    assert math.isclose(py, ty, abs_tol=1e-9)
    assert math.isclose(wrap_angle(yaw_from_paper_heading(ptheta) - tyaw), 0.0, abs_tol=1e-9)


def test_eq_1_left_wheel_further_turns_clockwise() -> None:
    # Eq. 1: Δθ = (L1 − L2)/D > 0 when the left wheel runs further: clockwise, yaw decreases.
    dtheta = paper_heading_change(0.11, 0.10, 0.30)
    assert math.isclose(dtheta, 0.01 / 0.30)
    exact = VehicleConfig(
        wheel_diameter_ratio=1.0, track_width_ratio=1.0, slip_variance_m2_per_m=0.0
    )
    rng = np.random.default_rng(0)
    truth = VehicleTruth(exact, NormalStream(rng), NormalStream(rng), 0.0, 0.0, 0.0)
    r = exact.wheel_radius_m
    dyaw = truth.move(0.11 / r, 0.10 / r)
    assert math.isclose(dyaw, -dtheta, rel_tol=1e-12)


def test_eq_1_in_the_twin_frame_is_the_paper_s_with_the_sign_turned() -> None:
    ds, dyaw = odometry_increments(0.11, 0.10, 0.30)
    assert ds == pytest.approx(0.105)
    assert dyaw == -paper_heading_change(0.11, 0.10, 0.30)


@given(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(0.05, 2.0))
def test_eq_1_negates_the_paper_s_heading_change_bit_for_bit(
    left: float, right: float, track: float
) -> None:
    _, dyaw = odometry_increments(left, right, track)
    assert dyaw == -paper_heading_change(left, right, track)


@given(st.floats(-100, 100), st.floats(-100, 100), angles, st.floats(-1.0, 1.0), angles)
def test_dead_reckoning_advances_then_turns(
    x: float, y: float, yaw: float, d: float, dyaw: float
) -> None:
    assert dead_reckoning_step(x, y, yaw, d, dyaw) == (
        *advance_along_heading(x, y, yaw, d),
        yaw + dyaw,
    )


@given(st.floats(-1e3, 1e3, allow_nan=False))
def test_wrap_angle_folds_into_minus_pi_exclusive_to_pi_inclusive(angle: float) -> None:
    wrapped = wrap_angle(angle)
    assert -math.pi < wrapped <= math.pi
    turns = (angle - wrapped) / (2.0 * math.pi)
    assert turns == pytest.approx(round(turns), abs=1e-9)
    # The array form has the same range and differs by the last bit of angle + π at most.
    array_wrapped = float(wrap_angles(angle))
    assert -math.pi < array_wrapped <= math.pi
    assert abs(wrap_angle(array_wrapped - wrapped)) <= math.ulp(abs(angle) + math.pi)


def test_wrap_angle_at_the_ends_of_its_range() -> None:
    assert wrap_angle(math.pi) == math.pi
    assert wrap_angle(-math.pi) == math.pi
    assert wrap_angle(3.0 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(0.1) == 0.1  # exact inside the range
    assert wrap_angle(-0.0) == 0.0
    np.testing.assert_array_equal(wrap_angles([math.pi, -math.pi, 0.0]), [math.pi, math.pi, 0.0])
    assert wrap_angles(np.zeros((2, 3))).shape == (2, 3)
