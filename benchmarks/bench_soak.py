"""Soak: one simulated hour at the highest speed factor, with clients coming and going.

Starts ``agv-twin serve`` (viser scene included) on free loopback ports at 50× (one simulated
hour in 72 s of wall time), then, until the simulated clock has run ``--sim-hours``, keeps
``--workers`` client loops busy. Each round a loop picks one behaviour at random and holds it for
a random while (0.1–4 s):

- ``watch``: reads the stream;
- ``steer``: reads and sends a few valid commands (mode, gyro drift), some invalid ones;
- ``stall``: connects and never reads (its frames back up and are dropped in the service);
- ``abort``: connects and resets the connection without a close handshake;
- ``rest``: a burst of REST reads and writes.

Meanwhile it samples, once per wall second, the server's resident memory (``/proc/<pid>``)
and ``/healthz`` + ``/api/metrics`` (every number must be finite), and at the end it counts the
lines of the server's log at ERROR or worse (and tracebacks).

Prints: resident memory at warm-up and at the end, its growth per simulated hour (least-squares
slope over the samples after warm-up; target < 20 MB), connections made, frames received,
commands sent, log errors, non-finite metrics. Asserts nothing. Loopback only.

    python benchmarks/bench_soak.py [--sim-hours 1] [--speed 50] [--workers 12] [--seed 0]
"""

import argparse
import asyncio
import json
import math
import random
import sys
import time
from dataclasses import dataclass, field
from typing import Any

import httpx
import websockets
from service import free_port, rss_mb, service

#: Simulated seconds discarded before the memory slope is fitted (caches, arenas warm up).
WARMUP_SIM_S = 120.0


@dataclass
class Tally:
    connections: int = 0
    frames: int = 0
    commands: int = 0
    acks: int = 0
    refusals: int = 0
    rest_calls: int = 0
    rest_5xx: int = 0
    client_errors: int = 0
    behaviours: dict[str, int] = field(default_factory=dict)
    non_finite: list[str] = field(default_factory=list)


def non_finite(value: Any, where: str = "") -> list[str]:
    if isinstance(value, float):
        return [] if math.isfinite(value) else [where]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in non_finite(v, f"{where}.{k}")]
    if isinstance(value, list):
        return [p for i, v in enumerate(value) for p in non_finite(v, f"{where}.{i}")]
    return []


def slope(points: list[tuple[float, float]]) -> float:
    """Least-squares slope dy/dx."""
    n = len(points)
    if n < 2:
        return math.nan
    mx = sum(x for x, _ in points) / n
    my = sum(y for _, y in points) / n
    sxx = sum((x - mx) ** 2 for x, _ in points)
    sxy = sum((x - mx) * (y - my) for x, y in points)
    return sxy / sxx if sxx else math.nan


COMMANDS = [
    {"name": "set_mode", "args": {"mode": "conventional"}},
    {"name": "set_mode", "args": {"mode": "improved"}},
    {"name": "set_gyro_drift", "args": {"bias_dps": 0.2}},
    {"name": "clear_gyro_drift"},
    {"name": "set_mode", "args": {"heading_filter": "yes"}},  # refused: wrong type
    {"name": "teleport"},  # refused: unknown
]


async def worker(
    url: str, base: str, rng: random.Random, tally: Tally, stop: asyncio.Event
) -> None:
    host, port = "127.0.0.1", int(base.rsplit(":", 1)[1])
    async with httpx.AsyncClient(base_url=base, timeout=10) as http:
        while not stop.is_set():
            behaviour = rng.choice(["watch", "watch", "steer", "stall", "abort", "rest"])
            tally.behaviours[behaviour] = tally.behaviours.get(behaviour, 0) + 1
            hold = rng.uniform(0.1, 4.0)
            try:
                await asyncio.wait_for(
                    behave(behaviour, url, host, port, http, rng, hold, tally), hold + 15
                )
            except (OSError, websockets.WebSocketException, TimeoutError, httpx.HTTPError):
                tally.client_errors += 1


async def behave(
    behaviour: str,
    url: str,
    host: str,
    port: int,
    http: httpx.AsyncClient,
    rng: random.Random,
    hold: float,
    tally: Tally,
) -> None:
    end = time.monotonic() + hold
    if behaviour == "rest":
        while time.monotonic() < end:
            for method, path, body in (
                ("GET", "/api/state", None),
                ("GET", "/api/events?since=0", None),
                ("PUT", "/api/mode", {"mode": rng.choice(["improved", "conventional"])}),
                ("PUT", "/api/path", {"waypoints": [[0, 0]]}),  # refused
            ):
                response = await http.request(method, path, json=body)
                tally.rest_calls += 1
                tally.rest_5xx += response.status_code >= 500
            await asyncio.sleep(0.05)
        return
    if behaviour in ("stall", "abort"):
        reader, writer = await asyncio.open_connection(host, port)
        key = "dGhlIHNhbXBsZSBub25jZQ=="
        writer.write(
            (
                f"GET /ws/telemetry HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                "Sec-WebSocket-Version: 13\r\n\r\n"
            ).encode()
        )
        await writer.drain()
        await reader.readuntil(b"\r\n\r\n")
        tally.connections += 1
        if behaviour == "stall":
            await asyncio.sleep(hold)  # read nothing
        transport = writer.transport
        transport.abort()
        return
    async with websockets.connect(url, max_size=2**22, open_timeout=10) as ws:
        tally.connections += 1
        next_command = time.monotonic() + rng.uniform(0.1, 1.0)
        while (left := end - time.monotonic()) > 0:
            if behaviour == "steer" and time.monotonic() >= next_command:
                await ws.send(json.dumps({"type": "command", "id": 1, **rng.choice(COMMANDS)}))
                tally.commands += 1
                next_command = time.monotonic() + rng.uniform(0.1, 1.0)
            try:
                frame = json.loads(await asyncio.wait_for(ws.recv(), min(left, 0.2)))
            except TimeoutError:
                continue
            tally.frames += frame["type"] == "telemetry"
            tally.acks += frame["type"] == "ack"
            tally.refusals += frame["type"] == "error"


