"""The attacks of the hardening review, at full size, against a real ``agv-twin serve``.

A watcher on the telemetry WebSocket counts the main twin's frames in each wall second while an
attack runs (and for ``--settle`` seconds after it); the service's resident memory is read from
/proc before and after. The watcher runs in a process of its own: the attacks make their bodies
(a 10 000-row CSV, 100 MB of cookie) in this one, and a watcher beside them would count its own
stalls as the service's. Per attack the benchmark prints what the service answered, the fewest
frames the watcher got in any second of it (against the stream rate), the longest gap between
two frames, and the growth of the resident memory. The target: ≥ 45 frames in every second
(at 50 Hz) and ≤ 50 MB of growth. The figures are the machine's as much as the service's: on a
loaded 2-core machine the watcher itself is starved (note ``uptime`` beside them).

    python benchmarks/bench_attacks.py [--scene] [--only NAME …]

Asserts nothing.
"""

import argparse
import asyncio
import itertools
import json
import math
import multiprocessing
import multiprocessing.context
import multiprocessing.sharedctypes
import os
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from multiprocessing.synchronize import Event

import httpx
import websockets
from service import free_port, rss_mb, service

#: Most arrivals the watcher keeps (at 50 Hz, some 5.5 hours).
MAX_ARRIVALS = 1_000_000


def watch(
    url: str,
    arrivals: "multiprocessing.sharedctypes.SynchronizedArray[float]",
    count: "multiprocessing.sharedctypes.Synchronized[int]",
    stop: Event,
) -> None:
    """In the watcher's process: note the monotonic time of each of the main twin's telemetry
    frames in ``arrivals`` (``count`` of them so far) until ``stop`` is set."""

    async def run() -> None:
        async with websockets.connect(url, max_size=2**24) as ws:
            while not stop.is_set():
                try:
                    text = await asyncio.wait_for(ws.recv(), 0.5)
                except TimeoutError:
                    continue
                frame = json.loads(text)
                if frame.get("type") == "telemetry" and frame.get("twin") == "main":
                    index = count.value
                    if index < MAX_ARRIVALS:
                        arrivals[index] = time.monotonic()
                        count.value = index + 1

    asyncio.run(run())


@dataclass
class Watcher:
    """Counts the main twin's telemetry frames per wall second, from a process of its own
    (monotonic time is the machine's, so its arrivals compare with this process's clock)."""

    url: str
    context: multiprocessing.context.SpawnContext = field(
        default_factory=lambda: multiprocessing.get_context("spawn")
    )

    def __post_init__(self) -> None:
        self._arrivals = self.context.Array("d", MAX_ARRIVALS, lock=False)
        self._count = self.context.Value("q", 0, lock=False)
        self._stop = self.context.Event()
        self._process = self.context.Process(
            target=watch, args=(self.url, self._arrivals, self._count, self._stop), daemon=True
        )

    def start(self) -> None:
        self._process.start()

    def stop(self) -> None:
        self._stop.set()
        self._process.join(timeout=10)
        if self._process.is_alive():
            self._process.kill()

    @property
    def arrivals(self) -> list[float]:
        return list(self._arrivals[: self._count.value])

    def figures(self, start: float, end: float) -> tuple[int, float]:
        """Fewest frames in a whole second of [start, end), and the longest gap, s."""
        inside = [t for t in self.arrivals if start <= t < end]
        seconds = max(1, int(end - start))
        counts = [0] * seconds
        for t in inside:
            index = int(t - start)
            if index < seconds:
                counts[index] += 1
        edges = [start, *inside, end]
        gap = max(b - a for a, b in itertools.pairwise(edges))
        return min(counts), gap


# --------------------------------------------------------------------------- the attacks

Attack = Callable[[str], Awaitable[str]]


def long_route(length_km: float) -> list[list[float]]:
    """An open zig-zag of about ``length_km`` within the twin's ±1000 m."""
    legs = max(2, math.ceil(length_km * 1000 / 1900))
    return [[-950.0 + 1900.0 * (i % 2), -950.0 + 1900.0 * i / legs] for i in range(legs + 1)]


async def maximal_path(base: str) -> str:
    # 999 m at 0.1 m: 9 986 nails, just under MAX_NAILS (10 000).
    body = {"waypoints": [[0.0, 0.0], [999.0, 0.0]], "closed": False, "nail_spacing_m": 0.1}
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        answer = await http.put("/api/path", json=body)
        nails = len((await http.get("/api/path")).content)
    return f"{answer.status_code}, GET /api/path {nails / 1e3:.0f} kB"


async def nails_over_the_limit(base: str) -> str:
    body = {"waypoints": long_route(198.0), "closed": False, "nail_spacing_m": 0.1}
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        answer = await http.put("/api/path", json=body)
    return f"{answer.status_code} ({answer.json()['errors'][0]['field']})"


async def explicit_nails(base: str) -> str:
    rows = "\n".join(f"{0.5 + 0.1 * i:.1f},0" for i in range(9_990))
    body = {
        "path": {"waypoints": [[0.0, 0.0], [1000.0, 0.0]], "closed": False},
        "nail_map_csv": "x_m,y_m\n" + rows,
    }
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        answer = await http.put("/api/scenario", json=body)
    return str(answer.status_code)


