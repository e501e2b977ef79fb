"""Calibration of the twin to a real vehicle: ``agv-twin calibrate``.

An engineer has measured their AGV, a table of deviations like the paper's Table 3 or a logged
trajectory on a known path, and wants the twin to reproduce it before asking it what-if
questions. This package fits named configuration fields (``--fit gyro.turn_on_bias_sigma_dps``)
to such a target with a derivative-free optimiser over common-random-number seed sets, reports
each fitted value with its uncertainty (from the objective's curvature) and warns where the
target cannot tell a parameter's value, then validates the fit on figures held out:

- :mod:`calibration.targets`: the target files (tables, logged trajectories) and their checks;
- :mod:`calibration.parameters`: the fitted fields, their bounds and scales;
- :mod:`calibration.problem`: which runs a parameter vector needs and what they predict;
- :mod:`calibration.fit`: screening, optimisation, uncertainty, identifiability, validation;
- :mod:`calibration.output`, :mod:`calibration.figures`: the scenario, JSON, report, figures;
- :mod:`calibration.cli`: the command.

The runs go through the experiments' runner and run store (a process pool or a Dask cluster;
resumable), so the command needs the ``experiments`` extra; :func:`main` says so, and returns
2, when a package of it is missing. How to use it and the paper's example: docs/calibration.md.
"""

import sys
from collections.abc import Sequence

EXTRA = "experiments"
INSTALL_HINT = f"pip install 'agv-twin[{EXTRA}]'"

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``agv-twin calibrate`` with ``argv`` (the arguments after ``calibrate``)."""
    try:
        from calibration.cli import main as run_command
    except ModuleNotFoundError as error:
        package = (error.name or "").partition(".")[0]
        if not package or package in (__name__, "experiments", "twin"):
            raise
        print(
            f"agv-twin calibrate: the calibration needs {package!r}, which is not installed; "
            f"it comes with the {EXTRA!r} extra: {INSTALL_HINT}",
            file=sys.stderr,
        )
        return 2
    return run_command(None if argv is None else list(argv))
