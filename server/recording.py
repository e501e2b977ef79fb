"""Recordings: what the service publishes, written to MCAP files that Foxglove opens.

A recording taps the publisher (:meth:`server.loop.SimLoop.add_tap`): every telemetry, nail and
event frame of every twin, with the JSON text the WebSocket clients got. On the event loop's
thread a frame is only put on a bounded queue; a thread of the recording's own turns the frames
into Foxglove messages and writes them (:class:`experiments.foxglove_mcap.TwinMcapWriter`), so
the loop's ticks do not wait on the disk; the thread takes what has piled up every 50 ms, so
that the loop does not hand it the interpreter lock frame by frame. A frame that finds the
queue full (a disk that cannot keep up) is counted as dropped, not waited for.

The timeline. Every message is stamped with simulated time, ``log_time = publish_time = t_s``
in nanoseconds since the run's start. A reset, a path change or a scenario starts a new run at
``t_s = 0``; to keep the file's timestamps monotonic each new run is laid after the last
message of the one before, one base step later:

    stamp = offset(run) + t_s · 10⁹,   offset(next run) = last stamp + dt · 10⁹

so a recording's time is "simulated seconds since the first run's start, runs end to end".
Each run's configuration (seed, path, modes, the whole ``TwinConfig`` as JSON) is an MCAP
metadata record ``run-N``; the path and the nails (``/scene``) are written at the start and
after each path change.

Disk. Recordings live in one directory and take at most ``recordings_quota_bytes`` together:
when one starts, and while it grows, the oldest finished ones are deleted first (an event frame
of kind ``recording`` and a ``dropped`` entry in the list say so); one that alone outgrows the
quota is stopped. A recording is written as ``<id>.mcap.part`` and renamed ``<id>.mcap`` once
its summary and footer are written, so a file that a killed service left behind shows as
``incomplete``. At shutdown the recording being written is closed cleanly.
"""

import asyncio
import contextlib
import json
import logging
import math
import re
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from mcap.reader import make_reader
from pydantic import TypeAdapter

from server.errors import ApiError
from server.loop import SimLoop
from server.schemas import (
    WS_SCHEMA_VERSION,
    EventFrame,
    NailFrame,
    RecordedFrame,
    RecordedFramesPage,
    RecordingInfo,
    RecordingsList,
    RecordingState,
    TelemetryFrame,
)
from server.settings import ServerSettings
from server.version import VERSION

if TYPE_CHECKING:
    from experiments.foxglove_mcap import TwinMcapWriter

log = logging.getLogger(__name__)

LogLevelName = Literal["debug", "info", "warning", "error"]

#: What a recording's id may look like (it names a file: no separators, no dots first).
ID_PATTERN = r"^[0-9A-Za-z][0-9A-Za-z_-]{0,63}$"
_ID = re.compile(ID_PATTERN)
SUFFIX = ".mcap"
PART_SUFFIX = ".mcap.part"
#: Frames waiting for the writer at most; past it they are dropped (and counted).
QUEUE_ITEMS = 20_000
#: How often the writer reports the file's size (and the quota is checked), wall seconds.
PROGRESS_S = 0.5
#: How often the writer takes the frames that have piled up, wall seconds.
POLL_S = 0.05
#: Entries of recordings dropped for the quota kept in the list at most.
DROPPED_KEPT = 100
#: The JSON frames of a recording, by the last part of their topic.
FRAME_TOPICS = ("telemetry", "nails", "events")
#: Frames one page of ``/frames`` gives at most.
MAX_FRAMES = 5000

_NS = 1_000_000_000


@cache
def frame_schemas() -> dict[str, dict[str, Any]]:
    """The JSON Schema of each recorded frame type (as sent: serialisation mode)."""
    return {
        "telemetry": TelemetryFrame.model_json_schema(mode="serialization"),
        "nail": TypeAdapter(NailFrame).json_schema(mode="serialization"),
        "event": EventFrame.model_json_schema(mode="serialization"),
    }


