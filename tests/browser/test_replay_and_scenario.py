"""The dashboard names the scenario the run uses (and the calibration that made it), and the
3-D scene follows a recording the dashboard plays, in headless Chromium against the real
service."""

from collections.abc import Iterator
from typing import Any

import pytest

from tests.browser.conftest import DOCS, Service
from tests.browser.test_scene import (
    SceneMessages,
    dismiss_the_software_webgl_notice,
    poll,
    settled,
)
from tests.browser.test_views import open_dashboard, seek
from tests.server.conftest import wait_for

#: A scenario as ``agv-twin calibrate`` writes it (docs/calibration.md): the name block with
#: its fit, then the configuration with the fitted values.
CALIBRATED: dict[str, Any] = {
    "scenario": {
        "name": "hall 3 AGV fitted to table3_conventional.csv",
        "fit": {
            "id": "b5b69fd12c64",
            "source": "table3_conventional.csv",
            "parameters": ["gyro.turn_on_bias_sigma_dps", "nails.placement_sigma_m"],
            # The second field's curvature gave no uncertainty: it is shown without one.
            "sigma": {"gyro.turn_on_bias_sigma_dps": 0.128},
        },
    },
    "gyro": {"turn_on_bias_sigma_dps": 0.349912},
    "nails": {"placement_sigma_m": 0.00123},
}
NAME = CALIBRATED["scenario"]["name"]


@pytest.fixture
def defaults_after(service: Service) -> Iterator[Service]:
    try:
        yield service
    finally:
        assert service.http.put("/api/scenario", json={}).status_code == 200


def fitted_cells(page: Any) -> dict[str, str]:
    cells: dict[str, str] = page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll("#scenario-fitted tbody tr")]
            .map((row) => [row.dataset.field, row.cells[1].textContent]))"""
    )
    return cells


def test_the_dashboard_names_the_scenario_and_its_fit(defaults_after: Service, page: Any) -> None:
    service = defaults_after
    open_dashboard(service, page)
    page.wait_for_function("document.getElementById('scenario-name').textContent !== '–'")
    assert page.is_hidden("#scenario-fit")  # no calibration made the defaults

    # Loaded while the page is open: the box follows the new run.
    assert service.http.put("/api/scenario", json=CALIBRATED).status_code == 200
    page.wait_for_function(f"document.getElementById('scenario-name').textContent === {NAME!r}")
    assert page.inner_text("#scenario-origin") == "loaded with PUT /api/scenario"
    assert "b5b69fd12c64" in page.inner_text("#scenario-head")
    page.click("#scenario-fit-summary")
    page.wait_for_function(
        """() => [...document.querySelectorAll("#scenario-fitted tbody td:last-child")]
            .every((cell) => cell.textContent !== "…")"""
    )
    assert fitted_cells(page) == {
        "gyro.turn_on_bias_sigma_dps": "0.349912 ± 0.128",
        "nails.placement_sigma_m": "0.00123",
    }
    assert "table3_conventional.csv" in page.inner_text("#scenario-fit-about")
    page.locator("#scenario-box").screenshot(path=str(DOCS / "dashboard-scenario.png"))

    # After a reload, and at a phone's width, it says the same.
    page.set_viewport_size({"width": 390, "height": 844})
    page.reload()
    page.wait_for_function(f"document.getElementById('scenario-name').textContent === {NAME!r}")
    page.wait_for_function(
        "document.querySelector('#scenario-fitted td:last-child')?.textContent === '0.349912 ± 0.128'"
    )
    assert page.evaluate("document.documentElement.scrollWidth") <= 390
    page.click("#scenario-fit-summary")
    box = page.locator("#scenario-box").bounding_box()
    assert box is not None and box["x"] >= 0 and box["x"] + box["width"] <= 390

    # Back to the defaults: the fit goes.
    assert service.http.put("/api/scenario", json={}).status_code == 200
    page.wait_for_function("document.getElementById('scenario-name').textContent === 'unnamed'")
    assert page.is_hidden("#scenario-fit")
    assert page.console_errors == []


def cursor(service: Service) -> Any:
    return service.get("/api/views/cursor")


def last_main_frame(service: Service, rid: str, t_s: float) -> dict[str, Any]:
    frames = service.get(f"/api/recordings/{rid}/frames?from_s={max(t_s - 1, 0)}&to_s={t_s + 1e-6}")
    telemetry = [f for f in frames["frames"] if f["topic"] == "/main/telemetry"]
    last: dict[str, Any] = telemetry[-1]
    return last


def test_the_scene_follows_a_recording_the_dashboard_plays(service: Service, page: Any) -> None:
    started = service.http.post("/api/recordings")
    assert started.status_code == 200, started.text
    rid = started.json()["id"]
    t0 = service.get("/api/sim")["t_s"]
    wait_for(lambda: service.get("/api/sim")["t_s"] > t0 + 14.0, what="a recording")
    info = service.http.post(f"/api/recordings/{rid}/stop").json()
    assert info["state"] == "finished"

    scene = page.context.new_page()
    messages = SceneMessages(scene)
    scene.goto(service.viser_url)
    scene.wait_for_function("document.querySelector('canvas') !== null", timeout=30000)

    open_dashboard(service, page)
    item = page.locator(f"#recordings li[data-id='{rid}'][data-state=finished]")
    item.wait_for(timeout=30000)
    item.locator("button.rec-open").click()
    # While it plays, the scene shows the recording, and says so.
    wait_for(
        lambda: (
            (c := cursor(service)) is not None
            and c["recording"] == rid
            and c["shown_t_s"] is not None
        ),
        what="the scene replaying",
    )
    poll(scene, lambda: any("REPLAY" in text and rid in text for text in messages.markdown()))

    # Paused and sought: the scene shows the recorded frame at that instant.
    page.click("#tl-play")
    target = info["start_t_s"] + 0.4 * (info["end_t_s"] - info["start_t_s"])
    seek(page, target)
    wait_for(lambda: abs(cursor(service)["t_s"] - target) < 0.05, what="the cursor sought")
    shown = cursor(service)
    frame = last_main_frame(service, rid, shown["t_s"])
    assert shown["shown_t_s"] == pytest.approx(frame["time_s"])
    pose = frame["frame"]["true_pose"]
    assert shown["shown_true_xy"] == pytest.approx([pose["x_m"], pose["y_m"]])
    t_label = f"t = {shown['t_s'] - info['start_t_s']:.2f} s"
    poll(scene, lambda: any("REPLAY" in text and t_label in text for text in messages.markdown()))
    scene.bring_to_front()  # a tab behind another draws nothing
    poll(scene, settled(scene))
    dismiss_the_software_webgl_notice(scene)
    scene.screenshot(path=str(DOCS / "scene-replay.png"))

    # Back to live: the scene follows the twin again.
    page.click("#tl-live")
    page.wait_for_function("state.playback === null && cursor.following")
    wait_for(lambda: cursor(service) is None, what="the scene live")
    poll(scene, lambda: not any("REPLAY" in text for text in messages.markdown()))
    assert page.console_errors == []
