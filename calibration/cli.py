"""The ``agv-twin calibrate`` command: options, files, and how a calibration runs.

    agv-twin calibrate --target FILE --fit NAME[=LO:HI[:log]] [--fit …] [--scenario FILE]
                       [--profile paper|extended] [--budget realistic|ideal] [--seeds N]
                       [--first-seed S] [--laps N] [--out DIR] [--validate FILE …]
                       [--method auto|cobyqa|least-squares|nelder-mead|powell]
                       [--max-evaluations N]
                       [--min-effect X] [--max-correlation X]
                       [--executor processes|dask] [--scheduler ADDRESS] [--jobs J]
                       [--resume] [--no-progress]

It prints the fitted values with their σ and the warnings (also on stderr), writes
``scenario.yaml``, ``calibration.json``, ``report.md`` and the figures into ``--out``
(:mod:`calibration.output`) and returns 0. A bad option, target, scenario or ``--fit`` returns
2 with a message naming the file and line, or the field, and what is wrong; a run that fails
returns 1, an interrupted command 130 (``--resume`` goes on from the runs kept in DIR/runs).
"""

import argparse
import hashlib
import math
import sys
from pathlib import Path
from typing import Any

from calibration.fit import (
    DEFAULT_MAX_CORRELATION,
    DEFAULT_MAX_EVALUATIONS,
    DEFAULT_METHOD,
    DEFAULT_MIN_EFFECT,
    METHODS,
    CalibrationResult,
    Calibrator,
    FitSettings,
)
from calibration.output import SCENARIO_META_KEY, fit_id, scenario_tree, write_all
from calibration.parameters import FitSpec, ParameterError, resolve
from calibration.problem import Problem
from calibration.targets import TargetError, TrajectoryTarget, load_target
from experiments.cli import (
    RUN_FAILURES,
    UsageError,
    non_negative_int,
    positive_int,
    run_failure,
)
from experiments.runner import EXECUTORS, Runner, default_jobs
from experiments.store import RunStore
from twin import BUDGET_NAMES, PROFILE_NAMES, ConfigFileError, TwinConfig
from twin.scenario import build_config, read_tree, scenario_from_tree

DEFAULT_SEEDS = 10
DEFAULT_OUT = "calibration-results"
PROG = "agv-twin calibrate"


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from error
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 1, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from error
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Fit the twin's unknown parameters to a real vehicle's measured figures (a "
        "Table-3-like table) or a logged trajectory, and validate on figures held out.",
    )
    parser.add_argument(
        "--target",
        type=Path,
        required=True,
        metavar="FILE",
        help="what to fit to: a table (CSV, JSON or YAML: path, mode, x_cm, y_cm[, x_sd_cm, "
        "y_sd_cm, runs, stopped]) or a logged trajectory (CSV: t_s,x_m,y_m[,yaw_rad])",
    )
    parser.add_argument(
        "--fit",
        action="append",
        required=True,
        metavar="NAME[=LO:HI[:log]]",
        help="a configuration field to fit, by its dotted name (gyro.turn_on_bias_sigma_dps); "
        "bounds from the field's own limits unless given; repeat for each parameter",
    )
    parser.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="FILE",
        help="the base scenario (JSON or YAML, as agv-twin serve --config takes): what is known "
        "of the vehicle; a trajectory's path, nails and mode come from it",
    )
    parser.add_argument(
        "--validate",
        type=Path,
        action="append",
        default=[],
        metavar="FILE",
        help="a target held out of the fit, predicted and compared in the report (repeatable)",
    )
    parser.add_argument(
        "--profile",
        choices=PROFILE_NAMES,
        default=None,
        help="the improved mode's navigation profile (default: the scenario's, else extended)",
    )
    parser.add_argument(
        "--budget",
        choices=BUDGET_NAMES,
        default=None,
        help="the error budget (default: the scenario's, else realistic)",
    )
    parser.add_argument(
        "--seeds",
        type=positive_int,
        default=DEFAULT_SEEDS,
        metavar="N",
        help=f"seeds per evaluation, the same at every one (default {DEFAULT_SEEDS}; at least 2)",
    )
    parser.add_argument("--first-seed", type=non_negative_int, default=0, metavar="S")
    parser.add_argument(
        "--laps",
        type=positive_int,
        default=1,
        metavar="N",
        help="laps per run of a closed path of a table (default 1, as the paper measured); the "
        "figure is the whole run's",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(DEFAULT_OUT),
        metavar="DIR",
        help=f"where the scenario, JSON, report and figures go (default ./{DEFAULT_OUT}); every "
        "run is kept in DIR/runs",
    )
    parser.add_argument(
        "--method",
        choices=METHODS,
        default=DEFAULT_METHOD,
        help="the optimiser (scipy.optimize): auto (default: cobyqa for a table, least-squares "
        "for a trajectory), cobyqa, least-squares, nelder-mead or powell",
    )
    parser.add_argument(
        "--max-evaluations",
        type=positive_int,
        default=DEFAULT_MAX_EVALUATIONS,
        metavar="N",
        help=f"evaluations the optimiser may make (default {DEFAULT_MAX_EVALUATIONS})",
    )
    parser.add_argument(
        "--min-effect",
        type=_non_negative_float,
        default=DEFAULT_MIN_EFFECT,
        metavar="X",
        help="a parameter must move some predicted number by X σ across its bounds to be "
        f"fitted (default {DEFAULT_MIN_EFFECT:g})",
    )
    parser.add_argument(
        "--max-correlation",
        type=_fraction,
        default=DEFAULT_MAX_CORRELATION,
        metavar="X",
        help=f"|correlation| above which two parameters are said to trade off "
        f"(default {DEFAULT_MAX_CORRELATION:g})",
    )
    parser.add_argument("--executor", choices=EXECUTORS, default="processes")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS")
    parser.add_argument("--jobs", type=positive_int, default=None, metavar="J")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="read the runs already in DIR/runs instead of computing them again",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    return parser


