"""What a calibration is fitted to, or validated on: measured figures of a real vehicle.

Two kinds of target, read by :func:`load_target`:

**A table** like the paper's Table 3: one row per run of the vehicle, its path, its mode and
the mean x and y deviation from the planned path in cm (the twin's Table 3 metric, PAPER.md:
the mean over samples of |x − x_ref| and |y − y_ref| against the nearest path point), with,
optionally, their spread (the standard deviation of one run's figure, ``x_sd_cm``/``y_sd_cm``),
how many runs were made (``runs``, 1 by default) and how many of them stopped before the end of
their lap or path (``stopped``, 0 by default: the vehicle lost its line and stopped with the
alarm raised). The figures are those of the runs that finished, ``runs − stopped`` of them. As
CSV::

    path,mode,x_cm,y_cm,x_sd_cm,y_sd_cm,runs,stopped
    trapezoid,conventional,3.2,3.8,,,1,0

or JSON/YAML, a list of such rows or a mapping with ``rows`` and, optionally, ``name`` and
``paths``: paths of the vehicle's own (``{name: {waypoints: [[x, y], …], closed: true}}``)
that rows may name beside the presets ``trapezoid`` and ``curve``::

    name: our AGV, hall 3
    paths: {loop: {waypoints: [[0, 0], [3, 0], [3, 2], [0, 2]], closed: true}}
    rows:
      - {path: loop, mode: improved, x_cm: 0.8, y_cm: 0.9, x_sd_cm: 0.2, y_sd_cm: 0.3, runs: 5}

**A logged trajectory** (CSV only): the vehicle's position against time on a known path, as a
tracker logged it, header ``t_s,x_m,y_m`` and optionally ``yaw_rad``; other columns (encoder
counts, gyro rates) are allowed and not read. Times strictly increase from ≥ 0. The path, its
nails and the mode are the base scenario's (``--scenario``). A log of more than
:data:`MAX_TRAJECTORY_POINTS` rows is thinned to that many, evenly spaced in time.

A file that cannot be used raises :class:`TargetError`, which names the file and the line (CSV)
or the field (JSON/YAML) and what is wrong.
"""

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pydantic
import yaml

from twin import PathConfig

FloatArray = npt.NDArray[np.float64]

#: The paths a table's rows may name without defining them.
PRESET_PATHS = ("trapezoid", "curve")
MODES = ("improved", "conventional")
#: The columns of a table (the first four are required).
TABLE_COLUMNS = ("path", "mode", "x_cm", "y_cm", "x_sd_cm", "y_sd_cm", "runs", "stopped")
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m", "yaw_rad")
#: Largest table, rows; largest trajectory file, rows; largest file, bytes.
MAX_ROWS = 1000
MAX_LOG_ROWS = 1_000_000
MAX_FILE_BYTES = 64 * 1024 * 1024
#: A log is thinned to this many times for the objective.
MAX_TRAJECTORY_POINTS = 400
#: Largest deviation a table may give, cm, and largest |coordinate| of a log, m.
MAX_DEVIATION_CM = 1000.0
MAX_COORDINATE_M = 1000.0


class TargetError(ValueError):
    """A target file that cannot be used; the message names the file, the line or field, why."""


@dataclass(frozen=True, slots=True)
class TableRow:
    """One row of a table: a run's path and mode, its mean deviations and their spread."""

    path: str
    mode: str
    x_cm: float
    y_cm: float
    x_sd_cm: float | None = None
    y_sd_cm: float | None = None
    runs: int = 1
    #: Of ``runs``, how many stopped before the end of their lap or path (the figures are over
    #: the others).
    stopped: int = 0
    where: str = ""


@dataclass(frozen=True, slots=True)
class TableTarget:
    """A Table-3-like target."""

    source: str
    rows: tuple[TableRow, ...]
    name: str = ""
    paths: Mapping[str, PathConfig] = field(default_factory=dict)
    kind: str = "table"

    def path_config(self, name: str) -> PathConfig:
        if name in self.paths:
            return self.paths[name]
        return PathConfig.model_validate({"preset": name})

    def describe(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "kind": self.kind,
            "name": self.name,
            "rows": [
                {
                    "path": r.path,
                    "mode": r.mode,
                    "x_cm": r.x_cm,
                    "y_cm": r.y_cm,
                    "x_sd_cm": r.x_sd_cm,
                    "y_sd_cm": r.y_sd_cm,
                    "runs": r.runs,
                    "stopped": r.stopped,
                }
                for r in self.rows
            ],
            "paths": {k: v.model_dump(mode="json") for k, v in self.paths.items()},
        }


