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
"""

import logging
from typing import Any

from server.commands import parse
from server.errors import ApiError
from server.loop import ObservedFrame, SimLoop
from server.origin import OriginPolicy
from server.scene import TwinScene
from server.scene_access import SceneGate
from server.schemas import NailFrame, TelemetryFrame
from server.settings import ServerSettings

log = logging.getLogger(__name__)


def scene_read_only(settings: ServerSettings) -> bool:
    """Whether the scene's controls are read-only for everyone.

    With a token configured and the viser server bound beyond loopback, the GUI only shows the
    twin. Otherwise the scene's gate (:mod:`server.scene_access`) decides per client: a foreign
    page never steers, and with a token only a client that proved it does.
    """
    return settings.token is not None and not settings.loopback


class SceneBridge:
    """Owns the viser scene of one app."""

    def __init__(self, settings: ServerSettings, loop: SimLoop) -> None:
        self._loop = loop
        self._main = loop.twin_names[0]
        self._path_rev = -1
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
