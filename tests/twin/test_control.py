"""The incremental PID (eq. 10), the fuzzy tuner against scikit-fuzzy, and closed-loop steps."""

import math

import control
import numpy as np
import pydantic
import pytest
import skfuzzy

from twin.control import (
    BENCH_TARGET_WHEEL_RAD_S,
    KD_TABLE_CLASSIC,
    KI_TABLE_CLASSIC,
    KP_TABLE_PAPER,
    LABELS,
    FuzzyConfig,
    FuzzyPid,
    FuzzyTables,
    FuzzyTuner,
    IncrementalPid,
    PidGains,
    SpeedControllerConfig,
    bench_speed_controller_config,
    pole_placement_pi,
)
from twin.motor import DcMotor, MotorConfig, wheel_load_inertia_kgm2

DT = 1e-3
VEHICLE_LOAD = wheel_load_inertia_kgm2(10.0, 0.05)


def plain_pid(kp: float, ki: float, kd: float, limit_v: float = 100.0) -> IncrementalPid:
    gains = PidGains(kp=kp, ki=ki, kd=kd)
    return IncrementalPid(SpeedControllerConfig(base_gains=gains, output_limit_v=limit_v), DT)


def controller(cfg: SpeedControllerConfig, fuzzy: bool, dt: float = DT) -> IncrementalPid:
    return FuzzyPid(cfg, dt) if fuzzy else IncrementalPid(cfg, dt)


# --- incremental PID --------------------------------------------------------------------------


def test_incremental_pid_by_hand() -> None:
    pid = plain_pid(2.0, 0.5, 1.0)
    # e = 1, 0.5, 0.2, −0.1 (set point 1, measurements 0, 0.5, 0.8, 1.1)
    # k=0: p = 2·1 = 2,        i = 0.5,   d = 1·(1 − 0 + 0) = 1        u = 3.5
    # k=1: p = 2·(−0.5) = −1,  i = 0.25,  d = 0.5 − 2·1 + 0 = −1.5     u = 1.25
    # k=2: p = 2·(−0.3) = −0.6, i = 0.1,  d = 0.2 − 2·0.5 + 1 = 0.2    u = 0.95
    # k=3: p = 2·(−0.3) = −0.6, i = −0.05, d = −0.1 − 2·0.2 + 0.5 = 0  u = 0.30
    for measurement, u in zip([0.0, 0.5, 0.8, 1.1], [3.5, 1.25, 0.95, 0.30], strict=True):
        assert pid.update(1.0, measurement) == pytest.approx(u)
        assert pid.output == pytest.approx(u)


def test_incremental_equals_positional_form_within_limits() -> None:
    kp, ki, kd = 0.7, 0.05, 0.3
    pid = plain_pid(kp, ki, kd, limit_v=1e3)
    errors = np.sin(np.arange(200) * 0.1) + 0.3 * np.cos(np.arange(200) * 0.37)
    total, previous = 0.0, 0.0
    for e in errors:
        total += e
        positional = kp * e + ki * total + kd * (e - previous)
        previous = e
        assert pid.update(float(e), 0.0) == pytest.approx(positional, abs=1e-10)


def test_gains_can_change_between_calls() -> None:
    pid = plain_pid(1.0, 0.0, 0.0)
    pid.update(1.0, 0.0)
    pid.set_gains(3.0, 0.1, 0.0)
    assert pid.gains == (3.0, 0.1, 0.0)
    # u = 1 + 3·(2 − 1) + 0.1·2
    assert pid.update(2.0, 0.0) == pytest.approx(4.2)
    pid.reset()
    assert pid.output == 0.0


def test_output_clamped_and_no_windup() -> None:
    pid = plain_pid(0.5, 0.2, 0.0, limit_v=12.0)
    # A long saturation: the error stays at +10 for 2000 samples.
    for _ in range(2000):
        u = pid.update(10.0, 0.0)
    assert u == 12.0
    # An unclamped memory would now hold 0.5·10 + 0.2·10·2000 = 4005 V and stay at the limit for
    # thousands of samples of negative error. The error changes sign: the output leaves the limit
    # on the very next sample.
    u = pid.update(10.0, 11.0)
    assert u == pytest.approx(12.0 + 0.5 * (-1.0 - 10.0) + 0.2 * (-1.0))
    u = pid.update(10.0, 11.0)
    assert u < 12.0 - 5.0
    for _ in range(100):
        u = pid.update(-100.0, 0.0)
    assert u == -12.0


