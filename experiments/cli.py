"""The ``agv-twin experiment`` command: sub-commands, options, and how they run.

Each sub-command takes ``--seeds N`` (seeds ``--first-seed`` … ``--first-seed + N − 1``),
``--out DIR``, ``--config FILE`` and ``--jobs J``; it prints its tables, writes its JSON,
Markdown and PNG files into DIR, and returns 0. A bad option or configuration file returns 2
with a message naming what is wrong; a run that fails returns 1, an interrupted command 130.

Where the runs are computed: ``--executor processes`` (the default, a process pool of ``--jobs``
processes) or ``--executor dask`` (a Dask cluster: the scheduler at ``--scheduler ADDRESS``, or
a local cluster of ``--jobs`` workers). Every finished run is written to ``DIR/runs`` as it
completes (:mod:`experiments.store`); ``--resume`` reads the runs found there instead of
computing them again, so an interrupted sweep goes on where it stopped.

Every sub-command also takes ``--budget realistic|ideal`` (the error budget, over the config
file's; by default the file's, else realistic). Those that drive the improved mode's method take
``--profile paper|extended|both`` (the navigation profile; both by default) and those that drive
several laps ``--laps N``; ``table3`` also ``--instrument-cm X``, the error of an instrument the
deviation is measured with beside the truth.
"""

import argparse
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import pydantic

from experiments import (
    EXTRA,
    INSTALL_HINT,
    ablation,
    budget,
    consistency,
    endurance,
    heading,
    midrun,
    montecarlo,
    revisit,
    sweep,
    table2,
    table3,
)
from experiments.cluster import ClusterError
from experiments.configfile import ConfigFileError, build_config, load_config
from experiments.output import PATHS, Context, Section
from experiments.recording import record_runs
from experiments.report import write_report
from experiments.runner import EXECUTORS, Runner, default_jobs
from experiments.store import RunStore, StoreError
from twin import (
    BUDGET_NAMES,
    PROFILE_NAMES,
    GyroDrift,
    NailMapConfig,
    TwinConfig,
    TwinDivergedError,
)

DEFAULT_SEEDS = 20
DEFAULT_OUT = "experiment-results"
DEFAULT_SPACINGS = "0.5,1,2,4"
DEFAULT_DRIFTS = "0,0.1,0.3,0.5"

EXPERIMENTS: dict[str, Callable[[Context], Section]] = {
    "table3": table3.run,
    "table2": table2.run,
    "heading": heading.run,
    "ablation": ablation.run,
    "sweep": sweep.run,
    "montecarlo": montecarlo.run,
    "endurance": endurance.run,
    "budget": budget.run,
    "consistency": consistency.run,
    "revisit": revisit.run,
    "midrun": midrun.run,
}
#: What ``all`` runs (the Monte Carlo is a study of its own, with hundreds of seeds).
#: What runs on which paths (the others have their own).
USES_PATHS = {"table3", "ablation", "sweep", "montecarlo", "budget", "consistency", "all"}
USES_GRID = {"sweep", "all"}
USES_TOLERANCE = {"montecarlo"}
#: Seeds by default, where a sub-command wants other than :data:`DEFAULT_SEEDS`.
SEEDS_BY_DEFAULT = {"montecarlo": montecarlo.DEFAULT_SEEDS}
#: What runs each navigation profile (--profile), and what drives several laps (--laps N).
USES_PROFILES = {"table3", "endurance", "budget", "consistency", "revisit", "midrun", "all"}
LAPS_BY_DEFAULT = {
    "table3": table3.DEFAULT_LAPS,
    "endurance": endurance.DEFAULT_LAPS,
    "budget": budget.DEFAULT_LAPS,
    "all": None,
}
USES_INSTRUMENT = {"table3", "all"}
USES_SWITCH_TIMES = {"midrun"}
PROFILE_CHOICES = (*PROFILE_NAMES, "both")

HELP = {
    "table3": "Table 3: mean x/y deviation, both modes on the trapezoid and the curve",
    "table2": "Table 2: motor step to 1000 r/min, fuzzy PID against plain PID (Fig. 5)",
    "heading": "Fig. 2: heading error, inertial unit alone against the Kalman filter",
    "ablation": "each improvement switched off in turn, on both paths",
    "sweep": "error against nail spacing and against injected gyro drift",
    "montecarlo": "distributions of the deviations over many seeds, against a tolerance",
    "endurance": "many laps: deviation lap by lap, line losses, stalls, on three paths",
    "budget": "each error source's share of the improved mode's deviation",
    "consistency": "the filter's NEES against its own covariance, with the 95 %% χ² bounds",
    "revisit": "Table 2 with independently tuned controllers, Fig. 2 with two kinds of gyro",
    "midrun": "the nail correction switched on mid-run, and a gyro drift step, on the trapezoid",
    "all": "everything above but endurance, montecarlo and midrun (studies of their own), and "
    "report.md",
}
#: What ``all`` runs: everything but the studies of their own.
ALL = tuple(name for name in EXPERIMENTS if name not in ("endurance", "montecarlo", "midrun"))


