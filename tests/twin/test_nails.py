"""The nail map's look-ups near a point: the nails in the grid cells around it, with their
positions."""

import numpy as np

from twin.nails import NailMap, NailMapConfig, NailSpec
from twin.paths import Path, PathConfig


def test_the_nails_near_a_point_come_with_their_positions() -> None:
    """true_near and surveyed_near give near_true's and near_surveyed's nails, in their order,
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
        true = nails.true_near(x, y)
        assert true == tuple((i, *nails.true_position(i)) for i in nails.near_true(x, y))
        surveyed = nails.surveyed_near(x, y)
        expected = tuple((i, *nails.surveyed_position(i)) for i in nails.near_surveyed(x, y))
        assert surveyed == expected
        assert all(index != 2 for index, _x, _y in true)
        found += len(true)
    assert found > 0
    assert nails.true_near(0.55, 0.02) and nails.true_near(40.0, 40.0) == ()
