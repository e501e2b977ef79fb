"""The magnetic-nail map: where the nails were meant to go, and where they are.

By default a nail every ``spacing_m`` of path from ``first_at_m`` on (vendors lay one at least
every metre; California PATH used 1.2 m); an explicit list of positions replaces that. The
vehicle steers towards the map, the sensors see the floor, and each nail differs from the map
and from its neighbours by three errors, each drawn once per seed from its own stream:

- its **placement**: the true position is the surveyed one plus N(0, σ_p²) per axis;
- its **strength**: its moment is m·(1 + ε), ε ~ N(0, σ_m²), the remanence spread of one batch;
- the **floor's height** at it: the sensors pass it δh ~ N(0, σ_h²) farther (δh > 0) or nearer
  than their nominal height, because the floor under the wheels and the floor at the nail are
  not one plane. The dipole's field falls as 1/h³, so a few millimetres at h ≈ 45 mm change the
  field by tens of per cent and the slope of ΔU against Δd, and so the k* that the bench
  calibration found, by as much.

The strength and the height are what the sensor bar sees of the nail in its reach
(:meth:`NailMap.nail_under` gives them, :meth:`twin.magnets.SensorBar.over_nail` takes them).
An explicit nail may also lie a given distance off its survey (``misplaced_x_m``,
``misplaced_y_m``) or be gone from the floor (``removed``) while the map still lists it.
"""

import math

import numpy as np
import numpy.typing as npt
from pydantic import Field, field_validator

from twin import kernels
from twin.frozen import FrozenModel
from twin.paths import Path, PathConfig

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Side of the cells of the lookup grid, metres: larger than the sensor bar's reach.
GRID_CELL_M = kernels.NAIL_GRID_CELL_M


class NailSpec(FrozenModel):
    """One surveyed nail, and how far it really lies from its survey beyond the drawn error."""

    x_m: float = Field(ge=-1000.0, le=1000.0, description="Surveyed x position.")
    y_m: float = Field(ge=-1000.0, le=1000.0, description="Surveyed y position.")
    misplaced_x_m: float = Field(
        0.0,
        ge=-1.0,
        le=1.0,
        description="The nail lies this far off its surveyed x, on top of the drawn placement "
        "error (a nail set off its spot, or moved since the survey).",
    )
    misplaced_y_m: float = Field(0.0, ge=-1.0, le=1.0, description="Likewise in y, m.")
    removed: bool = Field(
        False,
        description="On the map but no longer in the floor (dug out, lost under a repair).",
    )


#: Most nails a map may hold, laid along the path or listed: a few thousand cover kilometres of
#: AGV route at the usual 1 m spacing; the bound keeps one path change from costing minutes.
MAX_NAILS = 10_000


