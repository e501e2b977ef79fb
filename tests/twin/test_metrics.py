"""The running figures and the truth's reference point on the planned path."""

import math

import pytest

from twin.metrics import MetricsAccumulator, PathTracking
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
