"""Seeded noise streams: one generator per noise source, drawn in blocks.

Every source of randomness in the twin owns its own ``numpy.random.Generator`` spawned from the
run's seed, so two twins with the same seed see the same gyro and encoder noise whatever else
they do differently (common random numbers for mode comparisons). Drawing a block at a time keeps
the per-sample cost of a pure-Python step low; the order of draws from one stream depends only
on how many samples that source has taken, never on the mode.
"""

import numpy as np
import numpy.typing as npt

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
    """Standard normal samples from one generator, handed out one at a time (:meth:`next`) or
    a block at a time to a compiled loop (:meth:`take_block`, then :meth:`skip`; two streams
    read in step at once: :func:`take_blocks`)."""

    __slots__ = ("_array", "_block", "_index", "_rng", "_size")

    def __init__(self, rng: np.random.Generator, block_size: int = 4096) -> None:
        self._rng = rng
        self._size = block_size
        self._array: npt.NDArray[np.float64] = np.empty(0)
        self._block: list[float] = []
        self._index = block_size

    def _draw(self) -> None:
        self._array = self._rng.standard_normal(self._size)
        # Listed as Python floats on the first next() of the block (reading them is cheaper than
        # indexing the array); a block only a compiled loop reads is never listed.
        self._block = []
        self._index = 0

    def next(self) -> float:
        """The next N(0, 1) sample."""
        index = self._index
        try:
            value = self._block[index]
        except IndexError:
            if index >= self._size:
                self._draw()
                index = 0
            self._block = self._array.tolist()
            value = self._block[index]
        self._index = index + 1
        return value

    def take_block(self) -> tuple[npt.NDArray[np.float64], int]:
        """The block the next sample comes from, and its index there (a fresh block is drawn
        when this one is used up, as :meth:`next` would). The block is not to be changed."""
        if self._index >= self._size:
            self._draw()
        return self._array, self._index

    def skip(self, count: int) -> None:
        """Move past ``count`` samples of the block taken (at most the rest of it)."""
        self._index += count


def take_blocks(
    first: NormalStream, second: NormalStream, count: int
) -> tuple[npt.NDArray[np.float64], int, npt.NDArray[np.float64], int, int]:
    """Up to ``count`` samples of each of two streams for a compiled loop that reads them in
    step: each stream's block (:meth:`NormalStream.take_block`) and index there, and how many
    samples both blocks still hold (at most ``count``), which both streams move past."""
    if first._index >= first._size:
        first._draw()
    if second._index >= second._size:
        second._draw()
    first_index = first._index
    second_index = second._index
    left = first._size - first_index
    if left < count:
        count = left
    left = second._size - second_index
    if left < count:
        count = left
    first._index = first_index + count
    second._index = second_index + count
    return first._array, first_index, second._array, second_index, count
