"""The statistics a table's fit rests on, when some runs stop before the end of their lap.

No twin runs here: the predictions are made up, and the hidden twin's runs for
:func:`calibration.synthetic.table` come from a stand-in runner.
"""

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from calibration import synthetic
from calibration.fit import (
    Calibrator,
    FitSettings,
    measurement_covariance,
    observation_sigma,
    stopped_rows,
)
from calibration.parameters import FitParameter
from calibration.problem import Observations, Prediction, Problem
from calibration.targets import TableRow, TableTarget, load_target
from experiments.drive import RunResult
from twin import TwinConfig
from twin.scenario import build_config


def test_the_statistics_are_over_the_runs_that_finished() -> None:
    rng = np.random.default_rng(0)
    per_seed = rng.normal(size=(10, 4))
    completed = np.ones((10, 4), dtype=bool)
    every = Prediction(per_seed, completed)
    assert np.allclose(every.mean, per_seed.mean(axis=0))
    assert np.allclose(every.covariance, np.cov(per_seed, rowvar=False))
    assert np.allclose(every.mean_covariance, np.cov(per_seed, rowvar=False) / 10)
    assert every.incomplete == 0 and every.stopped_per_row == (0, 0)

    # Seed 3 stopped on the first row (its x and y), a stopped run's figure far off.
    per_seed[3, :2] = 15.0
    completed[3, :2] = False
    some = Prediction(per_seed, completed)
    assert some.incomplete == 1 and some.stopped_per_row == (1, 0)
    kept = np.delete(per_seed[:, 0], 3)
    assert some.mean[0] == pytest.approx(kept.mean())
    assert some.sd[0] == pytest.approx(kept.std(ddof=1))
    assert some.counts.tolist() == [9.0, 9.0, 10.0, 10.0]
    # The first row's mean against the second's: over the 9 seeds both are of.
    both = np.delete(per_seed[:, [0, 2]], 3, axis=0)
    expected = np.cov(both, rowvar=False)[0, 1] * 9 / (9 * 10)
    assert some.mean_covariance[0, 2] == pytest.approx(expected, rel=0.2)


def test_a_row_none_of_whose_runs_finished_falls_back_to_all_of_them() -> None:
    per_seed = np.arange(12.0).reshape(6, 2)
    stopped = Prediction(per_seed, np.zeros((6, 2), dtype=bool))
    assert stopped.all_incomplete == 2 and stopped.incomplete == 6
    assert np.allclose(stopped.mean, per_seed.mean(axis=0))


def test_the_jacobian_is_paired_over_the_seeds_finished_at_both_points() -> None:
    rng = np.random.default_rng(1)
    per_seed = rng.normal(1.0, 0.5, size=(10, 2))
    at = Prediction(per_seed, np.ones((10, 2), dtype=bool))
    shifted = per_seed + 0.1
    # A seed stops at the shifted point, with a stopped vehicle's figure: the change over the
    # other nine seeds is the parameters' 0.1, not a change of which vehicles are counted.
    shifted[4] = 20.0
    completed = np.ones((10, 2), dtype=bool)
    completed[4] = False
    moved = Prediction(shifted, completed)
    assert np.allclose(at.paired_difference(moved), 0.1)
    assert not np.allclose(moved.mean - at.mean, 0.1)


def _observations(given_sd: Sequence[float], runs: Sequence[float]) -> Observations:
    n = len(runs)
    return Observations(
        tuple(f"o{i}" for i in range(n)),
        np.ones(n),
        np.asarray(given_sd, dtype=float),
        np.asarray(runs, dtype=float),
        "cm",
    )


def test_the_targets_means_are_correlated_as_one_seeds_figures_are() -> None:
    rng = np.random.default_rng(2)
    common = rng.normal(size=(40, 1))
    per_seed = np.hstack([common + 0.3 * rng.normal(size=(40, 1)), 2.0 * common])
    prediction = Prediction(per_seed, np.ones((40, 2), dtype=bool))
    rho = np.corrcoef(per_seed, rowvar=False)[0, 1]
    obs = _observations([0.5, 4.0], [10, 8])
    covariance = measurement_covariance(obs, prediction)
    assert covariance[0, 0] == pytest.approx(0.25 / 10)
    assert covariance[1, 1] == pytest.approx(16.0 / 8)
    # The 8 runs of the second are among the first's 10: Cov = ρ·s₁·s₂·8/(10·8).
    assert covariance[0, 1] == pytest.approx(rho * 0.5 * 4.0 / 10)
    # Without a given spread the twin's own is taken; σ_i adds the twin's means' error.
    twin = measurement_covariance(_observations([np.nan, np.nan], [1, 1]), prediction)
    assert np.allclose(twin, prediction.covariance)
    sigma = observation_sigma(obs, prediction)
    assert sigma[1] == pytest.approx(np.sqrt(16.0 / 8 + prediction.covariance[1, 1] / 40))


