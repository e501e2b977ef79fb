"""Golden outputs: what the twin and the experiments produce for fixed seeds, recorded once and
compared against by ``test_golden.py``, so that a change meant to keep behaviour (a refactor)
can show that it did.

Run ``python -m tests.golden.record`` to record them anew, only for a change that is meant to
alter results; say so in its commit.

The recordings are of the twin before its error budget: every run here is pinned to the
``ideal`` budget (which keeps those numbers) and to what the experiments did then (one lap, the
extended profile), whatever the defaults are now.
"""

import dataclasses
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from twin import GyroDrift, ModeConfig, Twin, TwinConfig

DATA = Path(__file__).with_name("data")
ROOT = Path(__file__).resolve().parents[2]

#: The experiments whose JSON is kept, and their arguments.
EXPERIMENTS: dict[str, list[str]] = {
    "table3": ["--seeds", "2"],
    "table2": ["--seeds", "2"],
    "heading": ["--seeds", "2"],
}
#: The options that pin each experiment to the ideal budget and to what it did when recorded.
#: The recordings predate these options, so the command line the JSON reports is given
#: without them (:func:`experiment_json`); every number is compared as recorded.
PINNED: dict[str, list[str]] = {
    "table3": ["--budget", "ideal", "--profile", "extended", "--laps", "1"],
    "table2": ["--budget", "ideal"],
    "heading": ["--budget", "ideal"],
}
#: Base steps between two kept snapshots, and how many are kept.
SNAPSHOT_EVERY = 500
SNAPSHOTS = 80


def experiment_json(name: str, out: Path) -> Any:
    """The JSON that ``agv-twin experiment NAME`` writes for the kept seeds, pinned."""
    command = [
        "experiment",
        name,
        *EXPERIMENTS[name],
        *PINNED[name],
        "--jobs",
        "2",
        "--out",
        str(out),
    ]
    subprocess.run(
        [sys.executable, "-m", "server.cli", *command],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    data = json.loads((out / f"{name}.json").read_text())
    data["command"] = _without_pin(data["command"], PINNED[name])
    return data


def _without_pin(command: str, pin: list[str]) -> str:
    """``command`` without the pinning options (each option and its value, as printed)."""
    for option, value in zip(pin[::2], pin[1::2], strict=True):
        printed = f" {option} {value}"
        if printed not in command:
            raise ValueError(f"the command {command!r} does not show {printed.strip()!r}")
        command = command.replace(printed, "", 1)
    return command


def snapshot_sequence() -> list[dict[str, Any]]:
    """A run that touches the live commands: improved mode, then a gyro drift injected, then
    conventional mode, then improved again; a snapshot every ``SNAPSHOT_EVERY`` steps."""
    twin = Twin(TwinConfig.ideal(), seed=3)
    kept = []
    for index in range(SNAPSHOTS):
        if index == 20:
            twin.set_gyro_drift(GyroDrift(bias_dps=0.3, ramp_dps_per_s=0.01))
        elif index == 40:
            twin.set_mode(ModeConfig.conventional())
        elif index == 60:
            twin.set_mode(ModeConfig.improved())
        kept.append(dataclasses.asdict(twin.advance(SNAPSHOT_EVERY)))
    return kept


def main() -> None:
    DATA.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in EXPERIMENTS:
            result = experiment_json(name, Path(tmp) / name)
            (DATA / f"{name}.json").write_text(json.dumps(result, indent=1) + "\n")
    (DATA / "snapshots.json").write_text(json.dumps(snapshot_sequence(), indent=1) + "\n")


if __name__ == "__main__":
    main()
