"""The 3-D nodes of the scene: floor, path, nails, both twins' vehicles and trails, headings.

Frames and units: ROS REP-103, the twin's own convention. x and y on the floor, z up, metres,
yaw counter-clockwise from +x in radians. A yaw ψ is the rotation about z with quaternion
``wxyz = (cos ψ/2, 0, 0, sin ψ/2)`` (:func:`yaw_to_wxyz`).

The vehicle is drawn from the run's :class:`twin.VehicleGeometry`: its frame's origin is the
middle of the drive axle on the floor, the wheels (radius ``wheel_radius_m``) stand at
±``track_width_m``/2 across it, and the sensor bar lies ``bar_forward_offset_m`` ahead of it;
the body ends where the bar begins. A layout with another geometry redraws the vehicles.

Each twin has a :class:`TwinBody`: its vehicle at the true pose, a translucent ghost at the
estimated pose, and trails of both (the main twin also of its wheels' dead reckoning). The
compare twin's body sits under ``/compare``, shown while its frames keep coming.

The nails are one batched node (``/nails``): one cylinder mesh drawn at every nail's position,
so that a map of thousands of nails is one message to each browser and one node to draw,
however many nails it holds. A reading lights its nail with one of a few flash discs laid over
it (:data:`FLASH_SLOTS`; when more nails flash at once than there are discs, the oldest flash
gives its disc up), and one label (``/nail_label``) says what the latest reading measured.

A vehicle whose navigation raises the alarm (:func:`server.scene.text.alarm_level`: the guide
line lost, or the vehicle stalled) turns red inside a red ring on the floor; a degraded line
puts an amber ring round it.

Trails lie in layers a millimetre or so apart, from the floor up: the compare twin's, dead
reckoning, the true trail (the widest), the estimate, and the planned path on top as a thin
line. Where they all coincide (the improved mode, to a few millimetres) the path still shows,
with the true trail on both sides of it and the estimate along it; dead reckoning shows where
it has strayed from the truth, which is when it says something.

:class:`SceneNodes` builds the nodes and keeps their handles; the caller wraps its calls in
``with server.atomic():``. Nothing here has a clock: the flashes and labels are countdowns that
the caller ends with :meth:`SceneNodes.expire`.
"""

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt
import viser

from server.scene.palette import (
    ALARM_RGB,
    ALARM_RING_INNER_M,
    ALARM_RING_OUTER_M,
    ARROW_HEAD_LENGTH_M,
    ARROW_HEAD_RADIUS_M,
    ARROW_LENGTH_M,
    ARROW_SHAFT_RADIUS_M,
    BAR_RGB,
    BODY_RGB,
    COMPARE_GHOST_RGB,
    COMPARE_RGB,
    DEAD_RECKONING_RGB,
    ESTIMATE_RGB,
    FLASH_RGB,
    GHOST_RGB,
    INERTIAL_RGB,
    NAIL_BATCH_RGB,
    NAIL_RADIUS_M,
    PATH_RGB,
    PATH_THICKNESS_M,
    TRAIL_POINT_M,
    TRUE_RGB,
    TRUE_TRAIL_POINT_M,
    WARN_RGB,
    WHEEL_RGB,
    Rgb,
)
from server.scene.text import AlarmLevel, nail_label
from server.schemas import NailFrame, TelemetryFrame
from twin import Layout, Pose, VehicleGeometry

TRAIL_POINTS: Final = 2000
#: A trail takes a new point once the vehicle has moved this far, metres.
TRAIL_SPACING_M: Final = 0.01
FLASH_S: Final = 0.5
LABEL_S: Final = 4.0

WHEEL_WIDTH_M: Final = 0.03
BODY_DIMENSIONS_M: Final = (0.36, 0.26, 0.08)
SENSOR_BAR_DIMENSIONS_M: Final = (0.02, 0.32, 0.015)
#: Height of the body's underside above the wheels' axle, metres.
BODY_CLEARANCE_M: Final = 0.03
GHOST_OPACITY: Final = 0.35
NAIL_HEIGHT_M: Final = 0.006
#: Facets round a nail's cylinder: a disc of 5 cm reads as round with a dozen.
NAIL_SEGMENTS: Final = 12
LABEL_HEIGHT_M: Final = 0.08
PATH_Z_M: Final = 0.007
#: The alarm ring lies above the path and the trails.
ALARM_RING_Z_M: Final = 0.009
ALARM_RING_SEGMENTS: Final = 48
FLASH_SCALE: Final = 1.8
#: Flash discs: how many nails can be lit at once (a flash lasts FLASH_SECONDS of wall time;
#: at 1 m spacing, 0.5 m/s and 20× that is five).
FLASH_SLOTS: Final = 8

