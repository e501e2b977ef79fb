"""The twin in 3-D: a viser scene and control panel that follow the telemetry and steer the loop.

:class:`TwinScene` owns one :class:`viser.ViserServer` (its own thread, asyncio loop and port;
viser is not an ASGI app). The scene is built once by :meth:`TwinScene.start` and afterwards only
its handles are assigned, inside ``with server.atomic():`` so that every client applies one
frame's changes together. The scene consumes plain data (:class:`SceneFrame`,
:class:`SceneNailEvent`, waypoint tuples) and never imports the twin.

Frames and units: ROS REP-103, the twin's own convention. x and y on the floor, z up, metres,
yaw counter-clockwise from +x in radians. A yaw ψ is the rotation about z with quaternion
``wxyz = (cos ψ/2, 0, 0, sin ψ/2)`` (:func:`yaw_to_wxyz`).

Scene nodes (the names a browser test can look for):

===========================  ====================================================================
``/floor``                   infinite grid, 1 m sections and 0.25 m cells
``/path``                    the planned path, line segments (closed paths include the last leg)
``/nails/{i}``               one disc per nail, ``i`` its index in the nail list (= ``nail_id``)
``/nail_labels/{i}``         Δd and correction of the last reading at nail ``i`` (shown a while)
``/nail_labels/unmatched``   the same, for a reading with no nail of the map near it
``/agv``                     frame at the TRUE pose, origin at the middle of the drive axle
``/agv/body``                body box, 0.36 × 0.26 × 0.08 m
``/agv/wheel_left``          drive wheel, radius 0.05 m, at +0.15 m (track 0.30 m)
``/agv/wheel_right``         drive wheel at −0.15 m
``/agv/sensor_bar``          the magnetic sensor bar, 0.15 m ahead of the axle
``/ghost``                   frame at the ESTIMATED pose; same children as ``/agv``, translucent:
``/ghost/body`` …            ``/ghost/body``, ``/ghost/wheel_left``, ``/ghost/wheel_right``,
                             ``/ghost/sensor_bar``
``/headings/true``           arrow at the true position along the true heading
``/headings/filtered``       … along the Kalman-filtered heading
``/headings/inertial``       … along the inertial unit's (gyro-integrated) heading
``/trails/true``             the last ``trail_points`` true positions (point cloud)
``/trails/estimate``         the last ``trail_points`` estimated positions
===========================  ====================================================================

The control panel (folders *Status*, *Mode*, *Path*, *Gyro drift*, *Run*, *Plots*, *Metrics*):
mode dropdown and the three improvement switches, path preset, gyro drift bias and ramp with
*Apply drift* / *Clear drift*, *Pause* / *Resume* / *Reset*, the speed factor slider
(0.1–20), uPlot charts of the heading error (filtered and inertial unit, degrees) and of the
cross-track error (mm), and the running metrics.

Commands. A GUI callback runs in viser's thread pool and must not touch the twin: it only calls
``on_command(name, args)``, which the service turns into an entry of its command queue (with
``loop.call_soon_threadsafe``). The names and arguments are listed in :data:`COMMANDS`.

Feedback loops. The panel follows the frames: when the mode or the speed changes elsewhere
(REST, WebSocket, another browser), the widgets are set from the frame. viser runs ``on_update``
callbacks synchronously, with ``event.client is None``, when the server assigns a value; those
events are not the user's and send no command. A control the user has just changed ignores the
frames for :data:`HOLD_S` so that the frames still in flight, from before the loop took the
command, do not flip it back. The drift fields are the user's draft: they follow the frames only
when the reported drift changes.

Rates. :meth:`TwinScene.update` may be called as often as the service likes; it renders at most
``rate_hz`` times a second (default 30) and keeps the latest frame of those it skipped, which
:meth:`TwinScene.flush` renders (call it when the stream goes quiet, e.g. on pause). Trails are
sampled from every frame given (every :data:`TRAIL_SPACING_M` of travel), but the trail point
clouds, the charts and the markdown are sent at most every :data:`SLOW_PERIOD_S`, since they are
the heavy messages. The nail flash (:data:`FLASH_S`) and the nail labels (:data:`LABEL_S`) are
countdowns on the scene's clock, ended by the next render after they run out: no threads, no
sleeps.

Threads. :meth:`~TwinScene.start`, :meth:`~TwinScene.set_path`, :meth:`~TwinScene.update`,
:meth:`~TwinScene.nail_event`, :meth:`~TwinScene.flush` and :meth:`~TwinScene.stop` are meant to
be called from one thread (the service's event loop); viser's handle setters are thread-safe.
"""

from __future__ import annotations

import errno
import logging
import math
import socket
import time
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Final, Literal, NotRequired, TypedDict, TypeVar

import numpy as np
import numpy.typing as npt
import viser
import viser.uplot

logger = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# What the scene consumes: the frame keys.


class ScenePose(TypedDict):
    """A planar pose in the scene frame."""

    x_m: float
    y_m: float
    yaw_rad: float


class SceneHeadings(TypedDict):
    """The three headings drawn as arrows, radians (REP-103 yaw)."""

    true_rad: float
    filtered_rad: float
    inertial_rad: float


