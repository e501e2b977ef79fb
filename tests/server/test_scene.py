"""The viser scene: nodes, poses, throttling, trails, nail flashes, the panel and a real client.

Each test starts a real :class:`viser.ViserServer` on a free loopback port and stops it at the
end. Time is a fake clock handed to the scene, so the throttle and the countdowns are exact.
User actions are simulated the way viser handles a client's ``GuiUpdateMessage`` (store the
value, run the callbacks with the client in the event); one test sends that message over a
real WebSocket instead.
"""

import itertools
import math
import socket
import threading
import time
import urllib.request
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import numpy as np
import pytest
import viser
import zstandard
from viser import _messages as viser_messages
from websockets.sync.client import connect
from websockets.sync.connection import Connection
from websockets.typing import Subprotocol

from server.loop import telemetry_frame
from server.origin import OriginPolicy
from server.scene import (
    ALARM_RGB,
    COMPARE_TIMEOUT_S,
    FLASH_RGB,
    FLASH_S,
    FLASH_SCALE,
    FLASH_SLOTS,
    HOLD_S,
    LABEL_S,
    WARN_RGB,
    SceneStartError,
    TwinScene,
    alarm_level,
    framing_camera,
    hex_colour,
    legend_markdown,
    line_markdown,
    palette,
    path_segments,
    yaw_to_wxyz,
)
from server.scene_access import SceneGate
from server.scene_bridge import SceneBridge
from server.schemas import (
    FaultState,
    Guidance,
    GyroDriftInfo,
    Headings,
    ModeInfo,
    NailFrame,
    Navigation,
    TelemetryFrame,
    Wheels,
)
from server.settings import ServerSettings
from twin import (
    FilterState,
    Layout,
    LineStatus,
    Metrics,
    NailEvent,
    Pose,
    Twin,
    VehicleGeometry,
    WheelState,
    wrap_angle,
)

