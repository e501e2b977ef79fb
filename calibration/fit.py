"""The fit: screening, optimisation, uncertainty, identifiability, validation.

With m(u) the twin's prediction (mean over the common seeds) at the scaled parameters
u ∈ [0, 1]^p (:mod:`calibration.parameters`) and y the target's numbers. A table's numbers
are of the runs that finished their lap or path, on both sides: the target's rows count the
runs that stopped beside them, and the twin's means are over the seeds whose run finished
(:class:`~calibration.problem.Prediction`); the runs that stopped are compared row by row
(:func:`stopped_rows`), not fitted.

1. **Weights.** Each observation's standard error σ_i, from the start point u₀:
   σ_i² = s_i²/n_i + c_ii/N_i, where s_i is the target's spread of one run where it gives one,
   else the twin's own seed-to-seed spread (a measured run is taken to vary as the twin's runs
   do), n_i the runs the measured number is the mean of, c_ii the twin's seed-to-seed variance
   and N_i the seeds its mean is over (the prediction's own error). σ_i is at least
   :data:`SIGMA_FLOOR_FRACTION` of |y_i| and :data:`SIGMA_FLOOR` (cm, or m for a trajectory),
   so that a figure that does not vary over seeds cannot weigh without bound.
2. **Screening** (identifiability, first kind). Each parameter alone is set to its lower and
   its upper bound, the others at u₀ (2p evaluations, run together). Its effect is the largest
   change of a predicted number in units of σ_i. A parameter whose effect is below
   ``min_effect`` does not change the objective within its bounds: it is reported as such,
   left at its start value (the base configuration's) and not fitted, rather than given
   whatever value the optimiser stopped at.
3. **Optimisation** of the objective over the identified parameters:
   a table's χ²(u) = Σ_i ((m_i(u) − y_i)/σ_i)², a trajectory's mean squared position error
   (1/T)·Σ_k |p̄(t_k) − p_k|² (reported as its root, the RMS position error). The optimiser
   (scipy.optimize, :func:`chosen_method`): for a table COBYQA, a derivative-free trust-region
   method on quadratic models of the objective that keeps the bounds exactly; for a trajectory
   the trust-region-reflective least squares on the weighted residuals, its Jacobian by
   forward differences of step :data:`JACOBIAN_STEP` evaluated as one batch; Nelder–Mead and
   Powell on request. See docs/calibration.md for why. The best point evaluated is the result,
   its values rounded to six significant digits as the scenario file writes them.
4. **Uncertainty from the objective's curvature**, as a sandwich (Gauss–Newton) estimate: J the
   Jacobian of m at the result by forward differences of step :data:`JACOBIAN_STEP` (towards the
   interior, one batch of q evaluations; each difference over the seeds finished at both
   points, so that a seed's run stopping at one and not the other does not count as the
   parameters' effect), W the weights (1/σ_i², or 1/T for a trajectory), G = (JᵀWJ)⁻¹JᵀW and
   Cov(u) = G·Σ·Gᵀ with Σ = Σ_meas + Σ_seeds. Σ_seeds is the covariance of the twin's means
   over its N seeds at the result (c_ij·N_ij/(N_i·N_j), N_ij the seeds finished in both: the
   common seeds' own error); Σ_meas the target's means', ρ_ij·s_i·s_j·min(n_i, n_j)/(n_i·n_j),
   with s_i as in 1 and ρ the twin's correlation of one seed's figures (the rows of one
   vehicle, or of the same vehicles, are as correlated as one seed's are; a trajectory: one
   run's). A parameter's σ in its own unit is σ_u·|dθ/du|. The 95 % interval is
   ±t₀.₉₇₅(N − 1)·σ_u mapped through the scale (:func:`interval_factor`: σ rests on a
   covariance over N seeds). The correlation matrix is Cov(u)'s. σ_u also holds the
   optimiser's resolution, its last step size taken as a uniform error (:func:`resolution_u`).
5. **Identifiability, second kind**: two parameters with |correlation| above
   ``max_correlation`` trade off (the target fixes a combination of them, not each); a
   parameter whose σ_u is above :data:`POORLY_DETERMINED_SIGMA_U` is hardly determined. Both are
   warned of, with the numbers.
6. **Validation** on held-out targets: the prediction at the result, with its uncertainty
   σ_pred² = (J_v·Cov(u)·J_vᵀ)_ii + (Σ_seeds)_ii from the same kind of Jacobian on the held-out
   target, against the measured number and its own σ (as in 1), z = (m − y)/√(σ_pred² + σ_y²).

Every evaluation is recorded (phase, values, objective) for the objective's history.
"""

import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
import tqdm
from scipy import optimize, stats

from calibration.parameters import FitParameter, rounded
from calibration.problem import Observations, Prediction, Problem
from calibration.targets import TableTarget
from experiments.runner import Runner

FloatArray = npt.NDArray[np.float64]
#: A point of the search: scaled (u ∈ [0, 1]^p) or in the fields' own units.
Point = Sequence[float] | npt.NDArray[np.float64]

