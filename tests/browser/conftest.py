"""Fixtures of the browser tests: the real service in a subprocess and Debian's Chromium.

Chromium is driven by Playwright for Python with ``executable_path`` set to the system browser,
so no browser is downloaded. Without /usr/bin/chromium the tests are skipped with the reason
(``scripts/test`` installs it).
"""

import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.server.conftest import ROOT, free_port
from tests.server.procs import serve

CHROMIUM = os.environ.get("AGV_TWIN_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--no-first-run",
]
DOCS = ROOT / "docs"


@dataclass
class Service:
    base: str
    viser_url: str
    http: httpx.Client

    def get(self, path: str) -> Any:
        response = self.http.get(path)
        response.raise_for_status()
        return response.json()

    @property
    def viser_port(self) -> int:
        return int(self.viser_url.rstrip("/").rsplit(":", 1)[1])


def from_the_scene(url: str, viser_port: int) -> bool:
    """Whether a console message's page is the viser scene (under either loopback name)."""
    return any(
        url.startswith(f"http://{host}:{viser_port}/") for host in ("127.0.0.1", "localhost")
    )


@pytest.fixture(scope="session")
def recordings_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Where the session's service writes recordings (not the user's data directory)."""
    return tmp_path_factory.mktemp("recordings")


@pytest.fixture(scope="session")
def service(recordings_dir: Path) -> Iterator[Service]:
    """``agv-twin serve`` with its viser scene, on free ports, in its own process."""
    viser_port = free_port()
    args = [
        "--viser-port",
        str(viser_port),
        "--seed",
        "1",
        "--speed",
        "4",
        "--log-level",
        "warning",
    ]
    env = {"AGV_TWIN_RECORDINGS_DIR": str(recordings_dir)}
    with (
        serve(args, env=env) as served,
        httpx.Client(base_url=served.base, timeout=10.0) as http,
    ):
        yield Service(base=served.base, viser_url=f"http://127.0.0.1:{viser_port}/", http=http)


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    # Module scope: Playwright's sync API holds an asyncio loop on this thread while it runs,
    # which later tests that start their own loop must not find.
    if not (Path(CHROMIUM).is_file() and shutil.which(CHROMIUM)):
        pytest.skip(f"no Chromium at {CHROMIUM} (scripts/test installs Debian's chromium)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            yield chromium
        finally:
            chromium.close()


@pytest.fixture
def page(browser: Any, service: Service) -> Iterator[Any]:
    """A fresh page. ``page.console_errors`` gathers the errors of the dashboard's own
    scripts; the embedded viser scene (its own origin, under either loopback name) is left
    out."""
    context = browser.new_context(viewport={"width": 1500, "height": 1000})
    page = context.new_page()
    errors: list[str] = []
    page.console_errors = errors

    def console(message: Any) -> None:
        origin = (message.location or {}).get("url", "")
        if message.type == "error" and not from_the_scene(origin, service.viser_port):
            errors.append(f"{message.text} ({origin})")

    page.on("console", console)
    page.on("pageerror", lambda exc: errors.append(f"uncaught: {exc}"))
    try:
        yield page
    finally:
        context.close()


@pytest.fixture(autouse=True)
def _defaults(service: Service) -> None:
    """Each test starts from the start-up state: no compare twin, no recording being written."""
    for method, path, body in (
        ("POST", "/api/sim/resume", None),
        ("PUT", "/api/sim/speed", {"speed": 4.0}),
        ("PUT", "/api/mode", {"mode": "improved"}),
        ("PUT", "/api/path", {"preset": "trapezoid"}),
        ("DELETE", "/api/faults/gyro-drift", None),
    ):
        assert service.http.request(method, path, json=body).status_code == 200
    assert service.http.delete("/api/compare").status_code == 200
    for recording in service.get("/api/recordings")["recordings"]:
        if recording["state"] == "recording":
            stop = service.http.post(f"/api/recordings/{recording['id']}/stop")
            assert stop.status_code == 200


#: A straight run of 8 m with a nail every metre on the map, three of them gone from the
#: floor (tests/twin/test_line.py's gap): the line is lost at the third missing nail, some 13 s
#: in, the vehicle stops with the alarm raised, and 20 s later it is reported stalled.
LINE_GAP_SCENARIO: dict[str, Any] = {
    "path": {"waypoints": [[0.0, 0.0], [8.0, 0.0]], "closed": False},
    "nails": {"nails": [{"x_m": 0.5 + i, "y_m": 0.0, "removed": 4 <= i <= 6} for i in range(8)]},
    "nail_navigation": {"on_lost": "stop"},
}


@pytest.fixture
def line_gap(service: Service) -> Iterator[Service]:
    """The service with :data:`LINE_GAP_SCENARIO` loaded, paused at its start (resume it)
    with the speed at 8×; the defaults again afterwards."""
    assert service.http.post("/api/sim/pause").status_code == 200
    assert service.http.put("/api/scenario", json=LINE_GAP_SCENARIO).status_code == 200
    assert service.http.put("/api/sim/speed", json={"speed": 8.0}).status_code == 200
    try:
        yield service
    finally:
        assert service.http.put("/api/scenario", json={}).status_code == 200
