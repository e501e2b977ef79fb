"""WebSocket fuzzing against a real ``agv-twin serve``: several clients at once send random and
malformed frames (truncated JSON, deep nesting, huge numbers, NaN, wrong types, unknown
commands, binary, oversized). Each frame gets an error frame (or an ack, if chance made it a
valid command), or, past the protocol's size limit, a clean close; the service stays up, and a
client that only watches receives the telemetry the service publishes meanwhile.
"""

import asyncio
import contextlib
import dataclasses
import json
import random
import subprocess
import sys
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest
import websockets

from server.schemas import TelemetryFrame, server_frame_adapter
from server.serve import PROTOCOL_SIZE_FACTOR
from server.settings import ServerSettings
from tests.server.conftest import LiveServer
from tests.server.procs import Served, own_live_server, serve
from tests.server.test_fuzz_http import finite_numbers
from tests.server.wsclient import Stream, connect

#: Fuzzing clients at once, and frames each sends.
CLIENTS = 6
FRAMES_PER_CLIENT = 1000
LIMIT = ServerSettings().ws_max_message_bytes
#: The watcher must receive at least this share of the telemetry frames the service published
#: while it watched. Not all: every command the fuzzers get through publishes a fresh frame at
#: once (read-after-write), and a burst of those supersedes itself, so the stale ones are rightly
#: dropped. The rate itself is a benchmark's figure (benchmarks/bench_server.py): it depends on
#: the machine's load.
RECEIVED_SHARE = 0.5
#: The longest the watcher may go without a frame meanwhile: the stream slows on a loaded
#: machine (over a second at a load average of 12 on two cores), but it must not stop for
#: anyone (a freeze by one request lasted tens of seconds).
LONGEST_GAP_S = 5.0

Frame = dict[str, Any]
Payload = str | bytes


@pytest.fixture(scope="module")
def fuzz_server() -> Iterator[Served]:
    # The throttle is raised here, so that the frames are parsed (test_access checks it).
    env = {"AGV_TWIN_WS_COMMAND_RATE_HZ": "10000", "AGV_TWIN_WS_COMMAND_BURST": "10000"}
    with serve(["--no-scene", "--log-level", "warning"], env=env) as served:
        yield served


def _command(rng: random.Random) -> Frame:
    name = rng.choice(["set_speed", "set_mode", "step", "reset", "set_path", "pause", "resume"])
    args = {
        "set_speed": {"speed": rng.choice([1.0, 0.5, 2.0])},
        "set_mode": {"mode": rng.choice(["improved", "conventional"])},
        "step": {"steps": 1},
        "reset": {"seed": rng.randrange(100)},
        "set_path": {"preset": rng.choice(["trapezoid", "curve"])},
    }.get(name)
    frame: Frame = {"type": "command", "id": rng.randrange(10**6), "name": name}
    if args is not None:
        frame["args"] = args
    return frame


def _junk(rng: random.Random, depth: int = 0) -> Any:
    kind = rng.randrange(9 if depth < 4 else 5)
    if kind == 0:
        return rng.choice([None, True, False])
    if kind == 1:
        return rng.choice([0, -1, 2**63, -(2**64), 10**30, rng.randrange(-(10**9), 10**9)])
    if kind == 2:
        return rng.choice([0.0, -0.0, 1e308, -1e-308, 5e-324, rng.uniform(-1e6, 1e6)])
    if kind == 3:
        return "".join(chr(rng.randrange(32, 0x2FFF)) for _ in range(rng.randrange(20)))
    if kind == 4:
        return rng.choice(["NaN", "Infinity", "-Infinity", "nan", "1e999", ""])
    if kind in (5, 6):
        return [_junk(rng, depth + 1) for _ in range(rng.randrange(4))]
    return {
        rng.choice(["type", "id", "name", "args", "token", "x", "speed", "steps"]): _junk(
            rng, depth + 1
        )
        for _ in range(rng.randrange(5))
    }


def _wrong_types(rng: random.Random) -> str:
    frame: Frame = _command(rng)
    key = rng.choice(["type", "id", "name", "args"])
    frame[key] = _junk(rng)
    if "args" in frame and isinstance(frame["args"], dict) and frame["args"] and rng.random() < 0.5:
        arg = rng.choice(list(frame["args"]))
        frame["args"][arg] = _junk(rng)
    return json.dumps(frame)


