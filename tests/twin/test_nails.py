"""The nail map's look-ups near a point: the nails in the grid cells around it, with their
positions."""

import math

import numpy as np

from twin import kernels
from twin.fix_filter import FixFilter
from twin.nails import NailMap, NailMapConfig, NailSpec
from twin.paths import Path, PathConfig


def _true_near(nails: NailMap, x: float, y: float) -> list[tuple[int, float, float]]:
    """near_true's nails with their true positions, as (index, x, y)."""
    return [(i, *nails.true_position(i)) for i in nails.near_true(x, y)]


def _surveyed_near(nails: NailMap, x: float, y: float) -> list[tuple[int, float, float]]:
    """near_surveyed's nails with their surveyed positions, as (index, x, y)."""
    return [(i, *nails.surveyed_position(i)) for i in nails.near_surveyed(x, y)]


def _block(
    grid: tuple[np.ndarray, np.ndarray], x: float, y: float
) -> list[tuple[int, float, float]]:
    """The members of a compiled grid's cell around (x, y), as (index, x, y)."""
    cells, members = grid
    first, end = kernels.grid_block(cells, x, y)
    return [(int(i), nx, ny) for i, nx, ny in members[first:end].tolist()]


def test_the_nails_near_a_point_come_with_their_positions() -> None:
    """The compiled grids' cells hold near_true's and near_surveyed's nails, in their order,
    each with its true or surveyed position; a removed nail is in neither true look-up."""
    path = Path(PathConfig(preset="trapezoid"))
    config = NailMapConfig(
        nails=(
            NailSpec(x_m=0.5, y_m=0.0),
            NailSpec(x_m=0.6, y_m=0.05, misplaced_x_m=0.02),
            NailSpec(x_m=0.7, y_m=0.0, removed=True),
            NailSpec(x_m=3.0, y_m=1.0),
        )
    )
    nails = NailMap(config, path, np.random.default_rng(1))
    rng = np.random.default_rng(2)
    found = 0
    for x, y in rng.uniform(-0.5, 4.5, size=(2000, 2)).tolist():
        true = _block(nails.true_grid, x, y)
        assert true == _true_near(nails, x, y)
        assert _block(nails.surveyed_grid, x, y) == _surveyed_near(nails, x, y)
        assert all(index != 2 for index, _x, _y in true)
        assert 2 not in nails.near_true(x, y)
        found += len(true)
    assert found > 0
    assert _block(nails.true_grid, 0.55, 0.02) and _block(nails.true_grid, 40.0, 40.0) == []


def _map_with_neighbours() -> NailMap:
    """Nails close enough together for several to lie within the bar's reach at once."""
    path = Path(PathConfig(preset="trapezoid"))
    config = NailMapConfig(
        nails=(
            NailSpec(x_m=0.5, y_m=0.0),
            NailSpec(x_m=0.56, y_m=0.05, misplaced_x_m=0.02),
            NailSpec(x_m=0.62, y_m=-0.04),
            NailSpec(x_m=0.7, y_m=0.0, removed=True),
            NailSpec(x_m=3.0, y_m=1.0),
            NailSpec(x_m=-0.26, y_m=-0.01),
        )
    )
    return NailMap(config, path, np.random.default_rng(1))


