"""Recordings: MCAP files that Foxglove opens, read back with the ``mcap`` reader.

The content test ticks a loop by hand (as tests/server/test_loop.py does) with a recording
tapping it, and compares the file with what a WebSocket client was sent over the same span.
"""

import asyncio
import itertools
import json
import os
import signal
import subprocess
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import httpx
from fastapi.testclient import TestClient
from mcap.reader import make_reader

from server.app import create_app
from server.commands import Reset, SetCompare, SetPath
from server.events import EventLog
from server.hub import Hub
from server.loop import SimLoop
from server.recording import RecordingManager
from server.settings import ServerSettings
from tests.server.conftest import local_client, wait_for
from tests.server.procs import serve
from tests.server.test_loop import FakeClock
from twin import PathConfig, TwinConfig

FOXGLOVE_SCHEMAS = {
    "foxglove.FrameTransforms",
    "foxglove.PoseInFrame",
    "foxglove.SceneUpdate",
    "foxglove.Log",
}


def read(path: Path) -> dict[str, Any]:
    """What a reader finds in a recording: schemas, channels, messages by topic, metadata."""
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        messages: dict[str, list[tuple[int, int, bytes]]] = defaultdict(list)
        for _schema, channel, message in reader.iter_messages(log_time_order=False):
            messages[channel.topic].append((message.log_time, message.publish_time, message.data))
        return {
            "schemas": {s.name: s for s in summary.schemas.values()},
            "channels": {c.topic: c for c in summary.channels.values()},
            "counts": dict(summary.statistics.channel_message_counts),
            "messages": dict(messages),
            "metadata": {m.name: m.metadata for m in reader.iter_metadata()},
        }


def test_a_recording_holds_what_the_websocket_sent_across_a_reset_and_a_path_change(
    tmp_path: Path,
) -> None:
    async def body() -> tuple[Path, list[str]]:
        clock = FakeClock()
        hub = Hub(telemetry_slots=1000, event_slots=1000)
        settings = ServerSettings(
            tick_rate_hz=100.0, stream_rate_hz=50.0, recordings_dir=tmp_path, log_level="warning"
        )
        loop = SimLoop(settings, TwinConfig(), hub, EventLog(1000), clock=clock)
        recordings = RecordingManager(settings, loop)
        loop.add_tap(recordings.on_frame)
        channel = hub.connect()
        await loop.start(run=False)
        await recordings.open()

        async def run_for(seconds: float) -> None:
            for _ in range(round(seconds / 0.01)):
                clock.now += 0.01
                await loop.tick(clock.now)

        await run_for(0.5)
        while channel.pending:  # what was sent before the recording
            await channel.get()
        info = await recordings.start()
        await run_for(1.5)
        await loop.execute(Reset(seed=5))
        await run_for(0.6)
        await loop.execute(SetCompare(preset="conventional", switches={}))
        await run_for(0.6)
        await loop.execute(SetPath(path=PathConfig(preset="curve")))
        await run_for(0.6)
        stopped = await recordings.stop(info.id)
        assert stopped.state == "finished" and stopped.reason == "stopped"
        sent = []
        while channel.pending:
            sent.append(await channel.get())
        return tmp_path / stopped.file, sent

    path, sent = asyncio.run(body())
    found = read(path)
    assert set(found["schemas"]) >= FOXGLOVE_SCHEMAS
    assert {s.encoding for s in found["schemas"].values()} == {"protobuf", "jsonschema"}
    telemetry_schema = json.loads(found["schemas"]["agv_twin.TelemetryFrame"].data)
    assert "$ref" not in json.dumps(telemetry_schema) and "$defs" not in telemetry_schema

    # One message per frame on every channel of a twin.
    for twin in ("main", "compare"):
        topics = [
            f"/{twin}/{t}" for t in ("tf", "pose/true", "pose/estimate", "pose/dead_reckoning")
        ]
        counts = {found["counts"][found["channels"][t].id] for t in [*topics, f"/{twin}/telemetry"]}
        assert len(counts) == 1, (twin, counts)
    assert found["channels"]["/main/tf"].message_encoding == "protobuf"

    # The JSON frames are those the WebSocket sent (the first of each twin: where it stood
    # when the recording started).
    by_type: dict[str, list[str]] = defaultdict(list)
    for text in sent:
        frame = json.loads(text)
        topic = {"telemetry": "telemetry", "nail": "nails", "event": "events"}[frame["type"]]
        by_type[f"/{frame['twin']}/{topic}"].append(text)
    for topic, texts in by_type.items():
        recorded = [data.decode() for _t, _p, data in found["messages"][topic]]
        skip = 1 if topic.endswith("/telemetry") and topic.startswith("/main") else 0
        assert recorded[skip:] == texts, topic
    events = [json.loads(d) for _t, _p, d in found["messages"]["/main/events"]]
    assert next(e["kind"] for e in events) == "recording"
    assert {"sim", "compare", "path"} <= {e["kind"] for e in events}
    assert events[-1]["data"] == {"action": "stopped", "id": path.stem, "reason": "stopped"}

    # Simulated time, monotonic on every channel and across the runs.
    for topic, messages in found["messages"].items():
        stamps = [log_time for log_time, _p, _d in messages]
        assert stamps == sorted(stamps), topic
        assert all(log_time == publish for log_time, publish, _d in messages), topic
    telemetry = [(t, json.loads(d)) for t, _p, d in found["messages"]["/main/telemetry"]]
    runs = [frame["run"] for _t, frame in telemetry]
    assert runs[0] == 1 and runs[-1] == 3 and runs == sorted(runs)
    first_stamp, first = telemetry[0]
    assert first_stamp == round(first["t_s"] * 1e9) and first["t_s"] >= 0.5
    for (t0, f0), (t1, f1) in itertools.pairwise(telemetry):
        if f1["run"] == f0["run"]:
            assert t1 - t0 == round((f1["t_s"] - f0["t_s"]) * 1e9)
        else:  # a new run starts one base step after the last message of the one before
            assert f1["t_s"] == 0.0 and t1 > t0

    # The floor at the start and after the path change; a record per run; the end.
    assert len(found["messages"]["/scene"]) == 2
    assert {"agv-twin", "run-1", "run-2", "run-3", "end"} <= set(found["metadata"])
    run_2 = found["metadata"]["run-2"]
    assert run_2["seed"] == "5" and json.loads(run_2["config"])["path"]["preset"] == "trapezoid"
    assert found["metadata"]["run-3"]["compare_mode"] == "conventional"
    assert found["metadata"]["end"]["reason"] == "stopped"


