"""The viser scene wired into the real service: it is announced at /api/views, shows the twin
and follows path changes made over REST, and its GUI steers through the command queue."""

from typing import Any

import viser
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from tests.server.conftest import LiveServer, wait_for
from tests.server.test_scene import _choose_as_a_browser, _mode_dropdown, _receive_until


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
    # The nails are one batched node.
    wanted = {"/agv/body", "/ghost/body", "/path", "/nails"}
    with scene_socket(live) as ws:
        messages = _receive_until(ws, lambda m: wanted <= names(m))
        poses = [m for m in messages if m.get("name") == "/agv" and "position" in m]
        assert poses or "/agv" in names(messages)
        response = live.send("PUT", "/api/path", {"preset": "curve", "nail_spacing_m": 0.5})
        assert response.status_code == 200
        curve_nails = len(response.json()["nails"])
        assert curve_nails > nails
        # The path and its nails are drawn anew for the new path.
        _receive_until(ws, lambda m: {"/path", "/nails"} <= names(m))


def test_the_scene_gui_steers_through_the_queue(live: LiveServer) -> None:
    with scene_socket(live) as ws:
        messages = _receive_until(ws, lambda m: _mode_dropdown(m) is not None)
        mode_uuid = _mode_dropdown(messages)
        assert mode_uuid is not None

        # viser takes a client's GUI actions only once it has registered the client from its
        # first camera report, which it does on another thread; a browser reports its camera
        # long before anyone clicks. Here the click follows at once, so it is repeated until
        # the registration has caught up (each repeat is the same command: idempotent).
        def changed() -> bool:
            _choose_as_a_browser(ws, mode_uuid, "conventional")
            try:
                return bool(
                    wait_for(
                        lambda: live.get("/api/mode")["name"] == "conventional",
                        timeout=1.0,
                        what="conventional",
                    )
                )
            except AssertionError:
                return False

        wait_for(changed, what="the scene's mode change to reach the service")