def test_the_compiled_look_up_finds_the_nails_under_the_bar_as_the_grid_gives_them() -> None:
    """nails_under_bar on the map's true grid: the nails near_true gives within the reach, in
    that order, as (along, lateral) in the bar frame, the nearest's lateral offset (the first
    at the least distance) and the nail under the bar (the last at it), the bar's field
    constants set to those its member carries; none off the grid."""
    nails = _map_with_neighbours()
    cells, members = nails.true_grid
    indices = members[:, kernels.MEMBER_INDEX]
    members = np.column_stack((members, 10.0 + indices, 20.0 + indices))
    bar = np.zeros(kernels.BAR_PARAMS)
    found = np.zeros((len(nails), 2))
    near = np.zeros(kernels.NEAR_STATE)
    offset, reach = 0.15, 0.15
    near[kernels.NEAR_BAR_OFFSET] = offset
    near[kernels.NEAR_REACH2] = reach * reach
    rng = np.random.default_rng(3)
    several = 0
    for x, y, yaw in rng.uniform((-0.8, -0.4, -4.0), (3.5, 1.4, 4.0), size=(4000, 3)).tolist():
        bar[kernels.BAR_FIELD_K] = bar[kernels.BAR_H2] = -1.0
        count = kernels.nails_under_bar(found, near, cells, members, bar, x, y, yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        bar_x, bar_y = x + offset * c, y + offset * s
        expected: list[tuple[float, float]] = []
        lateral, nearest_d2, under, under_d2 = math.nan, math.inf, -1, reach * reach
        for index, nx, ny in _true_near(nails, bar_x, bar_y):
            dx, dy = nx - bar_x, ny - bar_y
            d2 = dx * dx + dy * dy
            if d2 <= reach * reach:
                expected.append((c * dx + s * dy, -s * dx + c * dy))
                if d2 < nearest_d2:
                    nearest_d2, lateral = d2, expected[-1][1]
                if d2 <= under_d2:
                    under, under_d2 = index, d2
        assert found[:count].tolist() == [list(pair) for pair in expected]
        assert near[kernels.NEAR_UNDER] == under
        if count:
            assert (bar[kernels.BAR_FIELD_K], bar[kernels.BAR_H2]) == (10.0 + under, 20.0 + under)
        else:
            assert bar[kernels.BAR_FIELD_K] == bar[kernels.BAR_H2] == -1.0
        assert near[kernels.NEAR_LATERAL] == lateral or (count == 0 and math.isnan(lateral))
        several += count > 1
    assert several > 0
    assert kernels.nails_under_bar(found, near, cells, members, bar, 500.0, -700.0, 0.0) == 0
    assert kernels.nails_under_bar(found, near, cells, members, bar, math.nan, 0.0, 0.0) == -1


def test_the_compiled_grid_block_is_the_grid_cell_s_members() -> None:
    """grid_block gives the span of members of the cell around a point: the nails, with their
    positions, that near_surveyed lists, in its order."""
    nails = _map_with_neighbours()
    for x, y in np.random.default_rng(4).uniform(-1.0, 4.0, size=(3000, 2)).tolist():
        assert _block(nails.surveyed_grid, x, y) == _surveyed_near(nails, x, y)


def test_the_compiled_watch_gives_the_variance_at_the_bar_and_the_nails_near_it() -> None:
    """bar_watch: the fix filter's variance across the heading at the bar, and the surveyed
    nails near_surveyed gives within a little more than the reach (every one within it), in that
    order."""
    nails = _map_with_neighbours()
    cells, members = nails.surveyed_grid
    offset, reach = 0.15, 0.03
    w = np.zeros(kernels.WATCH_NAILS + len(nails))
    w[kernels.WATCH_BAR_OFFSET] = offset
    w[kernels.WATCH_REACH2] = (1.001 * reach) ** 2
    fixes = FixFilter((0.01, 0.02, 0.003, 0.001, 0.01), 4e-6, 2.5e-7, 2.5e-7, 1e-6)
    steps, constants = fixes.arrays()
    rng = np.random.default_rng(5)
    listed = 0
    for x, y, yaw in rng.uniform((-0.5, -0.2, -4.0), (1.0, 0.2, 4.0), size=(4000, 3)).tolist():
        fixes.step(0.003, 0.01, 0.001, yaw)
        # The steps flushed by bar_watch: P as across_variance would have flushed it.
        reference = fixes.P.copy()
        kernels.fix_flush(reference, steps.copy(), constants)
        expected_variance = kernels.across_variance(reference, yaw, offset)
        variance, count = kernels.bar_watch(w, fixes.P, steps, constants, cells, members, x, y, yaw)
        assert variance == expected_variance
        bar_x, bar_y = x + offset * math.cos(yaw), y + offset * math.sin(yaw)
        ids = [int(i) for i in w[kernels.WATCH_NAILS : kernels.WATCH_NAILS + count]]
        around = list(nails.near_surveyed(bar_x, bar_y))
        assert ids == [i for i in around if i in ids]
        for index, nx, ny in _surveyed_near(nails, bar_x, bar_y):
            if math.hypot(nx - bar_x, ny - bar_y) < reach:
                assert index in ids
        listed += count
    assert listed > 0
