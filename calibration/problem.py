"""A calibration problem: which runs a parameter vector asks for, and what they predict.

For a parameter vector θ the base scenario's configuration tree is given θ's values at the
fitted fields and validated (:func:`twin.scenario.build_config`, so the budget's and the
profile's defaults lie beneath it as in a scenario file). Then:

- a **table** target drives, per seed, each of its rows' path in the row's mode (a closed path
  ``laps`` laps, an open one to its end) and predicts, per seed, the row's mean |x − x_ref| and
  |y − y_ref| in cm (:func:`experiments.drive.drive`, the Table 3 metric);
- a **trajectory** target runs the base scenario's own path and mode and predicts, per seed,
  the true x and y at the log's times in m (:func:`calibration.runs.trajectory_run`).

**Runs that stop.** A vehicle that loses its line stops with the alarm raised before its lap
ends (the twin's improved mode does when its navigation's assumptions are far from the vehicle:
a track width off by more than the encoders' turn error it assumes, nails placed centimetres
off on the curve); its figures are those of part of a lap. A measured table's figures are of
the runs that finished, with the runs that stopped counted beside them (``stopped``), and the
prediction is taken alike: each row's statistics over the seeds whose run finished
(:class:`Prediction`), the runs that stopped counted per row and compared with the table's
(:func:`calibration.fit.stopped_rows`). Mixing a stopped run's figure into a mean would make
the objective jump by the whole figure (tens of cm over N) as one seed stops or not.

**Common random numbers.** Every θ is run on the same seeds, so a seed's vehicle (its gyro's
bias, its wheels, its nails) is the same at every θ and the difference between two θ's
predictions is the parameters' effect, not the seeds'. The prediction is the mean over seeds,
m(θ) = (1/N)·Σ_s f_s(θ), a deterministic function of θ, as smooth as the twin's figures are in
its parameters (a nail read or missed is a step; a mean over seeds softens it).

Runs go through the experiments' :class:`~experiments.runner.Runner`: in a process pool or on a
Dask cluster, each kept in the run store as it is done, and read from it with ``--resume``.
"""

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from calibration.parameters import FitParameter, with_value
from calibration.runs import trajectory_run
from calibration.targets import TableTarget, Target, TrajectoryTarget
from experiments.drive import RunResult, drive
from experiments.runner import Runner
from twin import ModeConfig, TwinConfig, check_nail_count
from twin import Path as PlannedPath

FloatArray = npt.NDArray[np.float64]
Build = Callable[[Mapping[str, Any]], TwinConfig]

#: Fields a table's rows set themselves (the base scenario's are not used for a table).
ROW_FIELDS = ("path", "mode")


