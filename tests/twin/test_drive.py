"""One drive wheel's chain: speed loop, motor, wheel angle and encoder."""

import math

import pytest

from twin.config import TwinConfig
from twin.drive import WheelDrive

CONFIG = TwinConfig()
DT = CONFIG.rates.base_dt_s


def make_wheel() -> WheelDrive:
    return WheelDrive(
        CONFIG.motor,
        CONFIG.vehicle.wheel_load_inertia_kgm2,
        CONFIG.encoder,
        CONFIG.speed_control,
        DT,
    )


@pytest.mark.parametrize("fuzzy", [False, True])
def test_the_wheel_follows_its_set_point(fuzzy: bool) -> None:
    wheel = make_wheel()
    wheel.use_fuzzy(fuzzy)
    wheel.setpoint_rad_s = 10.0
    turned = sum(wheel.step() for _ in range(2000))
    assert turned == pytest.approx(wheel.angle_rad)
    state = wheel.state()
    assert state.true_rad_s == pytest.approx(10.0, rel=0.02)
    assert state.measured_rad_s == pytest.approx(10.0, rel=0.05)
    assert state.setpoint_rad_s == 10.0 and state.voltage_v > 0.0
    assert (state.kp, state.ki, state.kd) == wheel.controller.gains


def test_the_turn_is_trapezoidal_and_the_encoder_counts_it() -> None:
    wheel = make_wheel()
    wheel.setpoint_rad_s = 5.0
    for _ in range(300):
        before = wheel.motor.wheel_speed_rad_s
        turn = wheel.step()
        assert turn == 0.5 * (before + wheel.motor.wheel_speed_rad_s) * DT
    counts = CONFIG.encoder.counts_per_wheel_rev
    assert wheel.encoder.count == math.floor(wheel.angle_rad * counts / (2 * math.pi))


def test_a_change_of_controller_is_bumpless() -> None:
    wheel = make_wheel()
    wheel.setpoint_rad_s = 8.0
    for _ in range(500):
        wheel.step()
    plain = wheel.controller
    wheel.use_fuzzy(True)
    assert wheel.controller is not plain
    assert wheel.controller.output == plain.output
    wheel.use_fuzzy(False)
    assert wheel.controller is plain