@dataclass
class Entry:
    """A recording the service knows of."""

    id: str
    state: RecordingState
    path: Path
    size_bytes: int = 0
    messages: int = 0
    dropped_messages: int = 0
    start_t_s: float | None = None
    end_t_s: float | None = None
    start_wall_time: float | None = None
    end_wall_time: float | None = None
    reason: str | None = None

    def info(self) -> RecordingInfo:
        return RecordingInfo(
            id=self.id,
            state=self.state,
            file=self.path.name,
            size_bytes=self.size_bytes,
            messages=self.messages,
            dropped_messages=self.dropped_messages,
            start_t_s=self.start_t_s,
            end_t_s=self.end_t_s,
            start_wall_time=self.start_wall_time,
            end_wall_time=self.end_wall_time,
            reason=self.reason,
        )


# What the writer's queue carries: ("telemetry" | "nail" | "event", frame, text),
# ("scene", layout, run, t_s), ("metadata", name, values) or ("end", reason).
_Item = tuple[Any, ...]


class Session:
    """The recording being written: its queue and the thread that writes the file."""

    def __init__(
        self,
        entry: Entry,
        writer: "TwinMcapWriter",
        final_path: Path,
        base_dt_s: float,
        on_progress: Callable[[], None],
    ) -> None:
        self.entry = entry
        self._writer = writer
        self._final_path = final_path
        self._dt_ns = round(base_dt_s * _NS)
        self._on_progress = on_progress
        # A plain deque, not a queue.Queue: appending takes no lock and wakes no thread, so
        # the loop never hands the interpreter lock to the writer frame by frame; the writer
        # takes what has piled up every POLL_S instead.
        self._items: deque[_Item] = deque()
        self._end: str | None = None
        self._wake = threading.Event()
        self._run: int | None = None
        self._offset_ns = 0
        #: CPU time the writer thread has spent (for the benchmark).
        self.cpu_s = 0.0
        self.thread = threading.Thread(
            target=self._work, name=f"agv-twin recording {entry.id}", daemon=True
        )

    def put(self, item: _Item) -> None:
        if len(self._items) >= QUEUE_ITEMS:
            self.entry.dropped_messages += 1
            return
        self._items.append(item)

    def finish(self, reason: str) -> None:
        """Close the file once what is queued is written."""
        self._end = reason
        self._wake.set()

    # -------------------------------------------------------------------- the writer thread

    def _stamp(self, run: int, t_s: float) -> int:
        if self._run is None:
            self._run = run
        elif run != self._run:
            last = self._writer.last_ns
            self._offset_ns = (last if last is not None else self._offset_ns) + self._dt_ns
            self._run = run
        return self._offset_ns + round(t_s * _NS)

    def _work(self) -> None:
        started = time.thread_time()
        reported = time.monotonic()
        reason = "error: the writer stopped"
        items = self._items
        try:
            while True:
                end = self._end  # read before draining: what was queued before it is written
                while items:
                    self._write(items.popleft())
                if end is not None:
                    reason = end
                    break
                if time.monotonic() - reported >= PROGRESS_S:
                    reported = time.monotonic()
                    self._report()
                    self.cpu_s = time.thread_time() - started
                self._wake.wait(POLL_S)
        except Exception as exc:
            log.exception("recording %s failed", self.entry.id)
            reason = f"error: {type(exc).__name__}: {exc}"
        self._close(reason)
        self.cpu_s = time.thread_time() - started

    def _write(self, item: _Item) -> None:
        writer = self._writer
        kind = item[0]
        if kind == "metadata":
            _kind, name, values = item
            writer.metadata(name, values)
        elif kind == "scene":
            _kind, layout, run, t_s = item
            writer.scene(layout, self._stamp(run, t_s))
        elif kind == "telemetry":
            _kind, frame, text = item
            ns = self._stamp(frame.run, frame.t_s)
            twin = frame.twin
            writer.poses(twin, frame.true_pose, frame.estimate, frame.dead_reckoning, ns)
            schema = frame_schemas()["telemetry"]
            writer.json(f"/{twin}/telemetry", "agv_twin.TelemetryFrame", schema, text.encode(), ns)
        elif kind == "nail":
            _kind, frame, text = item
            ns = self._stamp(frame.run, frame.t_s)
            schema = frame_schemas()["nail"]
            writer.json(f"/{frame.twin}/nails", "agv_twin.NailFrame", schema, text.encode(), ns)
            level, message = nail_line(frame)
            writer.log(frame.twin, level, "agv-twin.nail", message, ns)
        elif kind == "event":
            _kind, frame, text = item
            ns = self._stamp(frame.run, frame.t_s)
            schema = frame_schemas()["event"]
            writer.json(f"/{frame.twin}/events", "agv_twin.EventFrame", schema, text.encode(), ns)
            level, message = event_line(frame)
            writer.log(frame.twin, level, f"agv-twin.{frame.kind}", message, ns)

    def _report(self) -> None:
        entry, writer = self.entry, self._writer
        entry.messages = writer.messages
        if writer.first_ns is not None:
            entry.start_t_s = writer.first_ns / _NS
        if writer.last_ns is not None:
            entry.end_t_s = writer.last_ns / _NS
        with contextlib.suppress(OSError):
            entry.size_bytes = entry.path.stat().st_size
        self._on_progress()

    def _close(self, reason: str) -> None:
        entry, writer = self.entry, self._writer
        entry.end_wall_time = time.time()
        try:
            writer.metadata(
                "end",
                {
                    "end_wall_time": repr(entry.end_wall_time),
                    "reason": reason,
                    "messages": str(writer.messages),
                    "dropped_messages": str(entry.dropped_messages),
                },
            )
            writer.close()
            writer.path.replace(self._final_path)
            entry.path = self._final_path
            entry.state = "finished"
        except Exception as exc:
            log.exception("recording %s could not be closed", entry.id)
            reason = f"error: {type(exc).__name__}: {exc}"
            entry.state = "incomplete"
        entry.reason = reason
        self._report()