class NailMapConfig(FrozenModel):
    """The nails along the path and how their readings are used."""

    spacing_m: float = Field(
        1.0, ge=0.1, le=100.0, description="Nail spacing along the path (vendors: ≥ 1 m)."
    )
    first_at_m: float = Field(
        0.5, ge=0.0, le=100.0, description="Arc length of the first nail from the path's start."
    )
    nails: tuple[NailSpec, ...] | None = Field(
        None,
        max_length=MAX_NAILS,
        description="An explicit nail map (ids are the positions in this list); replaces spacing.",
    )
    placement_sigma_m: float = Field(
        0.003,
        ge=0.0,
        le=0.1,
        description=(
            "Nail placement error, 1σ per axis, m. Assumed: nails drilled and set by hand on a "
            "chalk line against a surveyed map are off by a few mm (PARAMETERS.md, 'A realistic "
            "error budget'); commercial magnet-spot navigation quotes about 2 mm at the nail, "
            "which a hand-set floor does not beat. The ideal budget keeps 1 mm."
        ),
    )
    strength_sigma: float = Field(
        0.02,
        ge=0.0,
        le=0.5,
        description=(
            "Relative spread of the nails' moments, 1σ, drawn per nail per seed. A grade's "
            "remanence is sold within a window (hard ferrite Y30/C5: 380–400 mT, ±2.6 %; "
            "sintered NdFeB N35: 1.17–1.21 T, ±1.7 %; manufacturers' grade tables): spread "
            "uniformly over it a batch has σ ≈ 1–1.5 %, and the magnets' length tolerance "
            "(±0.1 mm of 10 mm, ±1 % of the moment) adds to it: 2 % (assumed from those "
            "windows). The ideal budget has identical nails (0)."
        ),
    )
    floor_height_sigma_m: float = Field(
        0.002,
        ge=0.0,
        le=0.02,
        description=(
            "Change of the sensors' height over each nail from the floor's unevenness, 1σ, m, "
            "drawn per nail per seed. DIN 18202 table 3, row 3 (finished floors: screeds as "
            "wearing surfaces or under floorings, the usual class of a floor AGVs run on) "
            "allows 2 mm under a straightedge between measuring points 0.1 m apart, 4 mm at "
            "1 m (3 mm at 0.6 m, interpolated). The bar's height is set by wheels a few tenths "
            "of a metre to 1 m from the nail, so a floor that just passes changes it by up to "
            "about 4 mm: taken as 2σ, σ = 2 mm. The ideal budget has a flat floor (0)."
        ),
    )
    association_radius_m: float = Field(
        0.10,
        gt=0.0,
        le=1.0,
        description="A reading is taken as the map nail nearest to where it was read, if this "
        "close, or within 3σ of the estimate's position where that is farther (a fix window "
        "opened on an estimate that may be centimetres off), never beyond half the spacing.",
    )
    heading_fix: bool = Field(
        True,
        description=(
            "Also fix the heading at the nails: the chord between two consecutive readings, as "
            "the heading share of each reading's Kalman gain (the pose, not only the position, "
            "that the paper's section 3 speaks of). Off: the paper's lateral correction only, "
            "and nothing learnt."
        ),
    )
    drift_learning_gain: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description=(
            "Share of the Kalman gain's correction of the gyro's drift rate and scale-factor "
            "error applied at a fix, and removed from every later gyro sample (1: the gain "
            "itself; 0: nothing learnt, the two only widen the estimate's covariance)."
        ),
    )
    learn_scale_factor: bool = Field(
        True,
        description="Learn the gyro's scale-factor error at the fixes, not only its drift.",
    )
    heading_fix_max_gap_m: float | None = Field(
        None,
        gt=0.0,
        le=1000.0,
        description=(
            "Longest travel since the previous fix over which a reading still fixes the heading "
            "and teaches the gyro's errors (beyond it, the position only); by default no limit: "
            "the estimate's covariance weighs a long chord by what the travel has made of it."
        ),
    )

    @property
    def heading_fix_gap_m(self) -> float:
        """The longest travel since the previous fix a heading fix is taken over, m."""
        if self.heading_fix_max_gap_m is not None:
            return self.heading_fix_max_gap_m
        return math.inf

    @field_validator("nails")
    @classmethod
    def _distinct(cls, nails: tuple[NailSpec, ...] | None) -> tuple[NailSpec, ...] | None:
        if nails is None:
            return None
        seen: dict[tuple[float, float], int] = {}
        for index, nail in enumerate(nails):
            key = (round(nail.x_m, 4), round(nail.y_m, 4))
            if key in seen:
                raise ValueError(
                    f"nail {index} repeats nail {seen[key]} at ({nail.x_m}, {nail.y_m})"
                )
            seen[key] = index
        return nails


def laid_nail_count(path: PathConfig, config: NailMapConfig) -> int:
    """How many nails the map of ``config`` holds on ``path`` (without laying them)."""
    if config.nails is not None:
        return len(config.nails)
    return Path(path).count_every(config.spacing_m, config.first_at_m)


def check_nail_count(path: PathConfig, config: NailMapConfig) -> None:
    """Refuse a map of more than :data:`MAX_NAILS` nails (ValueError, saying what to change)."""
    laid = laid_nail_count(path, config)
    if laid > MAX_NAILS:
        raise ValueError(
            f"a nail every {config.spacing_m:g} m along this path lays {laid} nails, more than "
            f"the {MAX_NAILS} a map may hold: lay them farther apart"
        )


