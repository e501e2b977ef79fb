"""The whole twin: determinism, common random numbers, commands, and the paper's claims."""

import math
import statistics

import pytest

from twin import GyroDrift, ModeConfig, PathConfig, Snapshot, Twin, TwinConfig
from twin.frames import wrap_angle
from twin.sensors import GyroConfig

PRESETS = ("trapezoid", "curve")


def run_lap(config: TwinConfig, seed: int, limit_s: float = 120.0) -> tuple[Snapshot, list]:
    """One lap of a closed path, or the whole of an open one; the last snapshot and the events."""
    twin = Twin(config, seed=seed)
    events = []
    while True:
        snap = twin.advance(1000)
        events.extend(snap.nail_events)
        if snap.finished or snap.metrics.laps >= 1 or snap.t_s >= limit_s:
            return snap, events


def config_for(path: str, mode: str, budget: str = "realistic", **update: object) -> TwinConfig:
    return TwinConfig(
        budget=budget,  # type: ignore[arg-type]
        mode=ModeConfig.named(mode),  # type: ignore[arg-type]
        path=PathConfig(preset=path),
    ).model_copy(update=update)


def test_same_seed_same_commands_same_snapshots() -> None:
    runs = []
    for _ in range(2):
        twin = Twin(TwinConfig(), seed=42)
        snaps = [repr(twin.step()) for _ in range(300)]
        twin.set_mode(ModeConfig.conventional())
        twin.set_gyro_drift(GyroDrift(bias_dps=0.2))
        snaps += [repr(twin.advance(500)) for _ in range(10)]
        runs.append(snaps)
    assert runs[0] == runs[1]


def test_another_seed_gives_another_run() -> None:
    a = Twin(TwinConfig(), seed=1).run_for(3.0)
    b = Twin(TwinConfig(), seed=2).run_for(3.0)
    assert a.true_pose != b.true_pose


def test_modes_see_the_same_sensor_noise() -> None:
    twins = {
        name: Twin(config_for("trapezoid", name), seed=9) for name in ("improved", "conventional")
    }
    gyros = {name: twin._gyro for name, twin in twins.items()}
    assert gyros["improved"].turn_on_bias == gyros["conventional"].turn_on_bias
    assert gyros["improved"].scale_factor_error == gyros["conventional"].scale_factor_error
    white: dict[str, list[float]] = {name: [] for name in twins}
    slip: dict[str, list[tuple[float, float]]] = {name: [] for name in twins}
    for _ in range(4000):
        for name, twin in twins.items():
            twin.step()
            white[name].append(twin._gyro.last_white_rad_s)
            slip[name].append(twin._truth.last_slip_draws)
    assert white["improved"] == white["conventional"]
    assert slip["improved"] == slip["conventional"]
    # ...while the runs themselves differ.
    assert twins["improved"].snapshot().estimate != twins["conventional"].snapshot().estimate


def test_mode_switch_while_running() -> None:
    twin = Twin(TwinConfig(), seed=3)
    before = twin.run_for(2.0)
    twin.set_mode(ModeConfig.conventional())
    snap = twin.run_for(0.1)
    assert snap.mode == "conventional" and not snap.fuzzy_pid
    # Conventional: the heading in use follows the inertial unit's angle from the switch on,
    # taken over from the filter's heading there.
    handed_over = wrap_angle(before.estimate.yaw_rad - before.inertial_yaw_rad)
    assert abs(handed_over) > 1e-4
    in_use = wrap_angle(snap.estimate.yaw_rad - snap.inertial_yaw_rad)
    assert math.isclose(in_use, handed_over, abs_tol=1e-9)
    twin.set_mode(ModeConfig(heading_filter=True, fuzzy_pid=False, nail_correction=False))
    snap = twin.run_for(0.1)
    assert snap.mode == "custom"
    assert math.isclose(snap.estimate.yaw_rad, snap.filtered_yaw_rad, abs_tol=1e-9)


def test_the_filter_switched_off_after_a_long_drive_hands_over_without_a_jump() -> None:
    """After a minute in improved mode the gyro's integrated angle is degrees off; switched to
    conventional, the vehicle steers on from the filter's heading and drifts from there."""
    twin = Twin(TwinConfig(), seed=0)
    before = twin.run_for(60.0)
    assert abs(math.degrees(wrap_angle(before.inertial_yaw_rad - before.true_yaw_rad))) > 5.0
    error_before = wrap_angle(before.estimate.yaw_rad - before.true_yaw_rad)
    twin.set_mode(ModeConfig.conventional())
    after = twin.step()
    error_after = wrap_angle(after.estimate.yaw_rad - after.true_yaw_rad)
    assert abs(error_after - error_before) < math.radians(0.05)
    worst = max(abs(twin.run_for(0.1).cross_track_m) for _ in range(20))
    assert worst < 0.03


def test_gyro_drift_injection_and_clearing() -> None:
    twin = Twin(TwinConfig(), seed=4)
    twin.run_for(1.0)
    twin.set_gyro_drift(GyroDrift(bias_dps=0.3, ramp_dps_per_s=0.1))
    snap = twin.run_for(2.0)
    assert math.isclose(snap.injected_drift_rad_s, math.radians(0.3 + 0.1 * 2.0), rel_tol=1e-9)
    twin.set_gyro_drift(GyroDrift())
    assert twin.run_for(0.5).injected_drift_rad_s == 0.0