def test_no_windup_in_closed_loop() -> None:
    # The set point is beyond what the supply can reach (no-load wheel speed ≈ 35 rad/s) for two
    # seconds, then drops to 10 rad/s: the loop must recover about as fast as from a fresh step
    # down, not after seconds of unwinding.
    cfg = SpeedControllerConfig()
    for fuzzy in (False, True):
        pid = controller(cfg, fuzzy)
        motor = DcMotor(MotorConfig(), VEHICLE_LOAD, DT)
        for _ in range(2000):
            u = pid.update(50.0, motor.wheel_speed_rad_s)
            motor.step(u)
        assert motor.saturated
        assert motor.wheel_speed_rad_s > 30.0
        speeds = []
        for _ in range(1000):
            motor.step(pid.update(10.0, motor.wheel_speed_rad_s))
            speeds.append(motor.wheel_speed_rad_s)
        outside = np.flatnonzero(np.abs(np.array(speeds) - 10.0) > 0.2)
        # Braking from ~35 to 10 rad/s against the supply takes ≈ 0.15 s at best.
        assert (outside[-1] + 1) * DT < 0.4


# --- memberships ------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [3, 6])
def test_memberships_at_peaks_midpoints_and_beyond(n: int) -> None:
    tuner = FuzzyTuner(FuzzyConfig(universe_n=n))
    h = n / 3
    for index in range(7):
        peak = -n + index * h
        expected = [0.0] * 7
        expected[index] = 1.0
        assert tuner.memberships(peak) == pytest.approx(expected)
        if index < 6:
            mid = [0.0] * 7
            mid[index] = mid[index + 1] = 0.5
            assert tuner.memberships(peak + h / 2) == pytest.approx(mid)
    # Shoulders: beyond the universe the outer sets count fully.
    assert tuner.memberships(-10.0 * n) == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert tuner.memberships(10.0 * n) == (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    # Against skfuzzy's triangles, and a partition of unity, on a grid.
    for x in np.linspace(-n, n, 97):
        mu = tuner.memberships(float(x))
        ref = [skfuzzy.trimf(np.array([x]), [c - h, c, c + h])[0] for c in _peaks(n)]
        assert mu == pytest.approx(ref, abs=1e-12)
        assert sum(mu) == pytest.approx(1.0)


def _peaks(n: int) -> list[float]:
    return [-n + index * n / 3 for index in range(7)]


# --- rule tables ------------------------------------------------------------------------------


def test_default_tables_are_the_paper_and_the_classic_ones() -> None:
    tables = FuzzyTables()
    assert tables.kp == KP_TABLE_PAPER
    assert tables.ki == KI_TABLE_CLASSIC
    assert tables.kd == KD_TABLE_CLASSIC
    # Spot checks against PAPER.md's Table 1 and PARAMETERS.md.
    assert tables.kp[0] == ("PB", "PB", "PM", "PM", "PS", "ZO", "ZO")
    assert tables.kp[6] == ("ZO", "ZO", "NM", "NM", "NB", "NB", "NB")
    assert tables.ki[3] == ("NM", "NM", "NS", "ZO", "PS", "PM", "PM")
    assert tables.kd[5][1] == "NS"  # the disputed cell, e = PM, ec = NM
    assert "disputed" in (FuzzyTables.model_fields["kd"].description or "")


def test_tables_validation() -> None:
    rows: list[list[str]] = [list(row) for row in KP_TABLE_PAPER]
    with pytest.raises(pydantic.ValidationError, match="7×7"):
        FuzzyTables.model_validate({"kp": rows[:6]})
    with pytest.raises(pydantic.ValidationError, match="7×7"):
        FuzzyTables.model_validate({"kp": [*rows[:6], rows[6][:6]]})
    bad = [row.copy() for row in rows]
    bad[2][3] = "XX"
    with pytest.raises(pydantic.ValidationError):
        FuzzyTables.model_validate({"kp": bad})
    # Tables are data: replaceable through the configuration, also from JSON.
    flipped = [row[::-1] for row in rows]
    cfg = FuzzyConfig.model_validate({"tables": {"kp": flipped}})
    assert cfg.tables.kp[0] == tuple(rows[0][::-1])
    assert FuzzyConfig.model_validate_json(cfg.model_dump_json()) == cfg


@pytest.mark.parametrize("n", [3, 6])
def test_every_cell_at_its_peak(n: int) -> None:
    cfg = FuzzyConfig(
        universe_n=n, e_max_rad_s=2.5, ec_max_rad_s2=70.0, dkp_max=0.9, dki_max=0.04, dkd_max=2.0
    )
    tuner = FuzzyTuner(cfg)
    ke, kec = tuner.input_gains
    h = n / 3
    tables = (cfg.tables.kp, cfg.tables.ki, cfg.tables.kd)
    scales = (cfg.dkp_max / n, cfg.dki_max / n, cfg.dkd_max / n)
    for row in range(7):
        for col in range(7):
            result = tuner.tune((-n + row * h) / ke, (-n + col * h) / kec)
            for out, table, scale in zip(result, tables, scales, strict=True):
                label_value = -n + LABELS.index(table[row][col]) * h
                assert out == pytest.approx(label_value * scale, abs=1e-9), (row, col)


def _reference_tune(cfg: FuzzyConfig, x: float, y: float) -> tuple[float, float, float]:
    """Max-membership inference with scikit-fuzzy, inputs already in universe units."""
    n = cfg.universe_n
    h = n / 3
    universe = np.linspace(-n, n, 6001)
    x = float(np.clip(x, -n, n))
    y = float(np.clip(y, -n, n))
    mu_e = np.array([skfuzzy.trimf(np.array([x]), [c - h, c, c + h])[0] for c in _peaks(n)])
    mu_ec = np.array([skfuzzy.trimf(np.array([y]), [c - h, c, c + h])[0] for c in _peaks(n)])
    sets = np.array([skfuzzy.trimf(universe, [c - h, c, c + h]) for c in _peaks(n)])
    strength = np.fmin(mu_e[:, None], mu_ec[None, :]).ravel()  # AND = min, 49 rules
    fired = strength > 0.0
    out = []
    for table, dk_max in (
        (cfg.tables.kp, cfg.dkp_max),
        (cfg.tables.ki, cfg.dki_max),
        (cfg.tables.kd, cfg.dkd_max),
    ):
        labels = np.array([LABELS.index(cell) for row in table for cell in row])
        clipped = np.fmin(strength[fired, None], sets[labels[fired]])  # each rule's clipped set
        aggregated = np.fmax.reduce(clipped, axis=0)  # aggregation = max
        out.append(skfuzzy.defuzz(universe, aggregated, "mom") * dk_max / n)
    return out[0], out[1], out[2]


@pytest.mark.parametrize("n", [3, 6])
def test_inference_matches_scikit_fuzzy(n: int) -> None:
    # K_e = K_ec = 1, so the grid below is exactly what the tuner quantises; the grid holds the
    # peaks, the midpoints (ties between rules), quarter points and points beyond the universe.
    cfg = FuzzyConfig(
        universe_n=n, e_max_rad_s=n, ec_max_rad_s2=n, dkp_max=1.5, dki_max=0.3, dkd_max=0.6
    )
    tuner = FuzzyTuner(cfg)
    h = n / 3
    grid = [float(v) for v in np.arange(-3.5, 3.5001, 0.25) * h]
    grid += [0.37 * h, -1.91 * h, 2.68 * h]
    tolerance = 2.0 * (2 * n / 6000) / n  # two grid steps of the reference universe, scaled
    for x in grid:
        for y in grid:
            ours = tuner.tune(x, y)
            ref = _reference_tune(cfg, x, y)
            for value, expected, dk in zip(ours, ref, (1.5, 0.3, 0.6), strict=True):
                assert value == pytest.approx(expected, abs=tolerance * dk), (x, y)


def test_tuner_output_stays_in_range_and_uses_the_shoulder_plateau() -> None:
    cfg = FuzzyConfig()
    tuner = FuzzyTuner(cfg)
    for e in np.linspace(-3 * cfg.e_max_rad_s, 3 * cfg.e_max_rad_s, 41):
        for ec in np.linspace(-3 * cfg.ec_max_rad_s2, 3 * cfg.ec_max_rad_s2, 41):
            dkp, dki, dkd = tuner.tune(float(e), float(ec))
            assert abs(dkp) <= cfg.dkp_max + 1e-12
            assert abs(dki) <= cfg.dki_max + 1e-12
            assert abs(dkd) <= cfg.dkd_max + 1e-12
    # e = PB, ec a quarter of the way from PM to PB: the PB rule fires at 0.75, and the mean of
    # the plateau [n − h/4, n] of Δkp's NB set is −n + h/8 in universe units.
    ke, kec = tuner.input_gains
    dkp, _, _ = tuner.tune(3.0 / ke, 2.75 / kec)
    assert dkp == pytest.approx((-3.0 + 1.0 / 8.0) * cfg.dkp_max / 3.0)


# --- fuzzy PID --------------------------------------------------------------------------------


def test_fuzzy_pid_gains_are_base_plus_delta_clipped_at_zero() -> None:
    base = PidGains(kp=1.0, ki=0.01, kd=0.0)
    fuzzy = FuzzyConfig(e_max_rad_s=2.0, ec_max_rad_s2=40.0, dkp_max=3.0, dki_max=0.05, dkd_max=1.0)
    pid = FuzzyPid(SpeedControllerConfig(base_gains=base, fuzzy=fuzzy), DT)
    assert pid.base_gains == (1.0, 0.01, 0.0)
    tuner = FuzzyTuner(fuzzy)
    # A step of 2 rad/s: e = PB, ec = PB (the step itself), Δkp = NB, Δki = PB, Δkd = PB.
    pid.update(2.0, 0.0)
    dkp, dki, dkd = tuner.tune(2.0, 2.0 / DT)
    assert (dkp, dki, dkd) == pytest.approx((-3.0, 0.05, 1.0))
    assert pid.gains == pytest.approx((0.0, 0.06, 1.0))  # 1 − 3 clipped to 0
    # e = ZO, ec = NB (the error fell by 2 rad/s in one sample): Δkp = PM, Δki = NM, Δkd = ZO.
    pid.update(2.0, 2.0)
    assert pid.gains == pytest.approx((1.0 + 2.0, 0.0, 0.0))  # ki: 0.01 − 0.033 clipped to 0
    # e = ZO, ec = ZO: back to the base gains, kd's NS clipped at 0.
    pid.update(2.0, 2.0)
    assert pid.gains == pytest.approx((1.0, 0.01, 0.0))
    pid.update(5.0, 0.0)
    pid.reset()
    assert pid.gains == (1.0, 0.01, 0.0)
    assert pid.output == 0.0


def test_tuning_period_holds_the_gains() -> None:
    base = PidGains(kp=1.0, ki=0.05, kd=0.5)
    fuzzy = FuzzyConfig(tuning_period=4)
    pid = FuzzyPid(SpeedControllerConfig(base_gains=base, fuzzy=fuzzy), DT)
    every_cfg = SpeedControllerConfig(
        base_gains=base, fuzzy=fuzzy.model_copy(update={"tuning_period": 1})
    )
    every = FuzzyPid(every_cfg, DT)
    history = []
    for k in range(12):
        measurement = 0.3 * k
        pid.update(2.0, measurement)
        every.update(2.0, measurement)
        history.append(pid.gains)
        if k % 4 == 0:  # tuned on samples 0, 4, 8, from the same (e, ec) as the every-sample one
            assert pid.gains == every.gains
    assert history[1] == history[2] == history[3] == history[0]
    assert history[5] == history[6] == history[7] == history[4]


def test_take_over_is_bumpless() -> None:
    cfg = SpeedControllerConfig()
    motor = DcMotor(MotorConfig(), VEHICLE_LOAD, DT)
    plain = IncrementalPid(cfg, DT)
    for _ in range(500):
        u = plain.update(8.0, motor.wheel_speed_rad_s)
        motor.step(u)
    assert u > 2.0  # holding 8 rad/s needs about 2.7 V
    speed = motor.wheel_speed_rad_s
    switched = FuzzyPid(cfg, DT)
    switched.take_over(plain)
    assert abs(switched.update(8.0, speed) - u) < 0.05
    fresh = FuzzyPid(cfg, DT)
    assert abs(fresh.update(8.0, speed) - u) > 1.0  # the jump a switch without take_over makes
    back = IncrementalPid(cfg, DT)
    back.take_over(plain)
    assert back.update(8.0, speed) == pytest.approx(plain.update(8.0, speed))


def test_another_period_keeps_the_continuous_gains() -> None:
    cfg = SpeedControllerConfig(base_gains=PidGains(kp=2.0, ki=0.1, kd=0.4))
    half = IncrementalPid(cfg, DT / 2)
    assert half.gains == pytest.approx((2.0, 0.05, 0.8))
    assert IncrementalPid(cfg, DT).gains == (2.0, 0.1, 0.4)
    fuzzy = FuzzyPid(cfg, DT / 2)
    assert fuzzy.base_gains == pytest.approx((2.0, 0.05, 0.8))
    assert fuzzy.tuner.config.dki_max == pytest.approx(cfg.fuzzy.dki_max / 2)
    assert fuzzy.tuner.config.dkd_max == pytest.approx(cfg.fuzzy.dkd_max * 2)
    with pytest.raises(ValueError):
        IncrementalPid(cfg, 0.0)


# --- design and defaults ----------------------------------------------------------------------


def test_default_base_gains_are_the_pole_placement() -> None:
    motor = MotorConfig()
    loaded = pole_placement_pi(motor, VEHICLE_LOAD, DT, 0.7, 30.0)
    bench = pole_placement_pi(motor, 0.0, DT, 0.7, 100.0)
    for cfg, design in (
        (SpeedControllerConfig(), loaded),
        (bench_speed_controller_config(), bench),
    ):
        assert cfg.base_gains.kp == pytest.approx(design.kp, rel=5e-3)
        assert cfg.base_gains.ki == pytest.approx(design.ki, rel=5e-3)
        assert cfg.base_gains.kd == 0.0
        assert cfg.fuzzy.dkp_max == pytest.approx(cfg.base_gains.kp / 2, rel=5e-3)
        assert cfg.fuzzy.dki_max == pytest.approx(cfg.base_gains.ki / 2, rel=2e-2)
    target = BENCH_TARGET_WHEEL_RAD_S
    assert target == pytest.approx(1000 * 2 * math.pi / 60 / 30)


def test_pole_placement_places_the_poles() -> None:
    motor = MotorConfig()
    for load, zeta, wn in ((0.0, 0.7, 100.0), (VEHICLE_LOAD, 0.7, 30.0), (VEHICLE_LOAD, 1.2, 20.0)):
        gains = pole_placement_pi(motor, load, DT, zeta, wn)
        # The dominant-pole model, from python-control: its pole and DC gain.
        motor_sys = control.tf(
            [motor.torque_constant / motor.gear_ratio],
            np.polymul(
                [motor.inductance_h, motor.resistance_ohm],
                [motor.rotor_inertia_kgm2 + load / motor.gear_ratio**2, motor.viscous_friction_nms],
            )
            + np.array([0.0, 0.0, motor.torque_constant**2]),
        )
        pole = max(control.poles(motor_sys).real)
        first_order = control.tf([-pole * control.dcgain(motor_sys)], [1.0, -pole])
        plant = control.c2d(first_order, DT, method="zoh")
        z = control.tf([1.0, 0.0], [1.0], DT)
        pid = ((gains.kp + gains.ki) * z - gains.kp) / (z - 1.0)
        closed = control.feedback(pid * plant, 1)
        s = np.roots([1.0, 2 * zeta * wn, wn * wn])
        expected = np.sort_complex(np.exp(s * DT))
        got = np.sort_complex(control.poles(closed))
        np.testing.assert_allclose(got, expected, atol=1e-9)


# --- closed loop ------------------------------------------------------------------------------


def _closed_loop_step(
    pid: IncrementalPid, load: float, target: float, t_end: float, window: int = 1
) -> tuple[np.ndarray, np.ndarray]:
    """Step response of the wheel speed; feedback = the true speed, or its mean over `window`."""
    motor = DcMotor(MotorConfig(), load, DT)
    n = round(t_end / DT)
    y = np.zeros(n + 1)
    recent = [0.0] * window
    measured = 0.0
    for k in range(n):
        u = pid.update(target, measured)
        y[k + 1] = motor.step(u)
        recent[k % window] = y[k + 1]
        measured = sum(recent) / window
    return np.arange(n + 1) * DT, y


def _step_info(
    pid: IncrementalPid, load: float, target: float, t_end: float, window: int = 1
) -> dict[str, float]:
    T, y = _closed_loop_step(pid, load, target, t_end, window)
    return control.step_info(y, T, yfinal=target)


def test_bench_step_fuzzy_beats_plain_pid() -> None:
    """The paper's Table 2: bare motor, 1000 r/min on the motor shaft, true speed feedback."""
    cfg = bench_speed_controller_config()
    plain = _step_info(IncrementalPid(cfg, DT), 0.0, BENCH_TARGET_WHEEL_RAD_S, 0.15)
    fuzzy = _step_info(FuzzyPid(cfg, DT), 0.0, BENCH_TARGET_WHEEL_RAD_S, 0.15)
    print("\nTable 2 (paper: fuzzy 2.38 %, 0.017 s, 0.008 s; plain 9.84 %, 0.035 s, 0.013 s)")
    for name, info in (("fuzzy", fuzzy), ("plain", plain)):
        print(
            f"{name}: overshoot {info['Overshoot']:.2f} %, settling {info['SettlingTime']:.3f} s, "
            f"rise {info['RiseTime']:.3f} s"
        )
    assert fuzzy["Overshoot"] < plain["Overshoot"] / 3
    assert fuzzy["SettlingTime"] < plain["SettlingTime"]
    assert 5.0 < plain["Overshoot"] < 15.0  # the plain PID overshoots like the paper's
    # The fuzzy tuner's softer start (Δkp = NB at e = PB) makes it rise more slowly, unlike the
    # paper's figures; this is recorded rather than tuned away.
    assert fuzzy["RiseTime"] > plain["RiseTime"]


@pytest.mark.parametrize("window", [1, 10])
@pytest.mark.parametrize("target", [2.0, 10.0])
def test_loaded_wheel_step_fuzzy_beats_plain_pid(window: int, target: float) -> None:
    """Loaded wheel (10 kg, 50 mm, 30:1), true speed or its 10 ms mean as the feedback."""
    cfg = SpeedControllerConfig()
    plain = _step_info(IncrementalPid(cfg, DT), VEHICLE_LOAD, target, 0.6, window)
    fuzzy = _step_info(FuzzyPid(cfg, DT), VEHICLE_LOAD, target, 0.6, window)
    print(f"\nloaded wheel, step {target} rad/s, feedback window {window} ms")
    for name, info in (("fuzzy", fuzzy), ("plain", plain)):
        print(
            f"{name}: overshoot {info['Overshoot']:.2f} %, settling {info['SettlingTime']:.3f} s, "
            f"rise {info['RiseTime']:.3f} s"
        )
    assert fuzzy["Overshoot"] < plain["Overshoot"]
    assert fuzzy["SettlingTime"] < plain["SettlingTime"]
    assert fuzzy["Overshoot"] < 5.0