def recording_client(tmp_path: Path, **settings: Any) -> TestClient:
    return local_client(
        create_app(ServerSettings(log_level="warning", recordings_dir=tmp_path, **settings))
    )


def test_the_api_starts_lists_pages_downloads_and_deletes(tmp_path: Path) -> None:
    with recording_client(tmp_path) as client:
        assert client.get("/api/recordings").json()["recordings"] == []
        started = client.post("/api/recordings")
        assert started.status_code == 200, started.text
        rid = started.json()["id"]
        assert started.json()["state"] == "recording"
        assert client.post("/api/recordings").status_code == 409
        for method in ("GET", "DELETE"):
            assert client.request(method, f"/api/recordings/{rid}").status_code == 409
        assert client.get(f"/api/recordings/{rid}/frames").status_code == 409
        client.put("/api/compare", json={"mode": "conventional"})
        begun_s = client.get("/api/sim").json()["t_s"]
        wait_for(lambda: client.get("/api/sim").json()["t_s"] > begun_s + 1.5, what="1.5 s of run")
        done = client.post(f"/api/recordings/{rid}/stop").json()
        assert done["state"] == "finished" and done["messages"] > 0
        assert client.post(f"/api/recordings/{rid}/stop").json() == done
        listed = client.get("/api/recordings").json()
        assert listed["recordings"] == [done] and listed["used_bytes"] == done["size_bytes"]
        download = client.get(f"/api/recordings/{rid}")
        assert download.status_code == 200 and len(download.content) == done["size_bytes"]
        assert download.content[:8] == b"\x89MCAP0\r\n"

        # Pages of frames: nothing lost, nothing twice, a timestamp never split.
        pages, cursor, skip = [], 0.0, 0
        while True:
            query = f"from_s={cursor}&skip={skip}&limit=3"
            page = client.get(f"/api/recordings/{rid}/frames?{query}").json()
            pages.append(page)
            if not page["truncated"]:
                break
            cursor, skip = page["next_from_s"], page["next_skip"]
        frames = [f for page in pages for f in page["frames"]]
        whole = client.get(f"/api/recordings/{rid}/frames?limit=5000").json()
        assert not whole["truncated"] and frames == whole["frames"]
        assert len(pages) > 3 and all(len(p["frames"]) <= 3 for p in pages)
        for before, after in itertools.pairwise(pages):
            # A page ends at a timestamp's end, unless its frames alone fill it.
            split = before["frames"][-1]["time_s"] == after["frames"][0]["time_s"]
            assert not split or {f["time_s"] for f in before["frames"]} == {after["from_s"]}
        assert {f["topic"] for f in frames} >= {"/main/telemetry", "/compare/telemetry"}
        compare_only = client.get(f"/api/recordings/{rid}/frames?twin=compare&limit=5000").json()
        assert {f["frame"]["twin"] for f in compare_only["frames"]} == {"compare"}
        # The timeline starts where the run was when the recording began (on a busy machine
        # that can be past 1 s), so the span is taken from the recording's first instant.
        start = done["start_t_s"]
        assert start == frames[0]["time_s"] and done["end_t_s"] - start > 1.0
        query = f"from_s={start + 0.5}&to_s={start + 1.0}&limit=5000"
        span = client.get(f"/api/recordings/{rid}/frames?{query}").json()
        assert span["frames"]
        assert all(start + 0.5 <= f["time_s"] < start + 1.0 for f in span["frames"])

        assert client.get("/api/recordings/nope").status_code == 404
        assert client.get("/api/recordings/..%2Fetc").status_code in (404, 422)
        assert client.delete(f"/api/recordings/{rid}").status_code == 200
        assert client.get("/api/recordings").json()["recordings"] == []
        assert not any(tmp_path.iterdir())


