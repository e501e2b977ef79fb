"""The viser scene wired into the real service: it is announced at /api/views, shows the twin
and follows path changes made over REST, and its GUI steers through the command queue."""

from typing import Any

import viser
import viser._messages as viser_messages
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from tests.server.conftest import LiveServer, wait_for
from tests.server.test_scene import _receive_until, _send


def scene_socket(live: LiveServer) -> Any:
    url = live.get("/api/views")["viser_url"]
    assert url and url.startswith("http://127.0.0.1:")
    return connect(
        url.replace("http://", "ws://"),
        subprotocols=[Subprotocol(f"viser-v{viser.__version__}")],
        max_size=None,
        open_timeout=10,
    )


def names(messages: list[dict[str, Any]]) -> set[str]:
    return {m["name"] for m in messages if isinstance(m.get("name"), str)}


def test_the_scene_follows_the_service(live: LiveServer) -> None:
    nails = len(live.get("/api/path")["nails"])
    wanted = {"/agv/body", "/ghost/body", "/path", f"/nails/{nails - 1}"}
    with scene_socket(live) as ws:
        messages = _receive_until(ws, lambda m: wanted <= names(m))
        poses = [m for m in messages if m.get("name") == "/agv" and "position" in m]
        assert poses or "/agv" in names(messages)
        response = live.send("PUT", "/api/path", {"preset": "curve", "nail_spacing_m": 0.5})
        assert response.status_code == 200
        curve_nails = len(response.json()["nails"])
        assert curve_nails > nails
        _receive_until(ws, lambda m: f"/nails/{curve_nails - 1}" in names(m))


def test_the_scene_gui_steers_through_the_queue(live: LiveServer) -> None:
    with scene_socket(live) as ws:
        messages = _receive_until(
            ws,
            lambda m: any(
                x["type"] == "GuiDropdownMessage" and x["props"].get("label") == "Mode" for x in m
            ),
        )
        mode_uuid = next(
            m["uuid"]
            for m in messages
            if m["type"] == "GuiDropdownMessage" and m["props"]["label"] == "Mode"
        )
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
        _send(
            ws,
            {"type": "GuiUpdateMessage", "uuid": mode_uuid, "updates": {"value": "conventional"}},
        )
        wait_for(lambda: live.get("/api/mode")["name"] == "conventional", what="conventional")
