"""The DC gearmotor against its analytic steady state and python-control's continuous model."""

import math

import control
import numpy as np
import pydantic
import pytest

from twin import TwinConfig
from twin.drive import WheelDrive
from twin.motor import Backlash, DcMotor, MotorConfig, wheel_load_inertia_kgm2, zoh_matrices

DT = 1e-3
#: The linear motor of the transfer function: the drive's deadband is a nonlinearity beside it
#: (tested on its own below).
CFG = MotorConfig(deadband_v=0.0)
VEHICLE_LOAD = wheel_load_inertia_kgm2(10.0, 0.05)  # 0.0125 kg·m² at each drive wheel


def transfer_function(cfg: MotorConfig, load_inertia_kgm2: float) -> control.TransferFunction:
    """ω_m/U = K / [(L s + R)(J s + b) + K²]."""
    R, L, K = cfg.resistance_ohm, cfg.inductance_h, cfg.torque_constant
    b = cfg.viscous_friction_nms
    J = cfg.rotor_inertia_kgm2 + load_inertia_kgm2 / cfg.gear_ratio**2
    den = np.polymul([L, R], [J, b]) + np.array([0.0, 0.0, K * K])
    return control.tf([K], den)


def run(motor: DcMotor, voltages: np.ndarray, load_torque_nm: float = 0.0) -> np.ndarray:
    """Motor speed at t = 0, dt, 2 dt, … for a voltage held over each step."""
    out = [motor.motor_speed_rad_s]
    for v in voltages:
        motor.step(float(v), load_torque_nm)
        out.append(motor.motor_speed_rad_s)
    return np.array(out)


def test_defaults_and_time_constants() -> None:
    R, L, K = CFG.resistance_ohm, CFG.inductance_h, CFG.torque_constant
    tau_e = L / R
    assert tau_e == pytest.approx(0.45e-3, rel=0.02)
    tau_m = R * CFG.rotor_inertia_kgm2 / (K * K + R * CFG.viscous_friction_nms)
    assert tau_m == pytest.approx(18e-3, rel=0.05)
    load = VEHICLE_LOAD
    assert load == pytest.approx(10.0 / 2.0 * 0.05**2)


@pytest.mark.parametrize(("load", "t_end"), [(0.0, 0.5), (VEHICLE_LOAD, 5.0)])
@pytest.mark.parametrize("voltage", [6.0, -3.0, 12.0])
def test_steady_state_speed_is_analytic(load: float, t_end: float, voltage: float) -> None:
    motor = DcMotor(CFG, load, DT)
    for _ in range(int(t_end / DT)):
        motor.step(voltage)
    K, R, b = CFG.torque_constant, CFG.resistance_ohm, CFG.viscous_friction_nms
    expected = K * voltage / (K * K + R * b)
    assert motor.motor_speed_rad_s == pytest.approx(expected, rel=1e-6)
    assert motor.wheel_speed_rad_s == pytest.approx(expected / CFG.gear_ratio, rel=1e-6)
    assert motor.current_a == pytest.approx(b * expected / K, rel=1e-5)
    assert motor.applied_voltage_v == voltage


@pytest.mark.parametrize("load", [0.0, VEHICLE_LOAD])
def test_step_response_matches_continuous_transfer_function(load: float) -> None:
    voltage = 5.0
    n = 400 if load == 0.0 else 2000
    T = np.arange(n + 1) * DT
    ours = run(DcMotor(CFG, load, DT), np.full(n, voltage))
    ref = control.step_response(transfer_function(CFG, load), T).outputs * voltage
    final = CFG.torque_constant * voltage / (CFG.torque_constant**2 + CFG.resistance_ohm * 2e-6)
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9 * final)


