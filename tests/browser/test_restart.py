"""A restart of the service, watched from the dashboard with the 3-D scene embedded: the page
goes stale (grey badge, "disconnected" in the title) while the service is away, and when it is
back on the same ports it follows the new run (the old run's nail readings gone) and the
embedded scene connects again by itself (viser's own page retries only while it has the
focus, which an iframe does not)."""

from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import CHROMIUM, CHROMIUM_ARGS
from tests.server.conftest import free_port
from tests.server.procs import Served, serve

SIM_TIME = "Number(document.getElementById('sim-time').textContent)"


def serve_on(port: int, viser_port: int) -> AbstractContextManager[Served]:
    """``agv-twin serve`` on the given ports until the block ends (SIGTERM, then SIGKILL)."""
    args = ["--viser-port", str(viser_port), "--speed", "4", "--log-level", "warning"]
    return serve(args, port=port)


class SceneSockets:
    """The viser scene's WebSockets that the page (its iframe's worker) opened, and how many
    frames each has received."""

    def __init__(self, page: Any, viser_port: int) -> None:
        self.received: list[int] = []
        self._port = f":{viser_port}"
        page.on("websocket", self._opened)

    def _opened(self, ws: Any) -> None:
        if self._port not in ws.url:
            return
        index = len(self.received)
        self.received.append(0)

        def frame(_payload: Any) -> None:
            self.received[index] += 1

        ws.on("framereceived", frame)


def poll(page: Any, condition: Any, what: str, timeout_ms: int = 45000) -> None:
    """Wait for a Python-side condition while the page keeps running."""
    waited = 0
    while not condition():
        if waited > timeout_ms:
            raise AssertionError(f"timed out waiting for {what}")
        page.wait_for_timeout(100)
        waited += 100


@pytest.mark.skipif(not Path(CHROMIUM).is_file(), reason=f"no Chromium at {CHROMIUM}")
def test_after_a_restart_the_dashboard_and_its_scene_come_back() -> None:
    from playwright.sync_api import sync_playwright

    port, viser_port = free_port(), free_port()
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1500, "height": 1000})
            scene = SceneSockets(page, viser_port)
            with serve_on(port, viser_port):
                page.goto(f"http://127.0.0.1:{port}/?scene=embed")
                page.wait_for_function("document.title === 'agv-twin — running'")
                poll(page, lambda: bool(scene.received) and scene.received[0] > 5, "the scene")
                page.wait_for_function(f"{SIM_TIME} > 40", timeout=30000)
                page.wait_for_function("document.querySelectorAll('#nails tbody tr').length > 2")
                before = max(
                    float(t) for t in page.locator("#nails tbody td:first-child").all_inner_texts()
                )
            # The service is away: the page says so, and shows what it had as stale.
            page.wait_for_function("document.title === 'agv-twin — disconnected'")
            badge = page.locator("#loop-state")
            assert badge.inner_text() == "stale" and "stale" in (badge.get_attribute("class") or "")
            assert page.locator("#stale").is_visible()
            sockets = len(scene.received)

            with serve_on(port, viser_port):
                page.wait_for_function("document.title === 'agv-twin — running'", timeout=30000)
                assert not page.locator("#stale").is_visible()
                # The embedded scene connected again, and receives the new service's scene.
                poll(
                    page,
                    lambda: len(scene.received) > sockets and scene.received[-1] > 5,
                    "the scene to reconnect",
                )
                # The new run's readings only: none from before the restart.
                now = float(page.evaluate(SIM_TIME))
                assert now < before
                shown = [
                    float(t) for t in page.locator("#nails tbody td:first-child").all_inner_texts()
                ]
                assert all(t <= now + 0.5 for t in shown), (shown, now)
        finally:
            browser.close()
