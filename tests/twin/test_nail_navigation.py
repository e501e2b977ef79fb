"""The nail correction on its own: a straight run over surveyed nails with a wrong estimate."""

import math

import numpy as np
import pytest

from twin.fix_filter import BIAS
from twin.heading_filter import HeadingFilter, HeadingFilterConfig
from twin.magnets import MagnetConfig, SensorBar, calibrate
from twin.nail_navigation import NailNavigation, NailNavigationConfig, _table_error_variance
from twin.nails import NailMap, NailMapConfig, NailSpec
from twin.navigation import NavigationEstimate
from twin.noise import NormalStream
from twin.paths import Path, PathConfig
from twin.sensors import Gyro, GyroConfig, GyroDrift
from twin.snapshot import NailEvent
from twin.vehicle import VehicleConfig, VehicleTruth

STEP_S = 0.01
SPEED_M_S = 0.5
BAR_M = MagnetConfig().bar_forward_offset_m
#: A gyro without noise or errors of its own; a drift is injected where a test wants one.
QUIET_GYRO = GyroConfig(
    noise_density_dps_rt_hz=0.0,
    bias_instability_dph=0.0,
    turn_on_bias_sigma_dps=0.0,
    scale_factor_sigma=0.0,
)


class Run:
    """The nail correction fed by a truth driving along +x from the origin and an estimate."""

    def __init__(
        self,
        nails_x: tuple[float, ...] = (0.5, 1.5),
        estimate_y: float = 0.0,
        estimate_yaw: float = 0.0,
        nails: NailMapConfig | None = None,
        navigation: NailNavigationConfig | None = None,
        misplaced_y: dict[int, float] | None = None,
        gyro_drift_dps: float = 0.0,
    ) -> None:
        rng = np.random.default_rng(1)
        misplaced_y = misplaced_y or {}
        config = (nails or NailMapConfig()).model_copy(
            update={
                "nails": tuple(
                    NailSpec(x_m=x, y_m=0.0, misplaced_y_m=misplaced_y.get(i, 0.0))
                    for i, x in enumerate(nails_x)
                ),
                "placement_sigma_m": 0.0,
            }
        )
        path = Path(PathConfig(waypoints=((0.0, 0.0), (20.0, 0.0)), closed=False))
        self.nail_map = NailMap(config, path, rng)
        magnets = MagnetConfig()
        bar = SensorBar(magnets, rng)
        calibration = calibrate(bar, magnets, rng)
        self.truth = VehicleTruth(
            VehicleConfig(), NormalStream(rng), NormalStream(rng), 0.0, 0.0, 0.0
        )
        self.gyro = Gyro(
            QUIET_GYRO.model_copy(update={"drift": GyroDrift(bias_dps=gyro_drift_dps)}),
            1.0 / STEP_S,
            NormalStream(rng),
            NormalStream(rng),
            np.random.default_rng(2),
        )
        heading_filter = HeadingFilter(HeadingFilterConfig(), STEP_S, estimate_yaw)
        self.estimate = NavigationEstimate(
            heading_filter, self.gyro, STEP_S, 0.0, estimate_y, estimate_yaw
        )
        self.estimate.filter_in_use = False
        self.nails = NailNavigation(
            config,
            navigation or NailNavigationConfig(),
            magnets,
            self.nail_map,
            bar,
            NormalStream(rng),
            calibration,
            enabled=True,
        )
        self.t = 0.0
        self.odometer = 0.0
        self.steps = 0
        self.events: list[NailEvent] = []

    def drive(self, distance_m: float, truth_y: float = 0.0) -> list[NailEvent]:
        """Drive the truth along y = truth_y, the estimate along its own heading (which turns
        with the gyro's angle, less the drift learnt)."""
        ds = SPEED_M_S * STEP_S
        nails = self.nails
        estimate = self.estimate
        for _ in range(round(distance_m / ds)):
            self.t += STEP_S
            self.steps += 1
            self.truth.x += ds
            self.truth.y = truth_y
            self.odometer += ds
            angle_before = self.gyro.angle_rad
            self.gyro.sample(0.0, self.t)
            yaw_before = estimate.yaw
            estimate.advance(ds, nails.drift_rate(self.gyro.rate_rad_s))
            nails.step(ds, STEP_S, self.gyro.angle_rad - angle_before, yaw_before)
            nails.update(self.t, self.truth, estimate, self.odometer)
            if self.steps % 2 == 0:
                nails.watch(self.t, estimate, True)
        events = list(nails.take_events())
        self.events += events
        return events


#: A start known no better than the errors the tests give the estimate.
LOOSE_START = NailNavigationConfig(start_position_sigma_m=0.02, start_heading_sigma_rad=0.03)