@dataclass(frozen=True, slots=True)
class TrajectoryTarget:
    """A logged trajectory, thinned to at most :data:`MAX_TRAJECTORY_POINTS` times."""

    source: str
    t_s: FloatArray
    x_m: FloatArray
    y_m: FloatArray
    yaw_rad: FloatArray | None
    logged_rows: int
    kind: str = "trajectory"
    name: str = ""

    def describe(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "kind": self.kind,
            "logged_rows": self.logged_rows,
            "points": int(self.t_s.size),
            "duration_s": float(self.t_s[-1]),
            "has_yaw": self.yaw_rad is not None,
        }


Target = TableTarget | TrajectoryTarget


def load_target(file: Path) -> Target:
    """The target in ``file`` (CSV by its header; JSON by ``.json``; YAML otherwise)."""
    source = str(file)
    try:
        size = file.stat().st_size
    except OSError as error:
        raise TargetError(f"{source}: cannot read it ({error.strerror})") from error
    if size > MAX_FILE_BYTES:
        raise TargetError(f"{source}: larger than {MAX_FILE_BYTES // (1024 * 1024)} MiB")
    try:
        text = file.read_text(encoding="utf-8")
    except UnicodeDecodeError as error:
        raise TargetError(f"{source}: not UTF-8 text (byte {error.start})") from error
    except OSError as error:
        raise TargetError(f"{source}: cannot read it ({error.strerror})") from error
    text = text.removeprefix("\ufeff")
    suffix = file.suffix.lower()
    if suffix == ".csv":
        return parse_csv(text, source)
    if suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise TargetError(
                f"{source}: line {error.lineno}: not valid JSON: {error.msg}"
            ) from None
    else:
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as error:
            mark = getattr(error, "problem_mark", None)
            where = f"line {mark.line + 1}: " if mark is not None else ""
            raise TargetError(f"{source}: {where}not valid YAML") from None
    return table_from_tree(data, source)


# --- CSV ------------------------------------------------------------------------------------


def parse_csv(text: str, source: str) -> Target:
    """A table or a trajectory in CSV text, told apart by the header."""
    reader = csv.reader(io.StringIO(text, newline=None), strict=True)
    try:
        try:
            header = [cell.strip().lower() for cell in next(reader)]
        except StopIteration:
            raise TargetError(
                f"{source}: empty file (a header row is needed: "
                f"{','.join(TABLE_COLUMNS[:4])} for a table, t_s,x_m,y_m for a trajectory)"
            ) from None
        if "t_s" in header:
            return _trajectory(reader, header, source)
        if "path" in header or "mode" in header:
            return _table_csv(reader, header, source)
        raise TargetError(
            f"{source}: line 1: neither a table (columns {', '.join(TABLE_COLUMNS[:4])}) nor a "
            "trajectory (columns t_s, x_m, y_m)"
        )
    except csv.Error as error:
        raise TargetError(f"{source}: line {reader.line_num}: {error}") from None


def _require(header: Sequence[str], names: Sequence[str], source: str) -> None:
    missing = [n for n in names if n not in header]
    if missing:
        raise TargetError(f"{source}: line 1: missing column {', '.join(missing)}")
    repeated = sorted({n for n in header if n and header.count(n) > 1})
    if repeated:
        raise TargetError(f"{source}: line 1: column {', '.join(repeated)} is repeated")


def _number(text: str, where: str, *, allow_blank: bool = False) -> float | None:
    text = text.strip()
    if text == "":
        if allow_blank:
            return None
        raise TargetError(f"{where}: missing")
    try:
        value = float(text)
    except ValueError:
        raise TargetError(f"{where}: not a number") from None
    if not math.isfinite(value):
        raise TargetError(f"{where}: not a finite number")
    return value


def _table_csv(reader: Any, header: list[str], source: str) -> TableTarget:
    _require(header, TABLE_COLUMNS[:4], source)
    unknown = [n for n in header if n and n not in TABLE_COLUMNS]
    if unknown:
        raise TargetError(
            f"{source}: line 1: unknown column {', '.join(unknown)} (a table has "
            f"{', '.join(TABLE_COLUMNS)})"
        )
    rows = []
    for line, cells in enumerate(reader, start=2):
        if not any(cell.strip() for cell in cells):
            continue
        if len(cells) > len(header):
            raise TargetError(f"{source}: line {line}: more fields than the header has")
        values = dict(zip(header, cells, strict=False))
        rows.append(_row(values, f"{source}: line {line}", {}))
        if len(rows) > MAX_ROWS:
            raise TargetError(f"{source}: line {line}: more than {MAX_ROWS} rows")
    return _checked_table(TableTarget(source=source, rows=tuple(rows)))


