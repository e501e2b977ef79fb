"""The experiments that reproduce the paper, as one command: ``agv-twin experiment``.

Sub-commands: ``table3`` (mean x/y deviation, both modes, both paths; Figs. 8, 9), ``table2``
(motor step response, fuzzy PID against plain PID; Fig. 5), ``heading`` (Fig. 2), ``ablation``,
``sweep`` (nail spacing and injected gyro drift), ``montecarlo`` (distributions over many seeds
against a tolerance) and ``all`` (the paper's and the sweeps, and ``report.md``).

This package is the command layer over the pure twin: every run is a pure function of a
configuration and a seed (:func:`experiments.drive.drive`), spread over a process pool or a
Dask cluster and put back in order, so the same seeds give the same numbers on any number of
processes; ``montecarlo`` runs hundreds of seeds, and every run is kept on disk as it finishes,
so an interrupted sweep resumes (``--resume``).

The experiments need packages the twin and the service do without (matplotlib, tqdm,
python-control, Dask); they come with the ``experiments`` extra. :func:`main` says so, and returns
2, when one of them is missing.
"""

import sys
from collections.abc import Sequence

EXTRA = "experiments"
INSTALL_HINT = f"pip install 'agv-twin[{EXTRA}]'"

__all__ = ["EXTRA", "INSTALL_HINT", "main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``agv-twin experiment`` with ``argv`` (the arguments after ``experiment``)."""
    # Imported here, not at the top, so that a missing dependency of the extra is reported
    # as such instead of as a traceback from whichever module happens to import it first.
    try:
        from experiments.cli import main as run_command
    except ModuleNotFoundError as error:
        package = (error.name or "").partition(".")[0]
        # A module of this package missing is a broken installation, not a missing extra.
        if not package or package == __name__:
            raise
        print(
            f"agv-twin experiment: the experiments need {package!r}, which is not installed; "
            f"it comes with the {EXTRA!r} extra: {INSTALL_HINT}",
            file=sys.stderr,
        )
        return 2
    return run_command(None if argv is None else list(argv))
