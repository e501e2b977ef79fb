"""The dashboard in headless Chromium against the real service."""

from typing import Any

from tests.browser.conftest import DOCS, Service
from tests.server.conftest import wait_for

SIM_TIME = "Number(document.getElementById('sim-time').textContent)"


def open_dashboard(service: Service, page: Any) -> None:
    page.goto(service.base + "/")
    page.wait_for_function("document.getElementById('conn').textContent === 'live'")
    page.wait_for_function(f"{SIM_TIME} > 0")
    # The simulated time can come before the mode (GET /api/sim answers first, or a status
    # frame): until the mode is shown the switches stand as the HTML has them, unchecked.
    page.wait_for_function("document.getElementById('mode-toggle').dataset.mode !== undefined")


def test_loads_streams_and_toggles_the_mode(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    first = float(page.locator("#sim-time").inner_text())
    page.wait_for_function(f"{SIM_TIME} > {first + 0.5}")  # the simulated time advances
    assert page.locator("#loop-state").inner_text() == "running"
    # A nail reading reaches the table, and the charts have drawn.
    page.wait_for_function("document.querySelectorAll('#nails tbody tr').length > 1", timeout=30000)
    page.screenshot(path=str(DOCS / "dashboard.png"))
    assert service.get("/api/mode")["name"] == "improved"
    page.click("#mode-toggle")
    wait_for(lambda: service.get("/api/mode")["name"] == "conventional", what="conventional")
    page.wait_for_function("document.getElementById('mode-toggle').dataset.mode === 'conventional'")
    page.click("#mode-toggle")
    wait_for(lambda: service.get("/api/mode")["name"] == "improved", what="improved")
    assert page.console_errors == []


def test_a_switch_changes_one_improvement(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    assert page.is_checked("#sw-nail_correction")  # the improved mode, as the page shows it
    page.uncheck("#sw-nail_correction")
    wait_for(lambda: service.get("/api/mode")["nail_correction"] is False, what="nails off")
    assert service.get("/api/mode")["name"] == "custom"
    assert page.console_errors == []


def test_bad_input_shows_the_api_error_and_changes_nothing(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.fill("#drift-bias", "1000")
    page.click("#form-drift button[type=submit]")
    banner = page.locator("#errors")
    banner.wait_for(state="visible")
    text = page.locator("#error-text").inner_text()
    assert "422" in text and "bias_dps" in text
    assert service.get("/api/faults")["gyro_drift"]["active"] is False

    page.click("#error-close")
    page.fill("#waypoints", "0, 0\n0, 0\n1, 1")
    page.uncheck("#wp-closed")
    page.click("#form-waypoints button[type=submit]")
    banner.wait_for(state="visible")
    text = page.locator("#error-text").inner_text()
    assert "422" in text and "waypoints" in text
    assert service.get("/api/path")["preset"] == "trapezoid"


def test_reconnects_after_the_socket_drops(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.evaluate("state.socket.close()")
    page.wait_for_function("document.getElementById('conn').textContent === 'live'")
    first = float(page.locator("#sim-time").inner_text())
    page.wait_for_function(f"{SIM_TIME} > {first}")
