"""Paths: presets against their analytic geometry, nearest point against brute force, validation."""

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from scipy.integrate import quad

from twin.paths import (
    CURVE_LENGTH_M,
    MAX_WAYPOINTS,
    Path,
    PathConfig,
    curve_curvature,
    curve_heading,
)

TRAPEZOID = Path(PathConfig(preset="trapezoid"))
CURVE = Path(PathConfig(preset="curve"))
TRAPEZOID_LENGTH = 6.0 + 2.0 * math.sqrt(5.0)


def brute_nearest_distance(path: Path, x: float, y: float) -> float:
    """Distance from (x, y) to the polyline, one segment at a time (independent of Path.nearest)."""
    best = math.inf
    pts = path.waypoints.tolist()
    if path.closed:
        pts = [*pts, pts[0]]
    for (ax, ay), (bx, by) in itertools.pairwise(pts):
        dx, dy = bx - ax, by - ay
        t = ((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy)
        t = min(max(t, 0.0), 1.0)
        best = min(best, math.hypot(x - ax - t * dx, y - ay - t * dy))
    return best


# ------------------------------------------------------------------------------ presets


def test_trapezoid_preset_is_the_planned_trapezoid() -> None:
    assert TRAPEZOID.closed
    np.testing.assert_allclose(TRAPEZOID.waypoints, [[0, 0], [4, 0], [3, 2], [1, 2]])
    assert TRAPEZOID.length == pytest.approx(TRAPEZOID_LENGTH, abs=1e-12)
    assert TRAPEZOID.point_at(0.0) == (0.0, 0.0)
    assert TRAPEZOID.heading_at(0.0) == 0.0
    # Counter-clockwise: every turn is to the left and they add up to one full turn.
    assert (TRAPEZOID.turn_angles > 0).all()
    assert TRAPEZOID.turn_angles.sum() == pytest.approx(2.0 * math.pi)
    base_angle = math.atan2(2.0, 1.0)  # interior angle at the base, tan = height / inset
    np.testing.assert_allclose(
        TRAPEZOID.turn_angles, [math.pi - base_angle, math.pi - base_angle, base_angle, base_angle]
    )


def test_curve_preset_is_the_sine_curvature_s_curve() -> None:
    assert not CURVE.closed
    assert CURVE.point_at(0.0) == (0.0, 0.0)
    assert CURVE.heading_at(0.0) == pytest.approx(0.0, abs=1e-3)
    assert CURVE.heading_at(CURVE.length) == pytest.approx(0.0, abs=1e-3)
    # Chords: sum of 2/κ·sin(κc/2) is shorter than the arc by far less than a millimetre.
    assert CURVE.length == pytest.approx(CURVE_LENGTH_M, abs=1e-3)
    assert CURVE.segment_lengths.max() <= 0.02 + 1e-9
    # Discrete curvature (turn / chord) follows κ(s) and never goes below a radius of 0.8 m.
    chord = CURVE.segment_lengths[0]
    kappa = CURVE.turn_angles[1:-1] / chord
    np.testing.assert_allclose(kappa, curve_curvature(CURVE.s[1:-1]), atol=2e-3)
    assert 1.0 / np.abs(kappa).max() > 0.8
    # An S: left, then right, net heading change zero, peak heading π at mid-length.
    assert CURVE.turn_angles.sum() == pytest.approx(0.0, abs=1e-9)
    assert CURVE.heading_at(CURVE.length / 2) == pytest.approx(math.pi, abs=0.02)
    # The vertices lie on the analytic curve x(s) = ∫cos ψ, y(s) = ∫sin ψ.
    for k in (37, 131, 262, 400, 525):
        s_k = k * CURVE_LENGTH_M / 525
        x = quad(lambda u: math.cos(float(curve_heading(u))), 0.0, s_k, limit=200)[0]
        y = quad(lambda u: math.sin(float(curve_heading(u))), 0.0, s_k, limit=200)[0]
        assert CURVE.waypoints[k] == pytest.approx([x, y], abs=1e-6)


def test_default_config_is_the_trapezoid() -> None:
    config = PathConfig()
    assert config.preset == "trapezoid"
    assert config.is_closed
    assert Path(config).length == pytest.approx(TRAPEZOID_LENGTH)


@pytest.mark.parametrize(
    "config",
    [
        PathConfig(preset="curve"),
        PathConfig(waypoints=((0, 0), (1, 0), (1, 1)), closed=True),
        PathConfig(waypoints=((0, 0), (2, 0.5))),
    ],
)
def test_config_round_trips_through_json(config: PathConfig) -> None:
    again = PathConfig.model_validate_json(config.model_dump_json())
    assert again == config
    assert Path(again).length == Path(config).length


def test_path_from_arrays_matches_path_from_config() -> None:
    points = [(0.0, 0.0), (3.0, 0.0), (3.0, 1.0)]
    a = Path(PathConfig(waypoints=tuple(points), closed=True))
    b = Path(np.array(points), closed=True)
    np.testing.assert_array_equal(a.waypoints, b.waypoints)
    assert a.length == b.length == pytest.approx(4.0 + math.sqrt(10.0))
    assert Path.from_config(PathConfig(preset="curve")).length == CURVE.length


def test_arrays_are_read_only() -> None:
    with pytest.raises(ValueError):
        TRAPEZOID.waypoints[0, 0] = 1.0
    with pytest.raises(ValueError):
        TRAPEZOID.s[1] = 0.0


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize(
    ("kwargs", "reason"),
    [
        ({"preset": "trapezoid", "waypoints": ((0, 0), (1, 0))}, "exactly one"),
        ({"waypoints": ((0, 0),)}, "at least 2"),
        ({"waypoints": ((0, 0), (1, 0)), "closed": True}, "at least 3"),
        ({"waypoints": ((0, 0), (1, 0), (1, 0), (2, 0))}, "waypoints 1 and 2 repeat"),
        ({"waypoints": ((0, 0), (1, 0), (1, 1), (0, 0)), "closed": True}, "repeats the first"),
        ({"waypoints": ((0, 0), (float("nan"), 0))}, "finite"),
        ({"waypoints": ((0, 0), (float("inf"), 0))}, "finite"),
        ({"waypoints": ((0, 0), (1500.0, 0))}, "outside"),
        ({"waypoints": tuple((float(i), 0.0) for i in range(MAX_WAYPOINTS + 1))}, "at most"),
        ({"preset": "trapezoid", "closed": False}, "leave closed unset"),
        ({"preset": "curve", "closed": True}, "leave closed unset"),
        ({"preset": "circle"}, "trapezoid"),
        ({"preset": "curve", "speed": 1.0}, "Extra inputs"),
    ],
)
def test_bad_configs_are_rejected_with_the_reason(kwargs: dict[str, object], reason: str) -> None:
    with pytest.raises(ValidationError, match=reason):
        PathConfig(**kwargs)


@pytest.mark.parametrize(
    ("points", "closed", "reason"),
    [
        (np.zeros((3, 3)), False, "pairs"),
        (np.array([[0.0, 0.0]]), False, "at least 2"),
        (np.array([[0.0, 0.0], [1.0, 0.0]]), True, "at least 3"),
        (np.array([[0.0, 0.0], [0.0, 0.0]]), False, "repeat"),
        (np.array([[0.0, 0.0], [np.nan, 1.0]]), False, "finite"),
        (np.array([[0.0, 0.0], [0.0, -2000.0]]), False, "outside"),
    ],
)
def test_bad_arrays_are_rejected_with_the_reason(
    points: np.ndarray, closed: bool, reason: str
) -> None:
    with pytest.raises(ValueError, match=reason):
        Path(points, closed=closed)


def test_config_frozen() -> None:
    config = PathConfig(preset="curve")
    with pytest.raises(ValidationError):
        config.preset = "trapezoid"  # type: ignore[misc]


# ------------------------------------------------------------------------------ stations


def test_point_and_heading_at_stations() -> None:
    assert TRAPEZOID.point_at(2.0) == pytest.approx((2.0, 0.0))
    leg = math.sqrt(5.0)
    assert TRAPEZOID.point_at(4.0 + leg / 2) == pytest.approx((3.5, 1.0))
    assert TRAPEZOID.heading_at(4.0 + 0.1) == pytest.approx(math.atan2(2.0, -1.0))
    assert TRAPEZOID.heading_at(4.0 + leg + 1.0) == pytest.approx(math.pi)
    # Closed: stations wrap; open: they clamp.
    assert TRAPEZOID.point_at(TRAPEZOID_LENGTH + 1.0) == pytest.approx((1.0, 0.0))
    assert TRAPEZOID.point_at(-1.0) == pytest.approx(TRAPEZOID.point_at(TRAPEZOID_LENGTH - 1.0))
    assert CURVE.point_at(100.0) == pytest.approx(tuple(CURVE.waypoints[-1]))
    assert CURVE.point_at(-1.0) == (0.0, 0.0)
    np.testing.assert_allclose(
        TRAPEZOID.points_at([2.0, 4.0 + leg / 2]), [[2.0, 0.0], [3.5, 1.0]], atol=1e-12
    )


def test_points_every_metre_lays_the_nails() -> None:
    stations = TRAPEZOID.stations_every(1.0)
    np.testing.assert_allclose(stations, np.arange(11.0))
    points = TRAPEZOID.points_every(1.0)
    assert points.shape == (11, 2)
    np.testing.assert_allclose(points[0], [0.0, 0.0])
    np.testing.assert_allclose(points[4], [4.0, 0.0])
    # From an offset, a closed path wraps the stations back into [0, L).
    shifted = TRAPEZOID.stations_every(1.0, start=0.5)
    assert len(shifted) == 11
    assert shifted[-1] == pytest.approx(10.5 - TRAPEZOID_LENGTH)
    # Open path: stations up to the end, equally spaced along the path.
    curve_stations = CURVE.stations_every(1.0)
    np.testing.assert_allclose(curve_stations, np.arange(11.0))
    curve_points = CURVE.points_every(1.0)
    for k in range(10):
        px, py = curve_points[k]
        near = CURVE.nearest(float(px), float(py), hint_s=float(curve_stations[k]), window_m=0.1)
        assert near.s == pytest.approx(curve_stations[k], abs=1e-9)
    with pytest.raises(ValueError, match="spacing"):
        CURVE.stations_every(0.0)


def test_turn_angle_ahead() -> None:
    base_angle = math.pi - math.atan2(2.0, 1.0)  # the turn at a base corner
    assert TRAPEZOID.turn_angle_ahead(3.9, 0.2) == pytest.approx(base_angle)
    assert TRAPEZOID.turn_angle_ahead(3.9, 0.05) == 0.0
    # Wraps past the start: the corner at the origin is ahead of the end of the last leg.
    assert TRAPEZOID.turn_angle_ahead(TRAPEZOID_LENGTH - 0.1, 0.2) == pytest.approx(base_angle)
    assert TRAPEZOID.turn_angle_ahead(0.5, TRAPEZOID_LENGTH) == pytest.approx(2.0 * math.pi)
    assert CURVE.turn_angle_ahead(0.0, CURVE.length) == pytest.approx(0.0, abs=1e-9)
    assert CURVE.turn_angle_ahead(0.0, CURVE.length / 2) == pytest.approx(math.pi, abs=0.02)


def test_to_dict_is_json_and_rebuilds_the_path() -> None:
    for path in (TRAPEZOID, CURVE):
        data = json.loads(json.dumps(path.to_dict()))
        again = Path(np.array(data["waypoints"]), closed=data["closed"])
        assert again.length == pytest.approx(data["length_m"])
        assert len(data["vertex_s_m"]) == len(data["waypoints"])


# ------------------------------------------------------------------------------ nearest point


@settings(max_examples=150, deadline=None)
@given(
    preset=st.sampled_from(["trapezoid", "curve"]),
    x=st.floats(-3.0, 5.0),
    y=st.floats(-1.0, 6.0),
)
def test_global_nearest_matches_brute_force(preset: str, x: float, y: float) -> None:
    path = TRAPEZOID if preset == "trapezoid" else CURVE
    near = path.nearest(x, y)
    expected = brute_nearest_distance(path, x, y)
    assert abs(near.cross_track_m) == pytest.approx(expected, abs=1e-9)
    assert math.hypot(x - near.x, y - near.y) == pytest.approx(expected, abs=1e-9)
    assert path.point_at(near.s) == pytest.approx((near.x, near.y), abs=1e-9)
    assert 0.0 <= near.s <= path.length
    assert near.heading == path.segment_headings[near.segment]


@settings(max_examples=150, deadline=None)
@given(
    preset=st.sampled_from(["trapezoid", "curve"]),
    hint=st.floats(0.0, 10.4),
    window=st.floats(0.01, 3.0),
    x=st.floats(-3.0, 5.0),
    y=st.floats(-1.0, 6.0),
)
def test_local_nearest_matches_brute_force_over_the_window(
    preset: str, hint: float, window: float, x: float, y: float
) -> None:
    path = TRAPEZOID if preset == "trapezoid" else CURVE
    near = path.nearest(x, y, hint_s=hint, window_m=window)
    # Brute force: the path sampled every 0.2 mm over the window's stations.
    step = 2e-4
    count = math.ceil(2.0 * window / step) + 1
    stations = np.linspace(hint - window, hint + window, count)
    if not path.closed:
        stations = np.clip(stations, 0.0, path.length)
    samples = path.points_at(stations)
    brute = float(np.hypot(samples[:, 0] - x, samples[:, 1] - y).min())
    dist = abs(near.cross_track_m)
    assert dist <= brute + 1e-9
    assert dist >= brute - step
    # The answer lies inside the window (measured round the loop on a closed path).
    gap = abs(near.s - hint)
    if path.closed:
        gap = min(gap, path.length - gap)
    assert gap <= window + 1e-9
    assert path.point_at(near.s) == pytest.approx((near.x, near.y), abs=1e-9)


def test_cross_track_is_positive_left_of_the_direction_of_travel() -> None:
    # Trapezoid, counter-clockwise: left = inside.
    assert TRAPEZOID.nearest(2.0, 0.1).cross_track_m == pytest.approx(0.1)
    assert TRAPEZOID.nearest(2.0, -0.1).cross_track_m == pytest.approx(-0.1)
    assert TRAPEZOID.nearest(2.0, 1.9).cross_track_m == pytest.approx(0.1)  # top leg runs −x
    assert TRAPEZOID.nearest(2.0, 2.1).cross_track_m == pytest.approx(-0.1)
    assert TRAPEZOID.nearest(2.0, 0.0).cross_track_m == 0.0
    # Curve: offset along the left normal at many stations.
    for s in np.linspace(0.3, 10.2, 23):
        px, py = CURVE.point_at(float(s))
        psi = CURVE.heading_at(float(s))
        nx, ny = -math.sin(psi), math.cos(psi)
        for offset in (0.01, -0.01):
            near = CURVE.nearest(px + offset * nx, py + offset * ny, hint_s=float(s))
            assert near.cross_track_m == pytest.approx(offset, abs=1e-4)


def test_local_search_wraps_round_a_closed_path() -> None:
    end = TRAPEZOID_LENGTH
    # Just after the start, with a hint on the last leg: found across the seam.
    near = TRAPEZOID.nearest(0.05, 0.01, hint_s=end - 0.1, window_m=0.5)
    assert near.s == pytest.approx(0.05)
    assert near.segment == 0
    # Just before the start, with a hint on the first leg: found on the last leg.
    before = TRAPEZOID.point_at(end - 0.05)
    near = TRAPEZOID.nearest(before[0], before[1], hint_s=0.1, window_m=0.5)
    assert near.s == pytest.approx(end - 0.05)
    assert near.segment == 3
    # A hint several laps on is the same station.
    near = TRAPEZOID.nearest(2.0, 0.05, hint_s=2.0 + 3 * end, window_m=0.2)
    assert near.s == pytest.approx(2.0)


def test_local_search_stays_on_its_leg_where_another_passes_closer() -> None:
    hairpin = Path(np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 0.2], [0.0, 0.2]]))
    # (2, 0.12) is nearer to the return leg (0.08 m) than to the outbound one (0.12 m).
    assert hairpin.nearest(2.0, 0.12).s == pytest.approx(5.0 + 0.2 + 3.0)
    near = hairpin.nearest(2.0, 0.12, hint_s=1.95, window_m=0.5)
    assert near.s == pytest.approx(2.0)
    assert near.cross_track_m == pytest.approx(0.12)
    near = hairpin.nearest(2.0, 0.12, hint_s=8.25, window_m=0.5)
    assert near.cross_track_m == pytest.approx(0.08)  # the return leg runs −x: left is −y


def test_wide_window_uses_the_vectorised_search_and_agrees() -> None:
    for hint in np.linspace(0.0, CURVE.length, 17):
        for window in (0.1, 0.5, 2.0):
            x, y = 0.3 * math.cos(hint) + 0.5, 2.0 + 0.2 * math.sin(3 * hint)
            near = CURVE.nearest(x, y, hint_s=float(hint), window_m=window)
            s_lo, s_hi = max(hint - window, 0.0), min(hint + window, CURVE.length)
            stations = np.linspace(s_lo, s_hi, 40_001)
            pts = CURVE.points_at(stations)
            brute = float(np.hypot(pts[:, 0] - x, pts[:, 1] - y).min())
            assert abs(near.cross_track_m) == pytest.approx(brute, abs=(s_hi - s_lo) / 40_000)
