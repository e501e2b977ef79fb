"""What every experiment shares: its context, and the writing of JSON, Markdown and tables."""

import json
import math
from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from experiments.drive import RunResult, drive
from experiments.runner import Runner
from twin import TwinConfig

K = TypeVar("K", bound=Hashable)

PATHS = ("trapezoid", "curve")


@dataclass(frozen=True)
class Context:
    """The command's settings, shared by the experiments it runs."""

    config: TwinConfig
    overrides: dict[str, Any]
    seeds: tuple[int, ...]
    out: Path
    runner: Runner
    config_file: str | None = None
    paths: tuple[str, ...] = PATHS
    spacings_m: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    drifts_dps: tuple[float, ...] = (0.0, 0.1, 0.3, 0.5)
    command: str = ""
    tolerance_cm: float = 2.0
    #: Laps per run of a closed path, for the experiments that drive several (None: each
    #: experiment's own default).
    laps: int | None = None
    #: The navigation profiles the improved mode runs with, in order.
    profiles: tuple[str, ...] = ("extended",)
    #: The error of the instrument the Table 3 metric is also measured with, m (0: none).
    instrument_sigma_m: float = 0.0
    #: When the midrun study switches the nail correction on, s (empty: its own default).
    switch_times_s: tuple[float, ...] = ()

    def meta(self, experiment: str) -> dict[str, Any]:
        """The header of an experiment's JSON: what was run, on what configuration."""
        return {
            "experiment": experiment,
            "command": self.command,
            "seeds": list(self.seeds),
            "config_file": self.config_file,
            "overrides": self.overrides,
            "config": self.config.model_dump(mode="json", exclude={"path", "mode"}),
        }


def run_variants(
    ctx: Context,
    variants: Mapping[K, TwinConfig],
    desc: str,
    traces: bool = True,
    laps: int = 1,
    instrument_sigma_m: float = 0.0,
) -> dict[K, list[RunResult]]:
    """Drive every variant under every seed (paired: the same seeds for all); runs by variant.

    With ``traces`` the first seed's runs keep their traces, for the figures. ``laps`` and
    ``instrument_sigma_m`` go to :func:`~experiments.drive.drive`.
    """
    keys = list(variants)
    first = ctx.seeds[0]
    extra: tuple[int | float, ...] = ()
    if laps != 1 or instrument_sigma_m != 0.0:
        extra = (laps, instrument_sigma_m)
    calls = [
        (variants[key], seed, traces and seed == first, *extra)
        for key in keys
        for seed in ctx.seeds
    ]
    results = ctx.runner.map(drive, calls, desc)
    n = len(ctx.seeds)
    return {key: results[i * n : (i + 1) * n] for i, key in enumerate(keys)}


@dataclass
class Section:
    """An experiment's results as a person reads them: console text, Markdown, figure files."""

    name: str
    title: str
    console: str
    markdown: str
    figures: list[str] = field(default_factory=list)
    verdicts: list[str] = field(default_factory=list)


def jsonable(value: Any) -> Any:
    """``value`` with NaN and infinities as null and numpy scalars as Python numbers."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(file: Path, data: dict[str, Any]) -> None:
    file.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(jsonable(data), indent=2, ensure_ascii=False, allow_nan=False)
    file.write_text(text + "\n", encoding="utf-8")


def write_text(file: Path, text: str) -> None:
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text(text if text.endswith("\n") else text + "\n", encoding="utf-8")


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A fixed-width table for the terminal, columns padded to their widest cell."""
    widths = [max(len(str(row[i])) for row in [header, *rows]) for i in range(len(header))]
    lines = ["  ".join(str(cell).ljust(w) for cell, w in zip(header, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += [
        "  ".join(str(cell).ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows
    ]
    return "\n".join(line.rstrip() for line in lines)


def seeds_note(seeds: Sequence[int]) -> str:
    """How the seeds were chosen, for a table's caption."""
    if not seeds:
        return "no seeds"
    if len(seeds) == 1:
        return f"1 seed ({seeds[0]})"
    return f"{len(seeds)} seeds ({seeds[0]}–{seeds[-1]})"


def stopped_seeds(runs: Sequence[RunResult]) -> list[int]:
    """The seeds whose vehicle stopped with the alarm raised (its line lost): their figures are
    of the run up to the stop, not of the whole path."""
    return [r.seed for r in runs if r.figures.get("stopped_by_alarm")]


def stopped_cell(seeds: Sequence[int], n: int) -> str:
    """``k of n`` runs stopped with the alarm, or ``–``."""
    return f"{len(seeds)} of {n}" if seeds else "–"


def verdict(ok: bool, text: str) -> str:
    """A line that says whether a target of the issue is met, and by what numbers."""
    return f"{'MET' if ok else 'NOT MET'}: {text}"