def _trajectory(reader: Any, header: list[str], source: str) -> TrajectoryTarget:
    _require(header, TRAJECTORY_COLUMNS[:3], source)
    has_yaw = "yaw_rad" in header
    columns: dict[str, list[float]] = {name: [] for name in TRAJECTORY_COLUMNS}
    index = {name: header.index(name) for name in TRAJECTORY_COLUMNS if name in header}
    previous = -math.inf
    for line, cells in enumerate(reader, start=2):
        if not any(cell.strip() for cell in cells):
            continue
        if len(columns["t_s"]) >= MAX_LOG_ROWS:
            raise TargetError(f"{source}: line {line}: more than {MAX_LOG_ROWS} rows")
        for name, at in index.items():
            where = f"{source}: line {line}: {name}"
            if at >= len(cells):
                raise TargetError(f"{where}: missing")
            value = _number(cells[at], where)
            assert value is not None
            if name in ("x_m", "y_m") and abs(value) > MAX_COORDINATE_M:
                raise TargetError(
                    f"{where}: {value:g} m is beyond ±{MAX_COORDINATE_M:g} m (is the log in mm? "
                    "the columns are in metres)"
                )
            columns[name].append(value)
        t = columns["t_s"][-1]
        if t < 0.0:
            raise TargetError(f"{source}: line {line}: t_s: negative ({t:g} s)")
        if t <= previous:
            raise TargetError(
                f"{source}: line {line}: t_s: {t:g} s does not increase (the line before has "
                f"{previous:g} s)"
            )
        previous = t
    count = len(columns["t_s"])
    if count < 3:
        raise TargetError(f"{source}: {count} rows: a trajectory needs at least 3")
    t_s = np.asarray(columns["t_s"], dtype=float)
    keep = thin(t_s, MAX_TRAJECTORY_POINTS)
    return TrajectoryTarget(
        source=source,
        t_s=t_s[keep],
        x_m=np.asarray(columns["x_m"], dtype=float)[keep],
        y_m=np.asarray(columns["y_m"], dtype=float)[keep],
        yaw_rad=np.asarray(columns["yaw_rad"], dtype=float)[keep] if has_yaw else None,
        logged_rows=count,
    )


def thin(t_s: FloatArray, most: int) -> npt.NDArray[np.intp]:
    """Indices of at most ``most`` samples, the nearest to evenly spaced times (first and last
    kept)."""
    if t_s.size <= most:
        return np.arange(t_s.size)
    wanted = np.linspace(t_s[0], t_s[-1], most)
    index = np.clip(np.searchsorted(t_s, wanted), 0, t_s.size - 1)
    before = np.clip(index - 1, 0, t_s.size - 1)
    nearer = np.where(np.abs(t_s[before] - wanted) <= np.abs(t_s[index] - wanted), before, index)
    return np.unique(nearer)


# --- JSON / YAML ----------------------------------------------------------------------------