TRAPEZOID = [(0.0, 0.0), (4.0, 0.0), (3.0, 2.0), (1.0, 2.0)]
NAILS = [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
#: The twin's default vehicle: track 0.30 m, wheels of 0.05 m, the bar 0.15 m ahead.
VEHICLE = VehicleGeometry(
    track_width_m=0.30, wheel_radius_m=0.05, bar_forward_offset_m=0.15, sensor_spacing_m=0.1
)
#: Stands in for the ClientHandle viser puts in the event of a client's action.
CLIENT: Any = object()

VEHICLE_PARTS = ("body", "wheel_left", "wheel_right", "sensor_bar")
EXPECTED_NODES = {
    "/floor",
    "/path",
    "/agv",
    "/ghost",
    *(f"/agv/{part}" for part in VEHICLE_PARTS),
    *(f"/ghost/{part}" for part in VEHICLE_PARTS),
    "/headings/true",
    "/headings/filtered",
    "/headings/inertial",
    "/trails/true",
    "/trails/estimate",
    "/nails",
    "/nail_label",
    *(f"/nail_flashes/{k}" for k in range(FLASH_SLOTS)),
    "/agv/alarm",
    "/compare/agv/alarm",
}


class FakeClock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += seconds


class Commands:
    """What the scene handed to on_command; appended to from viser's thread pool."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, dict[str, Any]]] = []
        self._lock = threading.Lock()

    def __call__(self, name: str, args: dict[str, Any]) -> None:
        with self._lock:
            self.calls.append((name, args))

    def wait_for(self, call: tuple[str, dict[str, Any]], timeout_s: float = 5.0) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                if call in self.calls:
                    return
            time.sleep(0.01)
        raise AssertionError(f"{call} never arrived; got {self.calls}")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def layout(
    waypoints: list[tuple[float, float]],
    closed: bool,
    nails: list[tuple[float, float]],
    *,
    preset: str | None = None,
    vehicle: VehicleGeometry = VEHICLE,
) -> Layout:
    return Layout(
        preset=preset,
        closed=closed,
        length_m=0.0,
        waypoints=tuple(waypoints),
        vertex_s_m=tuple(0.0 for _ in waypoints),
        nails=tuple(nails),
        vehicle=vehicle,
    )


ORIGIN = Pose(0.0, 0.0, 0.0)
LOCKED = LineStatus("locked", 0, 0.004, 0.0, "none", False)
WHEEL = WheelState(0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.1, 0.0)


def frame(
    t_s: float,
    x: float = 1.0,
    y: float = 0.5,
    yaw: float = 0.3,
    *,
    estimate: tuple[float, float, float] | None = None,
    filtered: float | None = None,
    inertial: float | None = None,
    mode: str = "improved",
    switches: tuple[bool, bool, bool] = (True, True, True),
    speed: float = 1.0,
    drift: tuple[float, float] = (0.0, 0.0),
    cross_track_m: float = 0.0,
) -> TelemetryFrame:
    ex, ey, eyaw = estimate if estimate is not None else (x + 0.02, y - 0.01, yaw + 0.01)
    drifting = drift != (0.0, 0.0)
    return TelemetryFrame(
        type="telemetry",
        seq=1,
        twin="main",
        wall_time=0.0,
        t_s=t_s,
        step=round(t_s * 1000),
        run=1,
        seed=0,
        state="running",
        speed=speed,
        path_rev=1,
        mode=ModeInfo(
            name=mode,
            heading_filter=switches[0],
            fuzzy_pid=switches[1],
            nail_correction=switches[2],
        ),
        true_pose=Pose(x, y, yaw),
        estimate=Pose(ex, ey, eyaw),
        dead_reckoning=Pose(x, y, yaw),
        headings=Headings(
            true_rad=yaw,
            filtered_rad=yaw + 0.01 if filtered is None else filtered,
            inertial_rad=yaw + 0.05 if inertial is None else inertial,
        ),
        wheels=Wheels(left=WHEEL, right=WHEEL),
        faults=FaultState(
            gyro_drift=GyroDriftInfo(drift[0], drift[1], 0.0 if drifting else None),
            gyro_bias_rad_s=0.0,
            injected_drift_rad_s=0.0,
        ),
        guidance=Guidance(
            v_cmd_m_s=0.5,
            omega_cmd_rad_s=0.0,
            progress_m=0.0,
            cross_track_m=cross_track_m,
            ref_x_m=x,
            ref_y_m=y,
            finished=False,
        ),
        filter=FilterState(yaw + 0.01, 0.0, math.nan, math.nan, 1e-6, 0.0, 1e-8),
        metrics=Metrics(
            samples=99,
            mean_abs_x_dev_m=0.0123,
            mean_abs_y_dev_m=0.0045,
            heading_rms_error_rad=math.radians(0.5),
            inertial_heading_rms_error_rad=math.nan,
            max_cross_track_m=0.02,
            max_heading_error_rad=0.01,
            laps=2,
            distance_m=3.5,
        ),
        navigation=Navigation(line=LOCKED, stalled=False),
    )


def nail_frame(
    nail_id: int,
    kind: str,
    *,
    x: float = math.nan,
    y: float = math.nan,
    delta_d_m: float = math.nan,
    correction_m: float = 0.0,
    estimate: Pose = ORIGIN,
) -> NailFrame:
    event = NailEvent(
        1.0, kind, nail_id, x, y, delta_d_m, correction_m, 0.0, estimate, estimate, math.nan
    )
    return NailFrame.of(event, twin="main", wall_time=0.0, run=1)


def user_sets(handle: Any, value: Any) -> None:
    """What viser does with a client's update of an input (GuiApi._handle_gui_updates)."""
    handle._impl.value = value
    for callback in list(handle._impl.update_cb):
        callback(viser.GuiEvent(client=CLIENT, client_id=0, target=handle))


def user_clicks(button: Any) -> None:
    user_sets(button, True)


def rotate(wxyz: np.ndarray, v: tuple[float, float, float]) -> np.ndarray:
    w, x, y, z = wxyz
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    return r @ np.asarray(v)


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def commands() -> Commands:
    return Commands()


@pytest.fixture
def make_scene(clock: FakeClock, commands: Commands) -> Iterator[Callable[..., TwinScene]]:
    started: list[TwinScene] = []

    def make(**options: Any) -> TwinScene:
        options.setdefault("clock", clock)
        port = options.pop("port", free_port())
        scene = TwinScene("127.0.0.1", port, commands, **options)
        scene.start()
        started.append(scene)
        return scene

    yield make
    for scene in started:
        scene.stop()


@pytest.fixture
def scene(make_scene: Callable[..., TwinScene]) -> TwinScene:
    scene = make_scene()
    scene.set_path(layout(TRAPEZOID, True, NAILS, preset="trapezoid"))
    return scene


# ---------------------------------------------------------------------------------------------
# Geometry helpers.


def test_yaw_quaternion_turns_x_onto_the_heading() -> None:
    for yaw in (0.0, 0.7, math.pi / 2, -2.5, math.pi):
        q = np.array(yaw_to_wxyz(yaw))
        assert np.linalg.norm(q) == pytest.approx(1.0)
        np.testing.assert_allclose(
            rotate(q, (1.0, 0.0, 0.0)), (math.cos(yaw), math.sin(yaw), 0.0), atol=1e-12
        )
    np.testing.assert_allclose(yaw_to_wxyz(math.pi / 2), (math.sqrt(0.5), 0, 0, math.sqrt(0.5)))


def test_wrap_and_path_segments() -> None:
    # The charts fold heading errors with the twin's own wrap.
    assert wrap_angle(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert wrap_angle(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    closed = path_segments(TRAPEZOID, True)
    assert closed.shape == (4, 2, 3)
    np.testing.assert_allclose(closed[-1], [[1.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    assert path_segments(TRAPEZOID, False).shape == (3, 2, 3)


# ---------------------------------------------------------------------------------------------
# Serving.


def test_the_page_is_served_over_http(scene: TwinScene) -> None:
    assert scene.url == f"http://127.0.0.1:{scene.port}"
    with urllib.request.urlopen(scene.url, timeout=5) as response:
        assert response.status == 200
        page = response.read().decode("utf-8", "replace")
    assert "<html" in page.lower()


def test_port_zero_takes_a_free_port(make_scene: Callable[..., TwinScene]) -> None:
    scene = make_scene(port=0)
    assert scene.port > 0
    assert scene.url.endswith(f":{scene.port}")


def test_a_busy_port_is_refused_unless_viser_may_move_on(
    make_scene: Callable[..., TwinScene],
) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(SceneStartError, match=str(port)):
            make_scene(port=port)
        moved = make_scene(port=port, strict_port=False)
        assert moved.port != port
        assert moved.started


def test_lifecycle_errors(make_scene: Callable[..., TwinScene], commands: Commands) -> None:
    idle = TwinScene("127.0.0.1", 0, commands)
    with pytest.raises(RuntimeError, match="start"):
        idle.update(frame(0.0))
    with pytest.raises(ValueError):
        TwinScene("127.0.0.1", 70000, commands)
    scene = make_scene()
    with pytest.raises(RuntimeError, match="already"):
        scene.start()
    with pytest.raises(ValueError, match="two waypoints"):
        scene.set_path(layout([(0.0, 0.0)], False, []))
    scene.stop()
    scene.stop()
    assert not scene.started
    # Started again on the same port, it is built afresh.
    scene.start()
    scene.set_path(layout(TRAPEZOID, True, NAILS))
    assert set(scene.node_names) >= EXPECTED_NODES


# ---------------------------------------------------------------------------------------------
# The scene.


def test_the_scene_has_every_node(scene: TwinScene) -> None:
    assert set(scene.node_names) >= EXPECTED_NODES
    path = scene.node("/path")
    assert path.points.shape == (4, 2, 3)
    # The nails: one batched node, an instance at each nail.
    nails = scene.node("/nails")
    np.testing.assert_allclose(nails.batched_positions[:, :2], NAILS)
    np.testing.assert_allclose(scene.nail_positions, NAILS)
    assert not scene.node("/agv/alarm").visible
    # The wheels lie on their sides at the track's half-width; the bar is ahead of the axle.
    left, right = scene.node("/agv/wheel_left"), scene.node("/agv/wheel_right")
    assert left.position[1] == pytest.approx(0.15) and right.position[1] == pytest.approx(-0.15)
    np.testing.assert_allclose(np.abs(rotate(left.wxyz, (0, 0, 1))), (0, 1, 0), atol=1e-12)
    assert left.radius == pytest.approx(0.05)
    assert scene.node("/agv/sensor_bar").position[0] == pytest.approx(0.15)
    assert scene.node("/ghost/body").opacity < 1.0
    assert scene.node("/agv/body").opacity is None


def test_a_new_path_rebuilds_the_path_and_nails_and_clears_the_trails(
    scene: TwinScene, clock: FakeClock
) -> None:
    for i in range(5):
        clock.advance(0.2)
        scene.update(frame(0.1 * i, x=0.1 * i))
    assert scene.node("/trails/true").visible
    scene.set_path(layout([(0.0, 0.0), (5.0, 0.0), (5.0, 3.0)], False, [(2.5, 0.0)]))
    np.testing.assert_allclose(scene.node("/nails").batched_positions[:, :2], [(2.5, 0.0)])
    assert scene.node("/path").points.shape == (2, 2, 3)
    assert not scene.node("/trails/true").visible
    assert not scene.node("/trails/estimate").visible
    assert scene.controls["path_preset"].value == "custom"
    scene.set_path(layout(TRAPEZOID, True, NAILS, preset="curve"))
    assert scene.controls["path_preset"].value == "curve"


def test_poses_follow_the_frames(scene: TwinScene, clock: FakeClock) -> None:
    for i, (x, y, yaw) in enumerate([(1.0, 0.5, 0.3), (2.0, 1.5, -2.0), (-1.0, 3.0, 3.0)]):
        clock.advance(0.1)
        f = frame(0.1 * i, x, y, yaw, estimate=(x + 0.1, y - 0.2, yaw + 0.05))
        assert scene.update(f)
        agv, ghost = scene.node("/agv"), scene.node("/ghost")
        np.testing.assert_allclose(agv.position, (x, y, 0.0))
        np.testing.assert_allclose(agv.wxyz, yaw_to_wxyz(yaw))
        np.testing.assert_allclose(ghost.position, (x + 0.1, y - 0.2, 0.0))
        np.testing.assert_allclose(ghost.wxyz, yaw_to_wxyz(yaw + 0.05))
        for key, heading in (("true", yaw), ("filtered", yaw + 0.01), ("inertial", yaw + 0.05)):
            arrow = scene.node(f"/headings/{key}")
            np.testing.assert_allclose(arrow.position[:2], (x, y))
            np.testing.assert_allclose(arrow.wxyz, yaw_to_wxyz(heading))
    assert scene.render_count == 3


def test_updates_are_throttled_to_the_rate_and_the_latest_is_kept(
    scene: TwinScene, clock: FakeClock
) -> None:
    rendered = 0
    for i in range(100):  # 100 Hz for a second
        rendered += scene.update(frame(0.01 * i, x=0.01 * i))
        clock.advance(0.01)
    assert 29 <= rendered <= 31
    assert scene.render_count == rendered

    clock.advance(1.0)
    assert scene.update(frame(2.0, x=5.0))
    assert not scene.update(frame(2.01, x=6.0))  # too soon: skipped, kept
    assert scene.node("/agv").position[0] == pytest.approx(5.0)
    assert scene.flush()
    assert scene.node("/agv").position[0] == pytest.approx(6.0)
    assert not scene.flush()  # nothing left to show

    slow = scene.render_count
    for i in range(10):  # slower than the rate: every frame shows
        clock.advance(0.05)
        assert scene.update(frame(3.0 + 0.05 * i))
    assert scene.render_count == slow + 10


def test_trails_are_bounded_and_follow_both_poses(
    make_scene: Callable[..., TwinScene], clock: FakeClock
) -> None:
    scene = make_scene(trail_points=50)
    scene.set_path(layout(TRAPEZOID, True, NAILS))
    for i in range(200):
        clock.advance(0.2)
        scene.update(frame(0.1 * i, x=0.05 * i, estimate=(0.05 * i, 0.3, 0.0)))
    true_trail = scene.node("/trails/true").points
    estimate_trail = scene.node("/trails/estimate").points
    assert true_trail.shape == (50, 3) and estimate_trail.shape == (50, 3)
    np.testing.assert_allclose(true_trail[-1, :2], (0.05 * 199, 0.5), rtol=1e-6)
    np.testing.assert_allclose(estimate_trail[:, 1], 0.3, rtol=1e-6)

    # Standing still adds nothing; simulated time going back (a reset) starts afresh.
    for _ in range(10):
        clock.advance(0.2)
        scene.update(frame(30.0, x=0.05 * 199))
    assert scene.node("/trails/true").points.shape == (50, 3)
    clock.advance(0.2)
    scene.update(frame(0.0, x=0.0))
    assert scene.node("/trails/true").points.shape == (1, 3)
    assert scene.chart_data("heading")[0].tolist() == [0.0]


def test_a_nail_flashes_and_is_labelled(scene: TwinScene, clock: FakeClock) -> None:
    scene.update(frame(0.0))
    scene.nail_event(nail_frame(1, "read", x=2.0, y=0.0, delta_d_m=0.0042, correction_m=-0.0021))
    flash = scene.flash_of(1)
    assert flash.visible and flash.color == FLASH_RGB["read"]
    assert flash.radius == pytest.approx(FLASH_SCALE * palette.NAIL_RADIUS_M)
    np.testing.assert_allclose(flash.position[:2], NAILS[1])
    assert scene.flashing == {1}
    # The nails themselves stay as they are: lighting one sends one small node, not the map.
    assert tuple(scene.node("/nails").batched_colors.reshape(-1)) == palette.NAIL_BATCH_RGB
    label = scene.node("/nail_label")
    assert label.visible and scene.labels_shown == {"1"}
    assert "+4.2 mm" in label.text and "-2.1 mm" in label.text
    np.testing.assert_allclose(label.position[:2], NAILS[1])

    clock.advance(FLASH_S * 0.6)
    scene.update(frame(0.1))
    assert scene.flashing == {1}
    clock.advance(FLASH_S * 0.6)
    scene.update(frame(0.2))
    assert scene.flashing == frozenset()
    assert not flash.visible
    with pytest.raises(KeyError):
        scene.flash_of(1)
    assert label.visible
    clock.advance(LABEL_S)
    scene.update(frame(0.3))
    assert not label.visible and scene.labels_shown == frozenset()

    # A missed nail has no Δd.
    scene.nail_event(nail_frame(2, "missed", x=3.0, y=0.0))
    assert scene.flash_of(2).color == FLASH_RGB["missed"]
    assert "Δd —" in label.text and label.visible
    # A reading near no nail of the map (it has no nail position) is labelled where it was
    # read: the estimated bar, 0.15 m ahead of the axle, and Δd to its left.
    scene.nail_event(nail_frame(-1, "unmatched", delta_d_m=0.01, estimate=Pose(0.35, 0.99, 0.0)))
    np.testing.assert_allclose(label.position[:2], (0.5, 1.0))
    assert scene.labels_shown == {"unmatched"}
    assert scene.flashing == {2}


def test_more_nails_lit_at_once_than_discs_take_the_oldest_flash(
    scene: TwinScene, clock: FakeClock
) -> None:
    many = [(0.1 * i, 0.0) for i in range(FLASH_SLOTS + 3)]
    scene.set_path(layout(TRAPEZOID, True, many))
    for nail_id in range(FLASH_SLOTS + 3):
        scene.nail_event(nail_frame(nail_id, "read"))
        clock.advance(0.01)
    # The discs are bounded; the latest readings keep theirs.
    assert scene.flashing == set(range(3, FLASH_SLOTS + 3))
    np.testing.assert_allclose(scene.flash_of(FLASH_SLOTS + 2).position[:2], many[-1])
    # A nail read again while lit keeps its disc.
    scene.nail_event(nail_frame(5, "clipped"))
    assert scene.flashing == set(range(3, FLASH_SLOTS + 3))
    assert scene.flash_of(5).color == FLASH_RGB["clipped"]
    flashes = {n for n in scene.node_names if n.startswith("/nail_flashes/")}
    assert len(flashes) == FLASH_SLOTS


def test_ten_thousand_nails_are_one_node(scene: TwinScene) -> None:
    nails = [(0.1 * (i % 100), 0.1 * (i // 100)) for i in range(10_000)]
    before = set(scene.node_names)
    scene.set_path(layout(TRAPEZOID, True, nails))
    assert set(scene.node_names) == before
    assert scene.node("/nails").batched_positions.shape == (10_000, 3)
    # A map without nails has no nail node.
    scene.set_path(layout(TRAPEZOID, True, []))
    assert "/nails" not in scene.node_names
    scene.nail_event(nail_frame(-1, "unmatched", delta_d_m=0.0))
    assert scene.labels_shown == {"unmatched"} and scene.flashing == frozenset()


def test_charts_and_metrics_follow_the_frames(scene: TwinScene, clock: FakeClock) -> None:
    yaw = math.pi - 0.01
    # The filtered heading just across ±π from the truth is 0.02 rad off, not 2π.
    for i in range(3):
        clock.advance(0.2)
        scene.update(
            frame(
                0.5 * i, yaw=yaw, filtered=-math.pi + 0.01, inertial=yaw - 0.1, cross_track_m=0.004
            )
        )
    t, filtered, inertial = scene.chart_data("heading")
    np.testing.assert_allclose(t, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(filtered, math.degrees(0.02), rtol=1e-6)
    np.testing.assert_allclose(inertial, math.degrees(-0.1), rtol=1e-6)
    _, cross_track = scene.chart_data("cross_track")
    np.testing.assert_allclose(cross_track, 4.0)
    metrics = scene.markdown("metrics")
    assert "12.3 mm" in metrics and "4.5 mm" in metrics and "0.500 °" in metrics
    assert "| laps | 2 |" in metrics
    assert "**running**" in scene.markdown("status")


def test_the_service_frame_shape_is_understood(scene: TwinScene, clock: FakeClock) -> None:
    f = frame(1.0, speed=4.0, cross_track_m=-0.002)
    clock.advance(0.2)
    scene.update(f)
    assert scene.controls["speed"].value == pytest.approx(4.0)
    assert scene.chart_data("cross_track")[1].tolist() == [pytest.approx(-2.0)]
    # A frame the service builds from a twin's snapshot, as it is.
    snap = Twin(seed=3).advance(2000)
    built = telemetry_frame(
        snap, seq=1, twin="main", wall_time=0.0, run=2, state="paused", speed=2.5, path_rev=1
    )
    clock.advance(0.2)
    assert scene.update(built)
    assert scene.controls["speed"].value == pytest.approx(2.5)
    assert scene.chart_data("cross_track")[1][-1] == pytest.approx(snap.cross_track_m * 1000)
    np.testing.assert_allclose(
        scene.node("/agv").position[:2], (snap.true_pose.x_m, snap.true_pose.y_m)
    )
    assert "**paused**" in scene.markdown("status")


def test_the_vehicle_is_drawn_from_the_layout(scene: TwinScene, clock: FakeClock) -> None:
    wide = VehicleGeometry(
        track_width_m=0.5, wheel_radius_m=0.08, bar_forward_offset_m=0.3, sensor_spacing_m=0.1
    )
    scene.set_path(layout(TRAPEZOID, True, NAILS, vehicle=wide))
    for root in ("/agv", "/ghost"):
        left, right = scene.node(f"{root}/wheel_left"), scene.node(f"{root}/wheel_right")
        assert left.position[1] == pytest.approx(0.25) and right.position[1] == pytest.approx(-0.25)
        assert left.radius == pytest.approx(0.08) and left.position[2] == pytest.approx(0.08)
        assert scene.node(f"{root}/sensor_bar").position[0] == pytest.approx(0.3)
        body = scene.node(f"{root}/body")
        # The body ends where the bar begins.
        assert body.position[0] + body.dimensions[0] / 2 < 0.3
    clock.advance(0.2)
    assert scene.update(frame(0.0, x=2.0, y=1.0))
    np.testing.assert_allclose(scene.node("/agv").position, (2.0, 1.0, 0.0))
    # A run of the twin reports its own geometry in its layout.
    twin_layout = Twin().layout()
    scene.set_path(twin_layout)
    geometry = twin_layout.vehicle
    left = scene.node("/agv/wheel_left")
    assert left.position[1] == pytest.approx(geometry.track_width_m / 2)
    assert left.radius == pytest.approx(geometry.wheel_radius_m)
    assert scene.node("/agv/sensor_bar").position[0] == pytest.approx(geometry.bar_forward_offset_m)


# ---------------------------------------------------------------------------------------------
# The panel.


def test_every_control_hands_its_command_over(scene: TwinScene, commands: Commands) -> None:
    controls = scene.controls
    user_sets(controls["mode"], "conventional")
    user_sets(controls["mode"], "custom")  # shows an ablation; nothing to send
    user_sets(controls["fuzzy_pid"], False)
    user_sets(controls["path_preset"], "curve")
    user_sets(controls["path_preset"], "custom")
    user_sets(controls["drift_bias"], 0.5)
    user_sets(controls["drift_ramp"], 0.01)
    user_clicks(controls["drift_apply"])
    user_clicks(controls["drift_clear"])
    for button in ("pause", "resume", "reset"):
        user_clicks(controls[button])
    user_sets(controls["speed"], 5.0)
    assert commands.calls == [
        ("set_mode", {"mode": "conventional"}),
        ("set_mode", {"heading_filter": True, "fuzzy_pid": False, "nail_correction": True}),
        ("set_path", {"preset": "curve"}),
        ("set_gyro_drift", {"bias_dps": 0.5, "ramp_dps_per_s": 0.01}),
        ("clear_gyro_drift", {}),
        ("pause", {}),
        ("resume", {}),
        ("reset", {}),
        ("set_speed", {"speed": 5.0}),
    ]


def test_the_panel_follows_the_frames_without_sending_commands(
    scene: TwinScene, clock: FakeClock, commands: Commands
) -> None:
    controls = scene.controls
    clock.advance(0.2)
    scene.update(
        frame(0.0, mode="custom", switches=(True, False, True), speed=3.0, drift=(0.2, 0.01))
    )
    assert controls["mode"].value == "custom"
    assert [controls[k].value for k in ("heading_filter", "fuzzy_pid", "nail_correction")] == [
        True,
        False,
        True,
    ]
    assert controls["speed"].value == pytest.approx(3.0)
    assert (controls["drift_bias"].value, controls["drift_ramp"].value) == (0.2, 0.01)
    clock.advance(0.2)
    scene.update(frame(0.1, mode="conventional", switches=(False, False, False), speed=50.0))
    assert controls["mode"].value == "conventional"
    assert controls["speed"].value == pytest.approx(20.0)  # shown at the slider's end
    assert commands.calls == []

    # The drift fields are the user's draft until the reported drift changes.
    user_sets(controls["drift_bias"], 1.5)
    clock.advance(0.2)
    scene.update(frame(0.2, mode="conventional", switches=(False, False, False)))
    assert controls["drift_bias"].value == 1.5
    clock.advance(0.2)
    scene.update(frame(0.3, mode="conventional", switches=(False, False, False), drift=(0.7, 0)))
    assert controls["drift_bias"].value == 0.7
    assert commands.calls == []


def test_a_control_just_changed_is_not_flipped_back_by_frames_in_flight(
    scene: TwinScene, clock: FakeClock, commands: Commands
) -> None:
    mode = scene.controls["mode"]
    user_sets(mode, "conventional")
    clock.advance(0.2)
    scene.update(frame(0.0, mode="improved"))  # sent before the loop took the command
    assert mode.value == "conventional"
    clock.advance(HOLD_S)
    scene.update(frame(0.1, mode="improved"))  # the loop refused it: the truth wins
    assert mode.value == "improved"
    assert commands.calls == [("set_mode", {"mode": "conventional"})]


def test_read_only_disables_the_controls_and_ignores_clients(
    make_scene: Callable[..., TwinScene], clock: FakeClock, commands: Commands
) -> None:
    scene = make_scene(read_only=True)
    scene.set_path(layout(TRAPEZOID, True, NAILS))
    assert scene.read_only
    assert scene.controls and all(control.disabled for control in scene.controls.values())
    user_sets(scene.controls["mode"], "conventional")
    user_clicks(scene.controls["pause"])
    user_sets(scene.controls["speed"], 7.0)
    assert commands.calls == []
    clock.advance(0.2)
    scene.update(frame(0.0, mode="improved"))
    assert scene.controls["mode"].value == "improved"  # still shows the truth


def test_a_client_the_gate_refuses_only_watches(
    make_scene: Callable[..., TwinScene], commands: Commands
) -> None:
    """The scene's gate (server.scene_access) decides per client: one it did not let steer
    (a foreign page, or no token shown) changes nothing; one it did, steers."""
    gate = SceneGate(OriginPolicy(), token="a-scene-token")
    scene = make_scene(gate=gate)
    scene.set_path(layout(TRAPEZOID, True, NAILS))
    user_sets(scene.controls["mode"], "conventional")  # client 0, not let in
    user_clicks(scene.controls["pause"])
    assert commands.calls == []
    gate._steering.add(0)  # as if client 0 had shown the token at its handshake
    user_clicks(scene.controls["pause"])
    assert commands.calls == [("pause", {})]


# ---------------------------------------------------------------------------------------------
# A real client.


def _decode(raw: bytes) -> list[dict[str, Any]]:
    """One viser window: lengths, zstd-compressed msgpack, then raw buffers."""
    inner_size = int.from_bytes(raw[:8], "little")
    compressed_size = int.from_bytes(raw[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        raw[16 : 16 + compressed_size], max_output_size=inner_size
    )
    messages: list[dict[str, Any]] = msgspec.msgpack.decode(inner)["messages"]
    return messages


def _receive_until(
    ws: Connection, done: Callable[[list[dict[str, Any]]], bool], timeout_s: float = 10.0
) -> list[dict[str, Any]]:
    messages: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout_s
    while not done(messages):
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            raise AssertionError("the scene never arrived")
        raw = ws.recv(timeout=remaining)
        assert isinstance(raw, bytes)
        messages += _decode(raw)
    return messages


def _send(ws: Connection, message: dict[str, Any]) -> None:
    ws.send(msgspec.msgpack.encode(message))


def _mode_dropdown(messages: list[dict[str, Any]]) -> str | None:
    """The uuid of the panel's Mode dropdown among the messages, if it has arrived."""
    for m in messages:
        if m["type"] == "GuiDropdownMessage" and m["props"].get("label") == "Mode":
            return str(m["uuid"])
    return None


def _choose_as_a_browser(ws: Connection, uuid: str, value: Any) -> None:
    """What a browser does to change a control: report its camera (viser counts a client as
    connected only then), then send the control's new value."""
    camera = viser_messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0),
        position=(0.0, -5.0, 5.0),
        fov=1.0,
        near=0.01,
        far=100.0,
        image_height=480,
        image_width=640,
        look_at=(0.0, 0.0, 0.0),
        up_direction=(0.0, 0.0, 1.0),
    )
    _send(ws, camera.as_serializable_dict())
    _send(ws, {"type": "GuiUpdateMessage", "uuid": uuid, "updates": {"value": value}})


def test_a_browser_client_gets_the_scene_and_its_actions_reach_on_command(
    scene: TwinScene, clock: FakeClock, commands: Commands
) -> None:
    clock.advance(0.2)
    scene.update(frame(0.0))
    wanted = {"/agv/body", "/ghost/body", "/path", "/nails", "/trails/true"}

    def complete(messages: list[dict[str, Any]]) -> bool:
        names = {m.get("name") for m in messages}
        labels = {m["props"].get("label") for m in messages if m["type"] == "GuiDropdownMessage"}
        return wanted <= names and "Mode" in labels

    with connect(
        f"ws://127.0.0.1:{scene.port}",
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=5,
    ) as ws:
        messages = _receive_until(ws, complete)
        mode_uuid = _mode_dropdown(messages)
        assert mode_uuid is not None
        _choose_as_a_browser(ws, mode_uuid, "conventional")
        commands.wait_for(("set_mode", {"mode": "conventional"}))
        assert scene.client_count == 1


# ---------------------------------------------------------------------------------------------
# Reading the scene: colours, legend, sizes, labels, both twins, the line state.


def _distance(a: tuple[int, int, int], b: tuple[int, int, int]) -> float:
    return math.dist(a, b)


def test_each_thing_has_a_colour_of_its_own_and_the_legend_names_it(
    scene: TwinScene, clock: FakeClock
) -> None:
    trails = {
        "path": palette.PATH_RGB,
        "true trail": palette.TRUE_RGB,
        "estimate": palette.ESTIMATE_RGB,
        "dead reckoning": palette.DEAD_RECKONING_RGB,
        "compare twin": palette.COMPARE_RGB,
    }
    # Far apart in RGB: the planned path and the true trail were (30,160,90) and (40,170,60).
    for (a, rgb_a), (b, rgb_b) in itertools.combinations(trails.items(), 2):
        assert _distance(rgb_a, rgb_b) > 120, (a, b)
    legend = scene.markdown("legend")
    assert legend == legend_markdown()
    for rgb in (*trails.values(), palette.INERTIAL_RGB, palette.GHOST_RGB):
        assert hex_colour(rgb) in legend
    for words in ("planned path", "true trail", "estimate", "dead reckoning", "compare twin"):
        assert words in legend
    assert hex_colour((40, 170, 60)) == "#28aa3c"
    # The trails drawn in those colours, and the path above them all.
    assert tuple(scene.node("/path").colors.reshape(-1, 3)[0]) == palette.PATH_RGB
    assert tuple(scene.node("/trails/dead_reckoning").colors.reshape(-1, 3)[0]) == (
        palette.DEAD_RECKONING_RGB
    )
    path_z = scene.node("/path").position[2]
    for i in range(3):
        clock.advance(0.2)
        scene.update(frame(0.1 * i, x=0.1 * i))
    for key in ("true", "estimate", "dead_reckoning"):
        assert scene.node(f"/trails/{key}").points[:, 2].max() < path_z


def test_arrows_and_nails_are_sized_for_the_framing_distance(scene: TwinScene) -> None:
    framing = framing_camera(TRAPEZOID)
    distance = math.dist(framing.position, framing.look_at)
    # viser's 75° vertical field of view, in a view 1000 pixels high.
    metres_per_pixel = 2.0 * distance * math.tan(math.radians(75.0) / 2.0) / 1000.0
    arrow = scene.node("/headings/true")
    assert float(np.ptp(arrow.points[..., 0])) / metres_per_pixel > 80
    nail_width_m = float(np.ptp(scene.node("/nails").vertices[:, 0]))
    assert nail_width_m == pytest.approx(2 * palette.NAIL_RADIUS_M)
    assert nail_width_m / metres_per_pixel > 10
    assert palette.TRUE_TRAIL_POINT_M / metres_per_pixel > 3


def test_one_nail_label_shows_at_a_time(scene: TwinScene, clock: FakeClock) -> None:
    scene.update(frame(0.0))
    scene.nail_event(nail_frame(0, "read", x=1.0, y=0.0, delta_d_m=0.001))
    scene.nail_event(nail_frame(1, "read", x=2.0, y=0.0, delta_d_m=0.002))
    label = scene.node("/nail_label")
    assert scene.labels_shown == {"1"}
    assert label.visible and "nail 1" in label.text
    np.testing.assert_allclose(label.position[:2], NAILS[1])
    clock.advance(0.5)
    scene.nail_event(nail_frame(0, "read", x=1.0, y=0.0, delta_d_m=0.003))
    assert scene.labels_shown == {"0"}
    assert label.visible and "+3.0 mm" in label.text
    np.testing.assert_allclose(label.position[:2], NAILS[0])
    assert [n for n in scene.node_names if "label" in n] == ["/nail_label"]
    assert scene.flashing == {0, 1}


def compare_frame(t_s: float, x: float, y: float, *, mode: str = "conventional") -> TelemetryFrame:
    return frame(
        t_s, x, y, 0.2, estimate=(x - 0.05, y + 0.04, 0.25), mode=mode, switches=(False,) * 3
    ).model_copy(update={"twin": "compare"})


def test_the_compare_twin_has_its_own_vehicle_ghost_and_trails(
    scene: TwinScene, clock: FakeClock
) -> None:
    assert not scene.node("/compare").visible
    for name in ("/compare/agv/body", "/compare/ghost/body", "/compare/trails/true"):
        assert name in scene.node_names
    assert tuple(scene.node("/compare/agv/body").color) == palette.COMPARE_RGB
    assert scene.node("/compare/ghost/body").opacity < 1.0
    for i in range(5):
        clock.advance(0.2)
        scene.update_compare(compare_frame(0.1 * i, 1.0 + 0.1 * i, 0.3))
        scene.update(frame(0.1 * i, x=1.0 + 0.1 * i, y=0.5))
    assert scene.compare_shown and scene.node("/compare").visible
    np.testing.assert_allclose(scene.node("/compare/agv").position, (1.4, 0.3, 0.0))
    np.testing.assert_allclose(scene.node("/compare/ghost").position, (1.35, 0.34, 0.0))
    np.testing.assert_allclose(scene.node("/agv").position, (1.4, 0.5, 0.0))
    assert scene.node("/compare/trails/true").points.shape == (5, 3)
    np.testing.assert_allclose(scene.node("/compare/trails/true").points[:, 1], 0.3, rtol=1e-6)
    # Both columns in the metrics, the compare twin's mode in the status.
    metrics = scene.markdown("metrics")
    assert "| metric | improved | compare: conventional |" in metrics
    assert "| laps | 2 | 2 |" in metrics
    assert "compare twin: mode conventional" in scene.markdown("status")

    # Its frames stop (the compare twin was removed): its nodes hide, its trails restart.
    clock.advance(COMPARE_TIMEOUT_S + 0.1)
    scene.update(frame(1.0, x=2.0, y=0.5))
    assert not scene.compare_shown and not scene.node("/compare").visible
    assert not scene.node("/compare/trails/true").visible
    assert "compare" not in scene.markdown("metrics")


def with_navigation(
    f: TelemetryFrame,
    state: str,
    *,
    stalled: bool = False,
    missed: int = 0,
    sigma_m: float = 0.004,
    since_t_s: float = 0.0,
    response: str = "none",
) -> TelemetryFrame:
    line = LineStatus(state, missed, sigma_m, since_t_s, response, False)
    return f.model_copy(update={"navigation": Navigation(line=line, stalled=stalled)})


def test_the_line_state_and_its_alarms_are_written_out() -> None:
    plain = frame(0.0)
    assert line_markdown(plain) == "line **locked** · σ across the path 4.0 mm"
    assert alarm_level(plain) is None
    lost = with_navigation(plain, "lost", missed=3, sigma_m=0.0123, since_t_s=4.5, response="stop")
    text = line_markdown(lost)
    assert text.startswith("⚠ line **LOST** — stopped, alarm raised")
    assert "since t = 4.5 s" in text and "3 nails missed in a row" in text
    assert "σ across the path 12.3 mm" in text
    assert alarm_level(lost) == "alarm"
    sweeping = with_navigation(plain, "lost", response="sweep")
    assert "sweeping for the line" in line_markdown(sweeping)
    degraded = with_navigation(plain, "degraded", missed=1)
    assert line_markdown(degraded).startswith("⚠ line **degraded** · 1 nail missed in a row")
    assert alarm_level(degraded) == "warn"
    standing = with_navigation(plain, "degraded", response="standstill")
    assert line_markdown(standing).startswith(
        "⚠ line **degraded** — stopped to read the gyro's drift at rest"
    )
    stalled = with_navigation(plain, "locked", stalled=True)
    assert "⚠ **STALLED**: no progress along the path" in line_markdown(stalled)
    assert alarm_level(stalled) == "alarm"
    off = with_navigation(plain, "off")
    assert line_markdown(off) == "line **off** (no nail correction)"
    assert alarm_level(off) is None


def test_a_lost_line_or_a_stall_turns_the_vehicle_red_in_a_red_ring(
    scene: TwinScene, clock: FakeClock
) -> None:
    body, ring = scene.node("/agv/body"), scene.node("/agv/alarm")
    clock.advance(0.2)
    scene.update(frame(0.0))
    assert not ring.visible and tuple(body.color) == palette.BODY_RGB
    assert "line **locked**" in scene.markdown("status")

    clock.advance(0.2)
    scene.update(with_navigation(frame(0.2), "degraded", missed=1))
    assert scene.alarm() == "warn"
    assert ring.visible and tuple(ring.color) == WARN_RGB and tuple(body.color) == palette.BODY_RGB

    clock.advance(0.2)
    scene.update(with_navigation(frame(0.4), "lost", missed=3, response="stop"))
    assert scene.alarm() == "alarm"
    assert ring.visible and tuple(ring.color) == ALARM_RGB and tuple(body.color) == ALARM_RGB
    assert "⚠ line **LOST** — stopped, alarm raised" in scene.markdown("status")
    # The ghost (the estimate) does not take the alarm: the vehicle does.
    assert tuple(scene.node("/ghost/body").color) == palette.GHOST_RGB

    clock.advance(0.2)
    scene.update(with_navigation(frame(0.6), "locked", stalled=True))
    assert scene.alarm() == "alarm" and "STALLED" in scene.markdown("status")

    clock.advance(0.2)
    scene.update(frame(0.8))
    assert scene.alarm() is None
    assert not ring.visible and tuple(body.color) == palette.BODY_RGB

    # The compare twin's vehicle shows its own alarm, and the status its line.
    clock.advance(0.2)
    scene.update_compare(with_navigation(compare_frame(1.0, 1.0, 0.3), "lost", response="sweep"))
    scene.update(frame(1.0))
    assert scene.alarm("compare") == "alarm" and scene.alarm() is None
    assert scene.node("/compare/agv/alarm").visible
    assert "compare twin: ⚠ line **LOST** — sweeping for the line" in scene.markdown("status")


def test_the_legend_names_the_alarms() -> None:
    legend = legend_markdown()
    assert hex_colour(ALARM_RGB) in legend and "guide line lost or vehicle stalled" in legend
    assert hex_colour(WARN_RGB) in legend and "guide line degraded" in legend


def test_the_view_controls_stay_enabled_when_read_only(
    make_scene: Callable[..., TwinScene],
) -> None:
    scene = make_scene(read_only=True)
    assert all(control.disabled for control in scene.controls.values())
    assert not any(control.disabled for control in scene.view_controls.values())


def _gui_uuid(messages: list[dict[str, Any]], kind: str, label: str) -> str | None:
    for m in messages:
        if m["type"] == kind and m["props"].get("label") == label:
            return str(m["uuid"])
    return None


def test_the_camera_follows_the_vehicle_and_frames_the_path(
    scene: TwinScene, clock: FakeClock
) -> None:
    clock.advance(0.2)
    scene.update(frame(0.0, x=0.5, y=0.0))
    with connect(
        f"ws://127.0.0.1:{scene.port}",
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=5,
    ) as ws:
        messages = _receive_until(
            ws,
            lambda m: (
                _gui_uuid(m, "GuiButtonMessage", "Frame the path") is not None
                and any(x["type"] == "SetCameraLookAtMessage" for x in m)
            ),
        )
        framing = framing_camera(TRAPEZOID)
        # New browsers open framing the path.
        initial = [m for m in messages if m["type"] == "SetCameraLookAtMessage"]
        assert tuple(initial[-1]["look_at"]) == pytest.approx(framing.look_at)
        follow_uuid = _gui_uuid(messages, "GuiCheckboxMessage", "Follow the vehicle")
        frame_uuid = _gui_uuid(messages, "GuiButtonMessage", "Frame the path")
        assert follow_uuid is not None and frame_uuid is not None

        def look_at(target: tuple[float, float, float]) -> Callable[[list[dict[str, Any]]], bool]:
            def seen(batch: list[dict[str, Any]]) -> bool:
                return any(
                    m["type"] == "SetCameraLookAtMessage"
                    and np.allclose(m["look_at"], target, atol=1e-6)
                    for m in batch
                )

            return seen

        # The user turns following on (and reports a camera, as a browser does); each render
        # then moves the camera with the vehicle, at the distance the user chose.
        _choose_as_a_browser(ws, follow_uuid, True)
        deadline = time.monotonic() + 5.0
        while not scene.view_controls["follow"].value or scene.client_count < 1:
            assert time.monotonic() < deadline, "the follow checkbox never reached the scene"
            time.sleep(0.01)
        x = 1.0
        moved: list[dict[str, Any]] = []

        def follows(batch: list[dict[str, Any]]) -> bool:
            nonlocal x
            moved.extend(batch)
            if look_at((x, 0.5, 0.0))(moved):
                return True
            # viser registers the client's camera on its own thread: drive on until it has.
            x += 0.1
            clock.advance(0.2)
            scene.update(frame(0.1, x=x, y=0.5))
            return False

        _receive_until(ws, follows)
        positions = [m for m in moved if m["type"] == "SetCameraPositionMessage"]
        # The camera keeps its offset from the point it looks at: (0, −5, 5) from the browser.
        assert positions and tuple(positions[-1]["position"]) == pytest.approx((x, -4.5, 5.0))

        # "Frame the path": that browser's camera goes back over the whole path, and stops
        # following.
        _choose_as_a_browser(ws, frame_uuid, True)
        _receive_until(ws, look_at(framing.look_at))
        assert scene.view_controls["follow"].value is False


class ObservedLoop:
    """What the scene bridge uses of a loop that hands observers the main twin's frames: the
    twins' names, the layout, the observers."""

    def __init__(self) -> None:
        self.twin_names = ["main", "compare"]
        self.layout = layout(TRAPEZOID, True, NAILS, preset="trapezoid")
        self.observers: list[Callable[[Any], None]] = []

    def add_observer(self, observer: Callable[[Any], None]) -> None:
        self.observers.append(observer)


class TappedLoop(ObservedLoop):
    """A loop that also has taps: every frame of every twin, with its JSON text."""

    def add_tap(self, tap: Callable[[Any, str], None]) -> None:
        self.observers.append(lambda frame: tap(frame, "{}"))

    def add_observer(self, observer: Callable[[Any], None]) -> None:
        raise AssertionError("a loop with taps feeds the scene through them alone")


def bridge_of(loop: ObservedLoop) -> SceneBridge:
    settings = ServerSettings(viser_port=free_port(), log_level="warning")
    bridge = SceneBridge(settings, loop)  # type: ignore[arg-type]
    bridge.start()
    return bridge


def test_the_bridge_takes_every_twins_frames_from_a_loop_with_taps() -> None:
    for loop in (TappedLoop(), ObservedLoop()):
        bridge = bridge_of(loop)
        try:
            assert len(loop.observers) == 1
        finally:
            bridge.stop()


def test_the_bridge_shows_the_compare_twins_frames_beside_the_main_ones() -> None:
    loop = TappedLoop()
    bridge = bridge_of(loop)
    try:
        (observer,) = loop.observers
        observer(frame(0.0, x=1.0, y=0.5))
        assert not bridge.scene.compare_shown
        observer(compare_frame(0.02, 1.2, 0.3))
        reading = NailEvent(1.0, "read", 1, 2.0, 0.0, 0.001, 0.0, 0.0, ORIGIN, ORIGIN, math.nan)
        observer(NailFrame.of(reading, twin="compare", wall_time=0.0, run=1))
        assert bridge.scene.flashing == frozenset()  # the compare twin's readings: not shown
        observer(frame(0.02, x=1.0, y=0.5))
        bridge.scene.flush()  # the frame, if the throttle kept it
        assert bridge.scene.compare_shown
        np.testing.assert_allclose(bridge.scene.node("/compare/agv").position, (1.2, 0.3, 0.0))
        np.testing.assert_allclose(bridge.scene.node("/agv").position, (1.0, 0.5, 0.0))
    finally:
        bridge.stop()
