"""The viser scene in headless Chromium: it renders, holds the twin's nodes and its legend,
follows a path change made from the dashboard, shows a compare twin beside the main one, and
raises the alarm when the guide line is lost."""

import io
import time
from typing import Any

import msgspec
import zstandard
from PIL import Image, ImageStat

from tests.browser.conftest import DOCS, Service

WANTED = {
    "/agv/body",
    "/agv/wheel_left",
    "/agv/sensor_bar",
    "/ghost/body",
    "/path",
    "/nails",
    "/nail_label",
    "/agv/alarm",
    "/trails/dead_reckoning",
    "/compare/agv/body",
}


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

    def markdown(self) -> list[str]:
        """The content of every GUI markdown, as last sent."""
        contents: dict[str, str] = {}
        for m in self.messages:
            if m.get("type") == "GuiMarkdownMessage":
                contents[m["uuid"]] = m["props"].get("_markdown", "")
            elif (
                m.get("type") == "GuiUpdateMessage"
                and "_markdown" in m.get("updates", {})
                and m["uuid"] in contents
            ):
                contents[m["uuid"]] = m["updates"]["_markdown"]
        return list(contents.values())

    def visible(self, name: str) -> bool | None:
        """The last visibility sent for a node (None if none was)."""
        shown = None
        for m in self.messages:
            if m.get("type") == "SetSceneNodeVisibilityMessage" and m.get("name") == name:
                shown = bool(m["visible"])
        return shown


def screenshot(page: Any) -> Image.Image:
    return Image.open(io.BytesIO(page.screenshot())).convert("L")


def not_blank(image: Image.Image) -> bool:
    return ImageStat.Stat(image).stddev[0] > 8.0


def faded_in(page: Any) -> bool:
    """viser fades its scene in after it connects: the view has its full contrast."""
    return ImageStat.Stat(screenshot(page)).stddev[0] > 30.0


def settled(page: Any) -> Any:
    """A condition for :func:`poll`: the view has stopped fading in (two screenshots in a row
    with nearly the same contrast, and not a blank one), whatever the scene holds."""
    last: list[float] = []

    def condition() -> bool:
        image = screenshot(page)
        contrast = ImageStat.Stat(image).stddev[0]
        steady = bool(last) and abs(contrast - last[-1]) < 0.5
        last.append(contrast)
        return steady and not_blank(image)

    return condition


def dismiss_the_software_webgl_notice(page: Any) -> None:
    """Close viser's "software WebGL" notice, which covers a corner of the view in headless
    Chromium (a browser with a GPU shows none)."""
    # A click from the page's own script: Playwright's click also waits for navigations,
    # which a busy software renderer can hold up for longer than its timeout.
    if page.evaluate(
        """() => {
            const close = document.querySelector("#webgl-software-rendering button");
            if (close) close.click();
            return close !== null;
        }"""
    ):
        page.wait_for_function("document.getElementById('webgl-software-rendering') === null")


def open_scene(service: Service, page: Any) -> SceneMessages:
    messages = SceneMessages(page)
    page.goto(service.viser_url)
    page.wait_for_function("document.querySelector('canvas') !== null", timeout=30000)
    return messages


def poll(page: Any, condition: Any, timeout_ms: int = 30000) -> None:
    """Wait for a Python-side condition while the page keeps running its event loop (the
    deadline in wall time: a condition that takes a screenshot takes seconds on a busy
    machine)."""
    deadline = time.monotonic() + timeout_ms / 1000.0
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("timed out")
        page.wait_for_timeout(100)


def test_the_scene_renders_the_vehicle_path_nails_and_legend(service: Service, page: Any) -> None:
    messages = open_scene(service, page)
    poll(page, lambda: messages.names() >= WANTED)
    # Every nail is an instance of one batched node: no node of its own.
    assert not {n for n in messages.names() if n.startswith("/nails/")}
    assert messages.count("/nails") >= 1
    poll(page, lambda: any("planned path" in text for text in messages.markdown()))
    legend = next(text for text in messages.markdown() if "planned path" in text)
    assert "dead reckoning" in legend and "compare twin" in legend
    assert messages.visible("/compare") is False  # no compare twin runs
    poll(page, lambda: not_blank(screenshot(page)))


def test_a_compare_twin_shows_beside_the_main_one(service: Service, page: Any) -> None:
    messages = open_scene(service, page)
    poll(page, lambda: messages.names() >= WANTED)
    assert service.http.put("/api/compare", json={"mode": "conventional"}).status_code == 200
    poll(page, lambda: messages.visible("/compare") is True)
    poll(page, lambda: messages.visible("/compare/trails/true") is True)
    poll(page, lambda: any("compare: conventional" in text for text in messages.markdown()))
    page.wait_for_timeout(6000)  # trails apart to look at
    poll(page, lambda: faded_in(page))
    dismiss_the_software_webgl_notice(page)
    page.screenshot(path=str(DOCS / "scene.png"))
    assert service.http.delete("/api/compare").status_code == 200
    poll(page, lambda: messages.visible("/compare") is False)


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
        poll(scene, lambda: messages.count("/nails") >= 2)  # the new path's nails, at once
        assert messages.count("/path") >= 2  # built at start, rebuilt for the new path
    finally:
        context.close()


def test_a_lost_line_turns_the_vehicle_red_in_a_red_ring(line_gap: Service, page: Any) -> None:
    service = line_gap
    messages = open_scene(service, page)
    poll(page, lambda: messages.names() >= WANTED)
    poll(page, lambda: any("line **locked**" in text for text in messages.markdown()))
    assert messages.visible("/agv/alarm") is not True
    assert service.http.post("/api/sim/resume").status_code == 200
    poll(page, lambda: any("line **LOST**" in text for text in messages.markdown()), 60000)
    poll(page, lambda: messages.visible("/agv/alarm") is True)
    status = next(text for text in messages.markdown() if "line **LOST**" in text)
    assert "stopped, alarm raised" in status
    dismiss_the_software_webgl_notice(page)
    # Closer, as a user would zoom in on the alarm (the path's framing is 10 m away).
    page.mouse.move(520, 500)
    for _ in range(6):
        page.mouse.wheel(0, -200)
    poll(page, settled(page))
    page.screenshot(path=str(DOCS / "scene-line-lost.png"))
