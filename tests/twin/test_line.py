"""The guide line of nails in the whole twin: acquired when the correction is switched on, kept
with nails set off their survey and with a poor gyro, lost where nails are gone, found again;
the nails right after a turn on the spot; and a run that stalls."""

import math

import pytest

from twin import (
    GyroDrift,
    ModeConfig,
    NailMapConfig,
    NailSpec,
    PathConfig,
    Snapshot,
    Twin,
    TwinConfig,
)
from twin.guidance import GuidanceConfig
from twin.line_watch import LineWatch
from twin.snapshot import LineEvent, NailEvent, Pose


def navigation(config: TwinConfig, **update: object) -> TwinConfig:
    return config.model_copy(
        update={"nail_navigation": config.nail_navigation.model_copy(update=update)}
    )


class Watch:
    """Drives a twin by 0.2 s chunks, keeping the events and the worst cross-track offset."""

    def __init__(self, twin: Twin) -> None:
        self.twin = twin
        self.snap = twin.snapshot()
        self.nail_events: list[NailEvent] = list(self.snap.nail_events)
        self.line_events: list[LineEvent] = list(self.snap.line_events)
        self.worst_cross_track_m = 0.0

    def until(self, *, laps: int = 0, t_s: float = 0.0) -> Snapshot:
        """Drive on until ``laps`` laps are done or the clock reaches ``t_s``."""
        twin = self.twin
        while True:
            snap = twin.advance(200)
            self.snap = snap
            self.nail_events += snap.nail_events
            self.line_events += snap.line_events
            self.worst_cross_track_m = max(self.worst_cross_track_m, abs(snap.cross_track_m))
            if (laps and snap.metrics.laps >= laps) or (t_s and snap.t_s >= t_s):
                return snap
            assert snap.t_s < 2000.0

    @property
    def states(self) -> list[str]:
        return [e.state for e in self.line_events]


# --------------------------------------------------------------------- the line watch alone


def test_the_line_watch_states() -> None:
    watch = LineWatch(0.03, 0.065, 0.5, 1.0, 3, "stop", enabled=True)
    here = Pose(0.0, 0.0, 0.0)
    assert watch.status().state == "locked"
    watch.cross_sigma_m = 0.02  # beyond half the calibrated range
    watch.judge(1.0, here)
    assert watch.state == "degraded"
    watch.cross_sigma_m = 0.003
    watch.passed_without_fix(2.0, here, "missed")
    watch.passed_without_fix(3.0, here, "gated")
    assert watch.state == "degraded" and watch.missed_in_row == 2
    watch.passed_without_fix(4.0, here, "missed")
    assert watch.state == "lost" and watch.response == "stop"
    watch.fixed(5.0, here)
    assert watch.state == "locked" and watch.response == "none" and watch.missed_in_row == 0
    watch.cross_sigma_m = 0.07  # beyond the capture range
    watch.judge(6.0, here)
    assert watch.state == "lost"
    watch.open_window(7.0, here, "switched on")
    assert watch.state == "degraded" and watch.window_open
    watch.judge(8.0, here)  # σ does not end a window: only nails missed do
    assert watch.state == "degraded"
    watch.response = "standstill"  # kept while the window's standstill lasts
    watch.judge(8.5, here)
    assert watch.response == "standstill" and watch.degraded_by_sigma_m == 0.015
    watch.response = "none"
    watch.switch_off(9.0, here)
    assert watch.state == "off"
    events = watch.take_events()
    assert [(e.previous, e.state) for e in events] == [
        ("locked", "degraded"),
        ("degraded", "lost"),
        ("lost", "locked"),
        ("locked", "lost"),
        ("lost", "degraded"),
        ("degraded", "off"),
    ]
    assert events[1].reason == "nail missed (3 in a row)" and events[1].t_s == 4.0