@dataclass(frozen=True)
class Prediction:
    """What the twin predicts at one parameter vector: per seed and over seeds.

    ``per_seed`` holds every run's figures (seeds × observations); ``completed`` says which
    runs finished their lap or path (a table's row: the vehicle did not stop with the alarm
    raised, or stall). A stopped vehicle's figures are those of a part of a lap, not of a lap,
    so the statistics over seeds are over the completed runs of each observation, as a measured
    table's are (:class:`~calibration.targets.TableRow`): the mean, the covariance of one seed's
    figures (over the seeds completed in both observations) and the covariance of the mean. An
    observation none of whose runs completed falls back to all its runs (and is warned of).
    """

    per_seed: FloatArray
    completed: npt.NDArray[np.bool_] | None = None

    @property
    def used(self) -> npt.NDArray[np.bool_]:
        """The runs the statistics are over: the completed ones, or all of an observation none
        of whose runs completed."""
        if self.completed is None:
            return np.ones(self.per_seed.shape, dtype=bool)
        used = self.completed.copy()
        used[:, ~used.any(axis=0)] = True
        return used

    @property
    def incomplete(self) -> int:
        """Runs that did not finish, over all rows."""
        return sum(self.stopped_per_row)

    @property
    def stopped_per_row(self) -> tuple[int, ...]:
        """A table's runs that did not finish, row by row."""
        if self.completed is None:
            return (0,) * (self.per_seed.shape[1] // 2)
        return tuple(int(n) for n in (~self.completed[:, ::2]).sum(axis=0))

    @property
    def all_incomplete(self) -> int:
        """Observations none of whose runs finished (their statistics are over all runs)."""
        if self.completed is None:
            return 0
        return int((~self.completed.any(axis=0)).sum())

    @property
    def counts(self) -> FloatArray:
        """Runs each observation's statistics are over."""
        return np.asarray(self.used.sum(axis=0), dtype=float)

    @property
    def mean(self) -> FloatArray:
        used = self.used
        total = np.where(used, self.per_seed, 0.0).sum(axis=0)
        return np.asarray(total / used.sum(axis=0), dtype=float)

    @property
    def covariance(self) -> FloatArray:
        """The covariance of one seed's figures over the seeds (observations × observations),
        each pair over the seeds used in both."""
        used = self.used.astype(float)
        n = self.per_seed.shape[1]
        if self.per_seed.shape[0] < 2:
            return np.zeros((n, n))
        centred = np.where(self.used, self.per_seed - self.mean, 0.0)
        both = used.T @ used
        products = centred.T @ centred
        with np.errstate(invalid="ignore", divide="ignore"):
            covariance = np.where(both >= 2, products / np.maximum(both - 1, 1), 0.0)
        return np.asarray(covariance, dtype=float)

    @property
    def mean_covariance(self) -> FloatArray:
        """The covariance of the means over the seeds: c_ij·n_ij/(n_i·n_j), n_ij the seeds used
        in both (c/N when every run completed)."""
        used = self.used.astype(float)
        both = used.T @ used
        counts = self.counts
        return np.asarray(self.covariance * both / np.outer(counts, counts), dtype=float)

    @property
    def sd(self) -> FloatArray:
        """One seed's standard deviation per observation."""
        return np.asarray(np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)), dtype=float)

    def paired_difference(self, other: "Prediction") -> FloatArray:
        """The mean change from ``self`` to ``other`` over the seeds used at both (common random
        numbers: the same vehicles' change, not a change of which vehicles are counted); the
        difference of the means where no seed is used at both."""
        both = self.used & other.used
        change = np.where(both, other.per_seed - self.per_seed, 0.0).sum(axis=0)
        count = both.sum(axis=0)
        fallback = other.mean - self.mean
        with np.errstate(invalid="ignore", divide="ignore"):
            paired = change / count
        return np.asarray(np.where(count > 0, paired, fallback), dtype=float)


@dataclass(frozen=True)
class Observations:
    """The measured numbers a target gives, in the target's unit."""

    labels: tuple[str, ...]
    measured: FloatArray
    #: One run's spread per observation where the target gives it, NaN where not.
    given_sd: FloatArray
    #: How many runs each measured number is the mean of (a table's row: those that finished).
    runs: FloatArray
    unit: str