def test_the_position_fix_removes_the_lateral_error() -> None:
    run = Run(estimate_y=0.01, nails=NailMapConfig(heading_fix=False), navigation=LOOSE_START)
    events = run.drive(0.8)
    assert [e.kind for e in events] == ["read"]
    (event,) = events
    assert event.nail_id == 0 and event.decision == "applied"
    assert event.delta_d_m == pytest.approx(0.0, abs=1.5e-3)
    assert event.innovation_m == pytest.approx(-0.01, abs=1.5e-3)
    assert event.correction_m == pytest.approx(-0.01, abs=1.5e-3)
    assert event.estimate_before.y_m == pytest.approx(0.01)
    assert abs(run.estimate.y) < 1.5e-3
    assert event.estimate_after.y_m == run.estimate.y
    assert run.nails.take_events() == ()


def test_the_gain_weighs_the_estimate_against_the_reading() -> None:
    """With the estimate known as well as the reading, the fix goes part of the way only."""
    run = Run(
        estimate_y=0.002,
        nails=NailMapConfig(heading_fix=False),
        navigation=NailNavigationConfig(start_position_sigma_m=0.0003),
    )
    (event,) = run.drive(0.8)
    assert event.decision == "applied"
    gain = event.correction_m / event.innovation_m
    assert 0.2 < gain < 0.9
    # The innovation's σ holds the estimate's and the reading's together: more than either.
    assert event.innovation_sigma_m > event.cross_sigma_m
    # Of which the reading's own, √R: S = H·P·Hᵀ + R.
    assert 0.0 < event.reading_sigma_m < event.innovation_sigma_m
    assert abs(run.estimate.y) > 0.2 * 0.002


def test_the_chord_between_two_nails_fixes_the_heading() -> None:
    run = Run(estimate_yaw=0.02, navigation=LOOSE_START)
    first, second = run.drive(1.8)
    assert first.decision == second.decision == "applied"
    # One reading cannot tell a heading error from a position error; the second, a chord
    # away, can (to what the drift may have done meanwhile).
    assert abs(run.estimate.yaw) < 2.5e-3
    assert abs(second.heading_correction_rad) > 0.0
    assert second.heading_sigma_rad < first.heading_sigma_rad
    # The bar stays where the second nail put it.
    bar_y = run.estimate.y + BAR_M * math.sin(run.estimate.yaw)
    assert abs(bar_y) < 2e-3


def test_the_gyro_drift_is_learnt_at_the_fixes() -> None:
    drift = math.radians(0.3)
    run = Run(nails_x=tuple(0.5 + i for i in range(10)), gyro_drift_dps=0.3)
    events = run.drive(10.0)
    assert all(e.decision == "applied" for e in events) and len(events) == 10
    assert run.nails.drift_rate(0.0) == pytest.approx(drift, rel=0.2)
    # What is left of the drift turns the heading by well under a milliradian per nail.
    assert abs(run.estimate.yaw) < 2e-3
    # Known far better than at the start, down to what the drift's allowed walk leaves.
    prior = math.radians(NailNavigationConfig().gyro_bias_sigma_dps)
    assert run.nails.fixes.sigma(BIAS) < 0.35 * prior


def test_no_heading_fix_without_it_configured() -> None:
    run = Run(estimate_yaw=0.02, nails=NailMapConfig(heading_fix=False), navigation=LOOSE_START)
    (event,) = run.drive(0.8)
    assert event.decision == "applied"
    assert event.heading_correction_rad == 0.0
    assert run.estimate.yaw == 0.02
    assert run.nails.drift_rate(0.0) == 0.0


def test_forget_drops_the_learnt_drift() -> None:
    run = Run(nails_x=tuple(0.5 + i for i in range(6)), gyro_drift_dps=0.3)
    run.drive(4.0)
    assert run.nails.drift_rate(0.0) > 0.0
    run.nails.forget(run.t, run.estimate)
    assert run.nails.drift_rate(0.3) == 0.0
    assert run.nails.line_status().state == "off"
    # The drift is unknown again: back to what the navigation assumes at start-up.
    prior = math.radians(NailNavigationConfig().gyro_bias_sigma_dps)
    assert run.nails.fixes.sigma(BIAS) == pytest.approx(prior)


def test_a_reading_far_from_any_map_nail_is_unmatched() -> None:
    run = Run(estimate_y=0.3)
    (event,) = run.drive(0.8)
    assert event.kind == "unmatched" and event.nail_id == -1
    assert event.decision == "unused" and event.innovation_m == 0.0
    assert event.reading_sigma_m == 0.0 and event.correction_m == 0.0
    assert run.estimate.y == 0.3
    assert run.nails.line_status().missed_in_row == 1


