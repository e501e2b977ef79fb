"""What a recording costs the loop: its share of the loop's step budget.

The loop may spend ``tick_budget`` (75 %) of each tick stepping the twins: 0.75 s of every wall
second is its step budget. A recording costs, per wall second of the service, the time its tap
takes on the loop's thread (queueing each frame) plus the CPU time of its writer thread (turning
frames into Foxglove messages and writing them: on another thread, but under the same
interpreter lock). The brief: at most 10 % of the step budget.

Here a loop with the main and a compare twin (two telemetry frames per publication) runs on a
fake wall clock, ticked back to back at the service's defaults (100 Hz ticks, 50 Hz stream), for
``--seconds`` of wall time at each ``--speeds`` factor, with a recording tapping it. Prints,
per speed: the loop's own time per wall second, the recording's (tap and writer), that as a
share of the step budget, frames and messages written, and the file's size. Asserts nothing.
``python benchmarks/bench_recording.py --help``.
"""

import argparse
import asyncio
import tempfile
import time
from pathlib import Path
from typing import Any

from server.commands import SetCompare
from server.events import EventLog
from server.hub import Hub
from server.loop import SimLoop
from server.recording import RecordingManager
from server.settings import ServerSettings
from twin import TwinConfig


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


async def loop_time(seconds: float, speed: float) -> float:
    """The same loop's time per wall second without a recording, ms."""
    settings = ServerSettings(
        tick_rate_hz=100.0, stream_rate_hz=50.0, speed=speed, log_level="warning", scene=False
    )
    clock = FakeClock()
    loop = SimLoop(settings, TwinConfig(), Hub(2, 256), EventLog(10_000), clock=clock)
    await loop.start(run=False)
    await loop.execute(SetCompare(preset="conventional", switches={}))
    period = 1.0 / settings.tick_rate_hz
    loop_s = 0.0
    for _ in range(round(seconds / period)):
        clock.now += period
        start = time.perf_counter()
        await loop.tick(clock.now)
        loop_s += time.perf_counter() - start
        await asyncio.sleep(0)
    return 1e3 * loop_s / seconds


async def measure(seconds: float, speed: float, directory: Path) -> dict[str, float]:
    settings = ServerSettings(
        tick_rate_hz=100.0,
        stream_rate_hz=50.0,
        speed=speed,
        recordings_dir=directory,
        log_level="warning",
        scene=False,
    )
    clock = FakeClock()
    loop = SimLoop(settings, TwinConfig(), Hub(2, 256), EventLog(10_000), clock=clock)
    recordings = RecordingManager(settings, loop)
    tap_s = 0.0
    frames = 0

    def timed_tap(frame: Any, text: str) -> None:
        nonlocal tap_s, frames
        start = time.perf_counter()
        recordings.on_frame(frame, text)
        tap_s += time.perf_counter() - start
        frames += 1

    loop.add_tap(timed_tap)
    await loop.start(run=False)
    await recordings.open()
    await loop.execute(SetCompare(preset="conventional", switches={}))
    info = await recordings.start()
    session = recordings.session
    assert session is not None
    period = 1.0 / settings.tick_rate_hz
    loop_s = 0.0
    for _ in range(round(seconds / period)):
        clock.now += period
        start = time.perf_counter()
        await loop.tick(clock.now)
        loop_s += time.perf_counter() - start
        await asyncio.sleep(0)
    stopped = await recordings.stop(info.id)
    writer_s = session.cpu_s
    budget_s = settings.tick_budget * seconds
    return {
        "speed": speed,
        "loop_ms_per_s": 1e3 * (loop_s - tap_s) / seconds,
        "tap_ms_per_s": 1e3 * tap_s / seconds,
        "writer_ms_per_s": 1e3 * writer_s / seconds,
        "share": (tap_s + writer_s) / budget_s,
        "frames": frames,
        "messages": stopped.messages,
        "dropped": stopped.dropped_messages,
        "size_mb": stopped.size_bytes / 1e6,
        "sim_s": loop.status().t_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="wall seconds per speed")
    parser.add_argument("--speeds", default="1,5", help="speed factors (comma-separated)")
    args = parser.parse_args()
    speeds = [float(s) for s in args.speeds.split(",") if s.strip()]
    print(
        f"{'speed':>5} {'sim s':>7} {'bare ms/s':>10} {'loop ms/s':>10} {'tap ms/s':>9} "
        f"{'writer ms/s':>12} "
        f"{'of budget':>10} {'frames':>7} {'messages':>9} {'dropped':>8} {'MB':>6}"
    )
    with tempfile.TemporaryDirectory(prefix="agv-twin-bench-") as directory:
        for speed in speeds:
            bare = asyncio.run(loop_time(args.seconds, speed))
            r = asyncio.run(measure(args.seconds, speed, Path(directory)))
            print(
                f"{r['speed']:>5g} {r['sim_s']:>7.1f} {bare:>10.1f} {r['loop_ms_per_s']:>10.1f} "
                f"{r['tap_ms_per_s']:>9.2f} {r['writer_ms_per_s']:>12.1f} "
                f"{100 * r['share']:>9.1f}% {r['frames']:>7.0f} {r['messages']:>9.0f} "
                f"{r['dropped']:>8.0f} {r['size_mb']:>6.2f}"
            )
    print(
        "bare: the loop without a recording; loop: with one (its tap apart); of budget: "
        "(tap + writer) per wall second / the loop's step budget (tick_budget x 1 s = 0.75 s); "
        "the brief asks <= 10 %."
    )


if __name__ == "__main__":
    main()