NAIL_LABEL_UNMATCHED: Final = "unmatched"
NAIL_LABEL: Final = "/nail_label"
COMPARE_ROOT: Final = "/compare"

Wxyz = tuple[float, float, float, float]
FloatArray = npt.NDArray[np.float64]


def yaw_to_wxyz(yaw_rad: float) -> Wxyz:
    """The quaternion of a rotation by ``yaw_rad`` about +z."""
    half = 0.5 * yaw_rad
    return (math.cos(half), 0.0, 0.0, math.sin(half))


def path_segments(waypoints: Sequence[tuple[float, float]], closed: bool) -> FloatArray:
    """The path as viser line segments, shape (N, 2, 3), on the floor."""
    points = np.array([(x, y, 0.0) for x, y in waypoints], dtype=np.float64)
    if closed:
        points = np.vstack([points, points[:1]])
    return np.stack([points[:-1], points[1:]], axis=1)


@dataclass(frozen=True, slots=True)
class Framing:
    """A camera that shows a whole path: where it looks and where it stands."""

    look_at: tuple[float, float, float]
    position: tuple[float, float, float]


def framing_camera(waypoints: Sequence[tuple[float, float]]) -> Framing:
    """Looking down on the path's bounding box from the south at about 45°, far enough that a
    box of span ``s`` fills some 70 % of a 50° field of view: ``0.9 s`` back, ``0.9 s`` up."""
    xy = np.asarray(waypoints, dtype=np.float64).reshape(-1, 2)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre = (lo + hi) / 2.0
    span = float(max(hi[0] - lo[0], hi[1] - lo[1], 2.0))
    cx, cy = float(centre[0]), float(centre[1])
    return Framing(look_at=(cx, cy, 0.0), position=(cx, cy - 0.9 * span, 0.9 * span))


def _rotation_about_x(angle_rad: float) -> Wxyz:
    half = 0.5 * angle_rad
    return (math.cos(half), math.sin(half), 0.0, 0.0)


def cylinder_mesh(
    radius_m: float, height_m: float, segments: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """A closed cylinder standing on the floor (z from 0 to ``height_m``) as vertices and
    faces: a ring of ``segments`` vertices at each end, and each cap's centre."""
    angles = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    ring = np.column_stack([radius_m * np.cos(angles), radius_m * np.sin(angles)])
    bottom = np.column_stack([ring, np.zeros(segments)])
    top = np.column_stack([ring, np.full(segments, height_m)])
    centres = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, height_m]])
    vertices = np.vstack([bottom, top, centres]).astype(np.float32)
    i = np.arange(segments)
    j = (i + 1) % segments
    low_centre, top_centre = 2 * segments, 2 * segments + 1
    faces = np.vstack(
        [
            np.column_stack([i, j, segments + j]),  # the side, counter-clockwise seen from out
            np.column_stack([i, segments + j, segments + i]),
            np.column_stack([np.full(segments, top_centre), segments + i, segments + j]),
            np.column_stack([np.full(segments, low_centre), j, i]),
        ]
    ).astype(np.uint32)
    return vertices, faces


def annulus_mesh(
    inner_m: float, outer_m: float, segments: int
) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint32]]:
    """A flat ring on the floor, facing up."""
    angles = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    circle = np.column_stack([np.cos(angles), np.sin(angles), np.zeros(segments)])
    vertices = np.vstack([inner_m * circle, outer_m * circle]).astype(np.float32)
    i = np.arange(segments)
    j = (i + 1) % segments
    faces = np.vstack(
        [np.column_stack([i, segments + i, segments + j]), np.column_stack([i, segments + j, j])]
    ).astype(np.uint32)
    return vertices, faces


