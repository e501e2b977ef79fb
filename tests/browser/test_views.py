"""The dashboard's views in headless Chromium against the real service: what the title, the
favicon and the fields say, a phone's width, the time axis's marks, the scroll-back with its
cursor and CSV export, the A/B overlay of a compare twin, and a recording played back."""

import csv
import io
import math
from pathlib import Path
from typing import Any

import pytest

from tests.browser.conftest import DOCS, Service
from tests.server.conftest import wait_for

SIM_TIME = "Number(document.getElementById('sim-time').textContent)"
COMPARE_RGB = (0x80, 0x5A, 0xD5)  # the compare twin's lines (app.js COLOURS.compare)
STEERED_BY_RGB = (0x31, 0x97, 0x95)  # the heading steered by with the filter off (COLOURS.inUse)


def open_dashboard(service: Service, page: Any, query: str = "") -> None:
    page.goto(f"{service.base}/{query}")
    page.wait_for_function("document.getElementById('conn').textContent === 'live'")
    page.wait_for_function(f"{SIM_TIME} > 0")


def seek(page: Any, t: float) -> None:
    """Drags the timeline's seek bar to ``t``, as a user's input does."""
    page.evaluate(
        """(t) => {
            const seek = document.getElementById("tl-seek");
            seek.value = String(t);
            seek.dispatchEvent(new Event("input", { bubbles: true }));
        }""",
        t,
    )


def canvas_pixels_near(page: Any, canvas_id: str, rgb: tuple[int, int, int]) -> int:
    """How many pixels of a chart are within a small distance of a colour."""
    count: int = page.evaluate(
        """([id, rgb]) => {
            const canvas = document.getElementById(id);
            const data = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height).data;
            let n = 0;
            for (let i = 0; i < data.length; i += 4) {
              const d = Math.abs(data[i] - rgb[0]) + Math.abs(data[i + 1] - rgb[1]) + Math.abs(data[i + 2] - rgb[2]);
              if (data[i + 3] > 200 && d < 60) n++;
            }
            return n;
        }""",
        [canvas_id, list(rgb)],
    )
    return count


# ---------------------------------------------------------------------------------------------
# What the page says about the service.