def test_reset_and_set_path() -> None:
    twin = Twin(TwinConfig(), seed=5)
    twin.run_for(2.0)
    snap = twin.reset(seed=6)
    assert snap.t_s == 0.0 and snap.seed == 6
    assert (snap.true_pose.x_m, snap.true_pose.y_m) == (0.0, 0.0)
    snap = twin.set_path(PathConfig(waypoints=((0.0, 0.0), (2.0, 0.0), (2.0, 1.5)), closed=False))
    assert twin.path.length == pytest.approx(3.5)
    snap = twin.run_for(20.0)
    assert snap.finished
    assert math.hypot(snap.true_pose.x_m - 2.0, snap.true_pose.y_m - 1.5) < 0.05


def test_snapshot_sides_and_diagnostics() -> None:
    twin = Twin(TwinConfig(), seed=8)
    snap = twin.run_for(5.0)
    assert snap.left.setpoint_rad_s > 0 and snap.right.setpoint_rad_s > 0
    assert snap.left.kp > 0 and snap.left.ki > 0
    assert snap.filter.p_heading_rad2 > 0
    # Truth, dead reckoning and estimate are kept apart and all near the path.
    for pose in (snap.true_pose, snap.dead_reckoning, snap.estimate):
        assert abs(pose.y_m) < 0.1 and 1.0 < pose.x_m < 3.0
    assert snap.dead_reckoning != snap.estimate


def test_nail_readings_recover_the_true_offset() -> None:
    """Identical nails on a flat floor, as the bench calibrated them: eq. 12 to a millimetre."""
    _, events = run_lap(TwinConfig.ideal(), seed=11)
    reads = [e for e in events if e.kind == "read"]
    assert len(reads) >= 10  # 10.5 m of trapezoid, a nail every metre
    for event in reads:
        assert abs(event.delta_d_m - event.true_bar_offset_m) < 1e-3
        assert abs(event.estimate_after.x_m - event.estimate_before.x_m) < 0.05


def test_on_a_real_floor_the_readings_carry_the_nails_errors() -> None:
    """With the realistic budget each nail's strength and the floor's height at it change the
    slope the bench calibrated (about 6 % per mm of height): the reading is off by a share of
    the offset, and by the bar's noise, not by more."""
    twin = Twin(TwinConfig(), seed=11)
    linear_range_m = twin.calibration.linear_range_m
    _, events = run_lap(TwinConfig(), seed=11)
    # Beyond the linear range Δd comes from the sweep's table and its error is the table's.
    reads = [e for e in events if e.kind == "read" and abs(e.true_bar_offset_m) <= linear_range_m]
    assert len(reads) >= 8
    errors = [abs(e.delta_d_m - e.true_bar_offset_m) for e in reads]
    assert all(
        error < 0.002 + 0.35 * abs(e.true_bar_offset_m)
        for error, e in zip(errors, reads, strict=True)
    )
    assert max(errors) > 1e-4  # not the ideal floor's


def _lap_figures(
    path: str, mode: str, seeds: range, budget: str = "realistic", **update: object
) -> tuple[list, list, list]:
    xs, ys, worst = [], [], []
    for seed in seeds:
        snap, _ = run_lap(config_for(path, mode, budget, **update), seed)
        xs.append(snap.metrics.mean_abs_x_dev_m)
        ys.append(snap.metrics.mean_abs_y_dev_m)
        worst.append(snap.metrics.max_cross_track_m)
    return xs, ys, worst


@pytest.mark.parametrize("path", PRESETS)
def test_improved_mode_beats_conventional(path: str) -> None:
    """The paper's Table 3 claim, over ten paired seeds: at least 40 % less mean deviation."""
    seeds = range(10)
    ix, iy, _ = _lap_figures(path, "improved", seeds)
    cx, cy, _ = _lap_figures(path, "conventional", seeds)
    assert statistics.mean(ix) <= 0.6 * statistics.mean(cx)
    assert statistics.mean(iy) <= 0.6 * statistics.mean(cy)
    # Conventional figures of the paper's order (a few cm): the default gyro drifts.
    assert 0.01 < statistics.mean(cx) < 0.10 and 0.01 < statistics.mean(cy) < 0.10


@pytest.mark.parametrize("path", PRESETS)
def test_injected_drift_is_removed_at_the_nails(path: str) -> None:
    """On the ideal floor (with the realistic budget a seed can lose the line under this drift:
    the nail update's weighting and gating are the nail navigation's to give)."""
    drifting = GyroConfig(drift=GyroDrift(bias_dps=0.5))
    seeds = range(5)
    _, _, improved = _lap_figures(path, "improved", seeds, "ideal", gyro=drifting)
    _, _, conventional = _lap_figures(path, "conventional", seeds, "ideal", gyro=drifting)
    assert max(improved) < 0.05  # bounded: the nails pull it back every metre
    assert min(conventional) > 0.15  # unbounded: grows over the lap