def reading_position(event: NailFrame, bar_forward_offset_m: float) -> tuple[float, float]:
    """Where the estimate put the nail of a reading: the estimated bar ahead of the axle, and
    Δd to its left (as the bar read it); for a reading that no map nail matches."""
    pose = event.estimate_before
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    delta_d = event.delta_d_m if event.delta_d_m is not None else math.nan
    if not math.isfinite(delta_d):
        delta_d = 0.0
    return (
        pose.x_m + bar_forward_offset_m * c - delta_d * s,
        pose.y_m + bar_forward_offset_m * s + delta_d * c,
    )


@dataclass(frozen=True, slots=True)
class VehicleLook:
    """How one drawn vehicle looks: its parts' colours and its opacity (None: opaque)."""

    body: Rgb
    wheels: Rgb
    bar: Rgb
    opacity: float | None = None


TRUE_LOOK: Final = VehicleLook(BODY_RGB, WHEEL_RGB, BAR_RGB)
GHOST_LOOK: Final = VehicleLook(GHOST_RGB, GHOST_RGB, GHOST_RGB, GHOST_OPACITY)
COMPARE_LOOK: Final = VehicleLook(COMPARE_RGB, WHEEL_RGB, BAR_RGB)
COMPARE_GHOST_LOOK: Final = VehicleLook(
    COMPARE_GHOST_RGB, COMPARE_GHOST_RGB, COMPARE_GHOST_RGB, GHOST_OPACITY
)


class Vehicle:
    """The handles of one drawn vehicle: a frame and its four parts, and for a vehicle at the
    true pose (``alarm_ring``) the ring its alarms show in."""

    def __init__(
        self,
        scene: viser.SceneApi,
        root: str,
        geometry: VehicleGeometry,
        look: VehicleLook,
        nodes: dict[str, viser.SceneNodeHandle],
        *,
        alarm_ring: bool = False,
    ) -> None:
        self.geometry = geometry
        self._look = look
        self.alarm: AlarmLevel | None = None
        radius = geometry.wheel_radius_m
        bar_x = geometry.bar_forward_offset_m
        # The body ends where the bar begins, so the bar shows from above.
        body_x = bar_x - SENSOR_BAR_DIMENSIONS_M[0] / 2 - BODY_DIMENSIONS_M[0] / 2
        self.frame = scene.add_frame(root, show_axes=False)
        body = scene.add_box(
            f"{root}/body",
            color=look.body,
            dimensions=BODY_DIMENSIONS_M,
            opacity=look.opacity,
            position=(body_x, 0.0, radius + BODY_CLEARANCE_M),
        )
        # A viser cylinder stands along its local z; a wheel's axle is the vehicle's y.
        wheel_wxyz = _rotation_about_x(math.pi / 2.0)
        wheels = {
            side: scene.add_cylinder(
                f"{root}/wheel_{side}",
                radius=radius,
                height=WHEEL_WIDTH_M,
                color=look.wheels,
                opacity=look.opacity,
                wxyz=wheel_wxyz,
                position=(0.0, sign * geometry.track_width_m / 2.0, radius),
            )
            for side, sign in (("left", 1.0), ("right", -1.0))
        }
        bar = scene.add_box(
            f"{root}/sensor_bar",
            color=look.bar,
            dimensions=SENSOR_BAR_DIMENSIONS_M,
            opacity=look.opacity,
            position=(bar_x, 0.0, 0.02),
        )
        self._body = body
        self._parts: dict[str, viser.SceneNodeHandle] = {
            root: self.frame,
            f"{root}/body": body,
            f"{root}/wheel_left": wheels["left"],
            f"{root}/wheel_right": wheels["right"],
            f"{root}/sensor_bar": bar,
        }
        self._ring: viser.MeshHandle | None = None
        if alarm_ring:
            vertices, faces = annulus_mesh(
                ALARM_RING_INNER_M, ALARM_RING_OUTER_M, ALARM_RING_SEGMENTS
            )
            self._ring = scene.add_mesh_simple(
                f"{root}/alarm",
                vertices,
                faces,
                color=ALARM_RGB,
                side="double",
                position=(0.0, 0.0, ALARM_RING_Z_M),
                cast_shadow=False,
                receive_shadow=False,
                visible=False,
            )
            self._parts[f"{root}/alarm"] = self._ring
        nodes.update(self._parts)

    def place(self, pose: Pose) -> None:
        self.frame.position = (pose.x_m, pose.y_m, 0.0)
        self.frame.wxyz = yaw_to_wxyz(pose.yaw_rad)

    def show_alarm(self, level: AlarmLevel | None) -> None:
        """The alarm: the body red inside a red ring; a warning: an amber ring; none: as drawn.
        Sent only when the level changes."""
        if level == self.alarm or self._ring is None:
            return
        self.alarm = level
        self._body.color = ALARM_RGB if level == "alarm" else self._look.body
        if level is not None:
            self._ring.color = ALARM_RGB if level == "alarm" else WARN_RGB
        self._ring.visible = level is not None

    def remove(self, nodes: dict[str, viser.SceneNodeHandle]) -> None:
        # The frame last: removing it first would take its children's handles with it.
        for name, handle in reversed(self._parts.items()):
            handle.remove()
            nodes.pop(name, None)


