"""Seeded noise streams: one generator per noise source, drawn in blocks.

Every source of randomness in the twin owns its own ``numpy.random.Generator`` spawned from the
run's seed, so two twins with the same seed see the same gyro and encoder noise whatever else
they do differently (common random numbers for mode comparisons). Drawing a block at a time keeps
the per-sample cost of a pure-Python step low; the order of draws from one stream depends only
on how many samples that source has taken, never on the mode.
"""

import numpy as np

#: The noise sources, in the order their generators are spawned from the seed. Appending a new
#: source at the end keeps the streams of the existing ones unchanged.
SOURCES = (
    "gyro_white",
    "gyro_bias",
    "gyro_constants",
    "slip_left",
    "slip_right",
    "nail_placement",
    "magnet_offsets",
    "magnet_read",
    "magnet_calibration",
    "nail_strength",
    "floor_height",
    "bar_drive_noise",
    "wheel_tolerances",
    "instrument",
)


def spawn_generators(seed: int) -> dict[str, np.random.Generator]:
    """One independent generator per noise source, all derived from ``seed``."""
    children = np.random.SeedSequence(seed).spawn(len(SOURCES))
    return {
        name: np.random.default_rng(child) for name, child in zip(SOURCES, children, strict=True)
    }


class NormalStream:
    """Standard normal samples from one generator, handed out one at a time."""

    __slots__ = ("_block", "_index", "_rng", "_size")

    def __init__(self, rng: np.random.Generator, block_size: int = 4096) -> None:
        self._rng = rng
        self._size = block_size
        self._block: list[float] = []
        self._index = block_size

    def next(self) -> float:
        """The next N(0, 1) sample."""
        if self._index >= self._size:
            self._block = self._rng.standard_normal(self._size).tolist()
            self._index = 0
        value = self._block[self._index]
        self._index += 1
        return value
