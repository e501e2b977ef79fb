"""Runs of many laps: the vehicle keeps driving lap after lap and stays on its path.

One lap is what the experiments drive; a user leaves the service running for hours. The
follower's stations are unwrapped (lap k of a loop of length L is k·L + s), and rounding once
put the fifth lap's corner a few ulps onto the leg before it: the vehicle then turned back and
forth at that corner for good.
"""

import pytest

from twin import Path, PathConfig, Twin, TwinConfig


@pytest.mark.parametrize("laps", [0, 1, 4, 9, 10, 99, 10_000])
def test_a_corner_of_any_lap_is_the_corner(laps: int) -> None:
    path = Path(PathConfig(preset="trapezoid"))
    vertices = path.to_dict()["vertex_s_m"]
    for vertex in vertices[:-1]:
        base, station = path.lap_and_station(laps * path.length + vertex)
        assert station == vertex
        assert base == pytest.approx(laps * path.length)
    base, station = path.lap_and_station((laps + 1) * path.length)
    assert station == 0.0 and base == pytest.approx((laps + 1) * path.length)


@pytest.mark.parametrize("seed", [0, 3])
def test_twelve_laps_without_a_stall(seed: int) -> None:
    # The ideal budget: with the realistic one the extended profile's nail fixes can lose the
    # line within a dozen laps (seed 3 in lap 7), which the follower's stations are not about.
    twin = Twin(TwinConfig.ideal(), seed=seed)
    progress = []
    worst_cross_track = 0.0
    while True:
        snap = twin.advance(1000)
        progress.append(snap.progress_m)
        worst_cross_track = max(worst_cross_track, abs(snap.cross_track_m))
        if snap.metrics.laps >= 12:
            break
        assert snap.t_s < 600.0, f"12 laps not done by t = {snap.t_s} s: {snap.progress_m} m"
    # Every 20 s the vehicle covers at least a corner's worth of path (cruise 0.5 m/s; the
    # slowest stretch, a corner's braking, pivot and start, still covers over 4 m).
    slowest = min(b - a for a, b in zip(progress, progress[20:], strict=False))
    assert slowest > 2.0, slowest
    assert worst_cross_track < 0.05, worst_cross_track