class Trail:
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


@dataclass(frozen=True, slots=True)
class TrailLook:
    """One trail: which pose of a frame it follows, its colour, point width and layer."""

    pose: str
    rgb: Rgb
    point_m: float
    z_m: float


#: The main twin's trails by key (``/trails/{key}``).
MAIN_TRAILS: Final = {
    "true": TrailLook("true_pose", TRUE_RGB, TRUE_TRAIL_POINT_M, 0.003),
    "dead_reckoning": TrailLook("dead_reckoning", DEAD_RECKONING_RGB, TRAIL_POINT_M, 0.002),
    "estimate": TrailLook("estimate", ESTIMATE_RGB, TRAIL_POINT_M, 0.005),
}
#: The compare twin's trails (``/compare/trails/{key}``), below the main twin's.
COMPARE_TRAILS: Final = {
    "true": TrailLook("true_pose", COMPARE_RGB, TRUE_TRAIL_POINT_M, 0.001),
    "estimate": TrailLook("estimate", COMPARE_GHOST_RGB, TRAIL_POINT_M, 0.0015),
}


class TwinBody:
    """One twin's vehicle (at the true pose), its ghost (at the estimate) and its trails."""

    def __init__(
        self,
        root: str,
        trails: dict[str, TrailLook],
        looks: tuple[VehicleLook, VehicleLook],
        capacity: int,
    ) -> None:
        self.root = root
        self._trail_looks = trails
        self._looks = looks
        self.trails = {key: Trail(capacity) for key in trails}
        self._trail_handles: dict[str, viser.PointCloudHandle] = {}
        self._vehicles: tuple[Vehicle, Vehicle] | None = None

    @property
    def geometry(self) -> VehicleGeometry | None:
        return self._vehicles[0].geometry if self._vehicles is not None else None

    def build(self, scene: viser.SceneApi, nodes: dict[str, viser.SceneNodeHandle]) -> None:
        for key, look in self._trail_looks.items():
            name = f"{self.root}/trails/{key}"
            # One hidden point rather than none: the trail is empty until the first frame.
            self._trail_handles[key] = scene.add_point_cloud(
                name,
                points=np.zeros((1, 3), dtype=np.float32),
                colors=look.rgb,
                point_size=look.point_m,
                point_shape="circle",
                precision="float32",
                visible=False,
            )
            nodes[name] = self._trail_handles[key]

    def draw_vehicles(
        self,
        scene: viser.SceneApi,
        geometry: VehicleGeometry,
        nodes: dict[str, viser.SceneNodeHandle],
    ) -> None:
        if self._vehicles is not None:
            if self._vehicles[0].geometry == geometry:
                return
            for vehicle in self._vehicles:
                vehicle.remove(nodes)
        true_look, ghost_look = self._looks
        self._vehicles = (
            Vehicle(scene, f"{self.root}/agv", geometry, true_look, nodes, alarm_ring=True),
            Vehicle(scene, f"{self.root}/ghost", geometry, ghost_look, nodes),
        )

    def forget(self) -> None:
        self._trail_handles.clear()
        self._vehicles = None
        self.clear_trails()

    def place(self, frame: TelemetryFrame) -> None:
        if self._vehicles is None:
            raise RuntimeError("no layout yet: call set_path() first")
        agv, ghost = self._vehicles
        agv.place(frame.true_pose)
        ghost.place(frame.estimate)

    def show_alarm(self, level: AlarmLevel | None) -> None:
        if self._vehicles is not None:
            self._vehicles[0].show_alarm(level)

    @property
    def alarm(self) -> AlarmLevel | None:
        """The alarm level the vehicle shows."""
        return self._vehicles[0].alarm if self._vehicles is not None else None

    def add_to_trails(self, frame: TelemetryFrame) -> None:
        for key, look in self._trail_looks.items():
            pose: Pose = getattr(frame, look.pose)
            self.trails[key].add(pose.x_m, pose.y_m)

    def clear_trails(self) -> None:
        for trail in self.trails.values():
            trail.clear()

    def push_trails(self) -> None:
        for key, trail in self.trails.items():
            if not trail.dirty:
                continue
            handle = self._trail_handles.get(key)
            if handle is None:
                continue
            if trail.points:
                handle.points = trail.array(self._trail_looks[key].z_m)
                handle.visible = True
            else:
                handle.visible = False
            trail.dirty = False


