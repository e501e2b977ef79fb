"""The path follower on a perfect unicycle: convergence, the deviation floor, laps, limits.

The test vehicle is integrated by Euler steps of 1 ms with the command held for 20 ms (50 Hz),
optionally behind a first-order lag on each wheel (a stand-in for the wheel-speed loop). The
deviation is the twin's: the mean over the 50 Hz samples of |x − x_ref| and |y − y_ref|, with
(x_ref, y_ref) the nearest path point.
"""

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pytest
from pydantic import ValidationError

from twin.guidance import GuidanceCommand, GuidanceConfig, PathFollower
from twin.paths import Path, PathConfig

TRACK_M = 0.30
TRAPEZOID = Path(PathConfig(preset="trapezoid"))
CURVE = Path(PathConfig(preset="curve"))


@dataclass
class Run:
    follower: PathFollower
    commands: list[GuidanceCommand] = field(default_factory=list)
    deviations: list[tuple[float, float, float]] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    time_s: float = 0.0

    @property
    def mean_abs_dx(self) -> float:
        return float(np.mean([abs(d[0]) for d in self.deviations]))

    @property
    def mean_abs_dy(self) -> float:
        return float(np.mean([abs(d[1]) for d in self.deviations]))

    @property
    def max_cross_track(self) -> float:
        return max(abs(d[2]) for d in self.deviations)


def simulate(
    path: Path,
    config: GuidanceConfig | None = None,
    pose: tuple[float, float, float] | None = None,
    t_max_s: float = 60.0,
    wheel_lag_s: float = 0.0,
    until_progress_m: float = math.inf,
    pose_noise: tuple[float, float] = (0.0, 0.0),
    yaw_kick: tuple[int, float] = (-1, 0.0),
) -> Run:
    """Drive ``path`` from its start (or ``pose``) until finished, for at most ``t_max_s``.

    ``pose_noise`` (σ_xy m, σ_yaw rad) is white noise on the pose given to the follower (seeded);
    ``yaw_kick`` (command index, rad) turns the vehicle once, as a collision would.
    """
    config = config or GuidanceConfig()
    follower = PathFollower(config, path, TRACK_M)
    if pose is None:
        x, y = path.point_at(0.0)
        yaw = path.heading_at(0.0)
    else:
        x, y, yaw = pose
    dt = 0.001
    per_command = 20
    left = right = 0.0
    hint = 0.0
    run = Run(follower)
    rng = np.random.default_rng(7)
    sigma_xy, sigma_yaw = pose_noise
    for k in range(int(t_max_s / dt)):
        if k % per_command == 0:
            if k // per_command == yaw_kick[0]:
                yaw += yaw_kick[1]
            if sigma_xy or sigma_yaw:
                noise = rng.normal(0.0, 1.0, 3)
                command = follower.command(
                    x + sigma_xy * noise[0], y + sigma_xy * noise[1], yaw + sigma_yaw * noise[2]
                )
            else:
                command = follower.command(x, y, yaw)
            run.commands.append(command)
            run.poses.append((x, y, yaw))
            if command.finished or command.progress_m >= until_progress_m:
                run.time_s = k * dt
                break
            near = path.nearest(x, y, hint_s=hint, window_m=0.5)
            hint = near.s
            run.deviations.append((x - near.x, y - near.y, near.cross_track_m))
        if wheel_lag_s > 0.0:
            left += dt / wheel_lag_s * (command.left_wheel_m_s - left)
            right += dt / wheel_lag_s * (command.right_wheel_m_s - right)
        else:
            left, right = command.left_wheel_m_s, command.right_wheel_m_s
        v = 0.5 * (left + right)
        omega = (right - left) / TRACK_M
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += omega * dt
    else:
        run.time_s = t_max_s
    return run


# ------------------------------------------------------------------------------ convergence