class SceneMode(TypedDict):
    """The mode: ``name`` is ``improved``, ``conventional`` or ``custom`` (an ablation)."""

    name: str
    heading_filter: bool
    fuzzy_pid: bool
    nail_correction: bool


class SceneMetrics(TypedDict, total=False):
    """The running metrics; any of them may be missing, extra keys are ignored."""

    mean_abs_x_dev_m: float
    mean_abs_y_dev_m: float
    heading_rms_error_rad: float
    inertial_heading_rms_error_rad: float
    max_cross_track_m: float
    laps: int
    distance_m: float


class SceneGyroDrift(TypedDict):
    """The injected gyro drift: a constant bias plus a ramp."""

    bias_dps: float
    ramp_dps_per_s: float


class SceneFaults(TypedDict):
    gyro_drift: SceneGyroDrift


class SceneFrame(TypedDict):
    """One telemetry frame as :meth:`TwinScene.update` reads it.

    Required: ``t_s``, ``true_pose``, ``estimate``, ``headings``. The others are optional (a
    missing one leaves its widget as it was) and extra keys are ignored, so the service's own
    telemetry frame can be passed as it is: ``speed`` is read when ``speed_factor`` is absent and
    ``guidance.cross_track_m`` when ``cross_track_m`` is absent.
    """

    t_s: float
    true_pose: ScenePose
    estimate: ScenePose
    headings: SceneHeadings
    cross_track_m: NotRequired[float]
    mode: NotRequired[SceneMode]
    metrics: NotRequired[SceneMetrics]
    faults: NotRequired[SceneFaults]
    speed_factor: NotRequired[float]
    state: NotRequired[Literal["running", "paused", "fault"]]


class SceneNailEvent(TypedDict):
    """One pass of the sensor bar over a nail, as :meth:`TwinScene.nail_event` reads it.

    ``delta_d_m`` (measured lateral offset) is ``None`` or NaN for a missed nail. ``nail_x_m`` and
    ``nail_y_m`` are read when ``x_m`` and ``y_m`` are absent (the service's nail frame).
    """

    nail_id: int
    x_m: float
    y_m: float
    delta_d_m: float | None
    correction_m: float
    kind: str


#: Every frame key the scene reads, for a service that builds its frames to order.
FRAME_KEYS: Final = (
    "t_s",
    "true_pose",
    "estimate",
    "headings",
    "cross_track_m",
    "mode",
    "metrics",
    "faults",
    "speed_factor",
    "state",
)

#: What a GUI callback hands to ``on_command``: name → the argument keys it carries.
#: ``set_mode`` carries either ``mode`` or the three switches.
COMMANDS: Final[Mapping[str, tuple[str, ...]]] = {
    "set_mode": ("mode", "heading_filter", "fuzzy_pid", "nail_correction"),
    "set_path": ("preset",),
    "set_gyro_drift": ("bias_dps", "ramp_dps_per_s"),
    "clear_gyro_drift": (),
    "pause": (),
    "resume": (),
    "reset": (),
    "set_speed": ("speed",),
}

OnCommand = Callable[[str, dict[str, Any]], None]

# ---------------------------------------------------------------------------------------------
# Choices and rates.

MODE_PRESETS: Final = ("improved", "conventional")
#: ``custom`` shows an ablation reported by the frames; choosing it sends nothing.
MODE_OPTIONS: Final = (*MODE_PRESETS, "custom")
SWITCHES: Final = ("heading_filter", "fuzzy_pid", "nail_correction")
PATH_PRESETS: Final = ("trapezoid", "curve")
#: ``custom`` shows a path given as waypoints; choosing it sends nothing.
PATH_OPTIONS: Final = (*PATH_PRESETS, "custom")
SPEED_MIN: Final = 0.1
SPEED_MAX: Final = 20.0

RATE_HZ: Final = 30.0
#: Trails, charts and markdown are sent at most this often, seconds.
SLOW_PERIOD_S: Final = 0.1
TRAIL_POINTS: Final = 2000
#: A trail takes a new point once the vehicle has moved this far, metres.
TRAIL_SPACING_M: Final = 0.01
#: Samples kept in each chart (20 s at 30 Hz).
PLOT_POINTS: Final = 600
FLASH_S: Final = 0.5
LABEL_S: Final = 4.0
#: How long a control the user just changed ignores the frames, seconds.
HOLD_S: Final = 1.0

# ---------------------------------------------------------------------------------------------
# The vehicle, metres, in the vehicle frame (origin mid-axle on the floor, x forward, z up).

TRACK_M: Final = 0.30
WHEEL_RADIUS_M: Final = 0.05
WHEEL_WIDTH_M: Final = 0.03
BODY_DIMENSIONS_M: Final = (0.36, 0.26, 0.08)
SENSOR_BAR_AHEAD_M: Final = 0.15
SENSOR_BAR_DIMENSIONS_M: Final = (0.02, 0.32, 0.015)
#: The body ends where the bar begins, so the bar shows from above.
BODY_CENTRE_X_M: Final = (
    SENSOR_BAR_AHEAD_M - SENSOR_BAR_DIMENSIONS_M[0] / 2 - BODY_DIMENSIONS_M[0] / 2
)
BODY_CENTRE_Z_M: Final = WHEEL_RADIUS_M + 0.03
GHOST_OPACITY: Final = 0.35
NAIL_RADIUS_M: Final = 0.025
NAIL_HEIGHT_M: Final = 0.006
ARROW_LENGTH_M: Final = 0.45