async def csv_100k_rows(base: str) -> str:
    rows = "\n".join(f"{0.5 + i * 0.01:.2f},0" for i in range(100_000))
    body = {"nail_map_csv": "x_m,y_m\n" + rows}
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        answer = await http.put("/api/scenario", json=body)
    return f"{answer.status_code} ({len(rows) / 1e6:.1f} MB)"


async def huge_cookie(base: str) -> str:
    host, port = base.removeprefix("http://").split(":")
    reader, writer = await asyncio.open_connection(host, int(port))
    writer.write(f"GET /api/state HTTP/1.1\r\nHost: {host}\r\nCookie: ".encode())
    chunk = b"a" * 65_536
    sent = 0
    try:
        while sent < 100_000_000:
            writer.write(chunk)
            await writer.drain()
            sent += len(chunk)
    except (ConnectionError, OSError):
        pass
    try:
        head = await reader.read(200)
    except (ConnectionError, OSError):
        head = b""
    status = head.split(b"\r\n", 1)[0].decode(errors="replace")
    writer.close()
    return f"{status or 'closed'} after {sent / 1e6:.1f} MB sent"


async def slowloris(base: str) -> str:
    host, port = base.removeprefix("http://").split(":")
    writers = []
    for _ in range(200):
        try:
            _, writer = await asyncio.open_connection(host, int(port))
        except OSError:
            break
        writer.write(b"GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\n")
        writers.append(writer)
    end = time.monotonic() + 12.0
    alive = len(writers)
    while time.monotonic() < end:
        alive = 0
        for writer in writers:
            try:
                writer.write(b"X-a: b\r\n")
                await writer.drain()
                alive += not writer.is_closing()
            except (ConnectionError, OSError):
                pass
        await asyncio.sleep(1.0)
    for writer in writers:
        writer.close()
    return f"{len(writers)} opened, {alive} still open after 12 s"


async def path_burst(base: str) -> str:
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        answers = await asyncio.gather(
            *(
                http.put("/api/path", json={"waypoints": [[0, 0], [20.0 + i, 0], [20.0 + i, 5]]})
                for i in range(50)
            )
        )
    statuses: dict[int, int] = {}
    for answer in answers:
        statuses[answer.status_code] = statuses.get(answer.status_code, 0) + 1
    return ", ".join(f"{n}× {code}" for code, n in sorted(statuses.items()))


async def step_a_minute(base: str) -> str:
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        await http.post("/api/sim/pause")
        answer = await http.post("/api/sim/step", json={"steps": 60_000})
        await http.post("/api/sim/resume")
    return str(answer.status_code)


ATTACKS: dict[str, Attack] = {
    "maximal_path": maximal_path,
    "nails_over_the_limit": nails_over_the_limit,
    "explicit_nails": explicit_nails,
    "csv_100k_rows": csv_100k_rows,
    "huge_cookie": huge_cookie,
    "slowloris": slowloris,
    "path_burst": path_burst,
    "step_a_minute": step_a_minute,
}


async def restore(base: str) -> None:
    async with httpx.AsyncClient(base_url=base, timeout=120) as http:
        await http.put("/api/path", json={"preset": "trapezoid"})
        await http.post("/api/sim/resume")


async def run(args: argparse.Namespace, base: str, pid: int) -> None:
    watcher = Watcher(base.replace("http", "ws", 1) + "/ws/telemetry")
    watcher.start()
    try:
        await _run(args, base, pid, watcher)
    finally:
        watcher.stop()


async def _run(args: argparse.Namespace, base: str, pid: int, watcher: Watcher) -> None:
    await asyncio.sleep(2.0)
    print(f"load average {os.getloadavg()[0]:.1f}; stream 50 Hz; target ≥ 45 frames every second")
    print(f"{'attack':22} {'answer':44} {'min fps':>7} {'gap s':>6} {'RSS +MB':>8} {'load':>5}")
    for name in args.only or ATTACKS:
        await restore(base)
        await asyncio.sleep(1.0)
        before = rss_mb(pid)
        start = time.monotonic()
        answer = await ATTACKS[name](base)
        await asyncio.sleep(args.settle)
        end = time.monotonic()
        fewest, gap = watcher.figures(start, end)
        growth = rss_mb(pid) - before
        load = os.getloadavg()[0]
        print(
            f"{name:22} {answer[:44]:44} {fewest:7d} {gap:6.2f} {growth:8.1f} {load:5.1f}",
            flush=True,
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", action="store_true", help="run the viser scene too")
    parser.add_argument("--settle", type=float, default=3.0, help="seconds watched after each")
    parser.add_argument("--only", nargs="*", choices=sorted(ATTACKS), help="attacks to run")
    args = parser.parse_args()
    scene = ["--viser-port", str(free_port())] if args.scene else ["--no-scene"]
    with service(scene) as served:
        asyncio.run(run(args, served.base, served.process.pid))


if __name__ == "__main__":
    main()