def nail_line(frame: NailFrame) -> tuple[LogLevelName, str]:
    """A nail event in words, and how loud."""
    level: LogLevelName = "info" if frame.kind in ("read", "ambiguous") else "warning"
    text = f"nail {frame.nail_id} {frame.kind}"
    if math.isfinite(frame.delta_d_m):  # NaN for a nail missed
        text += f": offset {frame.delta_d_m * 1000:+.1f} mm"
    if frame.kind in ("read", "ambiguous"):
        text += (
            f", correction {frame.correction_m * 1000:+.1f} mm, "
            f"heading {frame.heading_correction_rad * 57.29577951308232:+.2f}°"
        )
    return level, text


def event_line(frame: EventFrame) -> tuple[LogLevelName, str]:
    """An event in words, and how loud."""
    failed = frame.kind == "loop" and frame.data.get("state") == "fault"
    level: LogLevelName = "error" if failed else "info"
    return level, f"{frame.kind}: {json.dumps(frame.data, default=str)}"


class RecordingManager:
    """The recordings of one service: the one being written, and those in the directory."""

    def __init__(self, settings: ServerSettings, loop: SimLoop) -> None:
        self._dir = settings.recordings_path
        self._quota = settings.recordings_quota_bytes
        self._loop = loop
        self._entries: dict[str, Entry] = {}
        self._session: Session | None = None
        self._aio: asyncio.AbstractEventLoop | None = None
        self._run = 0
        self._path_rev = 0
        self._stopping: set[str] = set()

    # ------------------------------------------------------------------------------ lifetime

    async def open(self) -> None:
        """Take up the recordings already in the directory (made if missing)."""
        self._aio = asyncio.get_running_loop()
        for entry in await asyncio.to_thread(scan, self._dir):
            self._entries[entry.id] = entry

    async def close(self) -> None:
        """Close the recording being written (the service is shutting down)."""
        if self._session is not None:
            await self.stop(self._session.entry.id, reason="shutdown")

    @property
    def session(self) -> Session | None:
        return self._session

    # -------------------------------------------------------------------------- the frames

    def on_frame(self, frame: Any, text: str) -> None:
        """The publisher's tap: queue a frame for the recording being written."""
        session = self._session
        if session is None:
            return
        if frame.run != self._run:
            self._new_run(session, frame.run, frame.t_s)
        session.put((frame.type, frame, text))

    def _new_run(self, session: Session, run: int, t_s: float) -> None:
        loop = self._loop
        self._run = run
        compare = loop.compare_info()
        session.put(
            (
                "metadata",
                f"run-{run}",
                {
                    "run": str(run),
                    "seed": str(loop.seed),
                    "path_rev": str(loop.path_rev),
                    "preset": loop.layout.preset or "",
                    "mode": loop.config.mode.name,
                    "compare_mode": compare.mode.name if compare is not None else "",
                    "config": loop.config.model_dump_json(),
                },
            )
        )
        if loop.path_rev != self._path_rev:
            self._path_rev = loop.path_rev
            session.put(("scene", loop.layout, run, t_s))

    # -------------------------------------------------------------------------- the API

    def list(self) -> RecordingsList:
        return RecordingsList(
            recordings=[entry.info() for entry in self._entries.values()],
            quota_bytes=self._quota,
            used_bytes=self._used(),
        )

    def get(self, recording_id: str) -> Entry:
        entry = self._entries.get(recording_id) if _ID.match(recording_id) else None
        if entry is None:
            raise ApiError(404, f"no recording {recording_id[:64]!r}")
        return entry

    def _finished(self, recording_id: str) -> Entry:
        entry = self.get(recording_id)
        if entry.state == "recording":
            raise ApiError(409, f"recording {recording_id!r} is still being written: stop it first")
        if entry.state == "dropped":
            raise ApiError(404, f"recording {recording_id!r} was deleted ({entry.reason})")
        return entry

    def file(self, recording_id: str) -> Path:
        """The file of a recording that is no longer being written."""
        return self._finished(recording_id).path

    async def start(self) -> RecordingInfo:
        if self._session is not None:
            raise ApiError(
                409,
                f"recording {self._session.entry.id!r} is being written; one at a time: stop "
                "it first",
            )
        loop = self._loop
        # Where every twin stands now (503 before the first frame: nothing is made then).
        texts = {twin: loop.latest_json(twin) for twin in loop.twin_names}
        frames = {twin: TelemetryFrame.model_validate_json(text) for twin, text in texts.items()}
        self._make_room()
        recording_id = self._new_id()
        part = self._dir / f"{recording_id}{PART_SUFFIX}"
        try:
            writer = await asyncio.to_thread(self._open_writer, part)
        except OSError as exc:
            raise ApiError(503, f"cannot write a recording in {self._dir}: {exc}") from None
        entry = Entry(id=recording_id, state="recording", path=part, start_wall_time=time.time())
        session = Session(
            entry,
            writer,
            self._dir / f"{recording_id}{SUFFIX}",
            loop.config.rates.base_dt_s,
            self._progress_threadsafe,
        )
        self._entries[recording_id] = entry
        self._session = session
        session.put(
            (
                "metadata",
                "agv-twin",
                {
                    "id": recording_id,
                    "version": VERSION,
                    "schema_version": str(WS_SCHEMA_VERSION),
                    "start_wall_time": repr(entry.start_wall_time),
                    "twins": ",".join(loop.twin_names),
                },
            )
        )
        # Where every twin stands, after the first run's record and the floor.
        first = frames[loop.twin_names[0]]
        self._path_rev = 0
        self._new_run(session, first.run, first.t_s)
        for twin, frame in frames.items():
            session.put(("telemetry", frame, texts[twin]))
        session.thread.start()
        loop.announce("recording", {"action": "started", "id": recording_id})
        return entry.info()

    def _open_writer(self, part: Path) -> "TwinMcapWriter":
        # The Foxglove SDK (a native extension) is loaded with the first recording only.
        from experiments.foxglove_mcap import TwinMcapWriter

        self._dir.mkdir(parents=True, exist_ok=True)
        return TwinMcapWriter(part)

    async def stop(self, recording_id: str, reason: str = "stopped") -> RecordingInfo:
        entry = self.get(recording_id)
        session = self._session
        if session is None or session.entry.id != recording_id:
            return entry.info()
        # Announced first, so that the stop is the file's last event.
        self._loop.announce(
            "recording", {"action": "stopped", "id": recording_id, "reason": reason}
        )
        self._session = None
        session.finish(reason)
        await asyncio.to_thread(session.thread.join)
        self._enforce_quota()
        return entry.info()

    async def delete(self, recording_id: str) -> None:
        entry = self._finished(recording_id)
        with contextlib.suppress(FileNotFoundError):
            await asyncio.to_thread(entry.path.unlink)
        del self._entries[recording_id]

    async def frames(
        self,
        recording_id: str,
        from_s: float,
        to_s: float | None,
        limit: int,
        twin: str | None,
        skip: int = 0,
    ) -> RecordedFramesPage:
        entry = self._finished(recording_id)
        try:
            return await asyncio.to_thread(read_frames, entry.path, from_s, to_s, limit, twin, skip)
        except (OSError, ValueError, RuntimeError) as exc:
            raise ApiError(
                409, f"recording {recording_id!r} cannot be read: {type(exc).__name__}: {exc}"
            ) from None

    # --------------------------------------------------------------------------- the quota

    def _used(self) -> int:
        return sum(e.size_bytes for e in self._entries.values() if e.state != "dropped")

    def _progress_threadsafe(self) -> None:
        if self._aio is not None and not self._aio.is_closed():
            with contextlib.suppress(RuntimeError):  # the event loop is closing
                self._aio.call_soon_threadsafe(self._enforce_quota)

    def _make_room(self) -> None:
        """Drop the oldest finished recordings while the recordings take more than the quota."""
        while self._used() > self._quota:
            oldest = next(
                (e for e in self._entries.values() if e.state in ("finished", "incomplete")),
                None,
            )
            if oldest is None:
                return
            self._drop(oldest)

    def _enforce_quota(self) -> None:
        self._make_room()
        session = self._session
        if session is not None and self._used() > self._quota:
            recording_id = session.entry.id
            if recording_id not in self._stopping:
                self._stopping.add(recording_id)
                task = asyncio.ensure_future(self.stop(recording_id, reason="quota"))
                task.add_done_callback(lambda _t: self._stopping.discard(recording_id))

    def _drop(self, entry: Entry) -> None:
        with contextlib.suppress(FileNotFoundError):
            entry.path.unlink()
        entry.state, entry.reason, entry.size_bytes = "dropped", "quota", 0
        log.info("recording %s deleted to stay within the quota", entry.id)
        self._loop.announce("recording", {"action": "dropped", "id": entry.id, "reason": "quota"})
        dropped = [e for e in self._entries.values() if e.state == "dropped"]
        for old in dropped[: max(len(dropped) - DROPPED_KEPT, 0)]:
            del self._entries[old.id]

    def _new_id(self) -> str:
        base = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        n = 1
        while f"{base}-{n}" in self._entries or (self._dir / f"{base}-{n}{SUFFIX}").exists():
            n += 1
        return f"{base}-{n}"