@pytest.mark.parametrize("offset", [0.1, -0.05, 0.3])
def test_straight_path_converges_from_a_lateral_offset_without_overshoot(offset: float) -> None:
    path = Path(np.array([[0.0, 0.0], [6.0, 0.0]]))
    run = simulate(path, pose=(0.0, offset, 0.0))
    e = np.array([d[2] for d in run.deviations])
    xs = np.array([p[0] for p in run.poses[: len(e)]])
    assert run.commands[0].mode == "pivot"  # first it turns towards the path
    overshoot = max(0.0, float(-(np.sign(offset) * e).min()))
    assert overshoot < 0.5e-3
    assert np.abs(e[xs > 1.5]).max() < 5e-3 * abs(offset) / 0.1
    assert np.abs(e[xs > 2.5]).max() < 0.2e-3
    assert run.commands[-1].finished


def test_misaligned_start_turns_on_the_spot_first() -> None:
    follower = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M)
    command = follower.command(0.0, 0.0, 1.0)
    assert command.mode == "pivot"
    assert command.v_m_s == 0.0
    assert command.omega_rad_s < 0.0
    assert command.left_wheel_m_s == -command.right_wheel_m_s


# ------------------------------------------------------------------------------ the floor


def test_trapezoid_lap_floor_with_a_perfect_pose() -> None:
    run = simulate(TRAPEZOID, GuidanceConfig(laps=1))
    assert run.commands[-1].finished
    assert run.commands[-1].progress_m == pytest.approx(TRAPEZOID.length, abs=2e-3)
    # Measured: 0.006 mm / 0.011 mm mean, 0.18 mm max (a stop just short of a vertex).
    assert run.mean_abs_dx < 0.2e-3
    assert run.mean_abs_dy < 0.2e-3
    assert run.max_cross_track < 2e-3
    # Measured 29.4 s: 21 s of cruising, four stops, four turns on the spot.
    assert 20.0 < run.time_s < 32.0
    # The corners are turned on the spot.
    modes = [c.mode for c in run.commands]
    assert modes.count("pivot") > 100
    creep = GuidanceConfig().creep_speed_m_s
    corners = TRAPEZOID.waypoints
    for command, (x, y, _) in zip(run.commands, run.poses, strict=True):
        if command.mode == "pivot":
            assert abs(command.v_m_s) <= creep  # the last of the braking, or holding the vertex
            assert np.hypot(corners[:, 0] - x, corners[:, 1] - y).min() < 1e-3


def test_curve_floor_with_a_perfect_pose_and_finish() -> None:
    run = simulate(CURVE)
    last = run.commands[-1]
    assert last.finished
    assert last.v_m_s == 0.0
    assert last.omega_rad_s == 0.0
    assert last.progress_m == pytest.approx(CURVE.length, abs=1e-9)
    x, y, _ = run.poses[-1]
    assert math.hypot(x - CURVE.waypoints[-1, 0], y - CURVE.waypoints[-1, 1]) < 2e-3
    # Measured: 0.04 mm / 0.04 mm mean, 0.11 mm max (the 2 cm chords' sag is 0.05 mm).
    assert run.mean_abs_dx < 0.2e-3
    assert run.mean_abs_dy < 0.2e-3
    assert run.max_cross_track < 1e-3
    # Driven through without stopping: no turn on the spot, cruise for most of the way.
    assert all(c.mode != "pivot" for c in run.commands)
    assert run.time_s < 24.0
    # Further calls stay stopped and finished.
    x, y, yaw = run.poses[-1]
    for _ in range(3):
        again = run.follower.command(x, y, yaw)
        assert again.finished
        assert again.v_m_s == again.omega_rad_s == 0.0
    assert run.follower.finished


@pytest.mark.parametrize("path", [TRAPEZOID, CURVE], ids=["trapezoid", "curve"])
def test_floor_stays_low_behind_a_lagging_wheel_loop(path: Path) -> None:
    run = simulate(path, GuidanceConfig(laps=1), wheel_lag_s=0.03)
    assert run.commands[-1].finished
    # Measured: trapezoid 0.02 / 0.02 mm, 0.4 mm max; curve 0.05 / 0.10 mm, 0.2 mm max.
    assert run.mean_abs_dx < 0.5e-3
    assert run.mean_abs_dy < 0.5e-3
    assert run.max_cross_track < 2e-3