def test_piecewise_constant_input_matches_zoh_of_the_transfer_function() -> None:
    # A varying command, held over each step: the exact ZOH model of the continuous plant.
    n = 300
    voltages = 8.0 * np.sin(np.arange(n) * 0.05) + 2.0 * np.sign(np.sin(np.arange(n) * 0.013))
    ours = run(DcMotor(CFG, 0.0, DT), voltages)
    sysd = control.c2d(control.ss(transfer_function(CFG, 0.0)), DT, method="zoh")
    ref = control.forced_response(sysd, np.arange(n + 1) * DT, np.append(voltages, 0.0)).outputs
    np.testing.assert_allclose(ours, ref, rtol=1e-8, atol=1e-8)


def test_load_torque_steady_state() -> None:
    motor = DcMotor(CFG, VEHICLE_LOAD, DT)
    voltage, torque = 6.0, 0.3  # N·m at the wheel, opposing rotation
    for _ in range(5000):
        motor.step(voltage, torque)
    K, R, b, N = CFG.torque_constant, CFG.resistance_ohm, CFG.viscous_friction_nms, CFG.gear_ratio
    expected = (K * voltage - R * torque / N) / (K * K + R * b)
    assert motor.motor_speed_rad_s == pytest.approx(expected, rel=1e-6)
    # The motor's torque at the wheel balances the load and the friction.
    assert motor.wheel_torque_nm == pytest.approx(torque + N * b * expected, rel=1e-6)


def test_saturation_clips_the_command() -> None:
    motor = DcMotor(CFG, 0.0, DT)
    motor.step(30.0)
    assert motor.applied_voltage_v == CFG.supply_v
    assert motor.saturated
    motor.step(-100.0)
    assert motor.applied_voltage_v == -CFG.supply_v
    assert motor.saturated
    motor.step(5.0)
    assert motor.applied_voltage_v == 5.0
    assert not motor.saturated
    # Beyond the rail the response is that of the rail itself.
    clipped = run(DcMotor(CFG, 0.0, DT), np.full(100, 40.0))
    at_rail = run(DcMotor(CFG, 0.0, DT), np.full(100, CFG.supply_v))
    np.testing.assert_array_equal(clipped, at_rail)
    with pytest.raises(ValueError, match="NaN"):
        motor.step(math.nan)


def _time_to_63_percent(load: float) -> float:
    motor = DcMotor(CFG, load, DT)
    final = CFG.torque_constant * 6.0 / (CFG.torque_constant**2 + CFG.resistance_ohm * 2e-6)
    k = 0
    while motor.motor_speed_rad_s < (1.0 - math.exp(-1.0)) * final:
        motor.step(6.0)
        k += 1
    return k * DT


def test_load_inertia_slows_the_response_in_proportion() -> None:
    unloaded = _time_to_63_percent(0.0)
    loaded = _time_to_63_percent(VEHICLE_LOAD)
    R, K, b, N = CFG.resistance_ohm, CFG.torque_constant, CFG.viscous_friction_nms, CFG.gear_ratio
    j0 = CFG.rotor_inertia_kgm2
    j1 = j0 + VEHICLE_LOAD / N**2
    # τ_m = R·J/(K² + R·b): the 63 % time follows it, within the electrical lag and one sample.
    assert loaded == pytest.approx(R * j1 / (K * K + R * b), abs=2e-3)
    assert unloaded == pytest.approx(R * j0 / (K * K + R * b), abs=1.5e-3)
    assert loaded / unloaded == pytest.approx(j1 / j0, rel=0.1)
    assert DcMotor(CFG, VEHICLE_LOAD, DT).total_inertia_kgm2 == pytest.approx(j1)


def test_reset_and_gear() -> None:
    motor = DcMotor(CFG, 0.0, DT)
    for _ in range(50):
        speed = motor.step(12.0)
    assert speed == motor.wheel_speed_rad_s == motor.motor_speed_rad_s / CFG.gear_ratio
    motor.reset()
    assert motor.motor_speed_rad_s == 0.0
    assert motor.current_a == 0.0
    assert motor.applied_voltage_v == 0.0
    assert not motor.saturated