GENERATORS: dict[str, Callable[[random.Random], Payload]] = {
    "truncated": lambda r: (t := json.dumps(_command(r)))[: r.randrange(1, len(t))],
    "deep_list": lambda r: "[" * r.choice([100, 1000, 20_000]) + "]" * r.choice([0, 100]),
    "deep_args": lambda r: (
        '{"type":"command","name":"set_speed","args":'
        + '{"a":' * r.choice([50, 500, 5000])
        + "1"
        + "}" * r.choice([0, 50, 500, 5000])
        + "}"
    ),
    "huge_number": lambda r: (
        '{"type":"command","id":1,"name":"set_speed","args":{"speed":'
        + r.choice(["1e400", "-1e400", "9" * 5000, "1" + "0" * 400, "1.0e-400"])
        + "}}"
    ),
    "nan": lambda r: (
        '{"type":"command","id":2,"name":"'
        + r.choice(['set_speed","args":{"speed":', 'step","args":{"steps":'])
        + r.choice(["NaN", "Infinity", "-Infinity", '"NaN"', '"inf"'])
        + "}}"
    ),
    "wrong_types": _wrong_types,
    "junk": lambda r: json.dumps(_junk(r)),
    "unknown": lambda r: json.dumps(
        {"type": "command", "id": "u", "name": r.choice(["fly", "rm -rf", "", "x" * 64, "PAUSE"])}
    ),
    "not_command": lambda r: json.dumps(
        {"type": r.choice(["ack", "hello", "Command", 7]), "id": 3}
    ),
    "binary": lambda r: r.randbytes(r.randrange(1, 2000)),
    "text_garbage": lambda r: "".join(
        chr(r.randrange(1, 0xD7FF)) for _ in range(r.randrange(1, 300))
    ),
    "oversized": lambda r: json.dumps(
        {
            "type": "command",
            "name": "set_path",
            "args": {"x": "a" * (LIMIT + r.randrange(1, LIMIT))},
        }
    ),
    "valid": lambda r: json.dumps(_command(r)),
}
#: Past this size the protocol layer closes the connection (1009) instead of answering.
PROTOCOL_LIMIT = LIMIT * PROTOCOL_SIZE_FACTOR


async def _answer(stream: Stream) -> Frame:
    frame = await stream.next(lambda f: f["type"] in ("ack", "error"), timeout=20)
    frame.pop("_received", None)
    server_frame_adapter.validate_python(frame)
    return frame


async def _fuzz_client(url: str, seed: int, tally: dict[str, int]) -> None:
    rng = random.Random(seed)
    names = list(GENERATORS)
    async with connect(url) as ws:
        stream = Stream(ws)
        for _ in range(FRAMES_PER_CLIENT):
            kind = rng.choice(names)
            payload = GENERATORS[kind](rng)
            await ws.send(payload)
            frame = await _answer(stream)
            if kind == "valid":
                # A valid command may still not fit the state (a step while running: 409).
                assert frame["type"] == "ack" or frame["code"] == 409, frame
            elif frame["type"] == "ack":
                kind = "accepted_by_chance"
            else:
                assert 400 <= frame["code"] < 500, (kind, payload[:200], frame)
            tally[kind] = tally.get(kind, 0) + 1
        # One frame past the protocol's limit: a clean close with "message too big".
        await ws.send("x" * (PROTOCOL_LIMIT + 1))
        with pytest.raises(websockets.ConnectionClosed) as closed:
            while True:
                await stream.recv(20)
        assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009
        tally["protocol_oversized"] = tally.get("protocol_oversized", 0) + 1


#: The watching client, run in a process of its own: in the test's process it would share one
#: event loop and one interpreter lock with the clients that fuzz, and the frames it could not
#: read in time (dropped by the service as stale, as they should be) would be the test's doing.
#: It counts the telemetry frames of the main twin until its standard input closes (over a
#: second at least), then prints the count, how many the service published meanwhile (the span
#: of their ``seq``, which counts every frame the service built for that twin) and the longest
#: wait between two frames on the service's own ``wall_time`` stamps.
WATCHER = """
import json, sys, threading, time
from websockets.sync.client import connect
done = threading.Event()
threading.Thread(target=lambda: (sys.stdin.read(), done.set()), daemon=True).start()
with connect(sys.argv[1], max_size=None) as ws:
    first = last = None
    count = 0
    longest_gap = 0.0
    print("ready", flush=True)
    start = time.monotonic()
    while not done.is_set() or time.monotonic() - start < 1.0:
        frame = json.loads(ws.recv(timeout=20))
        if frame["type"] == "telemetry" and frame["twin"] == "main":
            if first is None:
                first = last = frame
                continue
            count += 1
            longest_gap = max(longest_gap, frame["wall_time"] - last["wall_time"])
            last = frame
print(count, last["seq"] - first["seq"], longest_gap, flush=True)
"""