METHODS = ("auto", "cobyqa", "least-squares", "nelder-mead", "powell")
#: ``auto``: COBYQA for a table, least squares for a trajectory (see :func:`chosen_method`).
DEFAULT_METHOD = "auto"
DEFAULT_MAX_EVALUATIONS = 40
#: A parameter must move some predicted number by this many σ across its bounds to be fitted.
DEFAULT_MIN_EFFECT = 1.0
#: |correlation| above which two parameters are said to trade off.
DEFAULT_MAX_CORRELATION = 0.9
#: Forward-difference step of the Jacobian, in scaled units (of each parameter's range).
JACOBIAN_STEP = 0.05
#: The optimiser's first and last step sizes, scaled units.
INITIAL_STEP = 0.2
FINAL_STEP = 0.01
#: The least squares' step tolerance (relative, scaled units): it converges fast enough near
#: the optimum for its resolution to be negligible beside σ.
LEAST_SQUARES_XTOL = 1e-3
#: σ_u above which a parameter is warned of as hardly determined (a quarter of its range).
POORLY_DETERMINED_SIGMA_U = 0.25
#: Smallest σ of an observation: this fraction of its measured value, and this absolute value
#: (in the target's unit: cm for a table, m for a trajectory).
SIGMA_FLOOR_FRACTION = 0.01
SIGMA_FLOOR = {"cm": 0.01, "m": 0.001}
#: The curvature is checked this many σ from the result (:meth:`Calibrator._scan`), and a
#: widening by more than this factor is warned of.
SCAN_SIGMAS = 2.0
SCAN_WARN_FACTOR = 1.5
#: Leaving one seed out moves a parameter's Jacobian column by more than this (relative,
#: weighted norm): its effect rests on few vehicles. Where every seed's figures move alike the
#: column moves by about 1/(N − 1) (11 % for 10 seeds, 20 % for 6).
ONE_SEED_LEVERAGE = 0.5
#: Below this p of Fisher's exact test the twin's runs and the target's stop differently often.
STOPPED_P_VALUE = 0.05


@dataclass(frozen=True)
class FitSettings:
    method: str = DEFAULT_METHOD
    max_evaluations: int = DEFAULT_MAX_EVALUATIONS
    min_effect: float = DEFAULT_MIN_EFFECT
    max_correlation: float = DEFAULT_MAX_CORRELATION

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "max_evaluations": self.max_evaluations,
            "min_effect_sigma": self.min_effect,
            "max_correlation": self.max_correlation,
            "jacobian_step": JACOBIAN_STEP,
            "initial_step": INITIAL_STEP,
            "final_step": FINAL_STEP,
        }


@dataclass
class ParameterResult:
    parameter: FitParameter
    effect_sigma: float
    identified: bool
    value: float
    u: float
    sigma: float | None = None
    sigma_u: float | None = None
    interval: tuple[float, float] | None = None
    at_bound: bool = False

    @property
    def name(self) -> str:
        return self.parameter.name

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.parameter.as_dict(),
            "identified": self.identified,
            "effect_sigma": self.effect_sigma,
            "value": self.value,
            "sigma": self.sigma,
            "sigma_scaled": self.sigma_u,
            "interval_95": list(self.interval) if self.interval else None,
            "at_bound": self.at_bound,
        }


@dataclass
class Comparison:
    """Measured against predicted, observation by observation (a fit's or a validation's)."""

    observations: Observations
    predicted: FloatArray
    predicted_sd_seeds: FloatArray
    sigma_measured: FloatArray
    sigma_predicted: FloatArray
    start: FloatArray | None = None

    @property
    def residual(self) -> FloatArray:
        return self.predicted - self.observations.measured

    @property
    def z(self) -> FloatArray:
        total = np.sqrt(self.sigma_measured**2 + self.sigma_predicted**2)
        safe = np.where(total > 0.0, total, 1.0)
        return np.asarray(np.where(total > 0.0, self.residual / safe, 0.0), dtype=float)

    def rows(self) -> list[dict[str, Any]]:
        obs = self.observations
        rows = []
        for i, label in enumerate(obs.labels):
            row: dict[str, Any] = {
                "label": label,
                "unit": obs.unit,
                "measured": float(obs.measured[i]),
                "sigma_measured": float(self.sigma_measured[i]),
                "predicted": float(self.predicted[i]),
                "sigma_predicted": float(self.sigma_predicted[i]),
                "sd_over_seeds": float(self.predicted_sd_seeds[i]),
                "residual": float(self.residual[i]),
                "z": float(self.z[i]),
            }
            if self.start is not None:
                row["start"] = float(self.start[i])
            rows.append(row)
        return rows


@dataclass
class Validation:
    source: str
    comparison: Comparison
    summary: dict[str, float]
    #: Runs that stopped, row by row, the target's against the twin's (:func:`stopped_rows`).
    stopped: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class CalibrationResult:
    problem: Problem
    settings: FitSettings
    parameters: list[ParameterResult]
    sigma: FloatArray
    objective_kind: str
    start_objective: float
    fitted_objective: float
    comparison: Comparison
    covariance_u: FloatArray | None
    correlation: FloatArray | None
    identified_names: list[str]
    warnings: list[str]
    history: list[dict[str, Any]]
    optimiser: dict[str, Any]
    #: Runs at the result that stopped, row by row, the target's against the twin's.
    stopped: list[dict[str, Any]] = field(default_factory=list)
    #: Cov(u)'s parts (scaled units): the target's means', the fit seeds' (linear, jackknife).
    uncertainty_parts: dict[str, Any] = field(default_factory=dict)
    validations: list[Validation] = field(default_factory=list)

    def values(self) -> dict[str, float]:
        return {p.name: p.value for p in self.parameters}