@dataclass(slots=True)
class FlashSlot:
    """A flash disc, laid over the nail it lights until its time is up (-1: none)."""

    handle: viser.CylinderHandle
    nail_id: int = -1
    until: float = -math.inf


class SceneNodes:
    """Every 3-D node of the scene, by name (see the node table of :mod:`server.scene`)."""

    def __init__(self, trail_points: int) -> None:
        self.handles: dict[str, viser.SceneNodeHandle] = {}
        self.main = TwinBody("", MAIN_TRAILS, (TRUE_LOOK, GHOST_LOOK), trail_points)
        self.compare = TwinBody(
            COMPARE_ROOT, COMPARE_TRAILS, (COMPARE_LOOK, COMPARE_GHOST_LOOK), trail_points
        )
        self._scene: viser.SceneApi | None = None
        self._compare_root: viser.FrameHandle | None = None
        self._bar_offset_m = 0.0
        self._headings: dict[str, viser.ArrowsHandle] = {}
        self._path: viser.LineSegmentsHandle | None = None
        self._nails: viser.BatchedMeshHandle | None = None
        #: The nails' positions on the floor, (N, 2), by nail id.
        self.nail_xy: FloatArray = np.zeros((0, 2))
        self._flashes: list[FlashSlot] = []
        self._label: viser.LabelHandle | None = None
        self._label_key: str | None = None
        self._label_until = -math.inf
        self.framing: Framing | None = None

    @property
    def trails(self) -> dict[str, Trail]:
        """The main twin's trails by key."""
        return self.main.trails

    def build(self, scene: viser.SceneApi) -> None:
        """The nodes that need no layout: floor, heading arrows, trails, the compare root."""
        self._scene = scene
        self.handles["/floor"] = scene.add_grid(
            "/floor", infinite_grid=True, cell_size=0.25, section_size=1.0, fade_distance=60.0
        )
        arrow = np.array([[[0.0, 0.0, 0.0], [ARROW_LENGTH_M, 0.0, 0.0]]])
        # Slightly different heights keep three equal headings from z-fighting.
        for z_m, (key, rgb) in zip(
            (0.17, 0.19, 0.21),
            (("true", TRUE_RGB), ("filtered", ESTIMATE_RGB), ("inertial", INERTIAL_RGB)),
            strict=True,
        ):
            name = f"/headings/{key}"
            self._headings[key] = scene.add_arrows(
                name,
                points=arrow,
                colors=rgb,
                shaft_radius=ARROW_SHAFT_RADIUS_M,
                head_radius=ARROW_HEAD_RADIUS_M,
                head_length=ARROW_HEAD_LENGTH_M,
                position=(0.0, 0.0, z_m),
            )
            self.handles[name] = self._headings[key]
        self.main.build(scene, self.handles)
        # The compare twin's nodes hang under a frame at the origin: one switch shows them.
        self._compare_root = scene.add_frame(COMPARE_ROOT, show_axes=False, visible=False)
        self.handles[COMPARE_ROOT] = self._compare_root
        self.compare.build(scene, self.handles)
        for slot in range(FLASH_SLOTS):
            name = f"/nail_flashes/{slot}"
            handle = scene.add_cylinder(
                name,
                radius=NAIL_RADIUS_M * FLASH_SCALE,
                height=NAIL_HEIGHT_M * 1.5,  # over the nail it lights
                color=FLASH_RGB["read"],
                cast_shadow=False,
                visible=False,
            )
            self._flashes.append(FlashSlot(handle))
            self.handles[name] = handle
        self._label = scene.add_label(
            NAIL_LABEL, "", anchor="bottom-center", font_screen_scale=0.8, visible=False
        )
        self.handles[NAIL_LABEL] = self._label

    def forget(self) -> None:
        """Drop every handle (of a server that stopped) and clear the trails and countdowns."""
        self.handles.clear()
        self._scene = self._path = self._compare_root = None
        self.main.forget()
        self.compare.forget()
        self._headings.clear()
        self._nails = self._label = self._label_key = None
        self.nail_xy = np.zeros((0, 2))
        self._flashes.clear()
        self._label_until = -math.inf
        self.framing = None

    def _require(self) -> viser.SceneApi:
        if self._scene is None:
            raise RuntimeError("the scene is not started: call start() first")
        return self._scene

    @property
    def has_layout(self) -> bool:
        return self.main.geometry is not None

    # ----------------------------------------------------------------------------- layout

    def set_layout(self, layout: Layout) -> None:
        """Draw the path, its nails and the vehicles of a layout, and clear the trails."""
        scene = self._require()
        if len(layout.waypoints) < 2:
            raise ValueError(f"a path needs at least two waypoints, got {len(layout.waypoints)}")
        if self._path is not None:
            self._path.remove()
        if self._nails is not None:
            self._nails.remove()
            self._nails = None
            self.handles.pop("/nails", None)
        for flash in self._flashes:
            self._end_flash(flash)
        self._hide_label()

        self._path = scene.add_line_segments(
            "/path",
            points=path_segments(layout.waypoints, layout.closed),
            colors=PATH_RGB,
            thickness=PATH_THICKNESS_M,
            position=(0.0, 0.0, PATH_Z_M),
        )
        self.handles["/path"] = self._path
        self.nail_xy = np.asarray(layout.nails, dtype=np.float64).reshape(-1, 2)
        if len(self.nail_xy):
            self._nails = self._add_nails(scene, self.nail_xy)
            self.handles["/nails"] = self._nails
        self.main.draw_vehicles(scene, layout.vehicle, self.handles)
        self.compare.draw_vehicles(scene, layout.vehicle, self.handles)
        self._bar_offset_m = layout.vehicle.bar_forward_offset_m
        self.framing = framing_camera(layout.waypoints)
        for body in (self.main, self.compare):
            body.clear_trails()
        self.push_trails()

    @staticmethod
    def _add_nails(scene: viser.SceneApi, nail_xy: FloatArray) -> viser.BatchedMeshHandle:
        """Every nail as one instance of one mesh: a single node whatever their number."""
        vertices, faces = cylinder_mesh(NAIL_RADIUS_M, NAIL_HEIGHT_M, NAIL_SEGMENTS)
        count = len(nail_xy)
        positions = np.column_stack([nail_xy, np.zeros(count)]).astype(np.float32)
        wxyzs = np.tile(np.array([1.0, 0.0, 0.0, 0.0], dtype=np.float32), (count, 1))
        return scene.add_batched_meshes_simple(
            "/nails",
            vertices,
            faces,
            batched_wxyzs=wxyzs,
            batched_positions=positions,
            batched_colors=NAIL_BATCH_RGB,
            lod="off",  # a few dozen triangles: nothing to simplify
            flat_shading=True,  # the caps lit as flat discs, not rounded into the sides
            cast_shadow=False,
            receive_shadow=False,
        )

    # ----------------------------------------------------------------------------- frames

    def add_to_trails(self, frame: TelemetryFrame) -> None:
        self.main.add_to_trails(frame)

    def clear_trails(self) -> None:
        self.main.clear_trails()

    def place(self, frame: TelemetryFrame) -> None:
        """The vehicle at the true pose, its ghost at the estimate, the three headings."""
        self.main.place(frame)
        true_pose = frame.true_pose
        headings = frame.headings
        for key, yaw in (
            ("true", headings.true_rad),
            ("filtered", headings.filtered_rad),
            ("inertial", headings.inertial_rad),
        ):
            arrow = self._headings[key]
            arrow.position = (true_pose.x_m, true_pose.y_m, float(arrow.position[2]))
            arrow.wxyz = yaw_to_wxyz(yaw)

    def show_compare(self, shown: bool) -> None:
        """Show or hide the compare twin's vehicle, ghost and trails (hidden, they restart)."""
        root = self._compare_root
        if root is None or root.visible == shown:
            return
        root.visible = shown
        if not shown:
            self.compare.clear_trails()
            self.compare.push_trails()

    @property
    def compare_shown(self) -> bool:
        return self._compare_root is not None and self._compare_root.visible

    def push_trails(self) -> None:
        self.main.push_trails()
        self.compare.push_trails()

    # -------------------------------------------------------------------------- the nails

    def nail_event(self, event: NailFrame, now: float) -> None:
        """Flash the nail of a reading and label it; a reading no map nail matches is labelled
        where the estimate put it. One label shows at a time, the latest reading's: nails a
        metre apart are closer than their labels are long at the framing distance."""
        self._require()
        nail_id = event.nail_id
        if 0 <= nail_id < len(self.nail_xy):
            x, y = (float(v) for v in self.nail_xy[nail_id])
            self._flash(nail_id, x, y, FLASH_RGB.get(event.kind, FLASH_RGB["read"]), now)
            key = str(nail_id)
        else:
            x, y = reading_position(event, self._bar_offset_m)
            key = NAIL_LABEL_UNMATCHED
        if not (math.isfinite(x) and math.isfinite(y)) or self._label is None:
            return
        self._label.text = nail_label(event)
        self._label.position = (x, y, LABEL_HEIGHT_M)
        if self._label_key is None:
            self._label.visible = True
        self._label_key = key
        self._label_until = now + LABEL_S

    def _flash(self, nail_id: int, x: float, y: float, rgb: Rgb, now: float) -> None:
        """Light a nail with its own disc if it is lit already, else a free one, else the one
        that would go out first."""
        slot = next((f for f in self._flashes if f.nail_id == nail_id), None)
        if slot is None:
            slot = min(self._flashes, key=lambda f: (f.nail_id >= 0, f.until))
        if slot.nail_id != nail_id:
            slot.handle.position = (x, y, NAIL_HEIGHT_M * 0.75)
        slot.handle.color = rgb
        if slot.nail_id < 0:
            slot.handle.visible = True
        slot.nail_id = nail_id
        slot.until = now + FLASH_S

    @staticmethod
    def _end_flash(slot: FlashSlot) -> None:
        if slot.nail_id >= 0:
            slot.handle.visible = False
        slot.nail_id = -1
        slot.until = -math.inf

    def _hide_label(self) -> None:
        if self._label is not None and self._label_key is not None:
            self._label.visible = False
        self._label_key = None
        self._label_until = -math.inf

    def expire(self, now: float) -> None:
        """End the flashes and hide the label whose time is up."""
        for slot in self._flashes:
            if slot.nail_id >= 0 and now >= slot.until:
                self._end_flash(slot)
        if self._label_key is not None and now >= self._label_until:
            self._hide_label()

    def flash_of(self, nail_id: int) -> viser.CylinderHandle:
        """The disc that lights a nail now (KeyError if it is not lit)."""
        for slot in self._flashes:
            if slot.nail_id == nail_id:
                return slot.handle
        raise KeyError(nail_id)

    @property
    def flashing(self) -> frozenset[int]:
        """Ids of the nails lit now."""
        return frozenset(f.nail_id for f in self._flashes if f.nail_id >= 0)

    @property
    def labels_shown(self) -> frozenset[str]:
        """Keys of the nail labels shown now (a nail's id, or ``unmatched``)."""
        return frozenset() if self._label_key is None else frozenset({self._label_key})