def test_gentle_vertices_are_rounded_and_driven_through() -> None:
    # A zig-zag with 10° bends every metre: below the corner threshold, no stops.
    headings = np.radians([0.0, 10.0, 0.0, -10.0, 0.0, 10.0, 0.0])
    steps = np.column_stack((np.cos(headings), np.sin(headings)))
    points = np.vstack(([0.0, 0.0], np.cumsum(steps, axis=0)))
    path = Path(points)
    run = simulate(path)
    assert run.commands[-1].finished
    assert all(c.mode != "pivot" for c in run.commands)
    # The rounding cuts a bend by about r·φ/4 = 2 mm at most.
    assert run.max_cross_track < 3e-3
    assert run.mean_abs_dy < 0.5e-3


def test_u_turn_reverses_on_the_spot_and_comes_back() -> None:
    path = Path(np.array([[0.0, 0.0], [2.0, 0.0], [0.0, 0.0]]))
    run = simulate(path)
    last = run.commands[-1]
    assert last.finished
    assert last.progress_m == pytest.approx(4.0, abs=1e-9)
    x, y, yaw = run.poses[-1]
    assert math.hypot(x, y) < 2e-3
    assert math.cos(yaw) < -0.999
    assert run.max_cross_track < 2e-3


def test_noisy_pose_does_not_stall_the_corners() -> None:
    # White noise of 2 mm and 2 mrad on every pose given: every corner is still turned.
    run = simulate(TRAPEZOID, GuidanceConfig(laps=1), pose_noise=(2e-3, 2e-3))
    assert run.commands[-1].finished
    assert run.time_s < 32.0
    assert run.mean_abs_dx < 1e-3
    assert run.mean_abs_dy < 1e-3


def test_large_heading_error_while_driving_stops_and_turns_back() -> None:
    # At t = 3 s (0.9 m along the first leg, cruising) the vehicle is knocked 1.2 rad round.
    run = simulate(TRAPEZOID, GuidanceConfig(laps=1), yaw_kick=(150, 1.2))
    after = run.commands[150:]
    assert after[0].mode == "pivot"
    assert run.commands[-1].finished
    # It slows down before turning back, so it strays by less than the braking distance.
    assert run.max_cross_track < 0.25
    # Back on the path well before the first corner.
    xs = np.array([p[0] for p in run.poses[: len(run.deviations)]])
    e = np.array([d[2] for d in run.deviations])
    index = np.arange(len(e))
    late_first_leg = (index > 150) & (xs > 3.5) & (xs < 3.95)
    assert late_first_leg.any()
    assert np.abs(e[late_first_leg]).max() < 1e-3


# ------------------------------------------------------------------------------ laps


