"""Real-time factor of the twin: simulated seconds per second of one core, default rates.

    .venv/bin/python benchmarks/bench_twin.py [--seconds 60] [--repeats 3] [--baseline DIR]

For each profile (extended, paper) and mode (improved, conventional) of the realistic budget
it prints the real-time factor of

- ``advance()``, the fast path (here one snapshot per 1000 base steps);
- ``advance(20)`` with its snapshot, what the experiments and the service do (50 Hz);
- ``step()``, a snapshot after every 1 ms base step;

as CPU time of the process (the one core it runs on, whatever else the machine runs; the best
of ``--repeats``) and, for the fast path, wall time. Then the start-up: importing ``twin``, and
the first twin's first simulated second, which compiles the base step's kernels
(:mod:`twin.kernels`) into numba's cache, or loads them from it: both are measured, the first
with a cache of its own.

``--baseline DIR`` measures another checkout's twin (a ``git worktree`` of an older commit, say)
in the same run, each figure interleaved with this one's, and prints the ratios. Each
measurement runs in a fresh interpreter. Prints figures; asserts nothing.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CASES = [
    (profile, mode) for profile in ("extended", "paper") for mode in ("improved", "conventional")
]
#: How each call pattern is driven: base steps per call, and a snapshot per call.
PATTERNS = {"advance": 1000, "advance20": 20, "step": 1}


def _measure(seconds: float, profile: str, mode: str, pattern: str) -> dict[str, float]:
    """Real-time factors of one case, in this interpreter (a fresh one: see :func:`_run`)."""
    from twin import ModeConfig, Twin, TwinConfig

    config = TwinConfig.preset(profile=profile, mode=ModeConfig.named(mode))
    twin = Twin(config, seed=0)
    twin.advance(1000)  # the kernels compiled or loaded, the caches warm
    per_call = PATTERNS[pattern]
    # step() costs more per simulated second: a quarter of the time keeps the run short.
    if pattern == "step":
        seconds /= 4
    calls = max(round(seconds / twin.config.rates.base_dt_s) // per_call, 1)
    wall = time.perf_counter()
    cpu = time.process_time()
    if pattern == "step":
        for _ in range(calls):
            twin.step()
    else:
        for _ in range(calls):
            twin.advance(per_call)
    cpu = time.process_time() - cpu
    wall = time.perf_counter() - wall
    simulated = calls * per_call * twin.config.rates.base_dt_s
    return {"cpu": simulated / cpu, "wall": simulated / wall}


def _startup() -> dict[str, float]:
    """Import time of ``twin`` and the first twin's build and first simulated second."""
    start = time.perf_counter()
    from twin import Twin, TwinConfig

    imported = time.perf_counter()
    twin = Twin(TwinConfig(), seed=0)
    built = time.perf_counter()
    twin.advance(1000)
    first = time.perf_counter()
    return {"import": imported - start, "build": built - imported, "first_second": first - built}


def _run(
    checkout: Path,
    args: list[str],
    options: tuple[str, ...] = (),
    env: dict[str, str] | None = None,
) -> Any:
    """This script's ``--child`` mode in a fresh interpreter, with ``checkout``'s twin."""
    environment = {**os.environ, "PYTHONPATH": str(checkout), **(env or {})}
    output = subprocess.run(
        [sys.executable, __file__, *options, "--child", *args],
        cwd=checkout,
        env=environment,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(output.strip().splitlines()[-1])


def _load() -> str:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:
        return "load average unknown"
    return f"load average {one:.1f} {five:.1f} {fifteen:.1f} on {os.cpu_count()} cores"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure (the best kept)")
    parser.add_argument("--baseline", type=Path, help="another checkout to measure beside this")
    parser.add_argument("--child", nargs="*", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        if args.child == ["startup"]:
            print(json.dumps(_startup()))
        else:
            profile, mode, pattern = args.child
            print(json.dumps(_measure(args.seconds, profile, mode, pattern)))
        return

    checkouts = {"this": ROOT}
    if args.baseline is not None:
        checkouts = {"baseline": args.baseline.resolve(), "this": ROOT}
    print(f"real-time factor over {args.seconds:.0f} simulated s, realistic budget, one core")
    print(f"({_load()} at the start; CPU time of the process, best of {args.repeats})")
    for profile, mode in CASES:
        print(f"  {profile} profile, {mode}:")
        for pattern in PATTERNS:
            best: dict[str, dict[str, float]] = {
                name: {"cpu": 0.0, "wall": 0.0} for name in checkouts
            }
            for _ in range(args.repeats):
                for name, checkout in checkouts.items():
                    figures = _run(
                        checkout, [profile, mode, pattern], ("--seconds", str(args.seconds))
                    )
                    for key in ("cpu", "wall"):
                        best[name][key] = max(best[name][key], figures[key])
            cells = []
            for name in checkouts:
                cell = f"{name} {best[name]['cpu']:6.1f}x"
                if pattern == "advance":
                    cell += f" (wall {best[name]['wall']:6.1f}x)"
                cells.append(cell)
            if args.baseline is not None:
                ratio = best["this"]["cpu"] / best["baseline"]["cpu"]
                cells.append(f"ratio {ratio:4.2f}")
            label = {"advance": "advance()", "advance20": "advance(20)", "step": "step()"}
            print(f"    {label[pattern]:12s} " + "   ".join(cells))
    print(f"start-up ({_load()}):")
    for name, checkout in checkouts.items():
        with tempfile.TemporaryDirectory() as cache:
            cold = _run(checkout, ["startup"], env={"NUMBA_CACHE_DIR": cache})
            warm = _run(checkout, ["startup"], env={"NUMBA_CACHE_DIR": cache})
        print(
            f"  {name:8s} kernels compiled: import {cold['import']:.2f} s, first twin built "
            f"{cold['build']:.2f} s, its first second {cold['first_second']:.2f} s; loaded "
            f"from the cache: {warm['import']:.2f} s, {warm['build']:.2f} s, "
            f"{warm['first_second']:.2f} s"
        )


if __name__ == "__main__":
    main()
