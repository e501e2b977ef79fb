"""The viser scene beside the service: frames in, GUI commands out.

The loop hands the bridge its frames, as the models of :mod:`server.schemas`, on the event
loop's thread: every twin's, where the loop has taps (``add_tap(tap)``, each frame of every
twin with its JSON text), else the main twin's (:meth:`SimLoop.add_observer`). The bridge
redraws the scene's layout (path, nails, vehicle) when the path revision of the main twin (the
loop's first) changes, and passes its telemetry and nail frames on; the layout's nails are one
batched node, so that even a map of :data:`twin.MAX_NAILS` nails is drawn in one call on this
thread. Telemetry of any other twin is the compare twin's, shown beside it; its nail readings
are not labelled (it passes the same nails a moment apart). GUI callbacks arrive on viser's
threads and go back through :meth:`SimLoop.submit_threadsafe`, the same queue and validation
as REST: the scene never touches a twin.

Replay. While a view cursor is set (:meth:`SceneBridge.set_cursor`, ``PUT /api/views/cursor``:
the dashboard sends it while it plays or seeks a recording) the scene shows that recording at
that instant instead of the live twin (:mod:`server.scene.replay`): its vehicles, its trails up
to then, its line state, and a "replay" label at the top of the panel. The recording being
replayed is decoded once, in a worker thread, and kept; a cursor that arrives meanwhile is
shown when it is ready (the latest one only). The live frames keep coming and are kept aside
(the last one, the path revision); :meth:`SceneBridge.clear_cursor` (``DELETE``), or the
recording's deletion (noticed on the next live frame), redraws the live layout and goes back
to them.
"""

import asyncio
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.commands import parse
from server.errors import ApiError, FieldError
from server.loop import ObservedFrame, SimLoop
from server.origin import OriginPolicy
from server.recording import RecordingManager
from server.scene import TwinScene
from server.scene.replay import RecordedViews, ReplayCursor, load_recording
from server.scene_access import SceneGate
from server.schemas import NailFrame, TelemetryFrame, ViewCursor
from server.settings import ServerSettings

log = logging.getLogger(__name__)


def scene_read_only(settings: ServerSettings) -> bool:
    """Whether the scene's controls are read-only for everyone.

    With a token configured and the viser server bound beyond loopback, the GUI only shows the
    twin. Otherwise the scene's gate (:mod:`server.scene_access`) decides per client: a foreign
    page never steers, and with a token only a client that proved it does.
    """
    return settings.token is not None and not settings.loopback


@dataclass(frozen=True, slots=True)
class CursorWanted:
    """The instant of a recording the scene is asked to show."""

    recording: str
    t_s: float
    start_t_s: float
    end_t_s: float


