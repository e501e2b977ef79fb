"""Scenario files: a configuration, a seed and a nail map, in JSON or YAML, and nail maps as CSV.

A scenario file holds a (possibly partial) tree of :class:`~twin.TwinConfig` fields, merged key
by key into the defaults, so ``{"gyro": {"turn_on_bias_sigma_dps": 0.02}}`` changes that one
field and keeps every other default, including the non-default defaults of nested records (the
wheel loop's fuzzy tuner re-tunes every 10 samples, not its record's own default of 1). A
mapping replaces a mapping key by key, except ``path``, which is given whole; anything else
(a number, a list, null) replaces the default whole. The defaults merged into are those of the
file's ``budget`` and ``profile`` (``budget: ideal`` makes every error source the ideal
budget's unless the file sets it). Beside the configuration's own fields the top level may hold:

- ``seed``: the seed of the run;
- ``nail_map_csv``: a CSV nail map (path relative to the scenario file) that replaces the nails
  laid along the path, the way magnetic-spot navigation controllers take their maps.

For example (YAML)::

    seed: 7
    nail_map_csv: nails.csv
    path: {waypoints: [[0, 0], [4, 0], [4, 3]], closed: false}
    mode: {heading_filter: true, fuzzy_pid: false, nail_correction: true}
    gyro: {drift: {bias_dps: 0.2}}

A nail map CSV has a header row naming the columns ``x_m`` and ``y_m`` (metres) and optionally
``id``; one nail a row. One parser reads it, from a file or from the API's text alike: a UTF-8
byte-order mark is skipped, line ends may be LF, CRLF or CR, fields may be quoted. Numbers are
plain ASCII decimals (``-1.25``, ``3e-2``): no digit separators (``1_0``), no other scripts'
digits (``١``, ``５``), no ``nan`` or ``inf``. Rows are refused with the line number and the
reason, never the offending text itself: a missing column or value, a field over
``MAX_FIELD_CHARS``, a number that is not one, a repeated nail or id, or coordinates beyond
the twin's ±1000 m (a map in millimetres, for instance). This module reads files; the twin
itself never does.
"""

import csv
import io
import json
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pydantic
import yaml

from twin.config import TwinConfig
from twin.nails import MAX_NAILS, NailSpec

#: Keys of a scenario file beside the configuration's own fields.
SCENARIO_KEYS = ("seed", "nail_map_csv")
#: Fields that choose the defaults the rest of a file is merged into.
PRESET_KEYS = ("budget", "profile")
#: Fields a file gives whole rather than merged: a path is a preset or waypoints, not a blend of
#: the default preset and the file's waypoints.
REPLACED_WHOLE = ("path",)
#: Largest |coordinate| of a nail, m (as NailSpec allows).
MAX_COORDINATE_M = 1000.0
#: Longest field of a nail map CSV (a coordinate or an id), characters.
MAX_FIELD_CHARS = 64
#: A plain decimal number: ASCII digits, an optional sign, point and exponent.
PLAIN_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?", re.ASCII)


class ConfigFileError(ValueError):
    """A scenario or nail-map file that cannot be read, parsed or validated; says why."""


@dataclass(frozen=True, slots=True)
class Scenario:
    """What a scenario file describes: the configuration and, if it names one, the seed."""

    config: TwinConfig
    seed: int | None
    overrides: dict[str, Any]


def read_tree(file: Path) -> dict[str, Any]:
    """The mapping in a JSON (``.json``) or YAML (otherwise; YAML reads JSON too) file."""
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as error:
        raise ConfigFileError(f"{file}: cannot read it ({error.strerror})") from error
    kind = "JSON" if file.suffix.lower() == ".json" else "YAML"
    try:
        data = json.loads(text) if kind == "JSON" else yaml.safe_load(text)
    except (json.JSONDecodeError, yaml.YAMLError) as error:
        raise ConfigFileError(f"{file}: not valid {kind}: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigFileError(
            f"{file}: the top level must be a mapping of configuration fields, "
            f"got {type(data).__name__}"
        )
    return data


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