Rgb = tuple[int, int, int]
BODY_RGB: Final[Rgb] = (70, 110, 160)
WHEEL_RGB: Final[Rgb] = (40, 40, 40)
BAR_RGB: Final[Rgb] = (220, 40, 40)
GHOST_RGB: Final[Rgb] = (120, 190, 255)
PATH_RGB: Final[Rgb] = (30, 160, 90)
NAIL_RGB: Final[Rgb] = (150, 150, 165)
TRUE_RGB: Final[Rgb] = (40, 170, 60)
ESTIMATE_RGB: Final[Rgb] = (60, 120, 230)
INERTIAL_RGB: Final[Rgb] = (240, 140, 20)
#: Colour of a flashing nail by the kind of reading.
FLASH_RGB: Final[Mapping[str, Rgb]] = {
    "read": (255, 220, 0),
    "clipped": (255, 130, 0),
    "unmatched": (200, 60, 220),
    "missed": (230, 30, 30),
}
FLASH_SCALE: Final = 1.8

NAIL_LABEL_UNMATCHED: Final = "unmatched"

Wxyz = tuple[float, float, float, float]
FloatArray = npt.NDArray[np.float64]


class SceneStartError(OSError):
    """The viser server could not take the port it was given."""


def yaw_to_wxyz(yaw_rad: float) -> Wxyz:
    """The quaternion of a rotation by ``yaw_rad`` about +z."""
    half = 0.5 * yaw_rad
    return (math.cos(half), 0.0, 0.0, math.sin(half))


def wrap_rad(angle: float) -> float:
    """An angle folded into [−π, π)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def path_segments(waypoints: Sequence[tuple[float, float]], closed: bool) -> FloatArray:
    """The path as viser line segments, shape (N, 2, 3), on the floor."""
    points = np.array([(x, y, 0.0) for x, y in waypoints], dtype=np.float64)
    if closed:
        points = np.vstack([points, points[:1]])
    return np.stack([points[:-1], points[1:]], axis=1)


def _rotation_about_x(angle_rad: float) -> Wxyz:
    half = 0.5 * angle_rad
    return (math.cos(half), math.sin(half), 0.0, 0.0)


def _mm(value_m: float | None) -> str:
    if value_m is None or not math.isfinite(value_m):
        return "—"
    return f"{value_m * 1000.0:+.1f} mm"


def _num(value: object) -> float | None:
    """A frame's number, or None when it is missing, null or not finite."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    number = float(value)
    return number if math.isfinite(number) else None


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


T = TypeVar("T")


def _assign(handle: viser.GuiInputHandle[T], value: T) -> None:
    """Set a GUI input's value.

    viser declares the ``value`` setter apart from its getter, which mypy reads as a read-only
    property; the setter exists and is what viser's examples use.
    """
    handle.value = value  # type: ignore[misc]


Control = (
    viser.GuiDropdownHandle[str]
    | viser.GuiCheckboxHandle
    | viser.GuiNumberHandle[float]
    | viser.GuiSliderHandle[float]
    | viser.GuiButtonHandle
)


@dataclass(frozen=True, slots=True)
class _Panel:
    """The control panel's handles."""

    status: viser.GuiMarkdownHandle
    mode: viser.GuiDropdownHandle[str]
    switches: Mapping[str, viser.GuiCheckboxHandle]
    path_preset: viser.GuiDropdownHandle[str]
    drift_bias: viser.GuiNumberHandle[float]
    drift_ramp: viser.GuiNumberHandle[float]
    speed: viser.GuiSliderHandle[float]
    buttons: Mapping[str, viser.GuiButtonHandle]
    heading_plot: viser.GuiUplotHandle
    cross_track_plot: viser.GuiUplotHandle
    metrics: viser.GuiMarkdownHandle

    def controls(self) -> dict[str, Control]:
        inputs: dict[str, Control] = {"mode": self.mode, **self.switches}
        inputs |= {
            "path_preset": self.path_preset,
            "drift_bias": self.drift_bias,
            "drift_ramp": self.drift_ramp,
            "speed": self.speed,
        }
        return inputs | dict(self.buttons)