def test_the_quota_drops_the_oldest_finished_first_and_says_so(tmp_path: Path) -> None:
    # Three old recordings of 400 kB each (not valid MCAP: they are listed all the same).
    for n, name in enumerate(("20200101T000000Z-1", "20200102T000000Z-1", "20200103T000000Z-1")):
        file = tmp_path / f"{name}.mcap"
        file.write_bytes(b"\0" * 400_000)
        os.utime(file, (1_600_000_000 + n, 1_600_000_000 + n))
    with recording_client(tmp_path, recordings_quota_bytes=1 << 20) as client:
        before = client.get("/api/recordings").json()
        assert [r["state"] for r in before["recordings"]] == ["finished"] * 3
        assert before["used_bytes"] == 1_200_000
        rid = client.post("/api/recordings").json()["id"]
        listed = client.get("/api/recordings").json()
        states = {r["id"]: (r["state"], r["reason"]) for r in listed["recordings"]}
        assert states["20200101T000000Z-1"] == ("dropped", "quota")
        assert states["20200102T000000Z-1"] == ("finished", None)
        assert not (tmp_path / "20200101T000000Z-1.mcap").exists()
        assert listed["used_bytes"] <= listed["quota_bytes"]
        events = client.get("/api/events").json()["events"]
        dropped = [e["data"] for e in events if e.get("kind") == "recording"]
        assert {"action": "dropped", "id": "20200101T000000Z-1", "reason": "quota"} in dropped
        client.post(f"/api/recordings/{rid}/stop")
        assert client.get("/api/recordings/20200101T000000Z-1").status_code == 404


def test_a_shutdown_leaves_a_readable_file(tmp_path: Path) -> None:
    env = {"AGV_TWIN_RECORDINGS_DIR": str(tmp_path)}
    with serve(["--no-scene", "--log-level", "warning"], env=env) as served:
        started = httpx.post(f"{served.base}/api/recordings", timeout=10).json()
        wait_for(
            lambda: httpx.get(f"{served.base}/api/sim", timeout=10).json()["t_s"] > 1.0,
            what="1 s of run",
        )
        served.process.send_signal(signal.SIGTERM)
        try:
            served.process.wait(timeout=10)
        except subprocess.TimeoutExpired as exc:
            raise AssertionError(served.output()) from exc
        assert served.process.returncode == 0, served.output()
    path = tmp_path / f"{started['id']}.mcap"
    assert path.is_file(), list(tmp_path.iterdir())
    found = read(path)
    assert found["metadata"]["end"]["reason"] == "shutdown"
    assert FOXGLOVE_SCHEMAS - {"foxglove.Log"} <= set(found["schemas"])
    counts = Counter({topic: len(m) for topic, m in found["messages"].items()})
    # Over a second of run: 50 frames at 50 Hz on a quiet machine, fewer when a loaded one
    # publishes late; what counts is that they were kept, each on both channels.
    assert counts["/main/telemetry"] >= 10 and counts["/main/tf"] == counts["/main/telemetry"]