def build_config(
    overrides: Mapping[str, Any],
    source: str = "config",
    reserved: Mapping[str, str] | None = None,
) -> TwinConfig:
    """The default configuration with ``overrides`` merged in, validated.

    ``reserved`` maps fields the caller sets itself to the reason a file may not. Raises
    :class:`ConfigFileError` naming the offending field (dotted, e.g.
    ``gyro.turn_on_bias_sigma_dps``) and what is wrong with it.
    """
    reserved = reserved or {}
    for key, reason in reserved.items():
        if key in overrides:
            raise ConfigFileError(f"{source}: {key}: {reason}; leave it out of the file")
    # The defaults are those of the budget and profile the overrides choose.
    chosen = {key: overrides[key] for key in PRESET_KEYS if key in overrides}
    try:
        base = TwinConfig.model_validate(chosen)
    except pydantic.ValidationError as error:
        raise ConfigFileError(describe(error, source)) from error
    defaults = base.model_dump(exclude=set(reserved) | set(REPLACED_WHOLE))
    try:
        return TwinConfig.model_validate(merge(defaults, overrides))
    except pydantic.ValidationError as error:
        raise ConfigFileError(describe(error, source)) from error


def describe(error: pydantic.ValidationError, source: str) -> str:
    """One line a field error: ``source: dotted.field: reason (got value)``."""
    lines = []
    for item in error.errors(include_url=False):
        where = ".".join(str(part) for part in item["loc"]) or "(top level)"
        detail = item["msg"]
        if item["type"] == "extra_forbidden":
            detail = "not a field of the configuration (misspelt?)"
        elif "input" in item:
            shown = repr(item["input"])
            detail += f" (got {shown if len(shown) <= 80 else shown[:77] + '...'})"
        lines.append(f"{source}: {where}: {detail}")
    return "\n".join(lines)


def scenario_from_tree(
    tree: Mapping[str, Any],
    source: str = "scenario",
    base_dir: Path | None = None,
    *,
    csv_inline: bool = False,
) -> Scenario:
    """A scenario from its mapping; ``base_dir`` resolves a relative ``nail_map_csv``.

    With ``csv_inline`` (a scenario sent over the API) ``nail_map_csv`` holds the CSV text
    itself rather than a file name.
    """
    overrides = {k: v for k, v in tree.items() if k not in SCENARIO_KEYS}
    seed = tree.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigFileError(f"{source}: seed: a whole number >= 0 is needed (got {seed!r})")
    csv_name = tree.get("nail_map_csv")
    if csv_name is not None:
        if not isinstance(csv_name, str):
            what = "the CSV text" if csv_inline else "a file name"
            raise ConfigFileError(f"{source}: nail_map_csv: {what} is needed")
        if isinstance(overrides.get("nails"), Mapping) and "nails" in overrides["nails"]:
            raise ConfigFileError(f"{source}: nail_map_csv: give the nails here or in nails.nails")
        if csv_inline:
            specs = parse_nail_csv(csv_name, source=f"{source}: nail_map_csv")
        else:
            csv_path = Path(csv_name)
            if not csv_path.is_absolute() and base_dir is not None:
                csv_path = base_dir / csv_path
            specs = load_nail_csv(csv_path)
        nails = [n.model_dump() for n in specs]
        overrides = merge(overrides, {"nails": {"nails": nails}})
    return Scenario(config=build_config(overrides, source), seed=seed, overrides=overrides)


def load_scenario(file: Path | None) -> Scenario:
    """The scenario in ``file`` (the defaults without one)."""
    if file is None:
        return Scenario(config=TwinConfig(), seed=None, overrides={})
    return scenario_from_tree(read_tree(file), source=str(file), base_dir=file.parent)