class _Vehicle:
    """The handles of one drawn vehicle: a frame and its four parts."""

    def __init__(
        self,
        scene: viser.SceneApi,
        root: str,
        *,
        ghost: bool,
        nodes: dict[str, viser.SceneNodeHandle],
    ) -> None:
        opacity = GHOST_OPACITY if ghost else None
        body_rgb = GHOST_RGB if ghost else BODY_RGB
        wheel_rgb = GHOST_RGB if ghost else WHEEL_RGB
        bar_rgb = GHOST_RGB if ghost else BAR_RGB
        self.frame = scene.add_frame(root, show_axes=False)
        body = scene.add_box(
            f"{root}/body",
            color=body_rgb,
            dimensions=BODY_DIMENSIONS_M,
            opacity=opacity,
            position=(BODY_CENTRE_X_M, 0.0, BODY_CENTRE_Z_M),
        )
        # A viser cylinder stands along its local z; a wheel's axle is the vehicle's y.
        wheel_wxyz = _rotation_about_x(math.pi / 2.0)
        wheels = {
            side: scene.add_cylinder(
                f"{root}/wheel_{side}",
                radius=WHEEL_RADIUS_M,
                height=WHEEL_WIDTH_M,
                color=wheel_rgb,
                opacity=opacity,
                wxyz=wheel_wxyz,
                position=(0.0, sign * TRACK_M / 2.0, WHEEL_RADIUS_M),
            )
            for side, sign in (("left", 1.0), ("right", -1.0))
        }
        bar = scene.add_box(
            f"{root}/sensor_bar",
            color=bar_rgb,
            dimensions=SENSOR_BAR_DIMENSIONS_M,
            opacity=opacity,
            position=(SENSOR_BAR_AHEAD_M, 0.0, 0.02),
        )
        nodes[root] = self.frame
        nodes[f"{root}/body"] = body
        nodes[f"{root}/wheel_left"] = wheels["left"]
        nodes[f"{root}/wheel_right"] = wheels["right"]
        nodes[f"{root}/sensor_bar"] = bar

    def place(self, pose: Mapping[str, float]) -> None:
        self.frame.position = (float(pose["x_m"]), float(pose["y_m"]), 0.0)
        self.frame.wxyz = yaw_to_wxyz(float(pose["yaw_rad"]))


class _Trail:
    """A bounded trail of positions, sampled every :data:`TRAIL_SPACING_M`."""

    def __init__(self, capacity: int) -> None:
        self.points: deque[tuple[float, float]] = deque(maxlen=capacity)
        self.dirty = False

    def add(self, x: float, y: float) -> None:
        if self.points:
            last_x, last_y = self.points[-1]
            if math.hypot(x - last_x, y - last_y) < TRAIL_SPACING_M:
                return
        self.points.append((x, y))
        self.dirty = True

    def clear(self) -> None:
        self.points.clear()
        self.dirty = True

    def array(self, z_m: float) -> npt.NDArray[np.float32]:
        xy = np.asarray(self.points, dtype=np.float32).reshape(-1, 2)
        return np.column_stack([xy, np.full(len(xy), z_m, dtype=np.float32)])


