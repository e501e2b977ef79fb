"""The ``--config`` file: a JSON or YAML override of the twin's default configuration.

The file holds a (possibly partial) tree of :class:`~twin.TwinConfig` fields. It is merged key by
key into the defaults, so ``{"gyro": {"turn_on_bias_sigma_dps": 0.02}}`` changes that one field
and keeps every other default, including the non-default defaults of nested records (the wheel
loop's fuzzy tuner re-tunes every 10 samples, not its record's own default of 1). A mapping
replaces a mapping key by key; anything else (a number, a list, null) replaces the default
whole. The merged tree is validated by the model, and an error names the field it is about.

``path`` and ``mode`` are chosen by each experiment (the paper's two paths and two modes, the
heading course, the ablation's switches) and may not be set in the file.
"""

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pydantic
import yaml

from twin import TwinConfig

#: Fields an experiment sets itself, with the reason given when a file tries to.
RESERVED_FIELDS = {
    "path": "the path is chosen by each experiment (table3, ablation and sweep drive the "
    "trapezoid and the curve, heading its own course)",
    "mode": "the mode is chosen by each experiment (both modes, or the ablation's switches)",
}


class ConfigFileError(ValueError):
    """A ``--config`` file that cannot be read, parsed or validated; the message says why."""


def load_overrides(file: Path) -> dict[str, Any]:
    """The override tree in ``file`` (JSON for ``.json``, YAML otherwise; YAML reads JSON too)."""
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigFileError(f"config file {file}: cannot read it ({error.strerror})") from error
    try:
        data = json.loads(text) if file.suffix.lower() == ".json" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as error:
        raise ConfigFileError(f"config file {file}: not valid {_kind(file)}: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigFileError(
            f"config file {file}: the top level must be a mapping of TwinConfig fields, "
            f"got {type(data).__name__}"
        )
    return data


def _kind(file: Path) -> str:
    return "JSON" if file.suffix.lower() == ".json" else "YAML"


def merge(defaults: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """``defaults`` with ``overrides`` merged in, mapping by mapping."""
    merged = dict(defaults)
    for key, value in overrides.items():
        base = merged.get(key)
        if isinstance(value, Mapping) and isinstance(base, Mapping):
            merged[key] = merge(base, value)
        else:
            merged[key] = value
    return merged


def build_config(overrides: Mapping[str, Any], source: str = "config") -> TwinConfig:
    """The default configuration with ``overrides`` merged in, validated.

    Raises :class:`ConfigFileError` naming the offending field (dotted, e.g.
    ``gyro.turn_on_bias_sigma_dps``) and what is wrong with it.
    """
    for key, reason in RESERVED_FIELDS.items():
        if key in overrides:
            raise ConfigFileError(f"{source}: {key}: {reason}; leave it out of the file")
    defaults = TwinConfig().model_dump(exclude=set(RESERVED_FIELDS))
    try:
        return TwinConfig.model_validate(merge(defaults, overrides))
    except pydantic.ValidationError as error:
        raise ConfigFileError(_describe(error, source)) from error


def _describe(error: pydantic.ValidationError, source: str) -> str:
    lines = []
    for item in error.errors(include_url=False):
        where = ".".join(str(part) for part in item["loc"]) or "(top level)"
        detail = item["msg"]
        if item["type"] != "extra_forbidden" and "input" in item:
            shown = repr(item["input"])
            detail += f" (got {shown if len(shown) <= 80 else shown[:77] + '...'})"
        elif item["type"] == "extra_forbidden":
            detail = "not a field of the configuration (misspelt?)"
        lines.append(f"{source}: {where}: {detail}")
    return "\n".join(lines)


def load_config(file: Path | None) -> tuple[TwinConfig, dict[str, Any]]:
    """The configuration for ``--config FILE`` (the defaults without one) and its overrides."""
    if file is None:
        return TwinConfig(), {}
    overrides = load_overrides(file)
    return build_config(overrides, source=f"config file {file}"), overrides