def load_nail_csv(file: Path) -> tuple[NailSpec, ...]:
    """The nail map in a CSV file (see the module's docstring)."""
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise ConfigFileError(f"{file}: not UTF-8 text (byte {error.start})") from error
    except OSError as error:
        raise ConfigFileError(f"{file}: cannot read it ({error.strerror})") from error
    return parse_nail_csv(text, source=str(file))


def parse_nail_csv(text: str, source: str = "nail map") -> tuple[NailSpec, ...]:
    """The nail map in CSV text, in file order (a row's id, if any, must be unique)."""
    # newline=None: universal newlines, so CR-only files read as lines too.
    reader = csv.reader(io.StringIO(text.removeprefix("\ufeff"), newline=None), strict=True)
    try:
        return _parse_rows(reader, source)
    except csv.Error as error:
        # The csv module's own refusals (a field past its size limit, a stray quote) carry no
        # input text; they are said with the line they were met on.
        raise ConfigFileError(f"{source}: line {reader.line_num}: {error}") from None


def _parse_rows(rows: Any, source: str) -> tuple[NailSpec, ...]:
    header = _header(rows, source)
    nails: list[NailSpec] = []
    seen_at: dict[tuple[float, float], int] = {}
    seen_ids: dict[str, int] = {}
    for line, row in _numbered(rows, start=2):
        if not any(cell.strip() for cell in row):
            continue
        if len(nails) >= MAX_NAILS:
            raise ConfigFileError(f"{source}: line {line}: more than {MAX_NAILS} nails")
        if any(len(cell) > MAX_FIELD_CHARS for cell in row):
            raise ConfigFileError(
                f"{source}: line {line}: a field is longer than {MAX_FIELD_CHARS} characters"
            )
        values = dict(zip(header, (cell.strip() for cell in row), strict=False))
        x = _coordinate(values, "x_m", line, source)
        y = _coordinate(values, "y_m", line, source)
        key = (round(x, 6), round(y, 6))
        if key in seen_at:
            raise ConfigFileError(
                f"{source}: line {line}: nail at ({x:g}, {y:g}) repeats line {seen_at[key]}"
            )
        seen_at[key] = line
        if values.get("id"):
            if values["id"] in seen_ids:
                raise ConfigFileError(
                    f"{source}: line {line}: its id repeats line {seen_ids[values['id']]}"
                )
            seen_ids[values["id"]] = line
        nails.append(NailSpec(x_m=x, y_m=y))
    if not nails:
        raise ConfigFileError(f"{source}: no nails (a header row, then one nail a row)")
    return tuple(nails)


def _numbered(rows: Iterable[list[str]], start: int) -> Iterable[tuple[int, list[str]]]:
    return enumerate(rows, start=start)


def _header(rows: Any, source: str) -> list[str]:
    try:
        header = [cell.strip().lower() for cell in next(rows)]
    except StopIteration:
        raise ConfigFileError(f"{source}: empty file (a header x_m,y_m[,id] is needed)") from None
    missing = [name for name in ("x_m", "y_m") if name not in header]
    if missing:
        raise ConfigFileError(
            f"{source}: line 1: missing column {', '.join(missing)} (the header names x_m, y_m "
            "and optionally id)"
        )
    return header


def _coordinate(values: dict[str, str], column: str, line: int, source: str) -> float:
    text = values.get(column, "")
    if text == "":
        raise ConfigFileError(f"{source}: line {line}: {column} is missing")
    if PLAIN_DECIMAL.fullmatch(text) is None:
        raise ConfigFileError(
            f"{source}: line {line}: {column} is not a plain decimal number (like -1.25 or 3e-2)"
        )
    value = float(text)
    if not math.isfinite(value):
        raise ConfigFileError(f"{source}: line {line}: {column} is too large to be a number")
    if abs(value) > MAX_COORDINATE_M:
        raise ConfigFileError(
            f"{source}: line {line}: {column} = {value:g} m is beyond ±{MAX_COORDINATE_M:g} m "
            "(is the map in millimetres? the columns are in metres)"
        )
    return value