class SceneBridge:
    """Owns the viser scene of one app."""

    def __init__(
        self,
        settings: ServerSettings,
        loop: SimLoop,
        recordings: RecordingManager | None = None,
    ) -> None:
        self._loop = loop
        self._recordings = recordings
        self._main = loop.twin_names[0]
        self._path_rev = -1
        self._cursor: CursorWanted | None = None
        self._replay: ReplayCursor | None = None
        self._shown: tuple[float, float, float] | None = None  # time, true x, true y
        self._loading: asyncio.Task[None] | None = None
        self._loading_id: str | None = None
        self._latest: TelemetryFrame | None = None
        self.scene = TwinScene(
            settings.host,
            settings.viser_port,
            self._on_command,
            rate_hz=settings.viser_rate_hz,
            read_only=scene_read_only(settings),
            gate=SceneGate(
                OriginPolicy(
                    allowed_hosts=settings.allowed_hosts, allowed_origins=settings.cors_origins
                ),
                settings.token_value,
            ),
        )

    def start(self) -> None:
        self.scene.start()
        add_tap = getattr(self._loop, "add_tap", None)
        if callable(add_tap):
            add_tap(lambda frame, _text: self.on_frame(frame))
        else:
            self._loop.add_observer(self.on_frame)

    def stop(self) -> None:
        self.scene.stop()

    @property
    def url(self) -> str:
        return self.scene.url

    def on_frame(self, frame: ObservedFrame) -> None:
        if self._cursor is not None:
            self._aside(frame)
            return
        if frame.twin != self._main:
            if isinstance(frame, TelemetryFrame) and self.scene.started:
                self.scene.update_compare(frame)
            return
        if isinstance(frame, TelemetryFrame):
            if frame.path_rev != self._path_rev:
                self.scene.set_path(self._loop.layout)
                self._path_rev = frame.path_rev
            if not self.scene.update(frame) and frame.state != "running":
                self.scene.flush()  # a paused or faulted run sends few frames: show the last
        elif isinstance(frame, NailFrame):
            self.scene.nail_event(frame)

    # ------------------------------------------------------------------------------ replay

    def _aside(self, frame: ObservedFrame) -> None:
        """A live frame during a replay: kept for the return to live, not shown."""
        if frame.twin != self._main or not isinstance(frame, TelemetryFrame):
            return
        self._latest = frame
        cursor = self._cursor
        if cursor is not None and not self._recording_kept(cursor.recording):
            log.info("recording %s is gone: the scene shows the live twin", cursor.recording)
            self.clear_cursor()

    def _recording_kept(self, recording_id: str) -> bool:
        if self._recordings is None:
            return False
        try:
            return self._recordings.get(recording_id).state in ("finished", "incomplete")
        except ApiError:
            return False

    async def set_cursor(self, recording_id: str, t_s: float) -> ViewCursor:
        """Show ``recording_id`` at ``t_s`` (s on its timeline). 404 for a recording the
        service does not keep, 409 for one still being written or without a span yet, 422 for
        an instant outside it."""
        if self._recordings is None:
            raise ApiError(409, "this service keeps no recordings")
        entry = self._recordings.get(recording_id)
        if entry.state == "dropped":
            raise ApiError(404, f"no recording {recording_id!r}: it was deleted for the quota")
        if entry.state == "recording":
            raise ApiError(409, f"recording {recording_id!r} is still being written: stop it first")
        start, end = entry.start_t_s, entry.end_t_s
        if start is None or end is None:
            raise ApiError(409, f"recording {recording_id!r} has no telemetry to show")
        if not start <= t_s <= end:
            reason = f"{t_s:g} s is outside recording {recording_id!r}: {start:g} to {end:g} s"
            raise ApiError(
                422, errors=[FieldError(field="t_s", reason=reason, type="out_of_range")]
            )
        self._cursor = CursorWanted(recording_id, t_s, start, end)
        replay = self._replay
        if replay is not None and replay.views.recording == recording_id:
            self._show()
        elif self._loading_id != recording_id:
            self._start_loading(recording_id, entry.path)
        info = self.cursor_info()
        assert info is not None
        return info

    def _start_loading(self, recording_id: str, path: Path) -> None:
        if self._loading is not None:
            self._loading.cancel()
        self._replay = None
        self._loading_id = recording_id
        self._loading = asyncio.ensure_future(self._load(recording_id, path))

    async def _load(self, recording_id: str, path: Path) -> None:
        try:
            views: RecordedViews = await asyncio.to_thread(
                load_recording, recording_id, path, self._main
            )
        except asyncio.CancelledError:
            raise
        except Exception as exc:
            log.warning("recording %s cannot be replayed: %s", recording_id, exc)
            if self._cursor is not None and self._cursor.recording == recording_id:
                self.clear_cursor()
            return
        finally:
            if self._loading_id == recording_id:
                self._loading = None
                self._loading_id = None
        cursor = self._cursor
        if cursor is None or cursor.recording != recording_id:
            return
        self._replay = ReplayCursor(views, self._main)
        self._show()

    def _show(self) -> None:
        cursor, replay = self._cursor, self._replay
        if cursor is None or replay is None or not self.scene.started:
            return
        step = replay.step(cursor.t_s)
        label = (
            f"**REPLAY** t = {cursor.t_s - cursor.start_t_s:.2f} s of recording "
            f"`{cursor.recording}` ({cursor.end_t_s - cursor.start_t_s:.1f} s long; the run's "
            f"t = {step.frame.t_s:.2f} s), not the live twin"
        )
        self.scene.show_replay(step, label)
        pose = step.frame.true_pose
        self._shown = (step.time_s, pose.x_m, pose.y_m)

    def clear_cursor(self) -> None:
        """Show the live twin again (nothing to do when it does)."""
        if self._cursor is None:
            return
        self._cursor = None
        self._shown = None
        if self._loading is not None:
            self._loading.cancel()
            self._loading = None
            self._loading_id = None
        if not self.scene.started:
            return
        self.scene.end_replay()
        self.scene.set_path(self._loop.layout)
        latest = self._latest
        if latest is not None:
            self._path_rev = latest.path_rev
            self.scene.update(latest)
            self.scene.flush()

    def cursor_info(self) -> ViewCursor | None:
        """The replay the scene shows, or None while it shows the live twin."""
        cursor = self._cursor
        if cursor is None:
            return None
        shown = self._shown
        return ViewCursor(
            recording=cursor.recording,
            t_s=cursor.t_s,
            start_t_s=cursor.start_t_s,
            end_t_s=cursor.end_t_s,
            shown_t_s=shown[0] if shown is not None else None,
            shown_true_xy=(shown[1], shown[2]) if shown is not None else None,
        )

    def _on_command(self, name: str, args: dict[str, Any]) -> None:
        """A GUI action, on one of viser's threads."""
        try:
            future = self._loop.submit_threadsafe(parse(name, args))
        except (ApiError, RuntimeError) as exc:
            log.warning("scene command %s refused: %s", name, exc)
            return
        future.add_done_callback(self._report)

    @staticmethod
    def _report(future: Any) -> None:
        exc = future.exception()
        if exc is not None:
            log.warning("scene command failed: %s", exc)