def test_a_fresh_window_waits_for_its_chord_and_gives_it_one_nail() -> None:
    """The first fix of a window fixes the position only: σ across the path does not end the
    window before the second; a nail passed without a fix after the first ends it at once."""
    here = Pose(0.0, 0.0, 0.0)
    watch = LineWatch(0.03, 0.065, 0.5, 1.0, 3, "stop", enabled=True)
    watch.open_window(1.0, here, "switched on")
    watch.passed_without_fix(2.0, here, "missed")  # before the first fix: three are allowed
    assert watch.state == "degraded" and watch.window_open
    watch.fixed(3.0, here)
    watch.cross_sigma_m = 0.09  # beyond the capture range: the heading is not fixed yet
    watch.judge(4.0, here)
    assert watch.state == "degraded" and watch.window_open
    watch.fixed(5.0, here)  # the chord's fix closes the window; σ is judged again
    assert not watch.window_open and watch.state == "lost"
    watch.cross_sigma_m = 0.003
    watch.judge(6.0, here)
    assert watch.state == "locked"

    watch.open_window(7.0, here, "switched on")
    watch.fixed(8.0, here)
    watch.passed_without_fix(9.0, here, "missed")
    assert watch.state == "lost" and watch.response == "stop" and not watch.window_open
    assert watch.take_events()[-1].reason == (
        "nail missed (1 in a row) at the nail after the fix window's first fix"
    )


def test_the_estimate_is_asked_for_only_when_the_state_changes() -> None:
    """judge() may be given what gives the estimate: it is called for an event only."""
    watch = LineWatch(0.03, 0.065, 0.5, 1.0, 3, "stop", enabled=True)
    asked: list[float] = []

    def estimate() -> Pose:
        asked.append(1.0)
        return Pose(1.0, 2.0, 0.5)

    watch.cross_sigma_m = 0.003
    watch.judge(1.0, estimate)
    assert watch.state == "locked" and asked == []
    watch.cross_sigma_m = 0.02
    watch.judge(2.0, estimate)
    assert watch.state == "degraded" and len(asked) == 1
    watch.judge(3.0, estimate)
    assert len(asked) == 1
    assert watch.take_events()[0].estimate == Pose(1.0, 2.0, 0.5)


def test_every_snapshot_says_where_the_line_stands() -> None:
    improved = Twin(TwinConfig(), seed=2).run_for(3.0)
    assert improved.line.state == "locked" and improved.line.response == "none"
    # Inside the bar's reach with room: locked only needs σ below three quarters of it.
    reach_m = Twin(TwinConfig(), seed=2).calibration.table_range_m
    assert 0.0 < improved.line.cross_sigma_m < 0.5 * reach_m
    conventional = Twin(TwinConfig(mode=ModeConfig.conventional()), seed=2).run_for(3.0)
    assert conventional.line.state == "off"
    # Without fixes the estimate's uncertainty only grows.
    assert conventional.line.cross_sigma_m > improved.line.cross_sigma_m


# ------------------------------------------------------------------ switching on mid-run


@pytest.mark.parametrize("seed", [18, 19, 21])
def test_a_nail_read_before_the_estimate_reached_it_is_not_reported_missed(seed: int) -> None:
    """Switched on at 15 s the estimate is off by more than the bar's reach: the first nail is
    read before the estimated bar comes within reach of it, and its own fix brings it there.
    It is a fix, not a miss as well."""
    twin = Twin(TwinConfig(mode=ModeConfig.conventional()), seed=seed)
    twin.run_for(15.0)
    twin.set_mode(ModeConfig.improved())
    watch = Watch(twin)
    watch.until(t_s=24.0)
    applied = {e.nail_id for e in watch.nail_events if e.decision == "applied"}
    missed = {e.nail_id for e in watch.nail_events if e.kind == "missed"}
    assert applied and not applied & missed