class NailMap:
    """Surveyed and true nail positions, each nail's strength and the floor's height at it, with
    a grid for finding the nails near a point.

    ``rng`` draws the placement; ``strength_rng`` and ``floor_rng`` the strength and the height
    (each only when its σ is above 0, so that a budget without them draws nothing from them).
    """

    def __init__(
        self,
        config: NailMapConfig,
        path: Path,
        rng: np.random.Generator,
        strength_rng: np.random.Generator | None = None,
        floor_rng: np.random.Generator | None = None,
    ) -> None:
        if config.nails is not None:
            surveyed = np.array([[n.x_m, n.y_m] for n in config.nails], dtype=float).reshape(-1, 2)
        else:
            surveyed = path.points_every(config.spacing_m, config.first_at_m)
        self.surveyed = surveyed
        placement = rng.normal(0.0, config.placement_sigma_m, size=surveyed.shape)
        if config.nails is not None:
            placement += np.array(
                [[n.misplaced_x_m, n.misplaced_y_m] for n in config.nails], dtype=float
            ).reshape(-1, 2)
        self.true = surveyed + placement
        present = [not n.removed for n in config.nails] if config.nails is not None else None
        self._grid = _grid(self.true, present)
        self._surveyed_grid = _grid(surveyed)
        self._surveyed_list = surveyed.tolist()
        self._true_list = self.true.tolist()
        #: The grids of the true nails in the floor and of the surveyed ones, laid out for the
        #: compiled look-ups (:func:`twin.kernels.grid_block`): cells and members.
        self.true_grid = _grid_arrays(self._grid, self._true_list)
        self.surveyed_grid = _grid_arrays(self._surveyed_grid, self._surveyed_list)
        count = len(self._surveyed_list)
        #: Each nail's moment over the configured one, 1 + ε.
        self.moment_scale = np.ones(count)
        if config.strength_sigma > 0.0 and strength_rng is not None:
            self.moment_scale = 1.0 + strength_rng.normal(0.0, config.strength_sigma, size=count)
        #: How much farther than nominal the sensors pass over each nail, m.
        self.height_offset_m = np.zeros(count)
        if config.floor_height_sigma_m > 0.0 and floor_rng is not None:
            self.height_offset_m = floor_rng.normal(0.0, config.floor_height_sigma_m, size=count)
        #: Whether any nail differs from the configured strength or height.
        self.varies = bool(np.any(self.moment_scale != 1.0) or np.any(self.height_offset_m != 0.0))
        self._scale_list: list[float] = self.moment_scale.tolist()
        self._height_list: list[float] = self.height_offset_m.tolist()

    def __len__(self) -> int:
        return len(self._surveyed_list)

    def near_true(self, x: float, y: float) -> tuple[int, ...]:
        """Indices of the nails in the floor whose true position lies in the grid cells around
        (x, y)."""
        return _near(self._grid, x, y)

    def near_surveyed(self, x: float, y: float) -> tuple[int, ...]:
        """Indices of the nails whose surveyed position lies in the grid cells around (x, y)."""
        return _near(self._surveyed_grid, x, y)

    def true_position(self, index: int) -> tuple[float, float]:
        x, y = self._true_list[index]
        return x, y

    def surveyed_position(self, index: int) -> tuple[float, float]:
        x, y = self._surveyed_list[index]
        return x, y

    def nail_under(self, x: float, y: float, reach_m: float) -> tuple[float, float]:
        """The strength (moment scale) and the floor's height change of the nail whose true
        position is nearest to (x, y) within ``reach_m``; (1, 0) when none is."""
        best = -1
        best_d2 = reach_m * reach_m
        true = self._true_list
        for index in _near(self._grid, x, y):
            nx, ny = true[index]
            d2 = (nx - x) * (nx - x) + (ny - y) * (ny - y)
            if d2 <= best_d2:
                best, best_d2 = index, d2
        return self.nail_properties(best)

    def nail_properties(self, index: int) -> tuple[float, float]:
        """The strength (moment scale) and the floor's height change of nail ``index``; (1, 0)
        for none (−1)."""
        if index < 0:
            return 1.0, 0.0
        return self._scale_list[index], self._height_list[index]

    def stations(self, path: Path) -> list[float]:
        """The station of each surveyed nail on ``path`` (of the nearest path point), m."""
        return [path.nearest(x, y).s for x, y in self._surveyed_list]

    def nearest_surveyed(self, x: float, y: float) -> tuple[int, float]:
        """The surveyed nail nearest to (x, y) and its distance (−1, inf for an empty map)."""
        if not self._surveyed_list:
            return -1, math.inf
        d2 = (self.surveyed[:, 0] - x) ** 2 + (self.surveyed[:, 1] - y) ** 2
        index = int(np.argmin(d2))
        return index, math.sqrt(float(d2[index]))


Grid = dict[tuple[int, int], tuple[int, ...]]


def _grid(points: np.ndarray, present: list[bool] | None = None) -> Grid:
    """For each grid cell with a point in it or beside it, the indices of the points in the
    3×3 cells around it: the cells in rows of increasing x, each of increasing y, and each
    cell's points in index order (so that one look-up gives them)."""
    cells: dict[tuple[int, int], list[int]] = {}
    for index, (x, y) in enumerate(points.tolist()):
        if present is not None and not present[index]:
            continue
        key = (math.floor(x / GRID_CELL_M), math.floor(y / GRID_CELL_M))
        cells.setdefault(key, []).append(index)
    around = {(cx + i, cy + j) for cx, cy in cells for i in (-1, 0, 1) for j in (-1, 0, 1)}
    grid: Grid = {}
    for cx, cy in around:
        found: list[int] = []
        for i in (cx - 1, cx, cx + 1):
            for j in (cy - 1, cy, cy + 1):
                found.extend(cells.get((i, j), ()))
        grid[cx, cy] = tuple(found)
    return grid


def _near(grid: Grid, x: float, y: float) -> tuple[int, ...]:
    return grid.get((math.floor(x / GRID_CELL_M), math.floor(y / GRID_CELL_M)), ())


def _grid_arrays(grid: Grid, positions: list[list[float]]) -> tuple[IntArray, FloatArray]:
    """A grid (:func:`_grid`) with its points' positions as the arrays of
    :func:`twin.kernels.grid_block`: the cells in increasing (x, y) order with the first row of
    each one's members, and the members (index, x, y) in each cell's order."""
    keys = sorted(grid)
    cells = np.zeros((len(keys) + 1, 3), dtype=np.int64)
    rows: list[tuple[int, float, float]] = []
    for row, key in enumerate(keys):
        cells[row] = (key[0], key[1], len(rows))
        rows.extend((index, positions[index][0], positions[index][1]) for index in grid[key])
    cells[len(keys), kernels.GRID_FIRST] = len(rows)
    members = np.array(rows, dtype=np.float64).reshape(-1, 3)
    return cells, members