class TwinScene:
    """The viser scene and control panel of one twin.

    Args:
        host: Interface the viser server listens on.
        port: Its port; 0 for any free one (then read :attr:`port` after :meth:`start`).
        on_command: Called as ``on_command(name, args)`` from viser's thread pool when the user
            acts (see :data:`COMMANDS`); it must only hand the command over, never block.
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
    ) -> None:
        if not 0 <= port <= 65535:
            raise ValueError(f"port must be in 0..65535, not {port}")
        if rate_hz <= 0.0:
            raise ValueError(f"rate_hz must be positive, not {rate_hz}")
        if trail_points < 1:
            raise ValueError(f"trail_points must be at least 1, not {trail_points}")
        self._host = host
        self._requested_port = port
        self._on_command = on_command
        self._read_only = read_only
        self._strict_port = strict_port
        self._period_s = 1.0 / rate_hz
        self._clock = clock

        self._server: viser.ViserServer | None = None
        self._nodes: dict[str, viser.SceneNodeHandle] = {}
        self._panel: _Panel | None = None
        self._agv: _Vehicle | None = None
        self._ghost: _Vehicle | None = None
        self._headings: dict[str, viser.ArrowsHandle] = {}
        self._trail_handles: dict[str, viser.PointCloudHandle] = {}
        self._path: viser.LineSegmentsHandle | None = None
        self._nail_handles: dict[int, viser.CylinderHandle] = {}
        self._nail_labels: dict[str, viser.LabelHandle] = {}

        self._trails = {"true": _Trail(trail_points), "estimate": _Trail(trail_points)}
        self._plot_rows: deque[tuple[float, float, float, float]] = deque(maxlen=PLOT_POINTS)
        self._plots_dirty = False
        self._flash_until: dict[int, float] = {}
        self._label_until: dict[str, float] = {}
        self._hold_until: dict[str, float] = {}
        self._last_drift: tuple[float, float] | None = None
        self._last_t_s: float | None = None
        self._next_render = -math.inf
        self._next_slow = -math.inf
        self._pending: Mapping[str, Any] | None = None
        self._renders = 0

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
            self._build(server)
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
        self._nodes.clear()
        self._panel = self._agv = self._ghost = self._path = None
        self._headings.clear()
        self._trail_handles.clear()
        self._nail_handles.clear()
        self._nail_labels.clear()
        self._flash_until.clear()
        self._label_until.clear()
        self._hold_until.clear()
        for trail in self._trails.values():
            trail.clear()
        self._plot_rows.clear()
        self._last_drift = self._last_t_s = self._pending = None
        self._next_render = self._next_slow = -math.inf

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
        return self._read_only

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
        return tuple(sorted(self._nodes))

    def node(self, name: str) -> viser.SceneNodeHandle:
        """The viser handle of the scene node ``name`` (KeyError if there is none)."""
        return self._nodes[name]

    @property
    def controls(self) -> Mapping[str, Control]:
        """The panel's inputs by key: ``mode``, the three switches, ``path_preset``,
        ``drift_bias``, ``drift_ramp``, ``drift_apply``, ``drift_clear``, ``pause``, ``resume``,
        ``reset``, ``speed``."""
        return self._require_panel().controls()

    def chart_data(self, name: Literal["heading", "cross_track"]) -> tuple[FloatArray, ...]:
        """The data last sent to a chart (time first)."""
        panel = self._require_panel()
        plot = panel.heading_plot if name == "heading" else panel.cross_track_plot
        return tuple(plot.data)

    def markdown(self, name: Literal["status", "metrics"]) -> str:
        """The markdown last sent to the status or the metrics panel."""
        panel = self._require_panel()
        return (panel.status if name == "status" else panel.metrics).content

    def _require(self) -> viser.ViserServer:
        if self._server is None:
            raise RuntimeError("the scene is not started: call start() first")
        return self._server

    def _require_panel(self) -> _Panel:
        if self._panel is None:
            raise RuntimeError("the scene is not started: call start() first")
        return self._panel

    # -----------------------------------------------------------------------------------------
    # Building.

    def _build(self, server: viser.ViserServer) -> None:
        scene = server.scene
        with server.atomic():
            self._nodes["/floor"] = scene.add_grid(
                "/floor",
                infinite_grid=True,
                cell_size=0.25,
                section_size=1.0,
                fade_distance=60.0,
            )
            self._agv = _Vehicle(scene, "/agv", ghost=False, nodes=self._nodes)
            self._ghost = _Vehicle(scene, "/ghost", ghost=True, nodes=self._nodes)
            arrow = np.array([[[0.0, 0.0, 0.0], [ARROW_LENGTH_M, 0.0, 0.0]]])
            # Slightly different heights keep three equal headings from z-fighting.
            for z_m, (key, rgb) in zip(
                (0.17, 0.185, 0.2),
                (("true", TRUE_RGB), ("filtered", ESTIMATE_RGB), ("inertial", INERTIAL_RGB)),
                strict=True,
            ):
                name = f"/headings/{key}"
                self._headings[key] = scene.add_arrows(
                    name,
                    points=arrow,
                    colors=rgb,
                    shaft_radius=0.008,
                    head_radius=0.022,
                    head_length=0.06,
                    position=(0.0, 0.0, z_m),
                )
                self._nodes[name] = self._headings[key]
            for key, rgb in (("true", TRUE_RGB), ("estimate", ESTIMATE_RGB)):
                name = f"/trails/{key}"
                # One hidden point rather than none: the trail is empty until the first frame.
                self._trail_handles[key] = scene.add_point_cloud(
                    name,
                    points=np.zeros((1, 3), dtype=np.float32),
                    colors=rgb,
                    point_size=0.015,
                    point_shape="circle",
                    precision="float32",
                    visible=False,
                )
                self._nodes[name] = self._trail_handles[key]
            server.initial_camera.position = (0.0, -6.0, 6.0)
            server.initial_camera.look_at = (0.0, 0.0, 0.0)
            self._build_panel(server.gui)

    def _build_panel(self, gui: viser.GuiApi) -> None:
        ro = self._read_only
        with gui.add_folder("Status"):
            status = gui.add_markdown("waiting for the twin…")
        with gui.add_folder("Mode"):
            mode: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Mode", MODE_OPTIONS, initial_value="improved", disabled=ro
            )
            mode.on_update(self._on_mode)
            switches = {
                key: gui.add_checkbox(label, True, disabled=ro)
                for key, label in zip(
                    SWITCHES, ("Heading filter", "Fuzzy PID", "Nail correction"), strict=True
                )
            }
            for switch in switches.values():
                switch.on_update(self._on_switch)
        with gui.add_folder("Path"):
            path_preset: viser.GuiDropdownHandle[str] = gui.add_dropdown(
                "Preset", PATH_OPTIONS, initial_value=PATH_PRESETS[0], disabled=ro
            )
            path_preset.on_update(self._on_path)
        buttons: dict[str, viser.GuiButtonHandle] = {}
        with gui.add_folder("Gyro drift"):
            drift_bias = gui.add_number("Bias (°/s)", 0.0, step=0.01, disabled=ro)
            drift_ramp = gui.add_number("Ramp (°/s²)", 0.0, step=0.001, disabled=ro)
            buttons["drift_apply"] = gui.add_button("Apply drift", disabled=ro)
            buttons["drift_apply"].on_click(self._on_drift_apply)
            buttons["drift_clear"] = gui.add_button("Clear drift", disabled=ro)
            buttons["drift_clear"].on_click(self._on_drift_clear)
        with gui.add_folder("Run"):
            for key, label in (("pause", "Pause"), ("resume", "Resume"), ("reset", "Reset")):
                buttons[key] = gui.add_button(label, disabled=ro)
                buttons[key].on_click(self._button_handler(key))
            speed = gui.add_slider(
                "Speed ×", min=SPEED_MIN, max=SPEED_MAX, step=0.1, initial_value=1.0, disabled=ro
            )
            speed.on_update(self._on_speed)
        empty = np.zeros(0, dtype=np.float64)
        with gui.add_folder("Plots"):
            heading_plot = gui.add_uplot(
                (empty, empty, empty),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="filtered (°)", stroke="#3c78e6", width=1.5),
                    viser.uplot.Series(label="inertial (°)", stroke="#f08c14", width=1.5),
                ),
                title="Heading error",
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                legend=viser.uplot.Legend(show=True),
                aspect=1.6,
            )
            cross_track_plot = gui.add_uplot(
                (empty, empty),
                (
                    viser.uplot.Series(label="t (s)"),
                    viser.uplot.Series(label="cross-track (mm)", stroke="#28aa3c", width=1.5),
                ),
                title="Cross-track error",
                scales={"x": viser.uplot.Scale(time=False, auto=True)},
                legend=viser.uplot.Legend(show=True),
                aspect=1.6,
            )
        with gui.add_folder("Metrics"):
            metrics = gui.add_markdown("no metrics yet")
        self._panel = _Panel(
            status=status,
            mode=mode,
            switches=switches,
            path_preset=path_preset,
            drift_bias=drift_bias,
            drift_ramp=drift_ramp,
            speed=speed,
            buttons=buttons,
            heading_plot=heading_plot,
            cross_track_plot=cross_track_plot,
            metrics=metrics,
        )

    # -----------------------------------------------------------------------------------------
    # The path and the nails.

    def set_path(
        self,
        waypoints: Sequence[tuple[float, float]],
        closed: bool,
        nails: Sequence[tuple[float, float]],
        *,
        preset: str | None = None,
    ) -> None:
        """Draw a new planned path and its nails (for every client), and clear the trails.

        Args:
            waypoints: The path's polyline, metres, at least two points.
            closed: Whether the last waypoint joins the first.
            nails: Nail positions, metres; a nail's index is its ``nail_id``.
            preset: The preset's name for the path dropdown (``custom`` when None or unknown).
        """
        server = self._require()
        if len(waypoints) < 2:
            raise ValueError(f"a path needs at least two waypoints, got {len(waypoints)}")
        scene = server.scene
        with server.atomic():
            if self._path is not None:
                self._path.remove()
            for handle in self._nail_handles.values():
                handle.remove()
            for label in self._nail_labels.values():
                label.remove()
            for name in [n for n in self._nodes if n.startswith(("/nails/", "/nail_labels/"))]:
                del self._nodes[name]
            self._nail_handles.clear()
            self._nail_labels.clear()
            self._flash_until.clear()
            self._label_until.clear()

            self._path = scene.add_line_segments(
                "/path",
                points=path_segments(waypoints, closed),
                colors=PATH_RGB,
                thickness=0.012,
                position=(0.0, 0.0, 0.001),
            )
            self._nodes["/path"] = self._path
            for nail_id, (x, y) in enumerate(nails):
                name = f"/nails/{nail_id}"
                handle = scene.add_cylinder(
                    name,
                    radius=NAIL_RADIUS_M,
                    height=NAIL_HEIGHT_M,
                    color=NAIL_RGB,
                    position=(float(x), float(y), NAIL_HEIGHT_M / 2.0),
                )
                self._nail_handles[nail_id] = handle
                self._nodes[name] = handle

            for trail in self._trails.values():
                trail.clear()
            self._push_trails()
            shown = preset if preset is not None and preset in PATH_PRESETS else "custom"
            _assign(self._require_panel().path_preset, shown)

            xy = np.asarray(waypoints, dtype=np.float64)
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            centre = (lo + hi) / 2.0
            span = float(max(hi[0] - lo[0], hi[1] - lo[1], 2.0))
            # New clients open looking down on the whole path from the south.
            server.initial_camera.look_at = (float(centre[0]), float(centre[1]), 0.0)
            server.initial_camera.position = (
                float(centre[0]),
                float(centre[1] - 0.9 * span),
                0.9 * span,
            )

    # -----------------------------------------------------------------------------------------
    # Frames.

    def update(self, frame: Mapping[str, Any]) -> bool:
        """Show a telemetry frame (:class:`SceneFrame`); returns whether it was rendered now.

        Every frame feeds the trails; at most ``rate_hz`` frames a second are rendered, and the
        latest skipped one waits for :meth:`flush` or the next render.
        """
        self._require()
        t_s = float(frame["t_s"])
        if self._last_t_s is not None and t_s < self._last_t_s:
            # Simulated time went back: a reset or a new run, whose trails start afresh.
            for trail in self._trails.values():
                trail.clear()
            self._plot_rows.clear()
            self._plots_dirty = True
        self._last_t_s = t_s
        true_pose, estimate = frame["true_pose"], frame["estimate"]
        self._trails["true"].add(float(true_pose["x_m"]), float(true_pose["y_m"]))
        self._trails["estimate"].add(float(estimate["x_m"]), float(estimate["y_m"]))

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

    def flush(self) -> bool:
        """Render the latest skipped frame, if any, with the trails, charts and markdown."""
        server = self._require()
        frame, self._pending = self._pending, None
        if frame is None:
            now = self._clock()
            with server.atomic():
                self._expire(now)
                self._push_slow()
            return False
        self._render(frame, self._clock(), force_slow=True)
        return True

    def _render(self, frame: Mapping[str, Any], now: float, *, force_slow: bool) -> None:
        server = self._require()
        assert self._agv is not None and self._ghost is not None
        self._pending = None
        self._renders += 1
        true_pose = frame["true_pose"]
        headings = frame["headings"]
        true_rad = float(headings["true_rad"])
        filtered_rad = float(headings["filtered_rad"])
        inertial_rad = float(headings["inertial_rad"])
        cross_track = _num(frame.get("cross_track_m"))
        if cross_track is None:
            guidance = frame.get("guidance")
            if isinstance(guidance, Mapping):
                cross_track = _num(guidance.get("cross_track_m"))
        self._plot_rows.append(
            (
                float(frame["t_s"]),
                math.degrees(wrap_rad(filtered_rad - true_rad)),
                math.degrees(wrap_rad(inertial_rad - true_rad)),
                math.nan if cross_track is None else cross_track * 1000.0,
            )
        )
        self._plots_dirty = True

        with server.atomic():
            self._agv.place(true_pose)
            self._ghost.place(frame["estimate"])
            x, y = float(true_pose["x_m"]), float(true_pose["y_m"])
            for key, yaw in (
                ("true", true_rad),
                ("filtered", filtered_rad),
                ("inertial", inertial_rad),
            ):
                arrow = self._headings[key]
                arrow.position = (x, y, float(arrow.position[2]))
                arrow.wxyz = yaw_to_wxyz(yaw)
            self._sync_panel(frame, now)
            self._expire(now)
            if force_slow or now >= self._next_slow:
                self._next_slow = now + SLOW_PERIOD_S
                self._push_slow(frame)

    def _push_slow(self, frame: Mapping[str, Any] | None = None) -> None:
        self._push_trails()
        panel = self._require_panel()
        if self._plots_dirty:
            rows = np.asarray(self._plot_rows, dtype=np.float64).reshape(-1, 4)
            panel.heading_plot.data = (rows[:, 0], rows[:, 1], rows[:, 2])
            panel.cross_track_plot.data = (rows[:, 0], rows[:, 3])
            self._plots_dirty = False
        if frame is not None:
            panel.status.content = self._status_markdown(frame)
            panel.metrics.content = self._metrics_markdown(frame)

    def _push_trails(self) -> None:
        for (key, trail), z_m in zip(self._trails.items(), (0.008, 0.01), strict=True):
            if not trail.dirty:
                continue
            handle = self._trail_handles[key]
            if trail.points:
                handle.points = trail.array(z_m)
                handle.visible = True
            else:
                handle.visible = False
            trail.dirty = False

    # -----------------------------------------------------------------------------------------
    # The panel follows the frames.

    def _held(self, group: str, now: float) -> bool:
        return now < self._hold_until.get(group, -math.inf)

    def _sync_panel(self, frame: Mapping[str, Any], now: float) -> None:
        # Assigning a value runs its on_update callbacks with event.client None, which the
        # handlers ignore; an unchanged value is not even sent.
        panel = self._require_panel()
        mode = frame.get("mode")
        if isinstance(mode, Mapping) and not self._held("mode", now):
            name = mode.get("name")
            _assign(
                panel.mode, name if isinstance(name, str) and name in MODE_OPTIONS else "custom"
            )
            for key, switch in panel.switches.items():
                if key in mode:
                    _assign(switch, bool(mode[key]))
        speed = _num(frame.get("speed_factor", frame.get("speed")))
        if speed is not None and not self._held("speed", now):
            _assign(panel.speed, min(max(speed, SPEED_MIN), SPEED_MAX))
        faults = frame.get("faults")
        drift = faults.get("gyro_drift") if isinstance(faults, Mapping) else None
        if isinstance(drift, Mapping):
            bias, ramp = _num(drift.get("bias_dps")), _num(drift.get("ramp_dps_per_s"))
            if bias is not None and ramp is not None and (bias, ramp) != self._last_drift:
                # The fields are the user's draft: overwritten only when the drift changes.
                self._last_drift = (bias, ramp)
                _assign(panel.drift_bias, bias)
                _assign(panel.drift_ramp, ramp)

    @staticmethod
    def _status_markdown(frame: Mapping[str, Any]) -> str:
        state = str(frame.get("state", "—"))
        parts = [f"**{state}**", f"t = {float(frame['t_s']):.2f} s"]
        speed = _num(frame.get("speed_factor", frame.get("speed")))
        if speed is not None:
            parts.append(f"speed ×{speed:g}")
        mode = frame.get("mode")
        if isinstance(mode, Mapping) and "name" in mode:
            parts.append(f"mode {mode['name']}")
        lines = [" · ".join(parts)]
        faults = frame.get("faults")
        drift = faults.get("gyro_drift") if isinstance(faults, Mapping) else None
        if isinstance(drift, Mapping):
            bias, ramp = _num(drift.get("bias_dps")), _num(drift.get("ramp_dps_per_s"))
            if bias or ramp:
                lines.append(f"gyro drift: {bias or 0.0:+g} °/s, ramp {ramp or 0.0:+g} °/s²")
        return "\n\n".join(lines)

    @staticmethod
    def _metrics_markdown(frame: Mapping[str, Any]) -> str:
        metrics = frame.get("metrics")
        if not isinstance(metrics, Mapping):
            return "no metrics yet"
        rows: list[tuple[str, str]] = []
        for key, label, scale, unit, digits in (
            ("mean_abs_x_dev_m", "mean \\|x deviation\\|", 1000.0, "mm", 1),
            ("mean_abs_y_dev_m", "mean \\|y deviation\\|", 1000.0, "mm", 1),
            ("heading_rms_error_rad", "heading RMS error", 180.0 / math.pi, "°", 3),
            ("inertial_heading_rms_error_rad", "inertial unit RMS error", 180.0 / math.pi, "°", 3),
            ("max_cross_track_m", "max cross-track", 1000.0, "mm", 1),
            ("distance_m", "distance", 1.0, "m", 2),
        ):
            value = _num(metrics.get(key))
            if value is not None:
                rows.append((label, f"{value * scale:.{digits}f} {unit}"))
        laps = metrics.get("laps")
        if isinstance(laps, int | float) and not isinstance(laps, bool):
            rows.append(("laps", f"{laps:g}"))
        if not rows:
            return "no metrics yet"
        return "\n".join(["| metric | value |", "|---|---:|", *(f"| {a} | {b} |" for a, b in rows)])

    # -----------------------------------------------------------------------------------------
    # Nail events.

    def nail_event(self, event: Mapping[str, Any]) -> None:
        """Flash the nail of a reading (:class:`SceneNailEvent`) and label it with Δd and the
        correction in millimetres."""
        server = self._require()
        now = self._clock()
        raw_id = event.get("nail_id")
        nail_id = int(raw_id) if isinstance(raw_id, int | float) else -1
        kind = str(event.get("kind", "read"))
        x = _num(event.get("x_m", event.get("nail_x_m")))
        y = _num(event.get("y_m", event.get("nail_y_m")))
        nail = self._nail_handles.get(nail_id)
        delta_d = _num(event.get("delta_d_m"))
        correction = _num(event.get("correction_m"))
        text = f"nail {nail_id} {kind}: Δd {_mm(delta_d)}, correction {_mm(correction)}"
        with server.atomic():
            if nail is not None:
                nail.color = FLASH_RGB.get(kind, FLASH_RGB["read"])
                nail.scale = FLASH_SCALE
                self._flash_until[nail_id] = now + FLASH_S
                x, y = float(nail.position[0]), float(nail.position[1])
            if x is None or y is None:
                return
            key = str(nail_id) if nail is not None else NAIL_LABEL_UNMATCHED
            label = self._nail_labels.get(key)
            position = (x, y, 0.08)
            if label is None:
                name = f"/nail_labels/{key}"
                label = server.scene.add_label(
                    name, text, position=position, anchor="bottom-center", font_screen_scale=0.8
                )
                self._nail_labels[key] = label
                self._nodes[name] = label
            else:
                label.text = text
                label.position = position
                label.visible = True
            self._label_until[key] = now + LABEL_S

    def _expire(self, now: float) -> None:
        for nail_id, until in list(self._flash_until.items()):
            if now >= until:
                del self._flash_until[nail_id]
                nail = self._nail_handles.get(nail_id)
                if nail is not None:
                    nail.color = NAIL_RGB
                    nail.scale = 1.0
        for key, until in list(self._label_until.items()):
            if now >= until:
                del self._label_until[key]
                label = self._nail_labels.get(key)
                if label is not None:
                    label.visible = False

    @property
    def flashing(self) -> frozenset[int]:
        """Ids of the nails lit now."""
        return frozenset(self._flash_until)

    # -----------------------------------------------------------------------------------------
    # GUI callbacks: viser's thread pool. They read the panel and hand a command over, nothing
    # else.

    def _emit(
        self,
        event: viser.GuiEvent[Any],
        name: str,
        args: dict[str, Any],
        *,
        hold: str | None = None,
    ) -> None:
        if event.client is None or self._read_only:
            # The server's own assignment (the panel following a frame), or a client poking at
            # disabled controls.
            return
        if hold is not None:
            self._hold_until[hold] = self._clock() + HOLD_S
        try:
            self._on_command(name, args)
        except Exception:
            logger.exception("the %s command from the viser panel was not handed over", name)

    def _on_mode(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        value = event.target.value
        if value in MODE_PRESETS:
            self._emit(event, "set_mode", {"mode": value}, hold="mode")

    def _on_switch(self, event: viser.GuiEvent[viser.GuiCheckboxHandle]) -> None:
        # All three, read together: two quick clicks must not undo each other.
        panel = self._require_panel()
        switches = {key: bool(switch.value) for key, switch in panel.switches.items()}
        self._emit(event, "set_mode", switches, hold="mode")

    def _on_path(self, event: viser.GuiEvent[viser.GuiDropdownHandle[str]]) -> None:
        value = event.target.value
        if value in PATH_PRESETS:
            self._emit(event, "set_path", {"preset": value})

    def _on_speed(self, event: viser.GuiEvent[viser.GuiSliderHandle[float]]) -> None:
        self._emit(event, "set_speed", {"speed": float(event.target.value)}, hold="speed")

    def _on_drift_apply(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        panel = self._require_panel()
        args = {
            "bias_dps": float(panel.drift_bias.value),
            "ramp_dps_per_s": float(panel.drift_ramp.value),
        }
        self._emit(event, "set_gyro_drift", args)

    def _on_drift_clear(self, event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
        self._emit(event, "clear_gyro_drift", {})

    def _button_handler(self, name: str) -> Callable[[viser.GuiEvent[viser.GuiButtonHandle]], None]:
        def handler(event: viser.GuiEvent[viser.GuiButtonHandle]) -> None:
            self._emit(event, name, {})

        return handler