# ------------------------------------------------------------------------- reading the files


def scan(directory: Path) -> list[Entry]:
    """The recordings in ``directory`` (made if missing), oldest first."""
    directory.mkdir(parents=True, exist_ok=True)
    entries = []
    for path in directory.iterdir():
        if path.name.endswith(PART_SUFFIX):
            recording_id, state = path.name.removesuffix(PART_SUFFIX), "incomplete"
        elif path.name.endswith(SUFFIX):
            recording_id, state = path.name.removesuffix(SUFFIX), "finished"
        else:
            continue
        if not _ID.match(recording_id) or not path.is_file():
            continue
        stat = path.stat()
        entry = Entry(
            id=recording_id,
            state=state,  # type: ignore[arg-type]
            path=path,
            size_bytes=stat.st_size,
            start_wall_time=stat.st_mtime,
            end_wall_time=stat.st_mtime,
        )
        if state == "finished":
            with contextlib.suppress(Exception):  # a file that is not ours stays listed as is
                _read_summary(entry)
        entries.append(entry)
    entries.sort(key=lambda e: (e.start_wall_time or 0.0, e.id))
    return entries


def _read_summary(entry: Entry) -> None:
    with entry.path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            entry.messages = stats.message_count
            if stats.message_count:
                entry.start_t_s = stats.message_start_time / _NS
                entry.end_t_s = stats.message_end_time / _NS
        for record in reader.iter_metadata():
            values = record.metadata
            if record.name == "agv-twin" and "start_wall_time" in values:
                entry.start_wall_time = float(values["start_wall_time"])
            elif record.name == "end":
                if "end_wall_time" in values:
                    entry.end_wall_time = float(values["end_wall_time"])
                entry.reason = values.get("reason")
                entry.dropped_messages = int(values.get("dropped_messages", 0))


