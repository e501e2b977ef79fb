"""Recordings of experiment runs: ``agv-twin experiment … --record DIR``.

For each seed of the command, each of its preset paths and each of the two modes (improved and
conventional: the runs of Table 3, which the ablation and the sweeps start from), the run is
driven again as :func:`experiments.drive.drive` drives it (the same configuration, seed and
stopping rule, so the same run) and written to ``DIR/{path}-{mode}-seed{seed}.mcap``, one file
per run, in the service's layout (:mod:`experiments.foxglove_mcap`) with the twin named
``main``, so that one Foxglove layout opens both:

- ``/main/tf`` and ``/main/pose/…``: the true, estimated and dead-reckoning poses;
- ``/main/telemetry``: the twin's whole :class:`twin.Snapshot` as JSON (NaN as null);
- ``/main/nails`` (JSON) and ``/main/log``: the nail events;
- ``/scene``: the path and the nails; metadata ``agv-twin`` and ``run-1`` (seed, path, mode,
  the whole configuration).

Samples are taken at the guidance rate, stamped with simulated time (``t_s`` in ns).
"""

import math
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, Literal

import pydantic_core
from pydantic import TypeAdapter

from experiments.drive import TIME_LIMIT_FACTOR, TIME_LIMIT_MARGIN_S
from experiments.foxglove_mcap import LogLevelName, TwinMcapWriter
from experiments.output import Context
from twin import ModeConfig, NailEvent, PathConfig, Snapshot, Twin, TwinConfig

MODES: tuple[Literal["improved", "conventional"], ...] = ("improved", "conventional")
TWIN = "main"

_NS = 1_000_000_000


def file_name(path: str, mode: str, seed: int) -> str:
    return f"{path}-{mode}-seed{seed}.mcap"


def _version() -> str:
    try:
        return version("agv-twin")
    except PackageNotFoundError:
        return "0.0.0"


def _schemas() -> tuple[dict[str, Any], dict[str, Any]]:
    return (
        TypeAdapter(Snapshot).json_schema(mode="serialization"),
        TypeAdapter(NailEvent).json_schema(mode="serialization"),
    )


def _nail_line(event: NailEvent) -> tuple[LogLevelName, str]:
    level: LogLevelName = "info" if event.kind in ("read", "ambiguous") else "warning"
    text = f"nail {event.nail_id} {event.kind}"
    if math.isfinite(event.delta_d_m):
        text += f": offset {event.delta_d_m * 1000:+.1f} mm"
    return level, text


def record_run(config: TwinConfig, seed: int, file: str) -> str:
    """Drive one run as the experiments do and write it to ``file``; the file's name."""
    twin = Twin(config, seed)
    snapshot_schema, nail_schema = _schemas()
    chunk = config.rates.guidance_every
    nominal_s = twin.path.length / config.guidance.cruise_speed_m_s
    max_steps = round(
        (TIME_LIMIT_FACTOR * nominal_s + TIME_LIMIT_MARGIN_S) / config.rates.base_dt_s
    )
    writer = TwinMcapWriter(Path(file), allow_overwrite=True)
    try:
        writer.metadata("agv-twin", {"version": _version(), "source": "agv-twin experiment"})
        writer.metadata(
            "run-1",
            {
                "run": "1",
                "seed": str(seed),
                "preset": config.path.preset or "",
                "mode": config.mode.name,
                "config": config.model_dump_json(),
            },
        )
        writer.scene(twin.layout(), 0)

        def write(snap: Snapshot) -> None:
            ns = round(snap.t_s * _NS)
            for event in snap.nail_events:
                event_ns = round(event.t_s * _NS)
                data = pydantic_core.to_json(event, inf_nan_mode="null")
                writer.json(f"/{TWIN}/nails", "agv_twin.NailEvent", nail_schema, data, event_ns)
                level, text = _nail_line(event)
                writer.log(TWIN, level, "agv-twin.nail", text, event_ns)
            writer.poses(TWIN, snap.true_pose, snap.estimate, snap.dead_reckoning, ns)
            data = pydantic_core.to_json(snap, inf_nan_mode="null")
            writer.json(f"/{TWIN}/telemetry", "agv_twin.Snapshot", snapshot_schema, data, ns)

        write(twin.snapshot())
        steps = 0
        while steps < max_steps:
            snap = twin.advance(chunk)
            steps += chunk
            write(snap)
            if snap.finished or (twin.path.closed and snap.metrics.laps >= 1):
                break
    finally:
        writer.close()
    return file


def record_runs(ctx: Context, directory: Path) -> list[str]:
    """Record every (path, mode, seed) run of the command into ``directory``; the files."""
    directory.mkdir(parents=True, exist_ok=True)
    calls: list[tuple[TwinConfig, int, str]] = []
    for path in ctx.paths:
        for mode in MODES:
            config = ctx.config.model_copy(
                update={
                    "path": PathConfig.model_validate({"preset": path}),
                    "mode": ModeConfig.named(mode),
                }
            )
            calls += [
                (config, seed, str(directory / file_name(path, mode, seed))) for seed in ctx.seeds
            ]
    files: Sequence[str] = ctx.runner.map(record_run, calls, "recording")
    return list(files)