@pytest.mark.parametrize(("seed", "switch_s"), [(0, 1.0), (0, 2.5), (0, 4.5), (1, 3.0), (2, 2.0)])
def test_switched_on_mid_run_the_line_is_acquired(seed: int, switch_s: float) -> None:
    """Conventional first, then improved while the vehicle is still within the bar's reach:
    the first nail is taken, and the vehicle is back within a few centimetres for the lap."""
    twin = Twin(TwinConfig(mode=ModeConfig.conventional()), seed=seed)
    at_switch = twin.run_for(switch_s)
    assert abs(at_switch.cross_track_m) < 0.03
    assert at_switch.line.state == "off"
    twin.set_mode(ModeConfig.improved())
    watch = Watch(twin)
    while not any(e.decision == "applied" for e in watch.nail_events):
        watch.until(t_s=watch.snap.t_s + 0.2)
        # Within 5 s of driving on, after a standstill of a few seconds where one is wanted.
        assert watch.snap.t_s < switch_s + 10.0, "no fix within 10 s of switching on"
    assert watch.line_events[0].previous == "off"
    assert watch.line_events[0].reason == "nail correction switched on"
    first_fix = next(e for e in watch.nail_events if e.decision == "applied")
    watch.worst_cross_track_m = 0.0
    watch.until(t_s=first_fix.t_s + 35.0)  # a lap of the trapezoid
    assert watch.worst_cross_track_m <= 0.05
    assert "lost" not in watch.states
    assert watch.snap.line.state == "locked"


def test_a_heading_left_degrees_off_is_fixed_by_a_standstill() -> None:
    """Seed 20, conventional for 10 s: 5.2 cm off the path and the heading 4.3° off, in the
    first corner, with σ about 5°. Switched on, the vehicle stops, the gyro's drift is read at
    rest, and through the covariance the heading comes within 2° of the truth; the first nail
    fixes the position, the chord to the next locks the line. Driven on without the standstill,
    the first nail fixes the position only, and the vehicle reaches the next nail some 10 cm
    off, beyond the bar's capture range: the nail goes by unread and the window ends as lost,
    the vehicle stopped with the alarm."""
    ends: dict[float, tuple[Watch, list[str], float, float]] = {}
    for standstill_s in (2.0, 0.0):
        config = navigation(
            TwinConfig(mode=ModeConfig.conventional()), window_standstill_s=standstill_s
        )
        twin = Twin(config, seed=20)
        at_switch = twin.run_for(10.0)
        assert abs(at_switch.cross_track_m) > 0.045
        twin.set_mode(ModeConfig.improved())
        watch = Watch(twin)
        responses = [watch.snap.line.response]
        heading_after = math.nan
        at_rest_s = 0.0
        while watch.snap.t_s < 40.0 and watch.snap.line.response != "stop":
            snap = twin.advance(10)
            watch.snap = snap
            watch.nail_events += snap.nail_events
            watch.line_events += snap.line_events
            if snap.line.response != responses[-1]:
                if responses[-1] == "standstill" and math.isnan(heading_after):
                    error = math.remainder(snap.estimate.yaw_rad - snap.true_pose.yaw_rad, math.tau)
                    heading_after = abs(error)
                responses.append(snap.line.response)
            if snap.line.response == "standstill" and snap.v_cmd_m_s == snap.omega_cmd_rad_s == 0:
                at_rest_s += 0.01
        ends[standstill_s] = (watch, responses, heading_after, at_rest_s)
    still, responses, heading_after, at_rest_s = ends[2.0]
    assert responses[:2] == ["standstill", "none"] and "stop" not in responses
    assert at_rest_s >= 2.0  # braked, then held still while the drift was read
    assert heading_after < math.radians(2.0)
    assert still.snap.line.state == "locked" and "lost" not in still.states
    assert abs(still.snap.cross_track_m) < 0.02
    driven, responses, _, _ = ends[0.0]
    assert responses == ["none", "stop"] and driven.snap.line.state == "lost"
    first = next(e for e in driven.nail_events if e.decision == "applied")
    assert first.heading_sigma_rad > math.radians(3.0)  # the first nail: the position only
    assert any(e.kind == "missed" for e in driven.nail_events)