@dataclasses.dataclass(frozen=True)
class Watched:
    """What the watcher saw: frames received, frames the service published meanwhile, and the
    longest wait between two of them (s)."""

    received: int
    published: int
    longest_gap_s: float

    def check(self, what: str) -> None:
        print(
            f"watcher during {what}: {self.received} of {self.published} telemetry frames,"
            f" longest gap {self.longest_gap_s:.2f} s"
        )
        assert self.received >= RECEIVED_SHARE * self.published, (what, self)
        # The stream never stopped meanwhile (a loaded machine slows it; it must not halt it).
        assert self.longest_gap_s < LONGEST_GAP_S, (what, self)


@contextlib.contextmanager
def _watching(url: str) -> Iterator[Callable[[], Watched]]:
    """A watcher process on ``url``; call the yielded function to stop it and get its figures."""
    process = subprocess.Popen(
        [sys.executable, "-c", WATCHER, url],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert process.stdout is not None and process.stdin is not None
    try:
        assert process.stdout.readline().strip() == "ready"

        def stop() -> Watched:
            assert process.stdin is not None and process.stdout is not None
            process.stdin.close()
            received, published, gap = process.stdout.readline().split()
            return Watched(int(received), int(published), float(gap))

        yield stop
    finally:
        if process.poll() is None:
            process.kill()
        process.wait(timeout=30)


def test_malformed_frames_from_several_clients(fuzz_server: Served) -> None:
    url = fuzz_server.ws_url
    tally: dict[str, int] = {}

    async def run() -> None:
        await asyncio.gather(*(_fuzz_client(url, seed, tally) for seed in range(CLIENTS)))

    with _watching(url) as stop_watching:
        asyncio.run(run())
        watched = stop_watching()

    sent = sum(tally.values())
    print(f"\nWS fuzz: {sent} frames from {CLIENTS} clients: {tally}")
    assert sent == CLIENTS * (FRAMES_PER_CLIENT + 1)
    health = httpx.get(f"{fuzz_server.base}/healthz", timeout=10).json()
    assert health["status"] == "ok", health
    state = TelemetryFrame.model_validate_json(
        httpx.get(f"{fuzz_server.base}/api/state", timeout=10).content
    )
    finite_numbers(state.model_dump(), "state")
    watched.check("the fuzzing")


@pytest.fixture(scope="module")
def live() -> Iterator[LiveServer]:
    with own_live_server() as server:
        yield server


def test_a_flooding_client_is_cut_off_and_the_others_keep_their_stream(live: LiveServer) -> None:
    """Default limits: a client sending as fast as it can, reading only its answers."""

    async def flood() -> tuple[int, int | None]:
        frame = json.dumps({"type": "command", "name": "set_speed", "args": {"speed": 1.0}})
        sent = 0
        async with connect(live.ws_url) as ws:

            async def read() -> int | None:
                try:
                    while True:
                        answer = json.loads(await asyncio.wait_for(ws.recv(), 20))
                        if answer["type"] == "error":
                            codes[answer["code"]] = codes.get(answer["code"], 0) + 1
                except websockets.ConnectionClosed as exc:
                    return exc.rcvd.code if exc.rcvd else None

            reader = asyncio.create_task(read())
            with contextlib.suppress(websockets.ConnectionClosed):
                for _ in range(100_000):
                    await ws.send(frame)
                    sent += 1
                    if sent % 10 == 0:
                        await asyncio.sleep(0)  # let the reader run
            return sent, await reader

    codes: dict[int, int] = {}
    with _watching(live.ws_url) as stop_watching:
        sent, code = asyncio.run(flood())
        watched = stop_watching()
    print(f"\nflood: cut off after {sent} frames, errors {codes}, close {code}")
    assert code == 1008
    assert codes.get(429, 0) > 0 and set(codes) == {429}
    assert live.get("/healthz")["status"] == "ok"
    watched.check("the flood")