def test_a_map_nail_passed_without_a_reading_is_missed() -> None:
    run = Run()
    events = run.drive(1.2, truth_y=0.4)  # the bar passes 0.4 m beside the nail
    assert [e.kind for e in events] == ["missed"]
    (event,) = events
    assert event.nail_id == 0 and (event.nail_x_m, event.nail_y_m) == (0.5, 0.0)
    assert math.isnan(event.delta_d_m) and event.decision == "unused"
    assert event.estimate_before == event.estimate_after
    line = run.nails.line_status()
    assert line.state == "degraded" and line.missed_in_row == 1


def test_a_misplaced_nail_is_gated_and_does_not_move_the_estimate() -> None:
    """A nail 3 cm off its surveyed spot, after four good ones: the bar reads it well (the
    vehicle runs 15 mm to its side), but the reading disagrees with the estimate by far more
    than both can be off."""
    run = Run(
        nails_x=(0.5, 1.5, 2.5, 3.5, 4.5, 5.5),
        estimate_y=0.015,
        misplaced_y={4: 0.03},
        navigation=NailNavigationConfig(start_position_sigma_m=0.003),
    )
    events = run.drive(5.8, truth_y=0.015)
    assert [(e.nail_id, e.kind) for e in events] == [(i, "read") for i in range(6)]
    assert [e.decision for e in events] == ["applied"] * 4 + ["gated", "applied"]
    outlier = events[4]
    assert outlier.innovation_m == pytest.approx(-0.03, abs=2e-3)
    gate = NailNavigationConfig().gate_sigmas
    assert abs(outlier.innovation_m) > gate * outlier.innovation_sigma_m
    assert outlier.correction_m == 0.0 and outlier.heading_correction_rad == 0.0
    assert outlier.estimate_after == outlier.estimate_before
    # The good nail after it keeps the estimate on the truth, and the line.
    assert events[5].innovation_m == pytest.approx(0.0, abs=2e-3)
    assert run.estimate.y == pytest.approx(0.015, abs=2e-3)
    assert run.nails.line_status().state == "locked"


def test_the_table_error_follows_the_floor_and_the_nails_tolerances() -> None:
    """σ_table from the budget's 2 mm of floor height and 2 % of nail strength: about 13 % of the
    offset near the centre (k*'s error), growing to millimetres towards the differential's
    extremum; nothing for identical nails on a flat floor."""
    magnets = MagnetConfig()
    offsets, variance = _table_error_variance(magnets, 0.02, 0.002)
    sigma = np.sqrt(variance)
    at = {d: float(np.interp(d, offsets, sigma)) for d in (0.005, 0.01, 0.018, 0.023)}
    assert at[0.005] / 0.005 == pytest.approx(0.13, abs=0.02)
    assert at[0.01] / 0.01 == pytest.approx(0.13, abs=0.02)
    assert 0.0025 < at[0.018] < 0.0035 and 0.005 < at[0.023] < 0.007
    # A nail 30.8 mm off under sensors 2 mm high reads as nearer: the spread reaches centimetres.
    assert float(np.max(sigma)) > 0.005
    _offsets, flat = _table_error_variance(magnets, 0.0, 0.0)
    assert not np.any(flat)


def test_a_reading_far_out_weighs_less_with_the_realistic_tolerances() -> None:
    """The same reading near the edge of the linear range, with the nails' tolerances and
    without: the tolerances make it count for less (a larger R, a smaller correction)."""
    corrections = []
    for nails in (NailMapConfig(strength_sigma=0.0, floor_height_sigma_m=0.0), NailMapConfig()):
        run = Run(nails_x=(0.5,), nails=nails, navigation=LOOSE_START)
        events = run.drive(1.0, truth_y=-0.017)
        applied = [e for e in events if e.decision == "applied"]
        assert len(applied) == 1
        corrections.append(abs(applied[0].correction_m))
    assert corrections[1] < corrections[0]


@pytest.mark.parametrize("offset_m", [0.025, 0.036, 0.042])
def test_a_nail_beyond_the_extremum_is_read_by_the_normalised_difference(offset_m: float) -> None:
    """The bar 25–42 mm to one side of the nail, where ΔU flattens (extremum at 31 mm) and falls
    again: eq. 12 and its table read it coarsely at best; q reads it to a few millimetres, well
    within the σ it claims."""
    normalised = Run(estimate_y=offset_m)
    (event,) = normalised.drive(0.8, truth_y=offset_m)
    assert (event.kind, event.decision) == ("read", "applied")
    assert abs(event.delta_d_m - event.true_bar_offset_m) < min(0.0025, event.reading_sigma_m)
    difference = Run(estimate_y=offset_m, navigation=NailNavigationConfig(reading="difference"))
    (event,) = difference.drive(0.8, truth_y=offset_m)
    assert event.kind in ("clipped", "ambiguous") or abs(
        event.delta_d_m - event.true_bar_offset_m
    ) > 2 * abs(normalised.events[0].delta_d_m - normalised.events[0].true_bar_offset_m)
