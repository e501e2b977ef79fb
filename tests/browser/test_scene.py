"""The viser scene in headless Chromium: it renders, holds the twin's nodes, and follows a path
change made from the dashboard."""

import io
from typing import Any

import msgspec
import zstandard
from PIL import Image, ImageStat

from tests.browser.conftest import DOCS, Service

WANTED = {"/agv/body", "/agv/wheel_left", "/agv/sensor_bar", "/ghost/body", "/path", "/nails/0"}


class SceneMessages:
    """Every message the viser page receives over its WebSocket, decoded."""

    def __init__(self, page: Any) -> None:
        self.messages: list[dict[str, Any]] = []
        page.on("websocket", lambda ws: ws.on("framereceived", self._frame))

    def _frame(self, payload: Any) -> None:
        if not isinstance(payload, bytes | bytearray):
            return
        raw = bytes(payload)
        inner_size = int.from_bytes(raw[:8], "little")
        compressed_size = int.from_bytes(raw[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(
            raw[16 : 16 + compressed_size], max_output_size=inner_size
        )
        self.messages += msgspec.msgpack.decode(inner)["messages"]

    def names(self) -> set[str]:
        return {m["name"] for m in self.messages if isinstance(m.get("name"), str)}

    def count(self, name: str) -> int:
        return sum(1 for m in self.messages if m.get("name") == name and "props" in m)


def screenshot(page: Any) -> Image.Image:
    return Image.open(io.BytesIO(page.screenshot())).convert("L")


def not_blank(image: Image.Image) -> bool:
    return ImageStat.Stat(image).stddev[0] > 8.0


def open_scene(service: Service, page: Any) -> SceneMessages:
    messages = SceneMessages(page)
    page.goto(service.viser_url)
    page.wait_for_function("document.querySelector('canvas') !== null", timeout=30000)
    return messages


def poll(page: Any, condition: Any, timeout_ms: int = 30000) -> None:
    """Wait for a Python-side condition while the page keeps running its event loop."""
    waited = 0
    while not condition():
        if waited > timeout_ms:
            raise AssertionError("timed out")
        page.wait_for_timeout(100)
        waited += 100


def test_the_scene_renders_the_vehicle_path_and_nails(service: Service, page: Any) -> None:
    messages = open_scene(service, page)
    poll(page, lambda: messages.names() >= WANTED)
    nails = {n for n in messages.names() if n.startswith("/nails/")}
    assert len(nails) == len(service.get("/api/path")["nails"])
    poll(page, lambda: not_blank(screenshot(page)))
    page.screenshot(path=str(DOCS / "scene.png"))


def test_a_path_change_from_the_dashboard_shows_in_the_scene(
    service: Service, browser: Any
) -> None:
    context = browser.new_context(viewport={"width": 1200, "height": 800})
    try:
        scene = context.new_page()
        messages = open_scene(service, scene)
        poll(scene, lambda: messages.names() >= WANTED)
        before = len(service.get("/api/path")["nails"])
        dashboard = context.new_page()
        dashboard.goto(service.base + "/")
        dashboard.wait_for_function("document.getElementById('conn').textContent === 'live'")
        # The dashboard's waypoints with a nail every 0.5 m: more nails than the trapezoid has,
        # so the scene's new nails cannot be a re-send of the old path's.
        dashboard.fill("#wp-spacing", "0.5")
        dashboard.click("#form-waypoints button[type=submit]")
        poll(scene, lambda: len(service.get("/api/path")["nails"]) > before)
        path = service.get("/api/path")
        assert path["preset"] is None and path["closed"]
        nails = len(path["nails"])
        poll(scene, lambda: messages.count(f"/nails/{nails - 1}") >= 1)
        assert messages.count("/path") >= 2  # built at start, rebuilt for the new path
    finally:
        context.close()