def table_from_tree(data: Any, source: str) -> TableTarget:
    """A table from its JSON/YAML data: a list of rows, or a mapping with ``rows``."""
    if isinstance(data, list):
        data = {"rows": data}
    if not isinstance(data, Mapping):
        raise TargetError(
            f"{source}: the top level must be a list of rows or a mapping with rows "
            f"(got {type(data).__name__})"
        )
    unknown = sorted(str(k) for k in data if k not in ("rows", "name", "paths"))
    if unknown:
        raise TargetError(
            f"{source}: {unknown[0]}: not a key of a target (it has rows, name, paths)"
        )
    name = data.get("name", "")
    if not isinstance(name, str):
        raise TargetError(f"{source}: name: a text is needed")
    paths: dict[str, PathConfig] = {}
    raw_paths = data.get("paths") or {}
    if not isinstance(raw_paths, Mapping):
        raise TargetError(f"{source}: paths: a mapping of path names to paths is needed")
    for key, value in raw_paths.items():
        where = f"{source}: paths.{key}"
        if not isinstance(key, str) or key in PRESET_PATHS:
            raise TargetError(f"{where}: a new name is needed (not a preset's)")
        try:
            paths[key] = PathConfig.model_validate(value)
        except pydantic.ValidationError as error:
            first = error.errors(include_url=False)[0]
            loc = ".".join(str(p) for p in first["loc"])
            raise TargetError(f"{where}{'.' + loc if loc else ''}: {first['msg']}") from None
    rows_data = data.get("rows")
    if not isinstance(rows_data, list) or not rows_data:
        raise TargetError(f"{source}: rows: a non-empty list of rows is needed")
    if len(rows_data) > MAX_ROWS:
        raise TargetError(f"{source}: rows: more than {MAX_ROWS}")
    rows = []
    for i, item in enumerate(rows_data):
        where = f"{source}: rows[{i}]"
        if not isinstance(item, Mapping):
            raise TargetError(f"{where}: a mapping of {', '.join(TABLE_COLUMNS)} is needed")
        unknown = [str(k) for k in item if k not in TABLE_COLUMNS]
        if unknown:
            raise TargetError(f"{where}.{unknown[0]}: not a column of a table")
        values = {k: "" if v is None else str(v) for k, v in item.items()}
        for key, value in item.items():
            if isinstance(value, bool) or (
                key not in ("path", "mode")
                and value is not None
                and not isinstance(value, int | float)
            ):
                raise TargetError(f"{where}.{key}: a number is needed (got {value!r})")
        rows.append(_row(values, where, paths, dotted=True))
    return _checked_table(TableTarget(source=source, rows=tuple(rows), name=name, paths=paths))


# --- rows -----------------------------------------------------------------------------------


def _row(
    values: Mapping[str, str],
    where: str,
    paths: Mapping[str, PathConfig],
    *,
    dotted: bool = False,
) -> TableRow:
    def at(column: str) -> str:
        return f"{where}.{column}" if dotted else f"{where}: {column}"

    path = values.get("path", "").strip()
    known = (*PRESET_PATHS, *paths)
    if path not in known:
        raise TargetError(f"{at('path')}: {path!r} is not one of {', '.join(known)}")
    mode = values.get("mode", "").strip()
    if mode not in MODES:
        raise TargetError(f"{at('mode')}: {mode!r} is not one of {', '.join(MODES)}")
    numbers: dict[str, float | None] = {}
    for column in ("x_cm", "y_cm", "x_sd_cm", "y_sd_cm"):
        value = _number(values.get(column, ""), at(column), allow_blank=column.endswith("sd_cm"))
        if value is not None and not 0.0 <= value <= MAX_DEVIATION_CM:
            raise TargetError(f"{at(column)}: {value:g} cm is not within 0–{MAX_DEVIATION_CM:g}")
        numbers[column] = value
    for column in ("x_sd_cm", "y_sd_cm"):
        if numbers[column] == 0.0:
            raise TargetError(f"{at(column)}: a spread of 0 would weigh the row infinitely")
    runs_value = _number(values.get("runs", ""), at("runs"), allow_blank=True)
    runs = 1
    if runs_value is not None:
        if runs_value != int(runs_value) or not 1 <= runs_value <= 1_000_000:
            raise TargetError(f"{at('runs')}: a whole number ≥ 1 is needed")
        runs = int(runs_value)
    stopped_value = _number(values.get("stopped", ""), at("stopped"), allow_blank=True)
    stopped = 0
    if stopped_value is not None:
        if stopped_value != int(stopped_value) or not 0 <= stopped_value < runs:
            raise TargetError(
                f"{at('stopped')}: a whole number from 0 to runs − 1 is needed (the figures are "
                "of the runs that finished: at least one must have)"
            )
        stopped = int(stopped_value)
    x_cm, y_cm = numbers["x_cm"], numbers["y_cm"]
    assert x_cm is not None and y_cm is not None
    return TableRow(
        path=path,
        mode=mode,
        x_cm=x_cm,
        y_cm=y_cm,
        x_sd_cm=numbers["x_sd_cm"],
        y_sd_cm=numbers["y_sd_cm"],
        runs=runs,
        stopped=stopped,
        where=where,
    )


def _checked_table(target: TableTarget) -> TableTarget:
    if not target.rows:
        raise TargetError(f"{target.source}: no rows (a header row, then one row per run)")
    seen: dict[tuple[str, str], str] = {}
    for row in target.rows:
        key = (row.path, row.mode)
        if key in seen:
            raise TargetError(
                f"{row.where}: {row.path} {row.mode} repeats {seen[key]} (one row per path and "
                "mode: give a mean over runs with 'runs')"
            )
        seen[key] = row.where
    return target