def chosen_method(method: str, problem: Problem) -> str:
    """The optimiser ``auto`` stands for: COBYQA on a table's few numbers, the trust-region
    least squares on a trajectory's hundreds of residuals (which a method that sees only their
    sum of squares cannot use)."""
    if method != "auto":
        return method
    return "cobyqa" if isinstance(problem.target, TableTarget) else "least-squares"


def interval_factor(seeds: int) -> float:
    """The 95 % interval's half-width in σ: Student's t₀.₉₇₅ with N − 1 degrees of freedom,
    as σ rests on a covariance over N seeds (2.26 for 10 seeds, 2.78 for 5)."""
    return float(stats.t.ppf(0.975, max(seeds - 1, 1)))


def resolution_u(method: str) -> float:
    """The optimiser's resolution in scaled units, as a standard deviation: its last step
    taken as a uniform error (FINAL_STEP/√3; the least squares' is negligible)."""
    step = LEAST_SQUARES_XTOL if method == "least-squares" else FINAL_STEP
    return step / math.sqrt(3.0)


def display_objective(problem: Problem, value: float) -> float:
    """The objective as reported: χ² for a table, the RMS position error in cm for a log."""
    if isinstance(problem.target, TableTarget):
        return value
    return 100.0 * math.sqrt(max(value, 0.0))


def objective_kind(problem: Problem) -> str:
    return "chi2" if isinstance(problem.target, TableTarget) else "rms_position_error_cm"


def observation_sigma(obs: Observations, prediction: Prediction) -> FloatArray:
    """σ_i of each observation (see the module's docstring, 1)."""
    variance = prediction.sd**2
    one_run = np.where(np.isnan(obs.given_sd), variance, obs.given_sd**2)
    sigma = np.sqrt(one_run / obs.runs + np.diag(prediction.mean_covariance))
    floor = np.maximum(SIGMA_FLOOR_FRACTION * np.abs(obs.measured), SIGMA_FLOOR[obs.unit])
    return np.asarray(np.maximum(sigma, floor), dtype=float)


def measurement_covariance(obs: Observations, prediction: Prediction) -> FloatArray:
    """Σ_meas, the covariance of the target's means: each number's spread of one run (the
    target's where it gives one, else the twin's), correlated as the twin's figures of one seed
    are (the rows of one vehicle, or of the same vehicles), over the runs the means are of:
    Σ_ij = ρ_ij·s_i·s_j·min(n_i, n_j)/(n_i·n_j), the runs of the smaller count being among the
    other's."""
    twin_sd = prediction.sd
    sd = np.where(np.isnan(obs.given_sd), twin_sd, obs.given_sd)
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = prediction.covariance / np.outer(twin_sd, twin_sd)
    correlation = np.where(np.isfinite(correlation), np.clip(correlation, -1.0, 1.0), 0.0)
    np.fill_diagonal(correlation, 1.0)
    runs = obs.runs
    shared = np.minimum.outer(runs, runs) / np.outer(runs, runs)
    return np.asarray(correlation * np.outer(sd, sd) * shared, dtype=float)


def stopped_rows(problem: Problem, prediction: Prediction) -> list[dict[str, Any]]:
    """A table's runs that stopped before the end of their lap or path, row by row: the
    target's (``stopped`` of ``runs``) against the twin's at the same parameters (of its N
    seeds), with the two-sided p of Fisher's exact test that both stop alike (1 where neither
    stops). Empty for a trajectory."""
    target = problem.target
    if not isinstance(target, TableTarget):
        return []
    seeds = len(problem.seeds)
    rows = []
    for row, predicted in zip(target.rows, prediction.stopped_per_row, strict=True):
        table = [[row.stopped, row.runs - row.stopped], [predicted, seeds - predicted]]
        p_value = 1.0 if row.stopped + predicted == 0 else float(stats.fisher_exact(table)[1])
        rows.append(
            {
                "label": f"{row.path} {row.mode}",
                "runs": row.runs,
                "stopped": row.stopped,
                "seeds": seeds,
                "predicted_stopped": predicted,
                "p_value": p_value,
            }
        )
    return rows


