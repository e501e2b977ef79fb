"""What a sweep costs on the process pool and on Dask, and how Dask scales with its workers.

Run: ``.venv/bin/python benchmarks/bench_sweeps.py [--seeds 30] [--jobs J] [--runs 24]`` (with
the ``experiments`` extra installed: ``scripts/bootstrap experiments``).

Prints, measured in this one run:

- ``agv-twin experiment table3 --seeds 30`` (both paths, both modes: 120 runs) in a fresh
  interpreter under ``--executor processes`` and ``--executor dask`` (a LocalCluster of
  ``--jobs`` workers, started and closed within the command), wall times and their ratio;
- runs per second on a LocalCluster of 1 and of 2 workers (one thread each), the cluster
  started and its workers warmed up (one run each) before the clock starts, and the scaling
  efficiency: rate with 2 workers / (2 × rate with 1); the process pool's rates beside them.

Nothing is asserted: a benchmark reports, the tests never time anything. The figures depend on
what else the machine is doing; compare figures from one run only.
"""

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from experiments.drive import drive
from experiments.runner import Runner, default_jobs
from experiments.table3 import mode_configs, on_path
from twin import TwinConfig


def _command(args: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "experiments", *args],
        check=True,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def table3_wall_times(seeds: int, jobs: int) -> dict[str, float]:
    walls = {}
    for executor in ("processes", "dask"):
        with tempfile.TemporaryDirectory() as out:
            walls[executor] = _command(
                [
                    "table3",
                    "--seeds",
                    str(seeds),
                    "--jobs",
                    str(jobs),
                    "--executor",
                    executor,
                    "--out",
                    str(Path(out)),
                    "--no-progress",
                ]
            )
    return walls


def runs_per_second(executor: str, workers: int, runs: int) -> tuple[float, float]:
    """(start-up s, runs/s) of ``runs`` improved laps of the trapezoid on ``workers``."""
    config = on_path(TwinConfig(), "trapezoid").model_copy(
        update={"mode": mode_configs()["improved"]}
    )
    start = time.perf_counter()
    with Runner(workers, progress=False, executor=executor) as runner:
        # Warm-up: start the cluster or pool and import the twin in every worker.
        warm = [(config, 10_000 + k, False) for k in range(max(workers, 2))]
        runner.map(drive, warm, "warm-up")
        ready = time.perf_counter()
        calls = [(config, seed, False) for seed in range(runs)]
        runner.map(drive, calls, "timed")
        done = time.perf_counter()
    return ready - start, runs / (done - ready)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30)
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--runs", type=int, default=24, help="runs per scaling measurement")
    args = parser.parse_args()

    print(
        f"machine: {os.cpu_count()} cores, load average "
        f"{', '.join(f'{v:.1f}' for v in os.getloadavg())}"
    )
    walls = table3_wall_times(args.seeds, args.jobs)
    runs = args.seeds * 4
    print(f"\ntable3 --seeds {args.seeds} ({runs} runs), --jobs {args.jobs}, fresh interpreter:")
    for executor, wall in walls.items():
        print(f"  {executor:<10} {wall:7.1f} s   {runs / wall:5.2f} runs/s")
    print(f"  dask / processes: ×{walls['dask'] / walls['processes']:.2f}")

    print(f"\nruns per second, {args.runs} improved trapezoid laps, after a warm-up:")
    rates: dict[tuple[str, int], float] = {}
    for executor in ("dask", "processes"):
        for workers in (1, 2):
            startup, rate = runs_per_second(executor, workers, args.runs)
            rates[executor, workers] = rate
            print(
                f"  {executor:<10} {workers} worker{'s' if workers > 1 else ' '}: "
                f"{rate:5.2f} runs/s (start-up and warm-up {startup:4.1f} s)"
            )
    for executor in ("dask", "processes"):
        efficiency = rates[executor, 2] / (2.0 * rates[executor, 1])
        print(f"  {executor} scaling efficiency, 1 → 2 workers: {100.0 * efficiency:.0f} %")
    print(f"\nload average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