def test_closed_path_progress_counts_laps() -> None:
    length = TRAPEZOID.length
    run = simulate(TRAPEZOID, t_max_s=120.0, until_progress_m=3.0 * length)
    progress = np.array([c.progress_m for c in run.commands])
    assert (np.diff(progress) >= 0.0).all()
    assert int(progress[-1] // length) == 3
    laps = progress // length
    assert set(laps.astype(int).tolist()) == {0, 1, 2, 3}
    stations = np.array([c.s_m for c in run.commands])
    assert ((stations >= 0.0) & (stations < length)).all()
    # The progress hint never jumped across a leg: it moved at most a few cm per call.
    assert np.diff(progress).max() < 0.02
    assert run.max_cross_track < 2e-3
    assert not run.commands[-1].finished


def test_a_set_number_of_laps_ends_at_the_start() -> None:
    run = simulate(TRAPEZOID, GuidanceConfig(laps=2), t_max_s=120.0)
    last = run.commands[-1]
    assert last.finished
    assert last.progress_m == pytest.approx(2.0 * TRAPEZOID.length, abs=2e-3)
    x, y, _ = run.poses[-1]
    assert math.hypot(x, y) < 2e-3


# ------------------------------------------------------------------------------ limits


@pytest.mark.parametrize("path", [TRAPEZOID, CURVE], ids=["trapezoid", "curve"])
def test_rate_and_speed_limits_are_respected(path: Path) -> None:
    config = GuidanceConfig(laps=1)
    run = simulate(path, config, pose=(0.0, 0.05, 0.3))
    dt = config.period_s
    v = np.array([c.v_m_s for c in run.commands])
    w = np.array([c.omega_rad_s for c in run.commands])
    left = np.array([c.left_wheel_m_s for c in run.commands])
    right = np.array([c.right_wheel_m_s for c in run.commands])
    eps = 1e-12
    # Backwards only to hold the pivot point while turning on the spot, at creep speed.
    assert all(c.v_m_s >= 0.0 for c in run.commands if c.mode != "pivot")
    assert v.min() >= -config.creep_speed_m_s
    assert v.max() <= config.cruise_speed_m_s + eps
    assert np.abs(w).max() <= config.max_yaw_rate_rad_s + eps
    dv = np.diff(np.concatenate(([0.0], v)))
    assert dv.max() <= config.max_accel_m_s2 * dt + eps
    assert -dv.min() <= config.max_decel_m_s2 * dt + eps
    dw = np.diff(np.concatenate(([0.0], w)))
    assert np.abs(dw).max() <= config.max_yaw_accel_rad_s2 * dt + eps
    np.testing.assert_allclose(left, v - w * TRACK_M / 2, atol=1e-15)
    np.testing.assert_allclose(right, v + w * TRACK_M / 2, atol=1e-15)
    assert np.maximum(np.abs(left), np.abs(right)).max() <= config.max_wheel_speed_m_s + eps
    # The limits bind somewhere: the cruise speed and the yaw rate are both reached.
    assert v.max() == pytest.approx(config.cruise_speed_m_s)
    if path.closed:
        assert np.abs(w).max() == pytest.approx(config.max_yaw_rate_rad_s)


def test_wheel_speed_limit_scales_v_and_omega_together() -> None:
    config = GuidanceConfig(max_wheel_speed_m_s=0.55, laps=1)
    follower = PathFollower(config, TRAPEZOID, 0.6)
    run_v_w = []
    x, y, yaw = 0.0, 0.0, 0.0
    for _ in range(400):
        c = follower.command(x, y, yaw)
        run_v_w.append((c.left_wheel_m_s, c.right_wheel_m_s))
        x += c.v_m_s * math.cos(yaw) * 0.02
        y += c.v_m_s * math.sin(yaw) * 0.02
        yaw += c.omega_rad_s * 0.02
    assert max(max(abs(a), abs(b)) for a, b in run_v_w) <= 0.55 + 1e-12


# ------------------------------------------------------------------------------ misc


def test_deterministic() -> None:
    a = simulate(CURVE, pose=(0.0, 0.02, 0.1))
    b = simulate(CURVE, pose=(0.0, 0.02, 0.1))
    assert a.commands == b.commands


def test_steer_gives_the_command_s_wheel_speeds_and_keeps_the_rest() -> None:
    """steer() moves the follower as command() does; last_command() is that command."""
    commanding = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M)
    steering = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M)
    rng = np.random.default_rng(4)
    x = y = yaw = 0.0
    for _ in range(400):
        command = commanding.command(x, y, yaw)
        assert steering.steer(x, y, yaw) == (command.left_wheel_m_s, command.right_wheel_m_s)
        assert steering.last_command() == command
        assert (steering.v_m_s, steering.omega_rad_s, steering.stalled) == (
            command.v_m_s,
            command.omega_rad_s,
            command.stalled,
        )
        x += command.v_m_s * 0.02 * math.cos(yaw) + rng.normal(0.0, 1e-4)
        y += command.v_m_s * 0.02 * math.sin(yaw) + rng.normal(0.0, 1e-4)
        yaw += command.omega_rad_s * 0.02