#: What stops a sweep of runs (exit status 1): a run whose twin diverged, a cluster that cannot
#: run this code, a run store that cannot be used.
RUN_FAILURES = (TwinDivergedError, ClusterError, StoreError)


def run_failure(error: Exception) -> str:
    """One line on what stopped the runs (one of :data:`RUN_FAILURES`)."""
    if isinstance(error, TwinDivergedError):
        return f"a run diverged: {error}"
    if isinstance(error, StoreError):
        return f"the run store: {error}"
    return str(error)


class UsageError(ValueError):
    """A command-line value that cannot be used; the message says which and why."""


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from error
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from error
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from error
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _float_list(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(part) for part in text.split(",") if part.strip())
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"not a comma-separated list of numbers: {text!r}"
        ) from error
    if not values:
        raise argparse.ArgumentTypeError("the list is empty")
    if len(set(values)) != len(values):
        raise argparse.ArgumentTypeError(f"a value is repeated: {text!r}")
    return values


def _path_list(text: str) -> tuple[str, ...]:
    names = tuple(part.strip() for part in text.split(",") if part.strip())
    unknown = [n for n in names if n not in PATHS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"paths are a comma-separated list of {', '.join(PATHS)}; got {text!r}"
        )
    return tuple(dict.fromkeys(names))


