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


@pytest.fixture(scope="session")
def service() -> Iterator[Service]:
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
    with serve(args) as served, httpx.Client(base_url=served.base, timeout=10.0) as http:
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
    scripts; the embedded viser scene (its own origin) is left out."""
    context = browser.new_context(viewport={"width": 1500, "height": 1000})
    page = context.new_page()
    errors: list[str] = []
    page.console_errors = errors

    def console(message: Any) -> None:
        origin = (message.location or {}).get("url", "")
        if message.type == "error" and not origin.startswith(service.viser_url):
            errors.append(f"{message.text} ({origin})")

    page.on("console", console)
    page.on("pageerror", lambda exc: errors.append(f"uncaught: {exc}"))
    try:
        yield page
    finally:
        context.close()


@pytest.fixture(autouse=True)
def _defaults(service: Service) -> None:
    """Each test starts from the start-up state."""
    for method, path, body in (
        ("POST", "/api/sim/resume", None),
        ("PUT", "/api/mode", {"mode": "improved"}),
        ("PUT", "/api/path", {"preset": "trapezoid"}),
        ("DELETE", "/api/faults/gyro-drift", None),
    ):
        assert service.http.request(method, path, json=body).status_code == 200