async def soak(args: argparse.Namespace, base: str, pid: int) -> dict[str, Any]:
    url = base.replace("http", "ws", 1) + "/ws/telemetry"
    tally = Tally()
    stop = asyncio.Event()
    rng = random.Random(args.seed)
    workers = [
        asyncio.create_task(worker(url, base, random.Random(rng.random()), tally, stop))
        for _ in range(args.workers)
    ]
    target_s = args.sim_hours * 3600.0
    wall_cap = target_s / args.speed * 2.0 + 60.0
    samples: list[tuple[float, float]] = []  # (sim t_s, RSS MB)
    health: dict[str, Any] = {}
    start = time.monotonic()
    async with httpx.AsyncClient(base_url=base, timeout=10) as http:
        while time.monotonic() - start < wall_cap:
            health = (await http.get("/healthz")).json()
            metrics = (await http.get("/api/metrics")).json()
            tally.non_finite += non_finite(health, "healthz") + non_finite(metrics, "metrics")
            t_s = health["loop"]["t_s"]
            samples.append((t_s, rss_mb(pid)))
            if t_s >= target_s:
                break
            await asyncio.sleep(1.0)
    wall = time.monotonic() - start
    stop.set()
    await asyncio.gather(*workers, return_exceptions=True)
    warm = [(t, m) for t, m in samples if t >= WARMUP_SIM_S]
    return {
        "wall_s": wall,
        "sim_s": samples[-1][0],
        "rss_start_mb": samples[0][1],
        "rss_warm_mb": warm[0][1] if warm else math.nan,
        "rss_end_mb": samples[-1][1],
        "rss_max_mb": max(m for _, m in samples),
        "growth_mb_per_sim_hour": slope(warm) * 3600.0,
        "tally": tally,
        "health": health,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim-hours", type=float, default=1.0)
    parser.add_argument("--speed", type=float, default=50.0)
    parser.add_argument("--workers", type=int, default=12, help="client loops at once")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-scene", action="store_true", help="without the viser scene")
    args = parser.parse_args()

    serve_args = ["--speed", str(args.speed), "--log-level", "info"]
    serve_args += ["--no-scene"] if args.no_scene else ["--viser-port", str(free_port())]
    with service(serve_args) as served:
        result = asyncio.run(soak(args, served.base, served.process.pid))
    text = served.output()
    errors = [
        line
        for line in text.splitlines()
        if line.startswith(("ERROR", "CRITICAL")) or "Traceback" in line
    ]
    warnings = [line for line in text.splitlines() if line.startswith("WARNING")]
    tally: Tally = result["tally"]
    loop = result["health"].get("loop", {})
    stream = result["health"].get("stream", {})
    print(
        f"soak: {result['sim_s'] / 3600:.3f} simulated h in {result['wall_s']:.1f} s wall "
        f"(speed {args.speed:g}×, {args.workers} client loops, scene {'off' if args.no_scene else 'on'})"
    )
    print(
        f"  resident memory: start {result['rss_start_mb']:.1f} MB, after warm-up "
        f"{result['rss_warm_mb']:.1f} MB, end {result['rss_end_mb']:.1f} MB, "
        f"max {result['rss_max_mb']:.1f} MB"
    )
    print(
        f"  growth: {result['growth_mb_per_sim_hour']:+.2f} MB per simulated hour "
        "(least squares after warm-up; target < 20)"
    )
    print(
        f"  clients: {tally.connections} connections {tally.behaviours}; "
        f"{tally.frames} telemetry frames read; {tally.commands} commands "
        f"({tally.acks} acks, {tally.refusals} refusals); {tally.rest_calls} REST calls "
        f"({tally.rest_5xx} 5xx); client-side errors {tally.client_errors}"
    )
    print(
        f"  loop: lag {loop.get('lag_s')} s, slipped {loop.get('slipped_s')} s, "
        f"overruns {loop.get('overruns')}, state {loop.get('state')}; stream published "
        f"{stream.get('published')}, sent {stream.get('sent')}, dropped {stream.get('dropped')}"
    )
    print(
        f"  log: {len(errors)} error lines, {len(warnings)} warnings; "
        f"non-finite metrics: {len(tally.non_finite)}"
    )
    for line in errors[:10]:
        print(f"    {line}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
