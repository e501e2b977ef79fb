"""A recording as the 3-D scene replays it: its telemetry decoded once, and what to draw at t.

:func:`load_recording` reads an MCAP recording of the service (:mod:`server.recording`) in one
pass: the telemetry frames of every twin with their log times (the recording's timeline, runs
laid end to end, in seconds), and the layout of each run, rebuilt from the run's metadata
record (``run-N``: the seed and the whole configuration) by a twin of that configuration, so
that a recording made on another path is drawn on its own path. It is plain blocking I/O and
CPU: call it in a worker thread.

:class:`ReplayCursor` turns a decoded recording and an instant ``t`` into what the scene shows:
the main twin's last frame at or before ``t`` (the first one before the recording's first
frame), the compare twin's at the same instant if one was recorded then, and the trails of the
run up to ``t``. Moving forward within a run only adds the frames between the two instants to
the trails; moving back or into another run redraws them from the run's start.
"""

import bisect
import contextlib
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader

from server.schemas import TelemetryFrame
from twin import Layout, Twin, TwinConfig

log = logging.getLogger(__name__)

_NS = 1_000_000_000
#: A compare twin's frame is shown with the main one if it is at most this far before it, s.
COMPARE_WINDOW_S = 0.5


@dataclass(frozen=True, slots=True)
class TwinTrack:
    """One twin's recorded telemetry: log times (s, increasing) and the frames."""

    times: list[float]
    frames: list[TelemetryFrame]

    def index_at(self, t_s: float) -> int:
        """The last frame at or before ``t_s`` (-1 before the first)."""
        return bisect.bisect_right(self.times, t_s) - 1

    def run_start(self, index: int) -> int:
        """The first frame of the run of frame ``index``."""
        run = self.frames[index].run
        start = index
        while start > 0 and self.frames[start - 1].run == run:
            start -= 1
        return start


@dataclass(frozen=True, slots=True)
class RecordedViews:
    """What the scene needs of a recording: each twin's telemetry and each run's layout."""

    recording: str
    tracks: dict[str, TwinTrack]
    layouts: dict[int, Layout] = field(default_factory=dict)


def load_recording(recording: str, path: Path, main: str = "main") -> RecordedViews:
    """Decode a recording's telemetry and its runs' layouts (blocking: call it in a thread).

    Raises :class:`ValueError` if the recording holds no telemetry of the main twin."""
    times: dict[str, list[float]] = {}
    frames: dict[str, list[TelemetryFrame]] = {}
    runs: dict[int, tuple[int, str]] = {}
    with path.open("rb") as stream:
        reader = make_reader(stream)
        for _schema, channel, message in reader.iter_messages(log_time_order=True):
            parts = channel.topic.strip("/").split("/")
            if len(parts) != 2 or parts[1] != "telemetry" or channel.message_encoding != "json":
                continue
            frame = TelemetryFrame.model_validate_json(message.data)
            times.setdefault(parts[0], []).append(message.log_time / _NS)
            frames.setdefault(parts[0], []).append(frame)
        stream.seek(0)
        with contextlib.suppress(Exception):  # a file without a summary: its metadata unread
            for record in make_reader(stream).iter_metadata():
                values = record.metadata
                if record.name.startswith("run-") and "config" in values:
                    runs[int(values["run"])] = (int(values.get("seed", "0")), values["config"])
    if main not in frames:
        raise ValueError(f"recording {recording!r} holds no telemetry of the {main} twin")
    layouts: dict[int, Layout] = {}
    for run, (seed, config) in runs.items():
        try:
            layouts[run] = Twin(TwinConfig.model_validate_json(config), seed=seed).layout()
        except Exception as exc:  # a recording of another version: drawn on the live layout
            log.warning(
                "recording %s, run %d: its layout cannot be rebuilt: %s", recording, run, exc
            )
    tracks = {twin: TwinTrack(times[twin], frames[twin]) for twin in frames}
    return RecordedViews(recording=recording, tracks=tracks, layouts=layouts)


@dataclass(frozen=True, slots=True)
class ReplayStep:
    """What the scene draws for one instant of a replay."""

    #: The layout to draw now, or None to keep the one drawn (or when it is unknown).
    layout: Layout | None
    #: Clear the trails before adding ``trail``.
    restart_trails: bool
    #: The main twin's frames to add to its trails, oldest first.
    trail: Sequence[TelemetryFrame]
    #: The main twin's frame shown, and its log time.
    frame: TelemetryFrame
    time_s: float
    #: The compare twin's frame at that instant (None if none was recorded then) and the
    #: frames to add to its trails.
    compare: TelemetryFrame | None
    compare_trail: Sequence[TelemetryFrame]
    compare_restart: bool


class ReplayCursor:
    """Where a replay stands in one decoded recording; :meth:`step` says what to draw."""

    def __init__(self, views: RecordedViews, main: str = "main", compare: str = "compare") -> None:
        self.views = views
        self._main = views.tracks[main]
        self._compare = views.tracks.get(compare)
        self._run: int | None = None
        self._index = -1
        self._compare_index = -1

    def step(self, t_s: float) -> ReplayStep:
        main = self._main
        index = max(main.index_at(t_s), 0)
        frame = main.frames[index]
        start = main.run_start(index)
        restart = frame.run != self._run or index < self._index
        first = start if restart else self._index + 1
        layout = self.views.layouts.get(frame.run) if frame.run != self._run else None
        trail = main.frames[first : index + 1]
        compare_restart = restart or self._compare_index < 0
        compare, compare_trail = self._compare_step(main.times[index], frame.run, compare_restart)
        self._run, self._index = frame.run, index
        return ReplayStep(
            layout=layout,
            restart_trails=restart,
            trail=trail,
            frame=frame,
            time_s=main.times[index],
            compare=compare,
            compare_trail=compare_trail,
            compare_restart=compare_restart,
        )

    def _compare_step(
        self, time_s: float, run: int, restart: bool
    ) -> tuple[TelemetryFrame | None, Sequence[TelemetryFrame]]:
        track = self._compare
        if track is None:
            return None, ()
        index = track.index_at(time_s)
        if index < 0 or time_s - track.times[index] > COMPARE_WINDOW_S:
            self._compare_index = -1
            return None, ()
        frame = track.frames[index]
        if frame.run != run:
            self._compare_index = -1
            return None, ()
        start = track.run_start(index)
        first = start if restart or index < self._compare_index else self._compare_index + 1
        self._compare_index = index
        return frame, track.frames[first : index + 1]