class _StandInRunner:
    """Returns made-up runs: seed 1001 stops on every row, its figures those of a stop."""

    def map(self, function: Callable[..., Any], calls: Sequence[tuple[Any, ...]], desc: str) -> Any:
        results = []
        for _, seed, _, _ in calls:
            finished = seed != 1001
            deviation = 0.01 * (1 + seed % 3) if finished else 0.15
            figures = {
                "completed": finished,
                "mean_abs_x_dev_m": deviation,
                "mean_abs_y_dev_m": 2 * deviation,
            }
            results.append(RunResult(seed=seed, figures=figures))
        return results


def test_the_hidden_twins_table_counts_its_stopped_runs_and_leaves_them_out(
    tmp_path: Path,
) -> None:
    def build(tree: Mapping[str, Any]) -> TwinConfig:
        return build_config(tree, "test")

    file = tmp_path / "hidden.csv"
    rows = synthetic.table(
        file,
        {},
        {"nails.placement_sigma_m": 0.006},
        [("trapezoid", "improved")],
        (1000, 1001, 1002, 1003),
        build,
        _StandInRunner(),  # type: ignore[arg-type]
    )
    (row,) = rows
    assert row["runs"] == 4 and row["stopped"] == 1
    # The mean of the three that finished (1000, 1002, 1003: 2, 1 and 2 cm), not the stop's 15.
    assert row["x_cm"] == pytest.approx(5.0 / 3, rel=1e-4)
    target = load_target(file)
    assert isinstance(target, TableTarget) and target.rows[0].stopped == 1

    problem = Problem(
        target,
        [FitParameter("nails.placement_sigma_m", 0.0, 0.01, 0.003, False, "given", "")],
        {},
        (0, 1, 2, 3, 4, 5),
        build,
    )
    completed = np.ones((6, 2), dtype=bool)
    completed[[1, 4, 5], :] = False
    (compared,) = stopped_rows(problem, Prediction(np.ones((6, 2)), completed))
    assert compared["stopped"] == 1 and compared["runs"] == 4
    assert compared["predicted_stopped"] == 3 and compared["seeds"] == 6
    assert 0.05 < compared["p_value"] <= 1.0


def _calibrator(seeds: int) -> Calibrator:
    target = TableTarget(
        source="made-up.csv",
        rows=(TableRow("trapezoid", "improved", 1.0, 1.0, 0.5, 0.5, 10),),
    )
    problem = Problem(
        target,
        [FitParameter("nails.placement_sigma_m", 0.0, 0.01, 0.003, False, "given", "")],
        {},
        tuple(range(seeds)),
        lambda tree: build_config(tree, "test"),
    )
    calibrator = Calibrator(problem, _StandInRunner(), FitSettings(), progress=False)  # type: ignore[arg-type]
    calibrator._weights = np.ones(2)
    return calibrator


def test_the_jackknife_over_seeds_is_the_linear_seeds_error_where_the_figures_are_linear() -> None:
    rng = np.random.default_rng(3)
    n = 200
    calibrator = _calibrator(n)
    slope = np.array([2.0, 1.0])
    # At û = 0.5 the figures average the measured ones (1 cm): the result is the fit's.
    intercept = rng.normal(1.0, 0.3, size=(n, 2)) - 0.5 * slope
    at = Prediction(intercept + 0.5 * slope, np.ones((n, 2), dtype=bool))
    shifted = Prediction(intercept + 0.55 * slope, np.ones((n, 2), dtype=bool))
    jackknife = calibrator._seed_jackknife(at, [shifted], [0.05], np.array([0.5]), np.ones(2))
    assert jackknife is not None
    gain = slope / (slope @ slope)
    linear = gain @ at.mean_covariance @ gain
    assert jackknife[0, 0] == pytest.approx(linear, rel=0.05)


def test_the_curvature_check_widens_sigma_where_the_objective_is_flatter() -> None:
    calibrator = _calibrator(4)
    measured = calibrator.problem.observations.measured
    jacobian = np.array([[2.0], [2.0]])
    covariance = np.array([[0.01**2]])

    def answer(flatness: float) -> Callable[..., list[Prediction]]:
        def evaluate(points: Sequence[Any], phase: str, *args: Any, **kw: Any) -> Any:
            # Predictions that move as the Jacobian says, times ``flatness``, from û = 0.5.
            return [
                Prediction(
                    np.tile(measured + flatness * jacobian[:, 0] * (p[0] - 0.5), (4, 1)),
                    np.ones((4, 2), dtype=bool),
                )
                for p in points
            ]

        return evaluate

    calibrator.evaluate = answer(1.0)  # type: ignore[method-assign]
    kept = calibrator._scan(np.array([0.5]), [0], jacobian, covariance, 0.0)
    assert kept[0, 0] == pytest.approx(covariance[0, 0])
    assert len(calibrator.scan) == 2 and not calibrator.warnings
    calibrator.evaluate = answer(0.5)  # type: ignore[method-assign]
    widened = calibrator._scan(np.array([0.5]), [0], jacobian, covariance, 0.0)
    # Half the slope: a quarter of the curvature, twice the σ.
    assert np.sqrt(widened[0, 0]) == pytest.approx(0.02)
    assert any("σ is widened ×2" in w for w in calibrator.warnings)