def test_a_standstill_the_vehicle_never_comes_to_is_given_up() -> None:
    """A standstill is wanted but the encoders keep moving: after its length, the settling and
    the grace it is given up, and the window drives on."""
    twin = Twin(TwinConfig(), seed=0)
    nails = twin._nails
    estimate = twin._estimate
    nails.line.open_window(0.0, estimate.pose(), "switched on")
    nails._begin_standstill()
    assert nails.standstill_wanted and nails.line.response == "standstill"
    dt = 0.01
    for _ in range(int((2.0 + 0.3 + 5.0) / dt) - 5):
        nails.turn_step(estimate, 0.005, 0.0, 0.0, 0.0, dt)  # 0.5 m/s: not at rest
    assert nails.standstill_wanted
    for _ in range(10):
        nails.turn_step(estimate, 0.005, 0.0, 0.0, 0.0, dt)
    assert not nails.standstill_wanted and nails.line.response == "none"


def test_a_standstill_that_ends_after_the_line_was_lost_leaves_the_alarm_up() -> None:
    """The line lost while the vehicle stands (the alarm's ``stop``): the drift is still read,
    and the standstill's end does not release the vehicle."""
    twin = Twin(TwinConfig(), seed=0)
    nails = twin._nails
    estimate = twin._estimate
    nails.line.open_window(0.0, estimate.pose(), "switched on")
    nails._begin_standstill()
    nails.line.response = "stop"
    dt = 0.01
    for _ in range(int((0.3 + 2.0) / dt) + 10):
        nails.turn_step(estimate, 0.0, 0.0, 0.0, 0.0, dt)  # at rest
    assert not nails.standstill_wanted and nails.line.response == "stop"


# ---------------------------------------------------------------- keeping the line


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_nails_set_5_mm_off_their_survey_keep_the_line(seed: int) -> None:
    config = TwinConfig(nails=NailMapConfig(placement_sigma_m=0.005))
    watch = Watch(Twin(config, seed=seed))
    snap = watch.until(laps=5)
    assert "lost" not in watch.states
    assert watch.worst_cross_track_m < 0.04
    assert snap.metrics.mean_abs_x_dev_m < 0.01 and snap.metrics.mean_abs_y_dev_m < 0.01
    used = [e for e in watch.nail_events if e.decision == "applied"]
    assert len(used) >= 5 * 10


@pytest.mark.parametrize(("seed", "scale_factor"), [(0, 0.05), (1, -0.05), (2, 0.05)])
def test_a_gyro_5_percent_off_in_scale_keeps_the_line(seed: int, scale_factor: float) -> None:
    twin = Twin(TwinConfig(), seed=seed)
    twin._gyro.scale_factor_error = scale_factor  # beyond the 1 % (1σ) the default draws
    watch = Watch(twin)
    watch.until(laps=3)
    assert "lost" not in watch.states
    assert not [e for e in watch.nail_events if e.kind in ("missed", "unmatched")]
    assert watch.worst_cross_track_m < 0.03
    assert twin._nails.learnt_scale_factor == pytest.approx(scale_factor, abs=0.01)


def test_an_injected_drift_step_is_taken_up_at_the_nails() -> None:
    """A drift the navigation did not expect (0.5 °/s at once), on the ideal floor: the first
    readings after it may be gated, but the line is kept and the drift learnt. (On the realistic
    floor some seeds lose the line after such a step: see the next test.)"""
    twin = Twin(TwinConfig(budget="ideal"), seed=4)
    twin.run_for(15.0)
    twin.set_gyro_drift(GyroDrift(bias_dps=0.5))
    watch = Watch(twin)
    watch.until(t_s=60.0)
    assert "lost" not in watch.states
    assert watch.worst_cross_track_m < 0.05
    assert twin._nails.drift_rate(0.0) == pytest.approx(
        twin._gyro.bias(twin.time_s), abs=math.radians(0.05)
    )


