"""The running figures and the truth's reference point on the planned path."""

import itertools
import math

import pytest

from twin.metrics import (
    TRUTH_SEARCH_WINDOW_M,
    MetricsAccumulator,
    PathReference,
    PathTracking,
)
from twin.paths import Path, PathConfig


def test_the_figures_are_means_and_maxima_of_the_samples() -> None:
    metrics = MetricsAccumulator()
    metrics.add(0.01, -0.03, 0.02, 0.1, -0.2)
    metrics.add(-0.03, 0.01, -0.05, 2 * math.pi - 0.1, 0.2)  # heading errors are wrapped
    figures = metrics.snapshot(distance_m=3.0)
    assert figures.samples == 2
    assert figures.mean_abs_x_dev_m == pytest.approx(0.02)
    assert figures.mean_abs_y_dev_m == pytest.approx(0.02)
    assert figures.heading_rms_error_rad == pytest.approx(0.1)
    assert figures.inertial_heading_rms_error_rad == pytest.approx(0.2)
    assert figures.max_cross_track_m == 0.05
    assert figures.max_heading_error_rad == pytest.approx(0.1)
    assert figures.distance_m == 3.0


def test_tracking_finds_the_reference_point_and_counts_laps() -> None:
    square = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))
    path = Path(PathConfig(waypoints=square, closed=True))
    tracking = PathTracking(path, 0.0, 0.0)
    assert (tracking.ref_x, tracking.ref_y, tracking.cross_track_m) == (0.0, 0.0, 0.0)
    tracking.sample(0.3, 0.02, 0.0, 0.0, progress_m=0.3)
    assert (tracking.ref_x, tracking.ref_y) == pytest.approx((0.3, 0.0))
    assert tracking.cross_track_m == pytest.approx(0.02)  # left of the direction of travel
    figures = tracking.metrics.snapshot(0.3)
    assert figures.mean_abs_x_dev_m == pytest.approx(0.0)
    assert figures.mean_abs_y_dev_m == pytest.approx(0.02)
    assert figures.laps == 0
    # The search follows the truth around the path: near the start again, a lap later.
    for s in (0.7, 1.2, 1.7, 2.2, 2.7, 3.2, 3.7, 4.2, 4.7, 5.2, 5.7, 6.2, 6.7, 7.2, 7.7):
        x, y = path.point_at(s)
        tracking.sample(x, y, 0.0, 0.0, progress_m=s)
    tracking.sample(0.1, -0.01, 0.0, 0.0, progress_m=8.1)
    assert (tracking.ref_x, tracking.ref_y) == pytest.approx((0.1, 0.0))
    assert tracking.metrics.laps == 1


def _distance_to_path(path: Path, x: float, y: float) -> float:
    """The distance from (x, y) to the nearest point of the path, by brute force."""
    best = math.inf
    points = list(path.waypoints.tolist())
    if path.closed:
        points.append(points[0])
    for (ax, ay), (bx, by) in itertools.pairwise(points):
        dx, dy = bx - ax, by - ay
        t = min(max(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0), 1.0)
        best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
    return best


def _offset_laps(path: Path, offset_m: float, laps: int) -> list[tuple[float, float, float]]:
    """Points ``offset_m`` left of each leg (negative: right), 1 cm apart along the path for
    ``laps`` laps, a corner crossed on the straight line between the two legs' offset points;
    each with the station of the point it is offset from."""
    samples: list[tuple[float, float, float]] = []
    previous: tuple[float, float] | None = None
    for k in range(round(laps * path.length / 0.01)):
        s_unwrapped = 0.01 * k
        s = s_unwrapped % path.length
        x, y = path.point_at(s)
        heading = path.heading_at(s)
        point = (x - offset_m * math.sin(heading), y + offset_m * math.cos(heading))
        if previous is not None and math.dist(previous, point) > 0.05:
            for j in range(1, 20):
                f = j / 20.0
                samples.append(
                    (
                        previous[0] + f * (point[0] - previous[0]),
                        previous[1] + f * (point[1] - previous[1]),
                        math.nan,
                    )
                )
        samples.append((point[0], point[1], s))
        previous = point
    return samples


@pytest.mark.parametrize("offset_m", [0.3, -0.3, 1.0, -1.0])
def test_the_reference_is_the_nearest_point_whatever_the_offset(offset_m: float) -> None:
    """Driven 0.3 m and 1 m off each leg of the trapezoid, corners included, for three laps:
    every sample's offset is its distance from the path, and on a leg the reference point is
    on that leg; the progress never goes back."""
    path = Path(PathConfig(preset="trapezoid"))
    reference = PathReference(path)
    half = 0.5 * path.length
    progress = reference.s
    for x, y, s in _offset_laps(path, offset_m, laps=3):
        ref_x, ref_y, cross_track = reference.nearest(x, y)
        assert abs(cross_track) == pytest.approx(_distance_to_path(path, x, y), abs=1e-9)
        assert math.hypot(x - ref_x, y - ref_y) == pytest.approx(abs(cross_track), abs=1e-9)
        step = (reference.s - progress + half) % path.length - half
        assert step >= -1e-9
        progress = reference.s
        if math.isnan(s):
            continue
        foot_x, foot_y = path.point_at(s)
        inside_near_other_leg = abs(cross_track) < abs(offset_m) - 1e-9
        if not inside_near_other_leg:
            # Where the leg driven along is the nearest, the offset is the one driven at.
            assert abs(cross_track) == pytest.approx(abs(offset_m), abs=1e-9)
            if min(abs(s - v) for v in path.s) > abs(offset_m) + 0.01:
                assert (ref_x, ref_y) == pytest.approx((foot_x, foot_y), abs=1e-9)
                assert math.copysign(1.0, cross_track) == math.copysign(1.0, offset_m)


def test_a_window_alone_loses_the_leg_the_reference_does_not() -> None:
    """A vehicle that turns 0.6 m short of the trapezoid's last corner and drives along the
    first leg 0.54 m off it: a window around the last point alone stays on the closing leg and
    reads a growing offset; the reference re-seats on the first leg and stays there."""
    path = Path(PathConfig(preset="trapezoid"))
    turn_s = path.length - 0.6
    samples = [path.point_at(0.02 * k) for k in range(round(turn_s / 0.02))]
    turn_x, turn_y = path.point_at(turn_s)
    samples += [(turn_x + 0.02 * k, turn_y) for k in range(100)]
    reference = PathReference(path)
    window_s = 0.0
    window_worst = worst = 0.0
    for x, y in samples:
        window_s, _nx, _ny, window_cross, _h, _i = path.nearest_fields(
            x, y, window_s, TRUTH_SEARCH_WINDOW_M
        )
        truth = _distance_to_path(path, x, y)
        window_worst = max(window_worst, abs(window_cross) - truth)
        worst = max(worst, abs(abs(reference.nearest(x, y)[2]) - truth))
    assert window_worst > 1.0 and worst < 1e-9 and reference.reseated > 0
    assert reference.s == pytest.approx(samples[-1][0])  # on the first leg, beside the truth
