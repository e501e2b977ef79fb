"""Real-time factor of the twin: simulated seconds per wall second, one core, default rates.

    .venv/bin/python benchmarks/bench_twin.py [--seconds 60]

Prints figures; asserts nothing. ``advance`` is the fast path the server and the experiments use
(one snapshot per call); ``step`` builds a snapshot after every 1 ms base step.
"""

import argparse
import time

from twin import ModeConfig, Twin, TwinConfig


def real_time_factor(mode: ModeConfig, seconds: float, per_step_snapshot: bool) -> float:
    twin = Twin(TwinConfig(mode=mode), seed=0)
    steps = round(seconds / twin.config.rates.base_dt_s)
    start = time.perf_counter()
    if per_step_snapshot:
        for _ in range(steps):
            twin.step()
    else:
        for _ in range(steps // 1000):
            twin.advance(1000)
    return seconds / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"real-time factor over {args.seconds:.0f} simulated s (higher is faster)")
    for name, mode in (
        ("improved", ModeConfig.improved()),
        ("conventional", ModeConfig.conventional()),
    ):
        fast = real_time_factor(mode, args.seconds, per_step_snapshot=False)
        stepped = real_time_factor(mode, args.seconds / 4, per_step_snapshot=True)
        print(
            f"  {name:12s}  advance(): {fast:6.1f}x   step() with a snapshot each: {stepped:6.1f}x"
        )


if __name__ == "__main__":
    main()
