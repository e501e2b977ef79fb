"""The scene itself: one viser server, its nodes and its panel, fed with frames.

:class:`TwinScene` owns one :class:`viser.ViserServer` (its own thread, asyncio loop and port;
viser is not an ASGI app). The scene is built once by :meth:`TwinScene.start` and afterwards
only its handles are assigned, inside ``with server.atomic():`` so that every client applies
one frame's changes together.

Both twins. :meth:`TwinScene.update` takes the main twin's frames; :meth:`TwinScene.update_compare`
the compare twin's, whose vehicle, ghost and trails show while its frames keep coming (they
hide :data:`COMPARE_TIMEOUT_S` after the last one, when the compare twin was removed).

Camera. New browsers open framing the path (``initial_camera``); *Frame the path* puts one
browser's camera back there, and *Follow the vehicle* moves every browser's camera with the
true vehicle, keeping its distance and angle (a camera's position and its look-at point are
shifted together), so that a user can still orbit and zoom while it follows.

Alarms. Each render shows the navigation's alarm of the frame it renders
(:func:`server.scene.text.alarm_level`) on that twin's vehicle: red inside a red ring when the
guide line is lost or the vehicle stalled, an amber ring when the line is degraded; the status
pane says it in words.

Rates. :meth:`TwinScene.update` may be called as often as the service likes; it renders at most
``rate_hz`` times a second (default 30) and keeps the latest frame of those it skipped, which
:meth:`TwinScene.flush` renders (call it when the stream goes quiet, e.g. on pause). Trails are
sampled from every frame given (every :data:`~server.scene.nodes.TRAIL_SPACING_M` of travel),
but the trail point clouds, the charts and the markdown are sent at most every
:data:`SLOW_PERIOD_S`, since they are the heavy messages. The nail flash and the nail labels
are countdowns on the scene's clock, ended by the next render after they run out: no threads,
no sleeps.

Threads. :meth:`~TwinScene.start`, :meth:`~TwinScene.set_path`, :meth:`~TwinScene.update`,
:meth:`~TwinScene.nail_event`, :meth:`~TwinScene.flush` and :meth:`~TwinScene.stop` are meant to
be called from one thread (the service's event loop); viser's handle setters are thread-safe.
"""

import errno
import logging
import math
import socket
import time
from collections.abc import Callable, Mapping
from typing import Final, Literal

import numpy as np
import viser

from server.scene.nodes import TRAIL_POINTS, FloatArray, Framing, SceneNodes, framing_camera
from server.scene.panel import Control, OnCommand, Panel
from server.scene.replay import ReplayStep
from server.scene.text import AlarmLevel, alarm_level
from server.scene_access import SceneGate
from server.schemas import NailFrame, TelemetryFrame
from twin import Layout

logger = logging.getLogger(__name__)

RATE_HZ: Final = 30.0
#: Trails, charts and markdown are sent at most this often, seconds.
SLOW_PERIOD_S: Final = 0.1
#: The compare twin's nodes hide this long after its last frame, seconds.
COMPARE_TIMEOUT_S: Final = 1.0
#: A following camera moves once the vehicle is this far from where it looks, metres.
FOLLOW_STEP_M: Final = 0.005
#: Width of the control panel, docked on the right so that it takes room from the 3-D view
#: rather than covering it (the path stays in sight in a narrow window).
PANEL_WIDTH_PX: Final = 320


class SceneStartError(OSError):
    """The viser server could not take the port it was given."""


def _display_host(host: str) -> str:
    if host in ("", "0.0.0.0", "::"):
        return "localhost"
    return f"[{host}]" if ":" in host else host


