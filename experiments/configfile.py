"""The ``--config`` file: a JSON or YAML override of the twin's default configuration.

The file is read and merged into the defaults as a scenario file is (:mod:`twin.scenario`),
but ``path`` and ``mode`` are chosen by each experiment (the paper's two paths and two modes,
the heading course, the ablation's switches) and may not be set in it, and the seeds come from
``--seeds``.
"""

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from twin import ConfigFileError, TwinConfig
from twin.scenario import build_config as build_scenario_config
from twin.scenario import read_tree

__all__ = ["RESERVED_FIELDS", "ConfigFileError", "build_config", "load_config"]

#: Fields an experiment sets itself, with the reason given when a file tries to.
RESERVED_FIELDS = {
    "path": "the path is chosen by each experiment (table3, ablation and sweep drive the "
    "trapezoid and the curve, heading its own course)",
    "mode": "the mode is chosen by each experiment (both modes, or the ablation's switches)",
    "seed": "the seeds are given by --seeds and --first-seed",
}


def build_config(overrides: Mapping[str, Any], source: str = "config") -> TwinConfig:
    """The default configuration with ``overrides`` merged in, validated; an error names the
    offending field."""
    return build_scenario_config(overrides, source, reserved=RESERVED_FIELDS)


def load_config(file: Path | None) -> tuple[TwinConfig, dict[str, Any]]:
    """The configuration for ``--config FILE`` (the defaults without one) and its overrides."""
    if file is None:
        return TwinConfig(), {}
    overrides = read_tree(file)
    # A scenario file's name block (agv-twin calibrate writes one) describes it; it is not
    # configuration.
    overrides.pop("scenario", None)
    if "nail_map_csv" in overrides:
        raise ConfigFileError(
            f"config file {file}: nail_map_csv: the experiments lay nails along their own paths"
        )
    return build_config(overrides, source=f"config file {file}"), overrides
