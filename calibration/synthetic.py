"""Synthetic targets: a twin with known, hidden parameter values plays the real vehicle.

A calibration that cannot find values it was given has no business finding a real vehicle's.
These helpers write the target files such a hidden twin would have measured, on seeds of its
own (other vehicles than the fit's seeds, as a real vehicle is):

- :func:`table` a Table-3-like CSV: per row the mean over the hidden twin's seeds of the row's
  mean x and y deviation, their spread over those seeds, ``runs`` = the number of seeds and
  ``stopped`` = how many of them stopped before the end of their lap or path (the mean and
  the spread are over the others, as a measured table's would be);
- :func:`trajectory` a logged trajectory CSV of one hidden run, true pose at the given times.

Used by the tests and the benchmark; the values are the twin's, computed as a fit computes
its predictions (:mod:`calibration.problem`).
"""

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from calibration.parameters import with_value
from calibration.problem import Build
from calibration.runs import trajectory_run
from calibration.targets import PRESET_PATHS
from experiments.drive import RunResult, drive
from experiments.runner import Runner
from twin import ModeConfig, PathConfig
from twin import Path as PlannedPath


def hidden_tree(base_tree: Mapping[str, Any], hidden: Mapping[str, float]) -> dict[str, Any]:
    tree = dict(base_tree)
    for name, value in hidden.items():
        tree = with_value(tree, name, value)
    return tree


def table(
    file: Path,
    base_tree: Mapping[str, Any],
    hidden: Mapping[str, float],
    rows: Sequence[tuple[str, str]],
    seeds: Sequence[int],
    build: Build,
    runner: Runner,
    *,
    paths: Mapping[str, PathConfig] | None = None,
    laps: int = 1,
    spread: bool = True,
) -> list[dict[str, Any]]:
    """Write the table the hidden twin measures on ``rows`` ((path, mode) pairs); its rows.

    ``paths`` defines the paths rows name beside the presets (the file is then YAML, with
    them); otherwise a CSV. Without ``spread`` the rows give no spread (as the paper's table).
    """
    paths = dict(paths or {})
    config = build(hidden_tree(base_tree, hidden))
    calls = []
    for path_name, mode in rows:
        path = (
            paths[path_name]
            if path_name in paths
            else PathConfig.model_validate({"preset": path_name})
        )
        mode_config = ModeConfig.improved() if mode == "improved" else ModeConfig.conventional()
        row_config = config.model_copy(update={"path": path, "mode": mode_config})
        row_laps = laps if PlannedPath(path).closed else 1
        calls += [(row_config, seed, False, row_laps) for seed in seeds]
    results: list[RunResult] = runner.map(drive, calls, "hidden twin")
    n = len(seeds)
    out = []
    for index, (path_name, mode) in enumerate(rows):
        runs = [r for r in results[index * n : (index + 1) * n] if r.figures["completed"]]
        if not runs:
            raise ValueError(f"every run of the hidden twin on {path_name} {mode} stopped")
        x = np.asarray([100.0 * float(r.figures["mean_abs_x_dev_m"]) for r in runs])
        y = np.asarray([100.0 * float(r.figures["mean_abs_y_dev_m"]) for r in runs])
        row: dict[str, Any] = {
            "path": path_name,
            "mode": mode,
            "x_cm": round(float(x.mean()), 5),
            "y_cm": round(float(y.mean()), 5),
        }
        if spread and len(runs) > 1:
            row["x_sd_cm"] = round(float(x.std(ddof=1)), 5)
            row["y_sd_cm"] = round(float(y.std(ddof=1)), 5)
        if (spread and n > 1) or len(runs) < n:
            row["runs"] = n
            row["stopped"] = n - len(runs)
        out.append(row)
    file.parent.mkdir(parents=True, exist_ok=True)
    if paths or any(p not in PRESET_PATHS for p, _ in rows):
        import yaml

        document = {
            "name": "synthetic: " + ", ".join(f"{k} = {v:g}" for k, v in hidden.items()),
            "paths": {k: v.model_dump(mode="json", exclude_none=True) for k, v in paths.items()},
            "rows": out,
        }
        file.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
    else:
        columns = ["path", "mode", "x_cm", "y_cm", "x_sd_cm", "y_sd_cm", "runs", "stopped"]
        lines = [",".join(columns)]
        lines += [",".join(str(row.get(c, "")) for c in columns) for row in out]
        file.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return out


def trajectory(
    file: Path,
    base_tree: Mapping[str, Any],
    hidden: Mapping[str, float],
    seed: int,
    times_s: Sequence[float],
    build: Build,
) -> None:
    """Write the log of one run of the hidden twin: its true pose at ``times_s``."""
    result = trajectory_run(build(hidden_tree(base_tree, hidden)), seed, tuple(times_s))
    lines = ["t_s,x_m,y_m,yaw_rad"]
    for t, x, y, yaw in zip(times_s, result["x_m"], result["y_m"], result["yaw_rad"], strict=True):
        lines.append(f"{t:.4f},{x:.6f},{y:.6f},{yaw:.6f}")
    file.parent.mkdir(parents=True, exist_ok=True)
    file.write_text("\n".join(lines) + "\n", encoding="utf-8")
