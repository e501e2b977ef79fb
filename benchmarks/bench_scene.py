"""What a big path change costs the stream while the 3-D scene draws it.

Starts ``agv-twin serve`` with its viser scene on free ports (from this checkout, or from the
source tree ``--root`` names, to compare with another version), connects ``--scene-clients``
viser WebSocket clients that read every message the scene sends (as a browser's page would)
and one telemetry watcher that notes when each frame arrives. Then, ``--repeats`` times, it
puts a path with ``--nails`` explicit nails (``PUT /api/path``: a straight line of 1000 m, a
nail every 0.1 m) and prints, per change:

- ``put_s``: the PUT's wall time, until its answer;
- ``gap_ms``: the longest time between two of the watcher's frames, from the PUT until
  ``--after`` seconds after its answer (the stream's period is 20 ms at 50 Hz);
- ``fps``: the watcher's frames per second over that window, and ``fps_before`` over as long
  a window before the PUT;
- ``scene_s``: from the PUT until every scene client had the new nails (the ``/nails`` node,
  or the last nail's own node where each nail is one), and ``scene_kB`` / ``scene_msgs``: what
  one scene client received for the change (also the frames it streams meanwhile).

``--no-scene`` serves without the scene, for the service's own share of the figures.

Prints the figures; asserts nothing. ``python benchmarks/bench_scene.py --help``.
"""

import argparse
import asyncio
import itertools
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import msgspec
import viser
import websockets
import zstandard
from service import ROOT, free_port, service
from websockets.typing import Subprotocol


def decode_viser(raw: bytes) -> list[dict[str, Any]]:
    """One viser window: lengths, zstd-compressed msgpack, then raw buffers."""
    inner_size = int.from_bytes(raw[:8], "little")
    compressed_size = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        raw[16 : 16 + compressed_size], max_output_size=inner_size
    )
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


@dataclass
class SceneClient:
    """A viser client: when each node name arrived last, and what it received."""

    arrived: dict[str, float] = field(default_factory=dict)
    bytes_in: int = 0
    messages: int = 0
    ready: asyncio.Event = field(default_factory=asyncio.Event)

    async def follow(self, url: str) -> None:
        protocol = Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(url, subprotocols=[protocol], max_size=None) as ws:
            async for raw in ws:
                if not isinstance(raw, bytes):
                    continue
                now = time.monotonic()
                self.bytes_in += len(raw)
                for message in decode_viser(raw):
                    self.messages += 1
                    name = message.get("name")
                    if isinstance(name, str):
                        self.arrived[name] = now
                self.ready.set()


@dataclass
class Watcher:
    """The telemetry frames' arrival times (monotonic seconds)."""

    times: list[float] = field(default_factory=list)
    ready: asyncio.Event = field(default_factory=asyncio.Event)

    async def follow(self, url: str) -> None:
        async with websockets.connect(url, max_size=2**24) as ws:
            async for message in ws:
                if '"type":"telemetry"' in message[:40] and '"twin":"main"' in message[:200]:
                    self.times.append(time.monotonic())
                    self.ready.set()

    def window(self, start: float, stop: float) -> tuple[float, float]:
        """The longest gap (s) between frames in [start, stop] (its edges count as frames),
        and the frames per second there."""
        inside = [t for t in self.times if start <= t <= stop]
        edges = [start, *inside, stop]
        gap = max(b - a for a, b in itertools.pairwise(edges))
        return gap, len(inside) / (stop - start)


def path_body(nails: int, offset_m: float) -> dict[str, Any]:
    xs = [-499.5 + 0.1 * i for i in range(nails)]
    return {
        "waypoints": [[-500.0, offset_m], [max(500.5, xs[-1] + 0.5), offset_m]],
        "closed": False,
        "nails": [[round(x, 3), offset_m] for x in xs],
    }


async def bench(args: argparse.Namespace) -> None:
    viser_port = free_port()
    scene = not args.no_scene
    serve_args = ["--viser-port", str(viser_port), "--seed", "1", "--log-level", "warning"]
    if not scene:
        serve_args.append("--no-scene")
    with service(serve_args, root=Path(args.root).resolve(), startup_s=90.0) as served:
        port, base = served.port, served.base
        tasks: list[asyncio.Task[None]] = []
        try:
            watcher = Watcher()
            clients = [SceneClient() for _ in range(args.scene_clients if scene else 0)]
            tasks.append(asyncio.create_task(watcher.follow(f"ws://127.0.0.1:{port}/ws/telemetry")))
            for client in clients:
                tasks.append(asyncio.create_task(client.follow(f"ws://127.0.0.1:{viser_port}")))
            await asyncio.wait_for(watcher.ready.wait(), 30)
            for client in clients:
                await asyncio.wait_for(client.ready.wait(), 30)
            await asyncio.sleep(args.after)  # the first scene and the stream settle
            last_nail = {"/nails", f"/nails/{args.nails - 1}"}
            print(
                f"{args.nails} nails, {len(clients)} scene client(s)"
                f"{'' if scene else ' (no scene: the service alone)'}, "
                f"root {Path(args.root).resolve()}, load {os.getloadavg()[0]:.2f}"
            )
            print("change  put_s  gap_ms  fps  fps_before  scene_s  scene_kB  scene_msgs")
            async with httpx.AsyncClient(base_url=base, timeout=300.0) as http:
                for repeat in range(args.repeats):
                    body = path_body(args.nails, 0.05 * (repeat % 2))
                    before = [(c.bytes_in, c.messages) for c in clients]
                    start = time.monotonic()
                    response = await http.put(
                        "/api/path",
                        content=json.dumps(body).encode(),
                        headers={"Content-Type": "application/json"},
                    )
                    answered = time.monotonic()
                    if response.status_code != 200:
                        raise SystemExit(f"PUT /api/path → {response.status_code}: {response.text}")
                    deadline = answered + max(args.after, 60.0)
                    while time.monotonic() < deadline and not all(
                        max((c.arrived.get(n, 0.0) for n in last_nail), default=0.0) > start
                        for c in clients
                    ):
                        await asyncio.sleep(0.02)
                    scene_done = max(
                        (max(c.arrived.get(n, 0.0) for n in last_nail) for c in clients),
                        default=answered,
                    )
                    stop = max(answered, scene_done) + args.after
                    await asyncio.sleep(max(0.0, stop - time.monotonic()))
                    gap, fps = watcher.window(start, stop)
                    _, fps_before = watcher.window(start - (stop - start), start)
                    kb = (clients[0].bytes_in - before[0][0]) / 1e3 if clients else 0.0
                    msgs = clients[0].messages - before[0][1] if clients else 0
                    print(
                        f"{repeat + 1:>6}  {answered - start:5.2f}  {gap * 1e3:6.0f}  {fps:4.1f}"
                        f"  {fps_before:10.1f}  {scene_done - start:7.2f}  {kb:8.0f}  {msgs:10d}"
                    )
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--nails", type=int, default=10_000, help="nails of the path (≤ 10000)")
    parser.add_argument("--repeats", type=int, default=3, help="path changes to measure")
    parser.add_argument("--scene-clients", type=int, default=1, help="viser clients connected")
    parser.add_argument(
        "--after", type=float, default=3.0, help="seconds watched after each change settles"
    )
    parser.add_argument(
        "--no-scene", action="store_true", help="serve without the scene: the service's own cost"
    )
    parser.add_argument(
        "--root", default=str(ROOT), help="source tree to serve (default: this checkout)"
    )
    asyncio.run(bench(parser.parse_args(argv)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