def _check_port_free(host: str, port: int) -> None:
    """Raise :class:`SceneStartError` if ``host:port`` cannot be bound now.

    viser does not fail on a busy port: it binds the next free one up to 1000 ports on (and
    never returns if all are busy). The service tells browsers where the scene is from its
    settings, so a port that moved would be a broken link; hence the check before viser starts.
    SO_REUSEADDR matches what asyncio sets, so a socket in TIME_WAIT is not taken for busy, and
    an address family the host lacks is skipped, as asyncio skips it.
    """
    try:
        infos = socket.getaddrinfo(
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
    except socket.gaierror as exc:
        raise SceneStartError(f"viser host {host!r} does not resolve: {exc}") from exc
    for family, kind, proto, _, address in infos:
        with socket.socket(family, kind, proto) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                probe.bind(address)
            except OSError as exc:
                if exc.errno == errno.EADDRNOTAVAIL:
                    continue
                raise SceneStartError(
                    f"viser port {port} on {host!r} is not available ({exc.strerror}); "
                    "choose another port, or 0 for any free one"
                ) from exc


class TwinScene:
    """The viser scene and control panel of one twin.

    Args:
        host: Interface the viser server listens on.
        port: Its port; 0 for any free one (then read :attr:`port` after :meth:`start`).
        on_command: Called as ``on_command(name, args)`` from viser's thread pool when the user
            acts (see :data:`~server.scene.panel.COMMANDS`); it must only hand the command
            over, never block.
        read_only: Disable every control (and ignore any update a client sends anyway).
        strict_port: Refuse a busy port with :class:`SceneStartError` (the default). With
            ``False`` viser's own behaviour applies: it takes the next free port.
        rate_hz: Most renders per second.
        trail_points: Most points per trail.
        clock: Monotonic seconds; the throttle, the flashes and the control holds run on it.
    """

    def __init__(
        self,
        host: str,
        port: int,
        on_command: OnCommand,
        *,
        read_only: bool = False,
        strict_port: bool = True,
        rate_hz: float = RATE_HZ,
        trail_points: int = TRAIL_POINTS,
        clock: Callable[[], float] = time.monotonic,
        gate: SceneGate | None = None,
    ) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be in 0..65535, not {port}")
        if rate_hz <= 0.0:
            raise ValueError(f"rate_hz must be positive, not {rate_hz}")
        if trail_points < 1:
            raise ValueError(f"trail_points must be at least 1, not {trail_points}")
        self._host = host
        self._requested_port = port
        self._strict_port = strict_port
        self._period_s = 1.0 / rate_hz
        self._clock = clock

        self._server: viser.ViserServer | None = None
        self._nodes = SceneNodes(trail_points)
        self._gate = gate
        self._panel = Panel(
            on_command,
            read_only=read_only,
            clock=clock,
            on_frame_path=self.frame_path_for,
            may_steer=gate.may_steer if gate is not None else None,
        )
        self._last_t_s: float | None = None
        self._compare: TelemetryFrame | None = None
        self._compare_seen = -math.inf
        self._next_render = -math.inf
        self._next_slow = -math.inf
        self._pending: TelemetryFrame | None = None
        self._renders = 0
        self._replaying = False

    # -----------------------------------------------------------------------------------------
    # Life cycle.

    def start(self) -> None:
        """Start the viser server and build the scene and the panel.

        Raises:
            SceneStartError: With ``strict_port``, when the port is taken.
            RuntimeError: When already started.
        """
        if self._server is not None:
            raise RuntimeError("the scene is already started")
        if self._strict_port and self._requested_port != 0:
            _check_port_free(self._host, self._requested_port)
        server = viser.ViserServer(
            host=self._host, port=self._requested_port, label="agv-twin", verbose=False
        )
        try:
            if self._strict_port and self._requested_port not in (0, server.get_port()):
                # Taken between the check and viser's bind: viser moved on to another port.
                raise SceneStartError(
                    f"viser port {self._requested_port} on {self._host!r} is not available"
                )
            self._server = server
            if self._gate is not None:
                self._gate.install(server)
            with server.atomic():
                self._nodes.build(server.scene)
                self._set_initial_camera(server, Framing((0.0, 0.0, 0.0), (0.0, -6.0, 6.0)))
                self._panel.build(server.gui)
                server.gui.main_panel.dock_right()
                server.gui.main_panel.set_width(PANEL_WIDTH_PX)
        except BaseException:
            self._server = None
            server.stop()
            raise
        logger.info("viser scene at %s", self.url)

    def stop(self) -> None:
        """Stop the viser server (waits a few seconds at most); a second call does nothing.

        The scene can be started again afterwards; it is built afresh.
        """
        server, self._server = self._server, None
        if server is None:
            return
        server.stop()
        # Handles of a stopped server must not be touched by a later start's set_path.
        self._nodes.forget()
        self._panel.forget()
        self._last_t_s = self._pending = self._compare = None
        self._compare_seen = self._next_render = self._next_slow = -math.inf
        self._replaying = False

    @property
    def started(self) -> bool:
        return self._server is not None

    @property
    def port(self) -> int:
        """The bound port once started (the OS's pick for port 0), else the requested one."""
        return self._server.get_port() if self._server is not None else self._requested_port

    @property
    def url(self) -> str:
        """The page's address, ``http://host:port`` (``localhost`` for a wildcard host)."""
        return f"http://{_display_host(self._host)}:{self.port}"

    @property
    def read_only(self) -> bool:
        return self._panel.read_only

    @property
    def client_count(self) -> int:
        """Browsers connected now."""
        return len(self._server.get_clients()) if self._server is not None else 0

    @property
    def render_count(self) -> int:
        """Frames rendered since start (the others were skipped by the throttle)."""
        return self._renders

    @property
    def node_names(self) -> tuple[str, ...]:
        """Names of the scene nodes this scene keeps, sorted."""
        return tuple(sorted(self._nodes.handles))

    def node(self, name: str) -> viser.SceneNodeHandle:
        """The viser handle of the scene node ``name`` (KeyError if there is none)."""
        return self._nodes.handles[name]

    @property
    def view_controls(self) -> Mapping[str, Control]:
        """The camera's controls: ``follow`` and ``frame_path`` (enabled even read-only)."""
        return self._panel.view_controls

    @property
    def compare_shown(self) -> bool:
        """Whether the compare twin's vehicle, ghost and trails are shown."""
        return self._nodes.compare_shown

    @property
    def labels_shown(self) -> frozenset[str]:
        """Keys of the nail labels shown now (a nail's id, or ``unmatched``)."""
        return self._nodes.labels_shown

    @property
    def controls(self) -> Mapping[str, Control]:
        """The panel's inputs by key: ``mode``, the three switches, ``path_preset``,
        ``drift_bias``, ``drift_ramp``, ``drift_apply``, ``drift_clear``, ``pause``, ``resume``,
        ``reset``, ``speed``."""
        return self._panel.controls

    def chart_data(self, name: Literal["heading", "cross_track"]) -> tuple[FloatArray, ...]:
        """The data last sent to a chart (time first)."""
        return self._panel.chart_data(name)

    def markdown(self, name: Literal["status", "metrics", "legend", "replay"]) -> str:
        """The markdown last sent to the status, the metrics, the legend or the replay pane
        (empty while live)."""
        return self._panel.markdown(name)

    @property
    def flashing(self) -> frozenset[int]:
        """Ids of the nails lit now."""
        return self._nodes.flashing

    def flash_of(self, nail_id: int) -> viser.CylinderHandle:
        """The disc that lights a nail now (KeyError if it is not lit)."""
        return self._nodes.flash_of(nail_id)

    @property
    def nail_positions(self) -> FloatArray:
        """The drawn nails' positions on the floor, (N, 2), by nail id."""
        return self._nodes.nail_xy

    def alarm(self, twin: Literal["main", "compare"] = "main") -> AlarmLevel | None:
        """The alarm a twin's vehicle shows: ``alarm`` (red, with a red ring), ``warn`` (an
        amber ring) or None."""
        return (self._nodes.main if twin == "main" else self._nodes.compare).alarm

    def _require(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("the scene is not started: call start() first")
        return self._server

    # -----------------------------------------------------------------------------------------
    # The layout: path, nails, vehicle.

    def set_path(self, layout: Layout) -> None:
        """Draw a run's layout (for every client): its path, its nails (a nail's index is its
        ``nail_id``) and the vehicle's geometry; clear the trails, and show the preset."""
        server = self._require()
        with server.atomic():
            self._nodes.set_layout(layout)
            self._panel.show_path_preset(layout.preset)
            # New clients open looking down on the whole path from the south.
            self._set_initial_camera(server, framing_camera(layout.waypoints))

    @staticmethod
    def _set_initial_camera(server: viser.ViserServer, framing: Framing) -> None:
        server.initial_camera.look_at = framing.look_at
        server.initial_camera.position = framing.position

    # -----------------------------------------------------------------------------------------
    # The camera.

    def frame_path_for(self, client: viser.ClientHandle) -> bool:
        """Put a browser's camera where it sees the whole path, and stop following (which
        would move it away again); False if that browser has not reported its camera yet."""
        framing = self._nodes.framing
        if framing is None:
            return False
        self._panel.stop_camera_follow()
        camera = client.camera
        try:
            # The position first: setting it carries the look-at point along.
            camera.position = framing.position
            camera.look_at = framing.look_at
        except AssertionError:  # viser knows no camera of a client before its first report
            return False
        return True

    def _follow(self, server: viser.ViserServer, frame: TelemetryFrame) -> None:
        target = np.array([frame.true_pose.x_m, frame.true_pose.y_m, 0.0])
        for client in server.get_clients().values():
            camera = client.camera
            try:
                shift = target - np.asarray(camera.look_at, dtype=np.float64)
                if math.hypot(shift[0], shift[1]) < FOLLOW_STEP_M:
                    continue
                camera.position = np.asarray(camera.position, dtype=np.float64) + shift
            except AssertionError:  # not reported its camera yet
                continue

    # -----------------------------------------------------------------------------------------
    # Frames.

    def update(self, frame: TelemetryFrame) -> bool:
        """Show a telemetry frame; returns whether it was rendered now.

        Every frame feeds the trails; at most ``rate_hz`` frames a second are rendered, and the
        latest skipped one waits for :meth:`flush` or the next render.
        """
        self._require()
        if self._last_t_s is not None and frame.t_s < self._last_t_s:
            # Simulated time went back: a reset or a new run, whose trails start afresh.
            self._nodes.clear_trails()
            self._panel.clear_charts()
        self._last_t_s = frame.t_s
        self._nodes.add_to_trails(frame)

        now = self._clock()
        if now < self._next_render:
            self._pending = frame
            return False
        # Keep the cadence when a little late; start it afresh after a pause in the frames.
        late = now - self._next_render
        self._next_render = (
            self._next_render + self._period_s if late < self._period_s else now + self._period_s
        )
        self._render(frame, now, force_slow=False)
        return True

    def update_compare(self, frame: TelemetryFrame) -> None:
        """Take a frame of the compare twin: it feeds its trails, and the next render places
        its vehicle and ghost."""
        self._require()
        if self._compare is not None and frame.t_s < self._compare.t_s:
            self._nodes.compare.clear_trails()
        self._compare = frame
        self._compare_seen = self._clock()
        self._nodes.compare.add_to_trails(frame)

    @property
    def _live_compare(self) -> TelemetryFrame | None:
        """The compare twin's latest frame, unless it has stopped coming."""
        if self._compare is None or self._clock() - self._compare_seen > COMPARE_TIMEOUT_S:
            return None
        return self._compare

    def flush(self) -> bool:
        """Render the latest skipped frame, if any, with the trails, charts and markdown."""
        server = self._require()
        frame, self._pending = self._pending, None
        if frame is None:
            now = self._clock()
            with server.atomic():
                self._nodes.expire(now)
                self._push_slow(None)
            return False
        self._render(frame, self._clock(), force_slow=True)
        return True

    def _render(self, frame: TelemetryFrame, now: float, *, force_slow: bool) -> None:
        server = self._require()
        self._pending = None
        self._renders += 1
        self._panel.add_to_charts(frame)
        compare = self._live_compare
        with server.atomic():
            self._nodes.place(frame)
            self._nodes.main.show_alarm(alarm_level(frame))
            self._nodes.show_compare(compare is not None)
            if compare is not None:
                self._nodes.compare.place(compare)
                self._nodes.compare.show_alarm(alarm_level(compare))
            self._panel.follow(frame, now)
            if self._panel.camera_follows:
                self._follow(server, frame)
            self._nodes.expire(now)
            if force_slow or now >= self._next_slow:
                self._next_slow = now + SLOW_PERIOD_S
                self._push_slow(frame)

    def _push_slow(self, frame: TelemetryFrame | None) -> None:
        self._nodes.push_trails()
        self._panel.push_slow(frame, self._live_compare)

    # -----------------------------------------------------------------------------------------
    # Replaying a recording.

    @property
    def replaying(self) -> bool:
        """Whether the scene shows a recording (:meth:`show_replay`) rather than the live twin."""
        return self._replaying

    def show_replay(self, step: ReplayStep, label: str) -> None:
        """Show an instant of a recording (:class:`server.scene.replay.ReplayCursor`'s step):
        its layout if it changed, its vehicles and trails up to then, its line state and
        alarms, and ``label`` at the top of the panel. Live frames must not be given meanwhile;
        :meth:`end_replay` goes back to them."""
        server = self._require()
        frame = step.frame
        with server.atomic():
            if step.layout is not None:
                self._nodes.set_layout(step.layout)
                self._set_initial_camera(server, framing_camera(step.layout.waypoints))
            if not self._nodes.has_layout:
                return
            if step.restart_trails:
                self._nodes.clear_trails()
            for recorded in step.trail:
                self._nodes.add_to_trails(recorded)
            if step.compare_restart:
                self._nodes.compare.clear_trails()
            for recorded in step.compare_trail:
                self._nodes.compare.add_to_trails(recorded)
            self._nodes.place(frame)
            self._nodes.main.show_alarm(alarm_level(frame))
            self._nodes.show_compare(step.compare is not None)
            if step.compare is not None:
                self._nodes.compare.place(step.compare)
                self._nodes.compare.show_alarm(alarm_level(step.compare))
            if self._panel.camera_follows:
                self._follow(server, frame)
            self._nodes.expire(self._clock())
            self._nodes.push_trails()
            self._panel.show_replay(label)
            self._panel.push_slow(frame, step.compare)
        self._replaying = True
        self._pending = None

    def end_replay(self) -> None:
        """Leave a replay: the label goes, the trails start afresh, and the next frames given
        (after :meth:`set_path` with the live layout) are the live twin's again."""
        server = self._require()
        with server.atomic():
            self._panel.show_replay(None)
            self._nodes.clear_trails()
            self._nodes.compare.clear_trails()
            self._nodes.show_compare(False)
            self._nodes.push_trails()
        self._replaying = False
        self._last_t_s = self._pending = self._compare = None
        self._compare_seen = -math.inf

    # -----------------------------------------------------------------------------------------
    # Nail events.

    def nail_event(self, event: NailFrame) -> None:
        """Flash the nail of a reading and label it with Δd and the correction in millimetres
        (a reading that no map nail matches is labelled where the estimate put it)."""
        server = self._require()
        with server.atomic():
            self._nodes.nail_event(event, self._clock())