def test_zoh_is_exact_for_any_step() -> None:
    # Ten steps of 0.1 ms equal one step of 1 ms (semigroup property of the exact ZOH).
    phi1, gamma1 = zoh_matrices(CFG, 0.0, 1e-3)
    phi10, gamma10 = zoh_matrices(CFG, 0.0, 1e-4)
    acc_phi = np.eye(2)
    acc_gamma = np.zeros((2, 2))
    for _ in range(10):
        acc_gamma = phi10 @ acc_gamma + gamma10
        acc_phi = phi10 @ acc_phi
    np.testing.assert_allclose(acc_phi, phi1, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(acc_gamma, gamma1, rtol=1e-9, atol=1e-12)


def test_validation() -> None:
    with pytest.raises(pydantic.ValidationError):
        MotorConfig(resistance_ohm=-1.0)
    with pytest.raises(pydantic.ValidationError):
        MotorConfig(supply_v=math.inf)
    with pytest.raises(pydantic.ValidationError):
        MotorConfig(unknown=1.0)  # type: ignore[call-arg]
    with pytest.raises(ValueError):
        DcMotor(CFG, -1.0, DT)
    with pytest.raises(ValueError):
        DcMotor(CFG, 0.0, 0.0)
    assert MotorConfig.model_validate_json(CFG.model_dump_json()) == CFG


# --- the drive's deadband and the gearbox's backlash ------------------------------------------


def test_the_deadband_takes_the_first_volts_of_a_command() -> None:
    banded = CFG.model_copy(update={"deadband_v": 0.25})
    still = DcMotor(banded, 0.0, DT)
    for _ in range(200):
        still.step(0.2)
    assert still.motor_speed_rad_s == 0.0 and still.applied_voltage_v == 0.0
    for voltage in (6.0, -3.0):
        motor = DcMotor(banded, 0.0, DT)
        for _ in range(2000):
            motor.step(voltage)
        K, R, b = CFG.torque_constant, CFG.resistance_ohm, CFG.viscous_friction_nms
        effective = voltage - math.copysign(0.25, voltage)
        assert motor.applied_voltage_v == effective
        assert motor.motor_speed_rad_s == pytest.approx(K * effective / (K * K + R * b), rel=1e-6)
    # The supply still clips first: a command beyond the rail gives the rail less the band.
    rail = DcMotor(banded, 0.0, DT)
    rail.step(40.0)
    assert rail.applied_voltage_v == CFG.supply_v - 0.25 and rail.saturated


def test_backlash_turns_the_wheel_only_across_the_gap() -> None:
    play = Backlash(0.04)
    assert play.lead_rad == -0.02  # against the forward flank: forward moves the wheel at once
    assert play.wheel_turn(0.1) == pytest.approx(0.1)
    # Reversing crosses the gap (0.04) before the wheel turns back.
    assert play.wheel_turn(-0.03) == pytest.approx(0.0)
    assert play.wheel_turn(-0.03) == pytest.approx(-0.02)
    assert play.lead_rad == pytest.approx(0.02)
    # Forward again: the gap once more.
    assert play.wheel_turn(0.05) == pytest.approx(0.01)
    assert Backlash(0.0).wheel_turn(0.3) == 0.3
    with pytest.raises(ValueError):
        Backlash(-1.0)


def test_the_encoder_counts_the_play_the_wheel_does_not_turn() -> None:
    """The encoder is on the motor shaft: over a reversal it counts the gap, the wheel does
    not turn through it; back to the first direction, the two agree again."""
    config = TwinConfig()
    backlash = math.radians(config.motor.backlash_deg)
    wheel = WheelDrive(
        config.motor,
        config.vehicle.wheel_load_inertia_kgm2,
        config.encoder,
        config.speed_control,
        DT,
    )
    for setpoint in (4.0, -4.0):
        wheel.setpoint_rad_s = setpoint
        for _ in range(600):
            wheel.step()
        if setpoint < 0.0:
            assert wheel.output_angle_rad - wheel.angle_rad == pytest.approx(-backlash, rel=1e-9)
    wheel.setpoint_rad_s = 4.0
    for _ in range(600):
        wheel.step()
    assert wheel.output_angle_rad - wheel.angle_rad == pytest.approx(0.0, abs=1e-12)