@pytest.mark.parametrize("seed", range(5))
def test_on_a_real_floor_a_drift_step_keeps_the_line_or_stops_the_vehicle(seed: int) -> None:
    """The same 0.5 °/s step on the realistic floor. Readings beyond the bar's linear range
    come from the sweep table, which a floor's height and a nail's strength put off by tens of
    percent; on some seeds the drift is then learnt too slowly and the line is lost. Whatever
    happens, nothing is silent: a lost line stops the vehicle with the alarm raised."""
    twin = Twin(TwinConfig(), seed=seed)
    twin.run_for(15.0)
    twin.set_gyro_drift(GyroDrift(bias_dps=0.5))
    watch = Watch(twin)
    snap = watch.until(t_s=60.0)
    if "lost" in watch.states:
        assert snap.line.state == "lost" and snap.line.response == "stop"
        assert snap.v_cmd_m_s == 0.0
        assert all(abs(w.true_rad_s) < 0.05 for w in (snap.left, snap.right))
    else:
        assert watch.worst_cross_track_m < 0.065  # the bar's reach


# ------------------------------------------------------- losing the line and finding it

STRAIGHT = PathConfig(waypoints=((0.0, 0.0), (14.0, 0.0)), closed=False)


def gap_config(on_lost: str) -> TwinConfig:
    """A straight run with nails every metre on the map, three of them gone from the floor."""
    nails = tuple(NailSpec(x_m=0.5 + i, y_m=0.0, removed=4 <= i <= 6) for i in range(13))
    config = TwinConfig(path=STRAIGHT, nails=NailMapConfig(nails=nails))
    return navigation(config, on_lost=on_lost)


def test_nails_gone_from_the_floor_lose_the_line_and_the_next_ones_find_it() -> None:
    watch = Watch(Twin(gap_config("continue"), seed=1))
    watch.until(t_s=32.0)
    missed = [e.nail_id for e in watch.nail_events if e.kind == "missed"]
    assert missed == [4, 5, 6]
    assert watch.states == ["degraded", "lost", "locked"]
    lost = watch.line_events[1]
    assert lost.reason == "nail missed (3 in a row)" and lost.missed_in_row == 3
    assert watch.snap.line.state == "locked" and watch.snap.finished


def test_a_lost_line_stops_the_vehicle_with_the_alarm_raised() -> None:
    watch = Watch(Twin(gap_config("stop"), seed=1))
    watch.until(t_s=20.0)
    lost_at = watch.line_events[-1].t_s
    assert watch.snap.line.state == "lost" and watch.snap.line.response == "stop"
    stopped = watch.until(t_s=lost_at + 5.0)
    assert stopped.v_cmd_m_s == 0.0 and stopped.omega_cmd_rad_s == 0.0
    later = watch.until(t_s=lost_at + 30.0)
    # Held at zero speed by the wheel loops (which let it wander a few millimetres a second).
    assert later.v_cmd_m_s == 0.0 and later.omega_cmd_rad_s == 0.0
    moved = math.hypot(
        later.true_pose.x_m - stopped.true_pose.x_m, later.true_pose.y_m - stopped.true_pose.y_m
    )
    assert moved < 0.08
    assert later.stalled and not later.finished
    # Switching the correction off and on again opens a fresh window: the vehicle drives on.
    watch.twin.set_mode(ModeConfig.conventional())
    watch.twin.set_mode(ModeConfig.improved())
    moving = watch.until(t_s=later.t_s + 5.0)
    assert moving.line.response == "none" and moving.v_cmd_m_s > 0.0