def load_base(file: Path | None) -> tuple[dict[str, Any], str]:
    """The base scenario's configuration tree (its nail CSV inlined), and its name."""
    if file is None:
        return {}, "defaults"
    tree = read_tree(file)
    tree.pop(SCENARIO_META_KEY, None)
    scenario = scenario_from_tree(tree, source=str(file), base_dir=file.parent)
    return dict(scenario.overrides), file.name


def _builder(source: str) -> Any:
    def build(tree: Any) -> TwinConfig:
        return build_config(tree, source=source)

    return build


def _command_line(args: argparse.Namespace) -> str:
    parts = [PROG, f"--target {args.target}"]
    parts += [f"--fit {spec}" for spec in args.fit]
    if args.scenario is not None:
        parts.append(f"--scenario {args.scenario}")
    if args.profile:
        parts.append(f"--profile {args.profile}")
    if args.budget:
        parts.append(f"--budget {args.budget}")
    parts.append(f"--seeds {args.seeds}")
    if args.first_seed:
        parts.append(f"--first-seed {args.first_seed}")
    if args.laps != 1:
        parts.append(f"--laps {args.laps}")
    parts += [f"--validate {v}" for v in args.validate]
    if args.method != DEFAULT_METHOD:
        parts.append(f"--method {args.method}")
    if args.max_evaluations != DEFAULT_MAX_EVALUATIONS:
        parts.append(f"--max-evaluations {args.max_evaluations}")
    return " ".join(parts)


def _digest(file: Path) -> str:
    return hashlib.sha256(file.read_bytes()).hexdigest()