def test_reset_starts_again() -> None:
    follower = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M)
    first = follower.command(0.0, 0.0, 0.0)
    for _ in range(50):
        follower.command(0.2, 0.0, 0.0)
    assert follower.progress_m > 0.1
    follower.reset()
    assert follower.progress_m == 0.0
    assert follower.command(0.0, 0.0, 0.0) == first


def test_start_station_other_than_zero() -> None:
    follower = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M, start_s_m=1.0)
    command = follower.command(1.0, 0.0, 0.0)
    assert command.progress_m == pytest.approx(1.0)
    assert command.mode == "drive"


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"lookahead_min_m": 0.5, "lookahead_max_m": 0.3}, "lookahead_min_m"),
        ({"creep_speed_m_s": 0.6}, "creep_speed_m_s"),
        ({"cruise_speed_m_s": 1.0}, "max_wheel_speed_m_s"),
        ({"max_yaw_rate_rad_s": 0.0}, "greater than 0"),
        ({"cruise_speed_m_s": float("nan")}, "finite"),
        ({"laps": -1}, "greater than or equal"),
        ({"gain": 1.0}, "Extra inputs"),
    ],
)
def test_bad_guidance_configs_are_rejected(kwargs: dict[str, object], reason: str) -> None:
    with pytest.raises(ValidationError, match=reason):
        GuidanceConfig(**kwargs)


def test_bad_track_width_is_rejected() -> None:
    with pytest.raises(ValueError, match="track_width_m"):
        PathFollower(GuidanceConfig(), TRAPEZOID, 0.0)


def test_every_config_field_documents_itself() -> None:
    for name, info in GuidanceConfig.model_fields.items():
        assert info.description, name


# ------------------------------------------------------------------ overrides and the stall


