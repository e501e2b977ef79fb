"""A calibration problem: which runs a parameter vector asks for, and what they predict.

For a parameter vector θ the base scenario's configuration tree is given θ's values at the
fitted fields and validated (:func:`twin.scenario.build_config`, so the budget's and the
profile's defaults lie beneath it as in a scenario file). Then:

- a **table** target drives, per seed, each of its rows' path in the row's mode (a closed path
  ``laps`` laps, an open one to its end) and predicts, per seed, the row's mean |x − x_ref| and
  |y − y_ref| in cm (:func:`experiments.drive.drive`, the Table 3 metric);
- a **trajectory** target runs the base scenario's own path and mode and predicts, per seed,
  the true x and y at the log's times in m (:func:`calibration.runs.trajectory_run`).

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
    """What the twin predicts at one parameter vector: per seed and over seeds."""

    per_seed: FloatArray
    incomplete: int = 0

    @property
    def mean(self) -> FloatArray:
        return np.asarray(self.per_seed.mean(axis=0), dtype=float)

    @property
    def covariance(self) -> FloatArray:
        """The covariance of one seed's figures over the seeds (observations × observations)."""
        if self.per_seed.shape[0] < 2:
            n = self.per_seed.shape[1]
            return np.zeros((n, n))
        return np.atleast_2d(np.cov(self.per_seed, rowvar=False, ddof=1))

    @property
    def sd(self) -> FloatArray:
        """One seed's standard deviation per observation."""
        if self.per_seed.shape[0] < 2:
            return np.zeros(self.per_seed.shape[1])
        return np.asarray(self.per_seed.std(axis=0, ddof=1), dtype=float)


@dataclass(frozen=True)
class Observations:
    """The measured numbers a target gives, in the target's unit."""

    labels: tuple[str, ...]
    measured: FloatArray
    #: One run's spread per observation where the target gives it, NaN where not.
    given_sd: FloatArray
    #: How many runs each measured number is the mean of.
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
            incomplete = 0
            for index in range(len(target.rows)):
                runs: Sequence[RunResult] = results[index * n : (index + 1) * n]
                columns.append([100.0 * float(r.figures["mean_abs_x_dev_m"]) for r in runs])
                columns.append([100.0 * float(r.figures["mean_abs_y_dev_m"]) for r in runs])
                incomplete += sum(not bool(r.figures["completed"]) for r in runs)
            return Prediction(np.asarray(columns, dtype=float).T, incomplete)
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
                runs.append(float(row.runs))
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