@dataclass
class Problem:
    """A target, the parameters fitted to it, the base configuration and the seeds."""

    target: Target
    parameters: Sequence[FitParameter]
    base_tree: Mapping[str, Any]
    seeds: tuple[int, ...]
    build: Build
    laps: int = 1
    observations: Observations = field(init=False)

    def __post_init__(self) -> None:
        self.observations = observations_of(self.target)
        base = self.config(self.start_values())
        if isinstance(self.target, TableTarget):
            for row in self.target.rows:
                check_nail_count(self.target.path_config(row.path), base.nails)

    # --- configurations ---------------------------------------------------------------------

    def start_values(self) -> list[float]:
        return [p.start for p in self.parameters]

    def tree(self, values: Sequence[float]) -> dict[str, Any]:
        """The base scenario's configuration tree with ``values`` at the fitted fields."""
        tree = dict(self.base_tree)
        for parameter, value in zip(self.parameters, values, strict=True):
            tree = with_value(tree, parameter.name, float(value))
        return tree

    def config(self, values: Sequence[float]) -> TwinConfig:
        return self.build(self.tree(values))

    # --- runs -------------------------------------------------------------------------------

    @property
    def run_function(self) -> Callable[..., Any]:
        return drive if isinstance(self.target, TableTarget) else trajectory_run

    def calls(self, values: Sequence[float]) -> list[tuple[Any, ...]]:
        """The runs one evaluation at ``values`` needs, in a fixed order."""
        config = self.config(values)
        target = self.target
        if isinstance(target, TableTarget):
            calls: list[tuple[Any, ...]] = []
            for row in target.rows:
                path = target.path_config(row.path)
                mode = (
                    ModeConfig.improved() if row.mode == "improved" else ModeConfig.conventional()
                )
                row_config = config.model_copy(update={"path": path, "mode": mode})
                laps = self.laps if PlannedPath(path).closed else 1
                calls += [(row_config, seed, False, laps) for seed in self.seeds]
            return calls
        times = tuple(float(t) for t in target.t_s)
        return [(config, seed, times) for seed in self.seeds]

    def predict(self, results: Sequence[Any]) -> Prediction:
        """The per-seed observations of one evaluation's run results (in :meth:`calls` order)."""
        n = len(self.seeds)
        target = self.target
        if isinstance(target, TableTarget):
            columns = []
            completed = []
            for index in range(len(target.rows)):
                runs: Sequence[RunResult] = results[index * n : (index + 1) * n]
                columns.append([100.0 * float(r.figures["mean_abs_x_dev_m"]) for r in runs])
                columns.append([100.0 * float(r.figures["mean_abs_y_dev_m"]) for r in runs])
                finished = [bool(r.figures["completed"]) for r in runs]
                completed += [finished, finished]
            return Prediction(
                np.asarray(columns, dtype=float).T, np.asarray(completed, dtype=bool).T
            )
        rows = [np.concatenate([r["x_m"], r["y_m"]]) for r in results]
        return Prediction(np.asarray(rows, dtype=float))

    def evaluate(
        self, runner: Runner, points: Sequence[Sequence[float]], desc: str = "calibrate"
    ) -> list[Prediction]:
        """The predictions at several parameter vectors, their runs computed together."""
        calls: list[tuple[Any, ...]] = []
        sizes = []
        for values in points:
            batch = self.calls(values)
            sizes.append(len(batch))
            calls += batch
        results = runner.map(self.run_function, calls, desc)
        predictions = []
        start = 0
        for size in sizes:
            predictions.append(self.predict(results[start : start + size]))
            start += size
        return predictions


def observations_of(target: Target) -> Observations:
    """The numbers a target gives, as one vector (a table: x then y per row; a trajectory: every
    x, then every y)."""
    if isinstance(target, TableTarget):
        labels: list[str] = []
        measured: list[float] = []
        sds: list[float] = []
        runs: list[float] = []
        for row in target.rows:
            for axis, value, sd in (("x", row.x_cm, row.x_sd_cm), ("y", row.y_cm, row.y_sd_cm)):
                labels.append(f"{row.path} {row.mode} {axis}")
                measured.append(value)
                sds.append(np.nan if sd is None else sd)
                runs.append(float(row.runs - row.stopped))
        return Observations(
            tuple(labels),
            np.asarray(measured, dtype=float),
            np.asarray(sds, dtype=float),
            np.asarray(runs, dtype=float),
            "cm",
        )
    assert isinstance(target, TrajectoryTarget)
    times = [f"{t:.3f}" for t in target.t_s]
    n = 2 * len(times)
    return Observations(
        tuple([f"x(t={t} s)" for t in times] + [f"y(t={t} s)" for t in times]),
        np.concatenate([target.x_m, target.y_m]).astype(float),
        np.full(n, np.nan),
        np.ones(n),
        "m",
    )