def _common_options(default_seeds: int) -> argparse.ArgumentParser:
    """The options every sub-command takes."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--seeds",
        type=positive_int,
        default=default_seeds,
        metavar="N",
        help=f"number of seeds (default {default_seeds}); every mode runs the same seeds",
    )
    common.add_argument(
        "--first-seed",
        type=non_negative_int,
        default=0,
        metavar="S",
        help="the first seed (default 0): the seeds are S … S+N−1",
    )
    common.add_argument(
        "--out",
        type=Path,
        default=Path(DEFAULT_OUT),
        metavar="DIR",
        help=f"directory for the JSON, Markdown and PNG files (default ./{DEFAULT_OUT}); "
        "every finished run is kept in DIR/runs",
    )
    common.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE",
        help="JSON or YAML override of the twin's configuration, merged into the defaults",
    )
    common.add_argument(
        "--jobs",
        type=positive_int,
        default=None,
        metavar="J",
        help="processes to run on, or workers of the local Dask cluster (default: all cores; "
        "a cluster at --scheduler has its own); the numbers do not depend on it",
    )
    common.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="processes",
        help="where the runs are computed: a process pool on this machine (default) or a Dask "
        "cluster (--scheduler, or a local one of --jobs workers); the numbers do not depend on it",
    )
    common.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="address of a running Dask scheduler (tcp://HOST:8786), with --executor dask",
    )
    common.add_argument(
        "--resume",
        action="store_true",
        help="read the runs already in DIR/runs instead of computing them again (only those "
        "of the same configuration, seeds and version)",
    )
    common.add_argument("--no-progress", action="store_true", help="no progress bar")
    common.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write each seed's improved and conventional runs, on each path, to "
        "DIR/{path}-{mode}-seed{seed}.mcap (Foxglove, Lichtblick)",
    )
    common.add_argument(
        "--budget",
        choices=BUDGET_NAMES,
        default=None,
        help="the error budget: realistic (sourced magnitudes) or ideal (the twin before the "
        "budget); over the config file's (default: the file's, else realistic)",
    )
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="agv-twin experiment",
        description="Reproduce the paper's experiments on the twin (Tables 2 and 3, Figs. 2, 5, "
        "8, 9), and run the sweeps it does not give.",
    )
    profiles = argparse.ArgumentParser(add_help=False)
    profiles.add_argument(
        "--profile",
        choices=PROFILE_CHOICES,
        default="both",
        help="the improved mode's navigation method: paper (eqs. 2–9 as printed, lateral nail "
        "correction), extended (drift state, chord heading fixes, bias learning) or both "
        "(default)",
    )
    instrument = argparse.ArgumentParser(add_help=False)
    instrument.add_argument(
        "--instrument-cm",
        type=_non_negative_float,
        default=0.0,
        metavar="X",
        help="also measure the deviation with an instrument of X cm error per axis (1σ per "
        "sample), labelled as such beside the true one (default 0: none)",
    )
    paths = argparse.ArgumentParser(add_help=False)
    paths.add_argument(
        "--paths",
        type=_path_list,
        default=PATHS,
        metavar="LIST",
        help="preset paths to drive (default trapezoid,curve)",
    )
    grid = argparse.ArgumentParser(add_help=False)
    grid.add_argument(
        "--spacings",
        type=_float_list,
        default=_float_list(DEFAULT_SPACINGS),
        metavar="LIST",
        help=f"nail spacings, m (default {DEFAULT_SPACINGS})",
    )
    grid.add_argument(
        "--drifts",
        type=_float_list,
        default=_float_list(DEFAULT_DRIFTS),
        metavar="LIST",
        help=f"injected gyro biases, °/s (default {DEFAULT_DRIFTS})",
    )
    tolerance = argparse.ArgumentParser(add_help=False)
    tolerance.add_argument(
        "--tolerance-cm",
        type=_positive_float,
        default=montecarlo.DEFAULT_TOLERANCE_CM,
        metavar="X",
        help="the deviation a run may have, cm: the share of runs over it is reported "
        f"(default {montecarlo.DEFAULT_TOLERANCE_CM:g})",
    )
    switch_times = argparse.ArgumentParser(add_help=False)
    switch_times.add_argument(
        "--switch-times",
        type=_float_list,
        default=None,
        metavar="LIST",
        help="when the nail correction is switched on, s after the start (default "
        + ",".join(f"{t:g}" for t in midrun.SWITCH_TIMES_S)
        + ")",
    )
    sub = parser.add_subparsers(dest="experiment", metavar="EXPERIMENT", required=True)
    for name, text in HELP.items():
        parents = [_common_options(SEEDS_BY_DEFAULT.get(name, DEFAULT_SEEDS))]
        if name in USES_PATHS:
            parents.append(paths)
        if name in USES_GRID:
            parents.append(grid)
        if name in USES_TOLERANCE:
            parents.append(tolerance)
        if name in USES_PROFILES:
            parents.append(profiles)
        if name in LAPS_BY_DEFAULT:
            parents.append(_laps_option(LAPS_BY_DEFAULT[name]))
        if name in USES_INSTRUMENT:
            parents.append(instrument)
        if name in USES_SWITCH_TIMES:
            parents.append(switch_times)
        sub.add_parser(name, parents=parents, help=text, description=text)
    return parser


def _laps_option(default: int | None) -> argparse.ArgumentParser:
    laps = argparse.ArgumentParser(add_help=False)
    laps.add_argument(
        "--laps",
        type=positive_int,
        default=default,
        metavar="N",
        help="laps per run of a closed path "
        + (f"(default {default})" if default else "(default: each experiment's own)")
        + "; an open path is driven once",
    )
    return laps


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from error
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def _check_grid(config: TwinConfig, spacings: Sequence[float], drifts: Sequence[float]) -> None:
    """Validate the grid against the configuration before anything runs."""
    for value in spacings:
        try:
            NailMapConfig.model_validate({**config.nails.model_dump(), "spacing_m": value})
        except pydantic.ValidationError as error:
            message = error.errors(include_url=False)[0]["msg"]
            raise UsageError(f"--spacings {value:g}: nails.spacing_m: {message}") from error
    for value in drifts:
        try:
            GyroDrift.model_validate({**config.gyro.drift.model_dump(), "bias_dps": value})
        except pydantic.ValidationError as error:
            message = error.errors(include_url=False)[0]["msg"]
            raise UsageError(f"--drifts {value:g}: gyro.drift.bias_dps: {message}") from error


def _command_line(args: argparse.Namespace) -> str:
    """The command, without the options that cannot change a number (--jobs, --out, where the
    runs are computed and whether they are resumed)."""
    parts = ["agv-twin experiment", args.experiment, f"--seeds {args.seeds}"]
    if args.first_seed:
        parts.append(f"--first-seed {args.first_seed}")
    if args.config is not None:
        parts.append(f"--config {args.config}")
    if args.experiment in USES_PATHS:
        parts.append("--paths " + ",".join(args.paths))
    if args.experiment in USES_GRID:
        parts.append("--spacings " + ",".join(f"{v:g}" for v in args.spacings))
        parts.append("--drifts " + ",".join(f"{v:g}" for v in args.drifts))
    if args.experiment in USES_TOLERANCE:
        parts.append(f"--tolerance-cm {args.tolerance_cm:g}")
    if args.budget is not None:
        parts.append(f"--budget {args.budget}")
    if args.experiment in USES_PROFILES:
        parts.append(f"--profile {args.profile}")
    if args.experiment in LAPS_BY_DEFAULT and args.laps is not None:
        parts.append(f"--laps {args.laps}")
    if args.experiment in USES_INSTRUMENT and args.instrument_cm:
        parts.append(f"--instrument-cm {args.instrument_cm:g}")
    if args.experiment in USES_SWITCH_TIMES and args.switch_times:
        parts.append("--switch-times " + ",".join(f"{v:g}" for v in args.switch_times))
    return " ".join(parts)


def _check_executor(args: argparse.Namespace) -> None:
    """The executor options agree, and what the chosen one needs is installed."""
    if args.scheduler is not None and args.executor != "dask":
        raise UsageError(
            "--scheduler is the address of a Dask scheduler: it goes with --executor dask"
        )
    if args.executor == "dask":
        from experiments.cluster import require_distributed

        require_distributed()


def main(argv: list[str] | None = None) -> int:
    """Run ``agv-twin experiment`` with ``argv`` (the arguments after ``experiment``)."""
    parser = build_parser()
    try:
        args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exit_:  # argparse has printed the usage and the error
        return int(exit_.code) if isinstance(exit_.code, int) else 2
    try:
        config, overrides = load_config(args.config)
        if args.budget is not None:
            overrides = {**overrides, "budget": args.budget}
            config = build_config(overrides, source="--budget")
        spacings = tuple(getattr(args, "spacings", ()))
        drifts = tuple(getattr(args, "drifts", ()))
        _check_grid(config, spacings, drifts)
        for value in getattr(args, "switch_times", None) or ():
            if not (math.isfinite(value) and 0.0 < value <= midrun.MAX_SWITCH_S):
                raise UsageError(
                    f"--switch-times {value:g}: a time after the start, s, in "
                    f"(0, {midrun.MAX_SWITCH_S:g}]"
                )
        _check_executor(args)
    except (ConfigFileError, UsageError) as error:
        print(f"agv-twin experiment: error: {error}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as error:
        print(
            f"agv-twin experiment: --executor dask needs {error.name!r}, which is not "
            f"installed; it comes with the {EXTRA!r} extra: {INSTALL_HINT}",
            file=sys.stderr,
        )
        return 2
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    jobs = args.jobs if args.jobs is not None else default_jobs()
    names = list(ALL) if args.experiment == "all" else [args.experiment]
    store = RunStore(args.out / "runs")
    runner = Runner(
        jobs,
        progress=not args.no_progress,
        executor=args.executor,
        scheduler=args.scheduler,
        store=store,
        resume=args.resume,
    )
    try:
        with runner:
            ctx = Context(
                config=config,
                overrides=overrides,
                seeds=seeds,
                out=args.out,
                runner=runner,
                config_file=None if args.config is None else str(args.config),
                paths=tuple(getattr(args, "paths", PATHS)),
                spacings_m=spacings or Context.spacings_m,
                drifts_dps=drifts or Context.drifts_dps,
                command=_command_line(args),
                tolerance_cm=getattr(args, "tolerance_cm", Context.tolerance_cm),
                laps=getattr(args, "laps", None),
                profiles=_profiles(getattr(args, "profile", None), config),
                instrument_sigma_m=getattr(args, "instrument_cm", 0.0) / 100.0,
                switch_times_s=tuple(getattr(args, "switch_times", None) or ()),
            )
            sections = []
            for name in names:
                section = EXPERIMENTS[name](ctx)
                sections.append(section)
                print(section.console, end="\n\n", flush=True)
            if args.experiment == "all":
                write_report(ctx, sections)
            if args.record is not None:
                print(f"{len(record_runs(ctx, args.record))} recordings in {args.record}")
            written = "report.md and " if args.experiment == "all" else ""
            print(f"{written}the files of {', '.join(names)} are in {args.out}", flush=True)
            print(_runs_note(runner, store), flush=True)
    except KeyboardInterrupt:
        print(
            f"agv-twin experiment: interrupted; {_runs_note(runner, store)}; --resume goes on "
            "from there",
            file=sys.stderr,
        )
        return 130
    except RUN_FAILURES as error:
        print(f"agv-twin experiment: {run_failure(error)}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # The reader of stdout went away (| head). Point stdout at /dev/null so that the flush
        # at exit does not raise again (the recipe of Python's signal documentation).
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 1
    except OSError as error:
        print(f"agv-twin experiment: cannot write the results: {error}", file=sys.stderr)
        return 1
    return 0


def _runs_note(runner: Runner, store: RunStore) -> str:
    """How many runs were computed and how many read back, for the last line of the output."""
    return f"runs: {runner.computed} computed, {runner.reused} read from {store.root}"


def _profiles(choice: str | None, config: TwinConfig) -> tuple[str, ...]:
    """The profiles to run: the one named, both (paper first), or the configuration's own."""
    if choice is None:
        return (config.profile,)
    return ("paper", "extended") if choice == "both" else (choice,)