def prepare(args: argparse.Namespace) -> tuple[Problem, list[Problem], dict[str, Any]]:
    """The problem, the validation problems and the fit's identity, from the options."""
    if args.seeds < 2:
        raise UsageError("--seeds: at least 2 (the spread over seeds weighs the residuals)")
    if args.scheduler is not None and args.executor != "dask":
        raise UsageError(
            "--scheduler is the address of a Dask scheduler: it goes with --executor dask"
        )
    if args.executor == "dask":
        from experiments.cluster import require_distributed

        require_distributed()
    base_tree, base_name = load_base(args.scenario)
    if args.profile is not None:
        base_tree["profile"] = args.profile
    if args.budget is not None:
        base_tree["budget"] = args.budget
    build = _builder("calibration")
    build(base_tree)
    target = load_target(args.target)
    validations = [load_target(file) for file in args.validate]
    specs = [FitSpec.parse(text) for text in args.fit]
    names = [s.name for s in specs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise UsageError(f"--fit {repeated[0]}: given more than once")
    parameters = [resolve(spec, base_tree, build) for spec in specs]
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    try:
        problem = Problem(target, parameters, base_tree, seeds, build, args.laps)
        held_out = [Problem(v, parameters, base_tree, seeds, build, args.laps) for v in validations]
    except ValueError as error:
        raise UsageError(f"the target cannot be run on this configuration: {error}") from None
    identity = {
        "target": _digest(args.target),
        "validate": [_digest(f) for f in args.validate],
        "parameters": [p.as_dict() for p in parameters],
        "seeds": list(seeds),
        "laps": args.laps,
        "base": base_tree,
        "method": args.method,
        "max_evaluations": args.max_evaluations,
        "min_effect": args.min_effect,
        "max_correlation": args.max_correlation,
    }
    config = build(base_tree)
    meta = {
        "id": fit_id(identity),
        "name": f"{base_name} fitted to {args.target.name}",
        "command": _command_line(args),
        "base_scenario": None if args.scenario is None else str(args.scenario),
        "profile": config.profile,
        "budget": config.budget,
    }
    if isinstance(target, TrajectoryTarget):
        meta["path"] = config.path.model_dump(mode="json")
        meta["mode"] = config.mode.name
    return problem, held_out, meta


def _print_result(
    result: CalibrationResult, meta: dict[str, Any], files: list[str], out: Path
) -> None:
    kind = "χ²" if result.objective_kind == "chi2" else "RMS position error, cm"
    print(f"calibration {meta['id']}: {meta['name']}")
    print(
        f"objective ({kind}): {result.start_objective:.4g} at the start, "
        f"{result.fitted_objective:.4g} fitted"
    )
    for p in result.parameters:
        if p.identified:
            print(
                f"  {p.name} = {p.value:.6g} ± {p.sigma if p.sigma is not None else math.nan:.2g}"
            )
        else:
            print(f"  {p.name} = {p.value:.6g} (not identified: left at its start value)")
    for validation in result.validations:
        s = validation.summary
        print(
            f"validation on {validation.source}: mean |error| {s['mean_abs_error']:.3g} "
            f"{validation.comparison.observations.unit}, {100 * s['within_2_sigma']:.0f} % "
            "within 2σ"
        )
    for warning in result.warnings:
        print(f"{PROG}: warning: {warning}", file=sys.stderr)
    print(f"{', '.join(files)} are in {out}")


def main(argv: list[str] | None = None) -> int:
    """Run ``agv-twin calibrate`` with ``argv`` (the arguments after ``calibrate``)."""
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exit_:
        return int(exit_.code) if isinstance(exit_.code, int) else 2
    try:
        problem, held_out, meta = prepare(args)
    except (TargetError, ParameterError, ConfigFileError, UsageError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as error:
        print(
            f"{PROG}: --executor dask needs {error.name!r}, which is not installed", file=sys.stderr
        )
        return 2
    store = RunStore(args.out / "runs")
    runner = Runner(
        args.jobs if args.jobs is not None else default_jobs(),
        progress=False,
        executor=args.executor,
        scheduler=args.scheduler,
        store=store,
        resume=args.resume,
    )
    settings = FitSettings(
        method=args.method,
        max_evaluations=args.max_evaluations,
        min_effect=args.min_effect,
        max_correlation=args.max_correlation,
    )
    try:
        with runner:
            calibrator = Calibrator(
                problem, runner, settings, progress=not args.no_progress, validations=held_out
            )
            result = calibrator.run()
        meta = {**meta, "runs_computed": runner.computed, "runs_reused": runner.reused}
        fit = {
            "id": meta["id"],
            "source": args.target.name,
            "parameters": [p.name for p in result.parameters if p.identified],
            "sigma": {
                p.name: p.sigma
                for p in result.parameters
                if p.identified and p.sigma is not None and math.isfinite(p.sigma)
            },
        }
        header = [
            f"Calibration {meta['id']}: {meta['name']}",
            meta["command"],
            "Fitted: "
            + (
                ", ".join(f"{p.name} = {p.value:.6g}" for p in result.parameters if p.identified)
                or "nothing"
            ),
        ]
        header += [
            f"Not identified (left at the base value): {p.name}"
            for p in result.parameters
            if not p.identified
        ]
        header.append(
            "Load it with PUT /api/scenario, agv-twin serve --config, or agv-twin experiment --config."
        )
        base_tree = problem.base_tree
        scenario = scenario_tree(result, base_tree, meta["name"], fit)
        files = write_all(args.out, result, meta, scenario, header)
    except KeyboardInterrupt:
        print(
            f"{PROG}: interrupted; runs: {runner.computed} computed, kept in {store.root}; "
            "--resume goes on from there",
            file=sys.stderr,
        )
        return 130
    except RUN_FAILURES as error:
        print(f"{PROG}: {run_failure(error)}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"{PROG}: cannot write the results: {error}", file=sys.stderr)
        return 1
    _print_result(result, meta, files, args.out)
    print(f"runs: {runner.computed} computed, {runner.reused} read from {store.root}")
    return 0
