"""What a calibration costs, and whether it finds what it was given: 3 parameters, a Table 3.

Run: ``.venv/bin/python benchmarks/bench_calibration.py [--seeds 10] [--jobs J] [--out DIR]``
(with the ``experiments`` extra installed).

A twin with hidden values of three parameters (:data:`HIDDEN`) measures the paper's Table 3
(both paths, both modes, one lap) on seeds of its own (:data:`TARGET_SEEDS`: other vehicles
than the fit's), as a table with its spread (:func:`calibration.synthetic.table`). Then
``agv-twin calibrate`` fits the three, from their defaults, with ``--seeds`` seeds per
evaluation (10: the issue's figure), in a fresh interpreter. Printed: the wall time of the
calibration (the issue's target: ≤ 10 min on this 2-core machine), the evaluations and runs,
and per parameter the hidden value, the fitted one, the error and the error in σ (the reported
uncertainty). The load average is printed beside, as others may share the machine, and the
CPU time the command and its workers took, which does not depend on them: divided by the
cores, it is the wall time on a machine to itself.

Nothing is asserted: a benchmark reports, the tests never time anything.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from calibration import synthetic
from experiments.runner import Runner, default_jobs
from twin import TwinConfig
from twin.scenario import build_config

#: The hidden values, with the bounds the fit searches (the defaults are 0.3, 0.003, 0.01).
HIDDEN = {
    "gyro.turn_on_bias_sigma_dps": (0.15, (0.0, 1.0)),
    "nails.placement_sigma_m": (0.006, (0.0, 0.01)),
    "vehicle.track_width_ratio_sigma": (0.025, (0.0, 0.05)),
}
ROWS = (
    ("trapezoid", "improved"),
    ("trapezoid", "conventional"),
    ("curve", "improved"),
    ("curve", "conventional"),
)
TARGET_SEEDS = tuple(range(1000, 1010))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=default_jobs())
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--max-evaluations", type=int, default=40)
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        help="the fit's first seed (another value: other vehicles, for a refit on an "
        "independent seed set)",
    )
    parser.add_argument(
        "--target-seeds",
        type=int,
        nargs=2,
        metavar=("FIRST", "COUNT"),
        default=(TARGET_SEEDS[0], len(TARGET_SEEDS)),
        help="the hidden twin's seeds (default 1000 10)",
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="go on from the runs already in OUT/fit/runs (the wall time then covers only the "
        "runs computed; the CPU time per run gives the whole calibration's)",
    )
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="bench-calibration-"))
    out.mkdir(parents=True, exist_ok=True)
    target = out / "table3_hidden.csv"
    target_seeds = tuple(range(args.target_seeds[0], args.target_seeds[0] + args.target_seeds[1]))

    def build(tree: Mapping[str, Any]) -> TwinConfig:
        return build_config(tree, "bench")

    start = time.perf_counter()
    with Runner(args.jobs, progress=False) as runner:
        synthetic.table(
            target,
            {},
            {name: value for name, (value, _) in HIDDEN.items()},
            ROWS,
            target_seeds,
            build,
            runner,
        )
    target_s = time.perf_counter() - start
    command = [
        sys.executable,
        "-m",
        "calibration",
        "--target",
        str(target),
        "--seeds",
        str(args.seeds),
        "--first-seed",
        str(args.first_seed),
        "--jobs",
        str(args.jobs),
        "--out",
        str(out / "fit"),
        "--max-evaluations",
        str(args.max_evaluations),
        "--no-progress",
    ]
    if args.resume:
        command.append("--resume")
    for name, (_, (low, high)) in HIDDEN.items():
        command += ["--fit", f"{name}={low:g}:{high:g}"]
    load_before = os.getloadavg()
    cpu_before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    wall_s = time.perf_counter() - start
    cpu_after = resource.getrusage(resource.RUSAGE_CHILDREN)
    load_after = os.getloadavg()
    # The command's processes and its pool's, which it waits for: what it cost the machine.
    cpu_s = (cpu_after.ru_utime - cpu_before.ru_utime) + (cpu_after.ru_stime - cpu_before.ru_stime)
    data = json.loads((out / "fit" / "calibration.json").read_text(encoding="utf-8"))
    print(
        f"target: {len(ROWS)} rows of the hidden twin over {len(target_seeds)} seeds "
        f"({target_seeds[0]}–{target_seeds[-1]}), {target_s:.0f} s; runs stopped: "
        + ", ".join(f"{r['label']} {r['stopped']} of {r['runs']}" for r in data["stopped"])
    )
    print(
        f"calibration: 3 parameters, {args.seeds} seeds per evaluation "
        f"({args.first_seed}–{args.first_seed + args.seeds - 1}), "
        f"{len(data['history'])} evaluations ({data['optimiser'].get('evaluations', 0)} of "
        f"the optimiser), wall time {wall_s:.0f} s = {wall_s / 60:.1f} min "
        f"(target ≤ 10 min); load average {load_before[0]:.1f} before, {load_after[0]:.1f} after"
    )
    computed, reused = data["runs_computed"], data["runs_reused"]
    per_run = cpu_s / max(computed, 1)
    whole = per_run * (computed + reused) / args.jobs
    print(
        f"runs: {computed} computed, {reused} read from the store; CPU time {cpu_s:.0f} s, "
        f"{per_run:.2f} s per run computed: the whole calibration on {args.jobs} cores to "
        f"itself about {whole:.0f} s = {whole / 60:.1f} min"
    )
    print(
        f"objective χ²: {data['objective']['start']:.4g} at the start, "
        f"{data['objective']['fitted']:.4g} fitted"
    )
    print(f"{'parameter':34} {'hidden':>9} {'fitted':>9} {'σ':>9} {'error':>9} {'error/σ':>8}")
    for entry in data["parameters"]:
        hidden = HIDDEN[entry["name"]][0]
        error = entry["value"] - hidden
        sigma = entry["sigma"]
        ratio = f"{error / sigma:+8.2f}" if sigma else "       –"
        sigma_text = f"{sigma:9.3g}" if sigma else "        –"
        print(
            f"{entry['name']:34} {hidden:9.4g} {entry['value']:9.4g} {sigma_text} "
            f"{error:+9.3g} {ratio}"
        )
    print(
        "runs at the result stopped: "
        + ", ".join(
            f"{r['label']} {r['predicted_stopped']} of {r['seeds']}" for r in data["stopped"]
        )
    )
    for warning in data["warnings"]:
        print(f"warning: {warning}")
    print(f"files in {out}")


if __name__ == "__main__":
    main()