def test_the_title_and_the_favicon_show_the_state(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.wait_for_function("document.title === 'agv-twin — running'")
    favicon = page.get_attribute("#favicon", "href") or ""
    assert favicon.startswith("data:image/svg+xml,") and "%231f8a4c" in favicon  # green
    served = service.http.get("/favicon.svg")
    assert served.status_code == 200 and served.text.lstrip().startswith("<svg")
    assert service.http.post("/api/sim/pause").status_code == 200
    page.wait_for_function("document.title === 'agv-twin — paused'")
    page.wait_for_function("document.getElementById('favicon').href.includes('%23b7791f')")
    assert service.http.post("/api/sim/resume").status_code == 200
    page.wait_for_function("document.title === 'agv-twin — running'")
    assert page.console_errors == []


def test_after_a_reload_the_fields_show_the_services_state(service: Service, page: Any) -> None:
    assert service.get("/api/sim")["speed"] == 4.0
    waypoints = {"waypoints": [[0, 0], [3, 0], [3, 2], [0, 2]], "closed": True}
    assert service.http.put("/api/path", json=waypoints).status_code == 200
    assert service.http.put("/api/mode", json={"mode": "conventional"}).status_code == 200
    # (after the path: a new path starts a new run, without the drift)
    drift = {"bias_dps": 0.3, "ramp_dps_per_s": 0.01}
    assert service.http.put("/api/faults/gyro-drift", json=drift).status_code == 200
    open_dashboard(service, page)
    page.reload()
    page.wait_for_function("document.getElementById('conn').textContent === 'live'")
    page.wait_for_function("document.getElementById('preset').value === 'custom'")
    assert page.input_value("#speed") == "4"
    page.wait_for_function("document.getElementById('drift-bias').value === '0.3'")
    assert page.input_value("#drift-ramp") == "0.01"
    assert "injected" in page.inner_text("#drift-now")
    page.wait_for_function("document.getElementById('mode-toggle').dataset.mode === 'conventional'")

    # Back to the defaults: the fields follow without a reload.
    assert service.http.put("/api/path", json={"preset": "curve"}).status_code == 200
    assert service.http.delete("/api/faults/gyro-drift").status_code == 200
    page.wait_for_function("document.getElementById('drift-bias').value === '0'")
    page.wait_for_function("document.getElementById('preset').value === 'curve'")
    assert page.inner_text("#drift-now") == "no drift injected"
    assert page.console_errors == []


def test_at_a_phones_width_the_page_stacks_without_sideways_scrolling(
    service: Service, browser: Any
) -> None:
    context = browser.new_context(viewport={"width": 390, "height": 844}, device_scale_factor=2)
    try:
        page = context.new_page()
        open_dashboard(service, page)
        page.wait_for_function("live.tracks.main && live.tracks.main.length > 100")
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
        # The columns stack: the charts above the controls, each as wide as the screen.
        charts = page.locator("#live").bounding_box()
        controls = page.locator("#controls").bounding_box()
        assert charts is not None and controls is not None
        assert controls["y"] >= charts["y"] + charts["height"] - 1
        assert charts["width"] <= 390
        page.screenshot(path=str(DOCS / "dashboard-phone.png"))
        # Opened panels and a long error stay within the width too.
        page.click("#csv summary")
        page.fill("#drift-bias", "1000")
        page.click("#form-drift button[type=submit]")
        page.locator("#errors").wait_for(state="visible")
        assert page.evaluate("document.documentElement.scrollWidth") <= 390
    finally:
        context.close()


# ---------------------------------------------------------------------------------------------
# The time axis.


def test_nail_readings_and_mode_changes_are_marked_on_the_time_axis(
    service: Service, page: Any
) -> None:
    open_dashboard(service, page)
    page.wait_for_function("live.nails.length >= 1", timeout=30000)
    nail = page.evaluate("live.nails[0]")
    assert nail["twin"] == "main" and nail["kind"] in ("read", "ambiguous", "clipped")
    # With the filter on, the heading steered by is the filter's: no line of its own.
    assert "steered by" not in page.inner_text("#legend-heading")
    assert canvas_pixels_near(page, "chart-heading", STEERED_BY_RGB) == 0
    assert service.http.put("/api/mode", json={"mode": "conventional"}).status_code == 200
    page.wait_for_function("live.marks.some((m) => m.kind === 'mode')")
    mark = page.evaluate("live.marks.find((m) => m.kind === 'mode')")
    assert mark["text"] == "main: conventional"
    rows_at_mark = page.evaluate(
        "(t) => [live.tracks.main.rowAt(t - 1e-6).mode, live.tracks.main.rowAt(t).mode]",
        mark["t"],
    )
    assert rows_at_mark == ["improved", "conventional"]  # the mark sits at the change
    # With the filter off, the heading steered by (the inertial unit's, handed over at the
    # switch) gets a line, from the switch on.
    page.wait_for_function(
        "document.getElementById('legend-heading').textContent.includes('main: steered by')"
    )
    wait_for(
        lambda: canvas_pixels_near(page, "chart-heading", STEERED_BY_RGB) > 20,
        what="the heading steered by drawn",
    )
    assert service.http.post("/api/sim/pause").status_code == 200
    frame = service.get("/api/state")
    page.wait_for_function(f"live.tracks.main.t.at(-1) === {frame['t_s']}")
    steered_by = math.remainder(
        frame["estimate"]["yaw_rad"] - frame["headings"]["true_rad"], 2 * math.pi
    )
    row = page.evaluate("live.tracks.main.rowAt(Infinity)")
    assert row["in_use_error_deg"] == pytest.approx(math.degrees(steered_by), abs=1e-9)
    assert service.http.post("/api/sim/resume").status_code == 200
    # The heading chart shows the filter's σ as a band: finite and positive in the rows.
    sigma = page.evaluate("live.tracks.main.rowAt(Infinity).heading_sigma_deg")
    assert 0 < sigma < 5
    assert "±1σ, ±2σ" in page.inner_text("#legend-heading")
    assert page.console_errors == []


def csv_download(page: Any, fields: list[str]) -> tuple[str, list[dict[str, str]]]:
    """Chooses the fields, exports, and reads the file the browser saved."""
    page.click("#csv summary")
    for box in page.locator("#csv-fields input").all():
        value = box.get_attribute("value")
        if (value in fields) != box.is_checked():
            box.click()
    with page.expect_download() as info:
        page.click("#csv-export")
    download = info.value
    text = Path(download.path()).read_text(encoding="utf-8")
    page.click("#csv summary")
    return download.suggested_filename, list(csv.DictReader(io.StringIO(text)))


def test_the_scroll_back_pauses_seeks_and_exports_csv(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.select_option("#tl-span", "10")
    page.wait_for_function("live.tracks.main && live.tracks.main.t.at(-1) > 25", timeout=30000)
    page.click("#tl-play")  # pause the views; the service runs on
    assert page.inner_text("#tl-play") == "play"
    held = page.evaluate("cursor.t")
    page.wait_for_function(f"live.tracks.main.t.at(-1) > {held + 2}")
    assert page.evaluate("cursor.t") == held
    page.wait_for_function("document.getElementById('tl-time').textContent.includes('behind live')")

    # Seek back: the tables follow the cursor.
    first = page.evaluate("live.tracks.main.t[0]")
    target = first + 12.0
    seek(page, target)
    page.wait_for_function(f"Math.abs(cursor.t - {target}) < 0.05")
    page.wait_for_function(
        f"Math.abs(Number(document.getElementById('tl-time').textContent.split(' ')[2]) - {target}) < 0.05"
    )
    shown = [float(t) for t in page.locator("#nails tbody tr td:first-child").all_inner_texts()]
    assert shown and max(shown) <= target + 1e-6
    laps_metric = page.evaluate(f"live.tracks.main.rowAt({target}).mean_abs_x_dev_m")
    assert page.inner_text("#m-x") == f"{laps_metric * 100:.2f} cm"

    # The CSV holds the chosen fields over the span shown, [cursor − 10 s, cursor].
    name, table = csv_download(page, ["cross_track_mm", "heading_sigma_deg", "mode", "t_s"])
    assert name.endswith(".csv") and name.startswith("agv-twin-run-")
    assert list(table[0]) == [
        "time_s",
        "twin",
        "heading_sigma_deg",
        "cross_track_mm",
        "mode",
        "t_s",
    ]
    times = [float(r["time_s"]) for r in table]
    assert min(times) >= target - 10.0 - 1e-6 and max(times) <= target + 1e-6
    # One row per frame in the span: 10 simulated seconds at 50 frames a wall second, ×4.
    in_span = page.evaluate(
        f"(() => {{ const [a, b] = live.tracks.main.span({target - 10}, {target}); return b - a; }})()"
    )
    assert len(table) == in_span and 10 * 50 / 4 * 0.4 <= in_span <= 10 * 50 / 4 * 1.2
    assert all(r["twin"] == "main" and r["mode"] == "improved" for r in table)
    assert all(math.isclose(float(r["t_s"]), float(r["time_s"])) for r in table)
    sample = table[len(table) // 2]
    expected = page.evaluate(f"live.tracks.main.rowAt({sample['time_s']}).cross_track_mm")
    assert float(sample["cross_track_mm"]) == pytest.approx(expected, abs=1e-9)

    # Back to live: following again.
    page.click("#tl-live")
    page.wait_for_function("cursor.following")
    assert page.inner_text("#tl-play") == "pause"
    assert page.console_errors == []


def test_csv_rows_are_the_frames_the_service_sent(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.wait_for_function("live.tracks.main && live.tracks.main.length > 50")
    assert service.http.post("/api/sim/pause").status_code == 200
    frame = service.get("/api/state")
    page.wait_for_function(f"live.tracks.main.t.at(-1) === {frame['t_s']}")
    _, table = csv_download(page, ["true_x_m", "true_y_m", "cross_track_mm", "left_kp"])
    last = table[-1]
    assert float(last["time_s"]) == pytest.approx(frame["t_s"])
    assert float(last["true_x_m"]) == pytest.approx(frame["true_pose"]["x_m"])
    assert float(last["true_y_m"]) == pytest.approx(frame["true_pose"]["y_m"])
    assert float(last["cross_track_mm"]) == pytest.approx(frame["guidance"]["cross_track_m"] * 1000)
    assert float(last["left_kp"]) == pytest.approx(frame["wheels"]["left"]["kp"])


# ---------------------------------------------------------------------------------------------
# Both twins, and recordings.


def test_a_compare_twin_is_overlaid_in_every_chart_and_table(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.select_option("#compare-mode", "conventional")
    page.click("#compare-start")
    page.wait_for_function(
        "document.getElementById('compare-now').textContent.startsWith('running')"
    )
    page.wait_for_function("live.tracks.compare && live.tracks.compare.length > 200", timeout=30000)
    # Lockstep: the twins' rows share their instants. Each twin's frames arrive on their own
    # (the newest of one may be in before the other's), and the service drops frames a busy
    # page does not take in time: so most of the instants both tracks span, not all, are in both.
    shared, compared = page.evaluate(
        """() => {
            const main = live.tracks.main, compare = live.tracks.compare;
            const instants = new Set(main.t.map((t) => t.toFixed(3)));
            const inside = compare.t.filter((t) => t >= main.first && t <= main.last);
            return [inside.filter((t) => instants.has(t.toFixed(3))).length, inside.length];
        }"""
    )
    assert compared > 100 and shared >= 0.9 * compared, (shared, compared)
    for chart in ("heading", "xtrack", "wheels", "innovation", "gains"):
        assert page.locator(f"#legend-{chart} .entry[data-twin=compare]").count() >= 1
    page.wait_for_function("document.getElementById('c-x').textContent.endsWith('cm')")
    assert page.inner_text("#c-label") == "compare, conventional"
    assert page.inner_text("#r-x").endswith("%")
    assert page.inner_text("#pr-x") == "53 %"  # the paper's trapezoid: 1 − 1.5/3.2
    assert canvas_pixels_near(page, "chart-xtrack", COMPARE_RGB) > 50
    readout = page.locator("#readout tbody tr").first.locator("td").all_inner_texts()
    assert readout[1] != "–"
    page.screenshot(path=str(DOCS / "dashboard.png"))
    page.click("#compare-stop")
    page.wait_for_function("document.getElementById('compare-now').textContent === 'off'")
    assert page.console_errors == []


def test_a_recording_is_played_back_and_scrubbed(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.select_option("#tl-span", "10")
    page.click("#rec-start")
    page.wait_for_function("document.getElementById('rec-now').textContent.startsWith('recording')")
    started = float(page.evaluate(SIM_TIME))
    # Longer than what the first load fetches (the span shown and a lookahead of 20 s).
    page.wait_for_function(f"{SIM_TIME} > {started + 45}", timeout=60000)
    (recording_id,) = [
        r["id"] for r in service.get("/api/recordings")["recordings"] if r["state"] == "recording"
    ]
    page.click("#rec-stop")
    # This recording's item (earlier tests' recordings may be listed too).
    item = page.locator(f"#recordings li[data-id='{recording_id}'][data-state=finished]")
    item.wait_for()
    info = next(r for r in service.get("/api/recordings")["recordings"] if r["id"] == recording_id)
    link = item.locator("a.rec-download")
    assert link.get_attribute("href") == f"/api/recordings/{recording_id}"

    item.locator("button.rec-open").click()
    page.wait_for_function("state.playback && state.playback.store.tracks.main")
    assert page.inner_text("#source") == f"playback: {recording_id}"
    page.wait_for_function("document.title.endsWith('· playback')")
    # It plays: the cursor moves through the recording's timeline.
    t_first = page.evaluate("cursor.t")
    page.wait_for_function(f"cursor.t > {t_first + 1}")
    assert info["start_t_s"] - 1e-6 <= page.evaluate("cursor.t") <= info["end_t_s"] + 1e-6

    # Scrub: pause, seek; the charts' rows and the tables follow.
    page.click("#tl-play")
    target = info["start_t_s"] + 5.0
    seek(page, target)
    page.wait_for_function(f"Math.abs(cursor.t - {target}) < 0.05")
    page.wait_for_function(
        f"state.playback.store.tracks.main && state.playback.store.tracks.main.rowAt({target})"
    )
    row = page.evaluate(f"state.playback.store.tracks.main.rowAt({target})")
    page.wait_for_function(
        f"document.getElementById('m-x').textContent === '{row['mean_abs_x_dev_m'] * 100:.2f} cm'"
    )
    _, table = csv_download(page, ["cross_track_mm"])
    times = [float(r["time_s"]) for r in table]
    span = float(page.input_value("#tl-span"))
    assert times and min(times) >= max(info["start_t_s"], target - span) - 1e-6
    assert max(times) <= target + 1e-6
    # The recorded frames are the recording's: compare one with the endpoint's own.
    frames = service.get(
        f"/api/recordings/{recording_id}/frames?from_s={target - 1}&to_s={target}&twin=main"
    )["frames"]
    telemetry = [f for f in frames if f["frame"]["type"] == "telemetry"][-1]
    shown = page.evaluate(
        f"state.playback.store.tracks.main.rowAt({telemetry['time_s']}).cross_track_mm"
    )
    assert shown == pytest.approx(telemetry["frame"]["guidance"]["cross_track_m"] * 1000)
    page.screenshot(path=str(DOCS / "dashboard-playback.png"))

    # A seek past what was loaded: the frames there are fetched, and shown.
    late = info["end_t_s"] - 2.0
    assert page.evaluate("state.playback.to") < late
    seek(page, late)
    page.wait_for_function(
        f"state.playback.store.tracks.main && state.playback.store.tracks.main.t.at(-1) >= {late}"
    )
    page.wait_for_function(f"Math.abs(cursor.t - {late}) < 0.05")

    page.click("#tl-live")
    page.wait_for_function("state.playback === null && cursor.following")
    assert page.console_errors == []


def test_a_new_run_clears_what_the_old_one_showed(service: Service, page: Any) -> None:
    open_dashboard(service, page)
    page.wait_for_function(
        "document.querySelectorAll('#nails tbody tr').length >= 2", timeout=30000
    )
    run = service.get("/api/sim")["run"]
    assert service.http.post("/api/sim/reset", json={}).status_code == 200
    page.wait_for_function(f"state.run === {run + 1}")
    # Whatever the table and the store hold now belongs to the new run.
    page.wait_for_function("live.tracks.main && live.tracks.main.length > 0")
    assert page.evaluate("live.tracks.main.rows.every((r) => r.run === state.run)")
    now = float(page.evaluate(SIM_TIME))
    shown = [float(t) for t in page.locator("#nails tbody td:first-child").all_inner_texts()]
    assert all(t <= now + 0.5 for t in shown), (shown, now)
    assert page.console_errors == []