class Calibrator:
    """Runs a calibration problem on a runner, recording every evaluation."""

    def __init__(
        self,
        problem: Problem,
        runner: Runner,
        settings: FitSettings,
        *,
        progress: bool = True,
        validations: Sequence[Problem] = (),
    ) -> None:
        self.problem = problem
        self.runner = runner
        self.settings = settings
        self.validations = list(validations)
        self.history: list[dict[str, Any]] = []
        self.warnings: list[str] = []
        self._weights: FloatArray | None = None
        #: Cov(u)'s parts at the result: the target's means', the seeds' (linear, jackknife).
        self.uncertainty_parts: dict[str, Any] = {}
        #: The scan of the curvature at ±SCAN_SIGMAS·σ: parameter, value, objective, rises.
        self.scan: list[dict[str, Any]] = []
        #: Per seed left out (rows) and fitted parameter: how much the Jacobian's column moves.
        self._leverage: FloatArray | None = None
        self._memo: dict[tuple[int, tuple[float, ...]], Prediction] = {}
        p = len(problem.parameters)
        total = 1 + 2 * p + settings.max_evaluations + p + 1 + 2 * p
        total += sum(1 + p for _ in self.validations)
        self._bar = tqdm.tqdm(
            total=total,
            desc="calibrate",
            unit="evaluation",
            file=sys.stderr,
            disable=not progress,
            dynamic_ncols=True,
        )
        self._best = math.inf

    # --- evaluations ------------------------------------------------------------------------

    def _values(self, u: Point) -> list[float]:
        return [p.value(float(x)) for p, x in zip(self.problem.parameters, u, strict=True)]

    def objective(self, prediction: Prediction, problem: Problem | None = None) -> float:
        problem = problem or self.problem
        residual = prediction.mean - problem.observations.measured
        if isinstance(problem.target, TableTarget):
            assert self._weights is not None
            return float(np.sum(self._weights * residual**2))
        return float(2.0 * np.mean(residual**2))

    def evaluate(
        self,
        points: Sequence[Point],
        phase: str,
        problem: Problem | None = None,
        *,
        values: bool = False,
    ) -> list[Prediction]:
        """Predictions at scaled points (``values``: points in the fields' own units). A point
        evaluated before is answered from memory and not recorded again."""
        problem = problem or self.problem
        physical = [list(map(float, pt)) if values else self._values(pt) for pt in points]
        keys = [(id(problem), tuple(point)) for point in physical]
        new = [i for i, key in enumerate(keys) if key not in self._memo]
        new = [i for n, i in enumerate(new) if keys[i] not in [keys[j] for j in new[:n]]]
        predictions = problem.evaluate(self.runner, [physical[i] for i in new])
        for i, prediction in zip(new, predictions, strict=True):
            self._memo[keys[i]] = prediction
            entry: dict[str, Any] = {
                "evaluation": len(self.history) + 1,
                "phase": phase,
                "values": {p.name: v for p, v in zip(problem.parameters, physical[i], strict=True)},
                "incomplete_runs": prediction.incomplete,
                "objective": None,
            }
            weighed = self._weights is not None or not isinstance(problem.target, TableTarget)
            if problem is self.problem and weighed:
                entry["objective"] = display_objective(problem, self.objective(prediction))
                if phase == "fit":
                    self._best = min(self._best, entry["objective"])
                    self._bar.set_postfix_str(f"best {self._best:.4g}")
            self.history.append(entry)
            self._bar.update()
        return [self._memo[key] for key in keys]

    # --- the steps --------------------------------------------------------------------------

    def run(self) -> CalibrationResult:
        try:
            return self._run()
        finally:
            self._bar.close()

    def _run(self) -> CalibrationResult:
        problem = self.problem
        params = list(problem.parameters)
        p = len(params)
        n_seeds = len(problem.seeds)
        obs = problem.observations
        u0 = np.asarray([q.unit(q.start) for q in params], dtype=float)
        points = [u0.copy()]
        for j in range(p):
            for end in (0.0, 1.0):
                point = u0.copy()
                point[j] = end
                points.append(point)
        start_prediction, *screen = self.evaluate(points[:1], "start") + self.evaluate(
            points[1:], "screen"
        )
        sigma = observation_sigma(obs, start_prediction)
        if isinstance(problem.target, TableTarget):
            self._weights = 1.0 / sigma**2
        for entry, prediction in zip(self.history, [start_prediction, *screen], strict=True):
            entry["objective"] = display_objective(problem, self.objective(prediction))
        start_objective = self.objective(start_prediction)

        effects = []
        for j in range(p):
            change = max(
                float(np.max(np.abs(screen[2 * j + k].mean - start_prediction.mean) / sigma))
                for k in (0, 1)
            )
            effects.append(change)
        identified = [j for j in range(p) if effects[j] >= self.settings.min_effect]
        for j in range(p):
            if j not in identified:
                q = params[j]
                self.warnings.append(
                    f"{q.name} does not change the objective within its bounds "
                    f"[{q.low:g}, {q.high:g}]: moved from one bound to the other it changes no "
                    f"predicted number by more than {effects[j]:.2f} σ (at least "
                    f"{self.settings.min_effect:g} σ is needed); it is left at its start value "
                    f"{q.start:g} and not fitted"
                )

        u_best = u0.copy()
        optimiser: dict[str, Any] = {
            "method": chosen_method(self.settings.method, problem),
            "fitted": [],
            "evaluations": 0,
        }
        if identified:
            u_best, optimiser = self._optimise(u0, identified)
        values = [rounded(v) for v in self._values(u_best)]
        values = [min(max(v, q.low), q.high) for v, q in zip(values, params, strict=True)]
        u_hat = np.asarray([q.unit(v) for q, v in zip(params, values, strict=True)])
        steps = {
            j: (JACOBIAN_STEP if u_hat[j] + JACOBIAN_STEP <= 1.0 else -JACOBIAN_STEP)
            for j in identified
        }
        jac_points = [u_hat.copy()]
        for j in identified:
            point = u_hat.copy()
            point[j] += steps[j]
            jac_points.append(point)
        before = len(self.history)
        fitted_prediction, *shifted = self.evaluate(jac_points, "jacobian")
        fitted_values = dict(zip([q.name for q in params], self._values(u_hat), strict=True))
        for entry in self.history[before:]:
            if entry["values"] == fitted_values:
                entry["phase"] = "fitted"
        fitted_objective = self.objective(fitted_prediction)
        stopped = self._stopped(fitted_prediction, problem, "the fit")

        jacobian = np.zeros((obs.measured.size, len(identified)))
        for column, (j, prediction) in enumerate(zip(identified, shifted, strict=True)):
            jacobian[:, column] = fitted_prediction.paired_difference(prediction) / steps[j]
        covariance_u, correlation = self._uncertainty(
            jacobian,
            fitted_prediction,
            shifted,
            [steps[j] for j in identified],
            u_hat[identified],
        )
        if covariance_u is not None:
            covariance_u = self._scan(u_hat, identified, jacobian, covariance_u, fitted_objective)
        if identified and n_seeds < len(identified) + 2:
            self.warnings.append(
                f"{n_seeds} seeds for {len(identified)} fitted "
                f"parameter{'' if len(identified) == 1 else 's'}: the seed-to-seed "
                "covariance behind the uncertainties has rank at most "
                f"{n_seeds - 1}, so σ is a rough estimate and the correlations are not to be "
                f"trusted (use at least {len(identified) + 2} seeds, 10 or more for σ)"
            )

        results = []
        for j, q in enumerate(params):
            fitted_parameter = ParameterResult(
                parameter=q,
                effect_sigma=effects[j],
                identified=j in identified,
                value=values[j] if j in identified else q.start,
                u=float(u_hat[j]) if j in identified else float(u0[j]),
            )
            if j in identified and covariance_u is not None:
                k = identified.index(j)
                # The optimiser's resolution, its last step as a uniform error, beside the data's.
                resolution = resolution_u(optimiser["method"])
                sigma_u = float(math.sqrt(max(covariance_u[k, k], 0.0) + resolution**2))
                fitted_parameter.sigma_u = sigma_u
                fitted_parameter.sigma = sigma_u * abs(q.slope(fitted_parameter.u))
                half = interval_factor(n_seeds) * sigma_u
                fitted_parameter.interval = (
                    q.value(fitted_parameter.u - half),
                    q.value(fitted_parameter.u + half),
                )
                fitted_parameter.at_bound = (
                    fitted_parameter.u <= 1e-9 or fitted_parameter.u >= 1 - 1e-9
                )
            results.append(fitted_parameter)
        self._identifiability_warnings(results, identified, jacobian, correlation, sigma)

        comparison = Comparison(
            observations=obs,
            predicted=fitted_prediction.mean,
            predicted_sd_seeds=fitted_prediction.sd,
            sigma_measured=np.sqrt(np.diag(measurement_covariance(obs, fitted_prediction))),
            sigma_predicted=self._prediction_sigma(jacobian, covariance_u, fitted_prediction),
            start=start_prediction.mean,
        )
        result = CalibrationResult(
            problem=problem,
            settings=self.settings,
            parameters=results,
            sigma=sigma,
            objective_kind=objective_kind(problem),
            start_objective=display_objective(problem, start_objective),
            fitted_objective=display_objective(problem, fitted_objective),
            comparison=comparison,
            covariance_u=covariance_u,
            correlation=correlation,
            identified_names=[params[j].name for j in identified],
            warnings=self.warnings,
            history=self.history,
            optimiser=optimiser,
            stopped=stopped,
            uncertainty_parts={**self.uncertainty_parts, "scan": self.scan},
        )
        for validation in self.validations:
            result.validations.append(
                self._validate(validation, values, identified, steps, covariance_u)
            )
        return result

    def _optimise(self, u0: FloatArray, identified: list[int]) -> tuple[FloatArray, dict[str, Any]]:
        """The best point the optimiser evaluated, over the identified parameters."""
        settings = self.settings
        best: dict[str, Any] = {"value": math.inf, "u": u0.copy()}

        def full(v: Point) -> FloatArray:
            u = u0.copy()
            for k, j in enumerate(identified):
                u[j] = min(max(float(v[k]), 0.0), 1.0)
            return u

        def objective(v: npt.NDArray[np.float64]) -> float:
            u = full(v)
            (prediction,) = self.evaluate([u], "fit")
            value = self.objective(prediction)
            if value < best["value"]:
                best.update(value=value, u=u)
            return value

        obs = self.problem.observations
        if isinstance(self.problem.target, TableTarget):
            assert self._weights is not None
            root_weights = np.sqrt(self._weights)
        else:
            root_weights = np.full(obs.measured.size, math.sqrt(2.0 / obs.measured.size))

        def residuals(v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            u = full(v)
            (prediction,) = self.evaluate([u], "fit")
            value = self.objective(prediction)
            if value < best["value"]:
                best.update(value=value, u=u)
            return np.asarray(root_weights * (prediction.mean - obs.measured), dtype=float)

        def jacobian(v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
            u = full(v)
            steps = [
                JACOBIAN_STEP if u[j] + JACOBIAN_STEP <= 1.0 else -JACOBIAN_STEP for j in identified
            ]
            points = [u]
            for j, step in zip(identified, steps, strict=True):
                point = u.copy()
                point[j] += step
                points.append(point)
            at, *shifted = self.evaluate(points, "fit")
            columns = [
                at.paired_difference(p) / step for p, step in zip(shifted, steps, strict=True)
            ]
            return np.asarray(root_weights[:, None] * np.stack(columns, axis=1), dtype=float)

        v0 = u0[identified]
        bounds = optimize.Bounds(np.zeros(len(identified)), np.ones(len(identified)))
        method = chosen_method(settings.method, self.problem)
        first = len(self.history)
        options: dict[str, Any]
        if method == "least-squares":
            answer = optimize.least_squares(
                residuals,
                v0,
                jac=jacobian,
                bounds=(np.zeros(len(identified)), np.ones(len(identified))),
                method="trf",
                xtol=LEAST_SQUARES_XTOL,
                ftol=1e-4,
                max_nfev=settings.max_evaluations,
            )
        elif method == "cobyqa":
            options = {
                "initial_tr_radius": INITIAL_STEP,
                "final_tr_radius": FINAL_STEP,
                "maxfev": settings.max_evaluations,
            }
            answer = optimize.minimize(
                objective, v0, method="COBYQA", bounds=bounds, options=options
            )
        elif method == "nelder-mead":
            simplex = [v0]
            for k in range(len(identified)):
                vertex = v0.copy()
                vertex[k] += INITIAL_STEP if vertex[k] + INITIAL_STEP <= 1.0 else -INITIAL_STEP
                simplex.append(vertex)
            options = {
                "initial_simplex": np.asarray(simplex),
                "xatol": FINAL_STEP,
                "fatol": 1e-3,
                "maxfev": settings.max_evaluations,
            }
            answer = optimize.minimize(
                objective, v0, method="Nelder-Mead", bounds=bounds, options=options
            )
        else:
            options = {"xtol": FINAL_STEP, "ftol": 1e-3, "maxfev": settings.max_evaluations}
            answer = optimize.minimize(
                objective, v0, method="Powell", bounds=bounds, options=options
            )
        evaluations = len(self.history) - first
        info = {
            "method": method,
            "library": "scipy.optimize."
            + ("least_squares" if method == "least-squares" else "minimize"),
            "fitted": [self.problem.parameters[j].name for j in identified],
            "evaluations": evaluations,
            "converged": bool(answer.success),
            "message": str(answer.message),
        }
        if not answer.success:
            self.warnings.append(
                f"the optimiser stopped before converging ({answer.message}); the best point "
                f"of its {evaluations} evaluations is taken: raise --max-evaluations to go on"
            )
        return np.asarray(best["u"], dtype=float), info

    def _uncertainty(
        self,
        jacobian: FloatArray,
        prediction: Prediction,
        shifted: Sequence[Prediction],
        steps: Sequence[float],
        u_hat: FloatArray,
    ) -> tuple[FloatArray | None, FloatArray | None]:
        """Cov(u) and the correlation matrix of the identified parameters (step 4)."""
        problem = self.problem
        obs = problem.observations
        q = jacobian.shape[1]
        if q == 0:
            return None, None
        weights = self._objective_weights()
        weighted = jacobian * weights[:, None]
        curvature = jacobian.T @ weighted
        gain = np.linalg.pinv(curvature) @ weighted.T
        target_part = gain @ measurement_covariance(obs, prediction) @ gain.T
        linear_seeds = gain @ prediction.mean_covariance @ gain.T
        jackknife = self._seed_jackknife(prediction, shifted, steps, u_hat, weights)
        seeds_part = linear_seeds if jackknife is None else jackknife
        covariance = target_part + seeds_part
        self.uncertainty_parts = {
            "target": target_part.tolist(),
            "seeds_linear": linear_seeds.tolist(),
            "seeds_jackknife": None if jackknife is None else jackknife.tolist(),
            "jacobian_leverage_per_seed": None
            if self._leverage is None
            else self._leverage.tolist(),
        }
        sd = np.sqrt(np.clip(np.diag(covariance), 0.0, None))
        with np.errstate(invalid="ignore", divide="ignore"):
            correlation = covariance / np.outer(sd, sd)
        correlation = np.where(np.isfinite(correlation), correlation, 0.0)
        np.fill_diagonal(correlation, 1.0)
        if np.linalg.matrix_rank(curvature) < q:
            self.warnings.append(
                "the predicted numbers do not determine every fitted parameter at the result "
                "(the curvature of the objective is singular there): see the correlations"
            )
        return np.asarray(covariance, dtype=float), np.asarray(correlation, dtype=float)

    def _scan(
        self,
        u_hat: FloatArray,
        identified: list[int],
        jacobian: FloatArray,
        covariance_u: FloatArray,
        fitted_objective: float,
    ) -> FloatArray:
        """The curvature checked at the scale of the uncertainty (step 4b): each fitted
        parameter alone at û ± :data:`SCAN_SIGMAS`·σ_u (2q evaluations, run together). The
        Gauss–Newton model expects the objective to rise there by δ²·(JᵀWJ)_jj. The parabola
        through the result and the two points curves ρ times as much (ρ the mean of the two
        sides' rise over the expected one); where ρ < 1 (the objective is rough or flat beyond
        the forward difference's 5 % step, as when a parameter acts through a few vehicles near
        losing their line) σ_u is widened by 1/√ρ, to at most half the range (ρ ≤ 0: no
        curvature at all); where ρ ≥ 1, σ_u is kept. A scan point below the result is warned
        of. The covariance's rows and columns are scaled alike, so the correlations stay."""
        weights = self._objective_weights()
        curvature = np.einsum("ij,i,ij->j", jacobian, weights, jacobian)
        sigma_u = np.sqrt(np.clip(np.diag(covariance_u), 0.0, None))
        points: list[FloatArray] = []
        sides: list[tuple[int, float]] = []
        for k, j in enumerate(identified):
            for sign in (-1.0, 1.0):
                point = u_hat.copy()
                point[j] = min(max(u_hat[j] + sign * SCAN_SIGMAS * sigma_u[k], 0.0), 1.0)
                distance = abs(point[j] - u_hat[j])
                if distance > 1e-9:
                    points.append(point)
                    sides.append((k, distance))
        predictions = self.evaluate(points, "scan") if points else []
        ratio_sums = np.zeros(len(identified))
        ratio_counts = np.zeros(len(identified))
        lower = [False] * len(identified)
        self.scan = []
        for (k, distance), point, prediction in zip(sides, points, predictions, strict=True):
            rise = self.objective(prediction) - fitted_objective
            expected = distance**2 * curvature[k]
            if expected > 0.0:
                ratio_sums[k] += rise / expected
                ratio_counts[k] += 1
            lower[k] = lower[k] or rise < 0.0
            self.scan.append(
                {
                    "parameter": self.problem.parameters[identified[k]].name,
                    "value": self.problem.parameters[identified[k]].value(
                        float(point[identified[k]])
                    ),
                    "objective": display_objective(self.problem, self.objective(prediction)),
                    "rise": rise,
                    "expected_rise": expected,
                }
            )
        factors = np.ones(len(identified))
        for k, j in enumerate(identified):
            name = self.problem.parameters[j].name
            if lower[k]:
                self.warnings.append(
                    f"{name}: {SCAN_SIGMAS:g}σ from the result the objective is lower than at "
                    "the result (the objective is rough, with other minima as deep, and the "
                    "optimiser stopped in one of them): refit on other seeds, or with more"
                )
            if not ratio_counts[k] or sigma_u[k] <= 0.0:
                continue
            # The parabola through the result and the scan's points, against the model's.
            ratio = ratio_sums[k] / ratio_counts[k]
            if ratio >= 1.0:
                continue
            widest = 0.5 / sigma_u[k]
            factors[k] = widest if ratio <= 0.0 else min(1.0 / math.sqrt(ratio), widest)
            if factors[k] > SCAN_WARN_FACTOR:
                self.warnings.append(
                    f"{name}: over ±{SCAN_SIGMAS:g}σ the objective curves "
                    f"{100 * max(ratio, 0.0):.0f} % as much as its curvature at the result "
                    f"says (rough or flat beyond the Jacobian's step): σ is widened "
                    f"×{factors[k]:.2g}"
                )
        return np.asarray(covariance_u * np.outer(factors, factors), dtype=float)

    def _objective_weights(self) -> FloatArray:
        obs = self.problem.observations
        if isinstance(self.problem.target, TableTarget):
            assert self._weights is not None
            return self._weights
        return np.full(obs.measured.size, 2.0 / obs.measured.size)

    def _seed_jackknife(
        self,
        prediction: Prediction,
        shifted: Sequence[Prediction],
        steps: Sequence[float],
        u_hat: FloatArray,
        weights: FloatArray,
    ) -> FloatArray | None:
        """The fit seeds' share of Cov(u), by the jackknife over the seeds: with seed s left
        out, the Gauss–Newton step from the result, Δ_s = (J_sᵀWJ_s)⁻¹J_sᵀW(y − m_s), m_s and
        J_s the prediction and the Jacobian over the other seeds (from the runs already made;
        the step kept within the bounds), and Cov = (N − 1)/N·Σ_s (Δ_s − Δ̄)(Δ_s − Δ̄)ᵀ. Where
        the figures are linear in the parameters this is G·(C/N)·Gᵀ; where one seed's figures
        turn sharply (a vehicle near losing its line), it is what leaving that vehicle out
        does to the fit, which C/N at one point does not see. None below 3 seeds."""
        n = prediction.per_seed.shape[0]
        if n < 3:
            return None
        measured = self.problem.observations.measured

        def without(p: Prediction, s: int) -> Prediction:
            keep = np.arange(n) != s
            return Prediction(p.per_seed[keep], None if p.completed is None else p.completed[keep])

        full = np.stack(
            [prediction.paired_difference(o) / h for o, h in zip(shifted, steps, strict=True)],
            axis=1,
        )
        root = np.sqrt(weights)[:, None]
        norm = np.linalg.norm(root * full, axis=0)
        deltas = []
        leverage = np.zeros((n, len(steps)))
        for s in range(n):
            at = without(prediction, s)
            columns = [
                at.paired_difference(without(other, s)) / step
                for other, step in zip(shifted, steps, strict=True)
            ]
            jacobian = np.stack(columns, axis=1)
            with np.errstate(invalid="ignore", divide="ignore"):
                leverage[s] = np.linalg.norm(root * (jacobian - full), axis=0) / norm
            weighted = jacobian * weights[:, None]
            step = np.linalg.pinv(jacobian.T @ weighted) @ weighted.T @ (measured - at.mean)
            deltas.append(np.clip(u_hat + step, 0.0, 1.0) - u_hat)
        self._leverage = np.where(np.isfinite(leverage), leverage, 0.0)
        spread = np.asarray(deltas) - np.mean(deltas, axis=0)
        return np.asarray((n - 1) / n * spread.T @ spread, dtype=float)

    def _prediction_sigma(
        self, jacobian: FloatArray, covariance_u: FloatArray | None, prediction: Prediction
    ) -> FloatArray:
        variance = np.diag(prediction.mean_covariance)
        if covariance_u is not None and jacobian.shape[1]:
            variance = variance + np.einsum("ij,jk,ik->i", jacobian, covariance_u, jacobian)
        return np.asarray(np.sqrt(np.clip(variance, 0.0, None)), dtype=float)

    def _identifiability_warnings(
        self,
        results: list[ParameterResult],
        identified: list[int],
        jacobian: FloatArray,
        correlation: FloatArray | None,
        sigma: FloatArray,
    ) -> None:
        names = [results[j].name for j in identified]
        if correlation is not None:
            for a in range(len(identified)):
                for b in range(a + 1, len(identified)):
                    rho = float(correlation[a, b])
                    if abs(rho) > self.settings.max_correlation:
                        self.warnings.append(
                            f"{names[a]} and {names[b]} trade off (correlation {rho:+.2f}, above "
                            f"±{self.settings.max_correlation:g}): the target fixes a combination "
                            "of them, not each; their values are one point of a ridge, read "
                            "them with their σ"
                        )
        for k, j in enumerate(identified):
            result = results[j]
            local = float(np.max(np.abs(jacobian[:, k]) / sigma)) if jacobian.size else 0.0
            if result.sigma_u is not None and result.sigma_u > POORLY_DETERMINED_SIGMA_U:
                self.warnings.append(
                    f"{result.name} is hardly determined: σ = {result.sigma:.3g} is "
                    f"{100 * result.sigma_u:.0f} % of its range"
                )
            elif local * JACOBIAN_STEP < 1e-6:
                self.warnings.append(
                    f"{result.name} has no effect near the result (its bounds' effect was "
                    f"{result.effect_sigma:.2f} σ): its uncertainty is not known"
                )
            if self._leverage is not None and self._leverage[:, k].max() > ONE_SEED_LEVERAGE:
                worst = int(np.argmax(self._leverage[:, k]))
                self.warnings.append(
                    f"{result.name}'s effect on the predictions rests on few vehicles: without "
                    f"seed {self.problem.seeds[worst]} its Jacobian moves by "
                    f"{100 * self._leverage[worst, k]:.0f} %; its figures move with the "
                    "parameter on some vehicles far more than on others (one near losing its "
                    "line, or one whose draw dominates), so the objective is rough in it and σ "
                    "rests on those few"
                )

    def _stopped(self, prediction: Prediction, problem: Problem, what: str) -> list[dict[str, Any]]:
        """The runs at the result that did not finish, row by row against the target's; warned
        of when any did, and when the twin's and the target's differ (Fisher p < 0.05)."""
        rows = stopped_rows(problem, prediction)
        if prediction.incomplete:
            runs = prediction.per_seed.shape[0] * prediction.per_seed.shape[1] // 2
            self.warnings.append(
                f"{prediction.incomplete} of {runs} runs of {what} at the result did not finish "
                "their lap or path in time (the vehicle lost its line and stopped, or stalled): "
                "their figures are left out of their rows' means, as a table's are of the runs "
                "that finished"
                + (
                    f"; {prediction.all_incomplete} predicted numbers have no finished run and "
                    "are those of vehicles that stopped"
                    if prediction.all_incomplete
                    else ""
                )
            )
        for row in rows:
            if row["p_value"] < STOPPED_P_VALUE:
                self.warnings.append(
                    f"{row['label']} ({what}): {row['predicted_stopped']} of the twin's "
                    f"{row['seeds']} runs stop before the end, {row['stopped']} of the target's "
                    f"{row['runs']} (Fisher p = {row['p_value']:.2g}): the fitted twin and the "
                    "vehicle do not lose their line alike"
                )
        return rows

    def _validate(
        self,
        problem: Problem,
        values: Sequence[float],
        identified: list[int],
        steps: dict[int, float],
        covariance_u: FloatArray | None,
    ) -> Validation:
        params = list(problem.parameters)
        points = [list(values)]
        for j in identified:
            u = params[j].unit(values[j]) + steps[j]
            shifted = list(values)
            shifted[j] = params[j].value(u)
            points.append(shifted)
        source = str(problem.target.source)
        fitted, *shifted_predictions = self.evaluate(
            points, f"validate {source}", problem, values=True
        )
        jacobian = np.zeros((problem.observations.measured.size, len(identified)))
        for column, (j, prediction) in enumerate(zip(identified, shifted_predictions, strict=True)):
            du = params[j].unit(points[column + 1][j]) - params[j].unit(values[j])
            jacobian[:, column] = fitted.paired_difference(prediction) / (du if du else steps[j])
        obs = problem.observations
        variance = np.diag(fitted.mean_covariance)
        if covariance_u is not None and jacobian.shape[1]:
            variance = variance + np.einsum("ij,jk,ik->i", jacobian, covariance_u, jacobian)
        comparison = Comparison(
            observations=obs,
            predicted=fitted.mean,
            predicted_sd_seeds=fitted.sd,
            sigma_measured=np.sqrt(np.diag(measurement_covariance(obs, fitted))),
            sigma_predicted=np.sqrt(np.clip(variance, 0.0, None)),
        )
        stopped = self._stopped(fitted, problem, f"the validation on {source}")
        residual = comparison.residual
        summary = {
            "incomplete_runs": float(fitted.incomplete),
            "mean_abs_error": float(np.mean(np.abs(residual))),
            "rms_error": float(np.sqrt(np.mean(residual**2))),
            "mean_abs_relative_error": float(
                np.mean(np.abs(residual) / np.maximum(np.abs(obs.measured), 1e-12))
            ),
            "within_2_sigma": float(np.mean(np.abs(comparison.z) <= 2.0)),
        }
        return Validation(source=source, comparison=comparison, summary=summary, stopped=stopped)