def test_a_sweep_finds_the_line_at_the_next_nail() -> None:
    watch = Watch(Twin(gap_config("sweep"), seed=1))
    watch.until(t_s=50.0)
    assert watch.states[:3] == ["degraded", "lost", "degraded"]
    assert watch.line_events[2].reason == "sweeping for the line"
    assert watch.states[-1] == "locked"
    found = next(e for e in watch.nail_events if e.t_s > watch.line_events[2].t_s)
    assert found.nail_id == 7 and found.decision == "applied"
    assert watch.snap.finished


# --------------------------------------------------------------- after a turn on the spot


@pytest.mark.parametrize("turn_deg", [90.0, 135.0])
@pytest.mark.parametrize("past_m", [0.14, 0.16, 0.2, 0.3])
def test_a_nail_just_after_a_turn_on_the_spot_is_read(turn_deg: float, past_m: float) -> None:
    """A nail 0.14–0.3 m past a corner: under the bar's arc at the end of the turn (the bar is
    0.15 m ahead of the axle the vehicle turns about), or reached by the bar once driving on."""
    turn = math.radians(turn_deg)
    nails = [NailSpec(x_m=x, y_m=0.0) for x in (0.5, 1.0, 1.5)]
    for r in (past_m, 1.0, 1.5):
        nails.append(NailSpec(x_m=2.0 + r * math.cos(turn), y_m=r * math.sin(turn)))
    end = (2.0 + 2.0 * math.cos(turn), 2.0 * math.sin(turn))
    path = PathConfig(waypoints=((0.0, 0.0), (2.0, 0.0), end), closed=False)
    watch = Watch(Twin(TwinConfig(path=path, nails=NailMapConfig(nails=tuple(nails))), seed=3))
    watch.until(t_s=14.0)
    assert watch.snap.finished
    assert [(e.nail_id, e.kind, e.decision) for e in watch.nail_events] == [
        (i, "read", "applied") for i in range(len(nails))
    ]
    after_turn = watch.nail_events[3]
    assert abs(after_turn.delta_d_m - after_turn.true_bar_offset_m) < 2e-3


def test_a_nail_inside_the_bars_arc_is_not_reported_missed() -> None:
    """A nail 0.1 m past the corner lies inside the arc the bar (0.15 m ahead) swings through:
    it cannot be read after the turn, and no estimate would have put the bar over it."""
    nails = [NailSpec(x_m=x, y_m=0.0) for x in (0.5, 1.0, 1.5)]
    nails += [NailSpec(x_m=2.0, y_m=0.1), NailSpec(x_m=2.0, y_m=0.5)]
    path = PathConfig(waypoints=((0.0, 0.0), (2.0, 0.0), (2.0, 2.0)), closed=False)
    watch = Watch(Twin(TwinConfig(path=path, nails=NailMapConfig(nails=tuple(nails))), seed=3))
    watch.until(t_s=14.0)
    assert not [e for e in watch.nail_events if e.kind == "missed"]
    assert [e.nail_id for e in watch.nail_events] == [0, 1, 2, 4]
    assert "lost" not in watch.states


# ---------------------------------------------------------------------------- the stall


def test_a_vehicle_that_cannot_move_is_reported_stalled() -> None:
    config = TwinConfig(guidance=GuidanceConfig(max_accel_m_s2=1e-6))
    twin = Twin(config, seed=0)
    assert not twin.run_for(19.0).stalled
    snap = twin.run_for(2.0)
    assert snap.stalled and not snap.finished


def test_a_vehicle_pinned_by_a_huge_drift_is_reported_stalled() -> None:
    """Conventional mode, a 40 °/s drift: the estimate spins, and the vehicle turns on the spot
    after it for good."""
    config = TwinConfig(mode=ModeConfig.conventional())
    twin = Twin(config, seed=0)
    twin.set_gyro_drift(GyroDrift(bias_dps=40.0))
    pinned = twin.run_for(15.0)
    snap = twin.run_for(25.0)
    assert snap.progress_m - pinned.progress_m < GuidanceConfig().stall_distance_m
    assert snap.stalled and not snap.finished