def read_frames(
    path: Path, from_s: float, to_s: float | None, limit: int, twin: str | None, skip: int = 0
) -> RecordedFramesPage:
    """The JSON frames of a recording in ``[from_s, to_s)`` of its timeline, oldest first (the
    frames of one timestamp in the order they were written), at most ``limit``, leaving out the
    first ``skip`` frames stamped ``from_s`` (those a previous page gave). A page ends before a
    timestamp whose frames it cannot all hold, unless they alone fill it."""
    start_ns = round(from_s * _NS)
    end_ns = round(to_s * _NS) if to_s is not None else None
    found: list[tuple[int, str, bytes]] = []
    with path.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        channels = summary.channels.values() if summary is not None else []
        topics = [
            c.topic
            for c in channels
            if c.message_encoding == "json"
            and (parts := c.topic.strip("/").split("/"))[-1] in FRAME_TOPICS
            and len(parts) == 2
            and (twin is None or parts[0] == twin)
        ]
        skipped = 0
        if topics and (end_ns is None or end_ns > start_ns):
            for _schema, channel, message in reader.iter_messages(
                topics=topics, starting_at=start_ns, ending_before=end_ns, log_time_order=True
            ):
                if skipped < skip and message.log_time == start_ns:
                    skipped += 1
                    continue
                found.append((message.log_time, channel.topic, message.data))
                if len(found) > limit:
                    break
    truncated = len(found) > limit
    next_ns: int | None = None
    next_skip = 0
    if truncated:
        next_ns = found[limit][0]
        kept = [f for f in found[:limit] if f[0] != next_ns]
        if kept:
            found = kept
        else:  # more frames share one timestamp than a page holds: go on within it
            found = found[:limit]
            next_skip = limit + (skip if next_ns == start_ns else 0)
    return RecordedFramesPage(
        frames=[
            RecordedFrame(time_s=ns / _NS, topic=topic, frame=json.loads(data))
            for ns, topic, data in found
        ],
        from_s=from_s,
        to_s=to_s,
        next_from_s=next_ns / _NS if next_ns is not None else None,
        next_skip=next_skip,
        truncated=truncated,
    )