def drive_with(
    follower: PathFollower, seconds: float, act: Callable[[int, GuidanceCommand], None]
) -> list[tuple[GuidanceCommand, tuple[float, float, float]]]:
    """A perfect unicycle under ``follower`` for ``seconds``; ``act(index, command)`` after
    each command (to halt, sweep or resume); the commands with the pose they were given."""
    x, y = follower.path.point_at(0.0)
    yaw = follower.path.heading_at(0.0)
    record = []
    dt, per_command = 0.001, 20
    command = follower.command(x, y, yaw)
    for k in range(int(seconds / dt)):
        if k % per_command == 0:
            command = follower.command(x, y, yaw)
            record.append((command, (x, y, yaw)))
            act(k // per_command, command)
        v = 0.5 * (command.left_wheel_m_s + command.right_wheel_m_s)
        omega = (command.right_wheel_m_s - command.left_wheel_m_s) / TRACK_M
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += omega * dt
    return record


STRAIGHT = Path(PathConfig(waypoints=((0.0, 0.0), (8.0, 0.0)), closed=False))


def test_halt_brakes_to_a_standstill_and_resume_drives_on() -> None:
    follower = PathFollower(GuidanceConfig(), STRAIGHT, TRACK_M)

    def act(index: int, command: GuidanceCommand) -> None:
        if index == 150:  # 3 s in, at cruise speed
            follower.halt()
        elif index == 400:
            follower.resume()

    record = drive_with(follower, 24.0, act)
    held = record[250:400]
    assert all(c.mode == "halt" and c.v_m_s == 0.0 and c.omega_rad_s == 0.0 for c, _ in held)
    # Braked within the deceleration limit, and stood still.
    speeds = [c.v_m_s for c, _ in record[150:250]]
    assert max(a - b for a, b in itertools.pairwise(speeds)) <= 0.6 * 0.02 + 1e-9
    assert held[0][1] == held[-1][1]
    assert record[-1][0].finished


def test_a_sweep_stops_at_the_station_and_turns_both_ways() -> None:
    follower = PathFollower(GuidanceConfig(), STRAIGHT, TRACK_M)
    started: list[int] = []

    def act(index: int, command: GuidanceCommand) -> None:
        if index == 50:
            follower.sweep(3.0, 0.35, 0.2)
            started.append(index)

    record = drive_with(follower, 45.0, act)
    # Slowed down at the deceleration limit (0.5 s from cruise), then capped.
    after = record[started[0] + 30 :]
    assert max(c.v_m_s for c, _ in after) <= 0.2 + 1e-9
    turning = [(c, pose) for c, pose in after if c.mode == "sweep"]
    assert turning
    xs = [pose[0] for _, pose in turning]
    assert min(xs) == pytest.approx(3.0, abs=0.01) and max(xs) == pytest.approx(3.0, abs=0.01)
    yaws = [pose[2] for _, pose in turning]
    assert max(yaws) == pytest.approx(0.35, abs=0.02)
    assert min(yaws) == pytest.approx(-0.35, abs=0.02)
    assert follower.sweep_done
    # It drives on after the sweep, at the capped speed, to the end of the path.
    assert record[-1][0].finished


def test_no_progress_is_reported_as_a_stall() -> None:
    config = GuidanceConfig(max_accel_m_s2=1e-6, stall_after_s=5.0)
    follower = PathFollower(config, STRAIGHT, TRACK_M)
    record = drive_with(follower, 8.0, lambda index, command: None)
    stalled = [c.stalled for c, _ in record]
    first = stalled.index(True)
    assert first * 0.02 == pytest.approx(5.0, abs=0.05)
    assert all(stalled[first:])


def test_a_run_that_moves_on_never_stalls() -> None:
    run = simulate(TRAPEZOID, t_max_s=40.0, wheel_lag_s=0.03)
    assert not any(c.stalled for c in run.commands)


def test_the_follower_s_state_reads_as_plain_python_values() -> None:
    """The state kept in the compiled law's array reads back as floats, bools and the mode's
    name (a snapshot serialises them), the same through the properties and the command."""
    follower = PathFollower(GuidanceConfig(), TRAPEZOID, TRACK_M)
    x, y = TRAPEZOID.point_at(0.0)
    command = follower.command(x, y, TRAPEZOID.heading_at(0.0))
    follower.sweep(1.0, 0.3, 0.2)
    for value in (follower.progress_m, follower.station_m, follower.v_m_s, follower.omega_rad_s):
        assert type(value) is float
    for flag in (follower.finished, follower.stalled, follower.sweep_done):
        assert type(flag) is bool
    assert follower.mode == command.mode == "drive"
    assert type(command.finished) is bool and type(command.stalled) is bool
    assert all(
        type(value) is float
        for value in (
            command.v_m_s,
            command.omega_rad_s,
            command.left_wheel_m_s,
            command.right_wheel_m_s,
            command.s_m,
            command.cross_track_m,
            command.progress_m,
            command.heading_error_rad,
            command.lookahead_m,
        )
    )


def test_a_halt_in_a_corner_s_turn_holds_and_resume_turns_on_and_drives_on() -> None:
    follower = PathFollower(GuidanceConfig(laps=1), TRAPEZOID, TRACK_M)
    turn: list[int] = []

    def act(index: int, command: GuidanceCommand) -> None:
        if command.mode == "pivot" and not turn:
            turn.append(index)
            follower.halt()
        elif turn and index == turn[0] + 50:
            follower.resume()

    record = drive_with(follower, 40.0, act)
    begun = turn[0]
    held = record[begun + 1 : begun + 51]
    assert all(c.mode == "halt" and c.v_m_s == 0.0 and c.omega_rad_s == 0.0 for c, _ in held)
    assert held[0][1] == held[-1][1]
    assert np.hypot(held[0][1][0] - 4.0, held[0][1][1]) < 1e-3  # at the first corner
    after = [c.mode for c, _ in record[begun + 51 :]]
    assert after[0] == "pivot" and "drive" in after
    assert record[-1][0].finished
