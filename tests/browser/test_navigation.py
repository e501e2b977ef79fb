"""The navigation's alarms on the dashboard, in headless Chromium against the real service: a
guide line lost on a floor with nails gone (the banner, the badge, the title, the marks and
the event list, live and in a recording played back), and a fault of the loop."""

from typing import Any

from tests.browser.conftest import DOCS, Service

ALARM_TEXT = "document.getElementById('alarm').textContent"
EVENT_KINDS = "[...document.querySelectorAll('#events tbody tr')].map((r) => r.dataset.kind)"

#: Hands the dashboard's socket listeners every frame through ``window.rewrite`` (when set),
#: and lets a test deliver a frame of its own with ``window.deliver(frame)``.
FRAME_HOOK = """
(() => {
  const Native = window.WebSocket;
  window.sockets = [];
  window.WebSocket = class extends Native {
    constructor(...args) { super(...args); window.sockets.push(this); this.hooked = []; }
    addEventListener(type, listener, options) {
      if (type !== "message") return super.addEventListener(type, listener, options);
      const hooked = (event) => {
        let data = event.data;
        if (window.rewrite && typeof data === "string") data = JSON.stringify(window.rewrite(JSON.parse(data)));
        listener(new MessageEvent("message", { data }));
      };
      this.hooked.push(hooked);
      return super.addEventListener(type, hooked, options);
    }
  };
  window.deliver = (frame) => {
    const socket = window.sockets[window.sockets.length - 1];
    socket.hooked.forEach((h) => h(new MessageEvent("message", { data: JSON.stringify(frame) })));
  };
})();
"""


def open_dashboard(service: Service, page: Any) -> None:
    page.goto(f"{service.base}/")
    page.wait_for_function("document.getElementById('conn').textContent === 'live'")


def test_a_lost_line_cannot_be_missed(line_gap: Service, page: Any) -> None:
    service = line_gap
    recording = service.http.post("/api/recordings")
    assert recording.status_code == 200, recording.text
    recording_id = recording.json()["id"]
    open_dashboard(service, page)
    # Before the gap: the badge is green, no banner.
    page.wait_for_function("document.getElementById('line-main').textContent === 'line locked'")
    assert "line-locked" in (page.get_attribute("#line-main", "class") or "")
    assert page.locator("#alarm").is_hidden()
    assert service.http.post("/api/sim/resume").status_code == 200

    # The third nail gone: the line is lost, the vehicle stopped with the alarm raised.
    page.wait_for_function(
        "document.getElementById('line-main').textContent.startsWith('line lost')",
        timeout=60000,
    )
    assert "line-lost" in (page.get_attribute("#line-main", "class") or "")
    banner = page.locator("#alarm")
    assert banner.is_visible()
    text = banner.inner_text()
    assert "main twin: guide line LOST — stopped, alarm raised" in text
    assert "3 nails missed in a row" in text
    # It stays in view however far down the page is scrolled.
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    page.wait_for_function("window.scrollY > 100")
    top = page.evaluate("document.getElementById('alarm').getBoundingClientRect().top")
    assert 0 <= top < 5
    page.evaluate("window.scrollTo(0, 0)")
    page.wait_for_function("document.title.endsWith('· LINE LOST')")
    assert "%23c53030" in (page.get_attribute("#favicon", "href") or "")  # red
    # The change is a mark on the time axis and a row of the event list, in red.
    page.wait_for_function(f"{EVENT_KINDS}.includes('line')")
    mark = page.evaluate("live.marks.find((m) => m.kind === 'line' && m.text === 'line lost')")
    assert mark["level"] == "alarm" and mark["detail"].startswith("nail missed (3 in a row)")
    row = page.locator("#events tbody tr[data-kind=line]").first
    assert "line lost: nail missed (3 in a row)" in row.inner_text()
    assert "level-alarm" in (row.get_attribute("class") or "")
    # The readout says it too.
    readout = page.locator("#readout tbody tr", has_text="guide line").locator("td").first
    assert readout.inner_text().startswith("lost · stopped, alarm raised · 3 missed in a row")

    # Standing still for the stall time: stalled as well.
    page.wait_for_function(f"{ALARM_TEXT}.includes('STALLED')", timeout=60000)
    assert "main twin: STALLED — no progress along the path" in banner.inner_text()
    page.wait_for_function(f"{EVENT_KINDS}.includes('stall')")
    page.wait_for_function("document.title.endsWith('· LINE LOST, STALLED')")
    page.select_option("#tl-span", "60")  # the whole run, its marks with it
    page.screenshot(path=str(DOCS / "dashboard-line-lost.png"))
    # At a phone's width the banner wraps rather than widening the page.
    page.set_viewport_size({"width": 390, "height": 844})
    page.wait_for_function("document.documentElement.scrollWidth <= 390")
    assert page.locator("#alarm").bounding_box()["width"] <= 390
    page.set_viewport_size({"width": 1500, "height": 1000})

    # Played back, the recording shows the same: the banner says it is the recording's.
    stopped = service.http.post(f"/api/recordings/{recording_id}/stop")
    assert stopped.status_code == 200, stopped.text
    page.evaluate("refreshRecordings()")
    item = page.locator(f"#recordings li[data-id='{recording_id}'][data-state=finished]")
    item.wait_for()
    info = next(r for r in service.get("/api/recordings")["recordings"] if r["id"] == recording_id)
    item.locator("button.rec-open").click()
    page.wait_for_function("state.playback && state.playback.store.tracks.main")
    page.click("#tl-play")  # pause, then go to the end
    page.evaluate(
        """(t) => {
            const seek = document.getElementById("tl-seek");
            seek.value = String(t);
            seek.dispatchEvent(new Event("input", { bubbles: true }));
        }""",
        info["end_t_s"] - 0.2,
    )
    page.wait_for_function(f"{ALARM_TEXT}.includes('in the recording played')", timeout=30000)
    page.wait_for_function("state.playback.store.marks.some((m) => m.kind === 'line')")
    # Back to its start: no alarm there.
    page.evaluate(
        """(t) => {
            const seek = document.getElementById("tl-seek");
            seek.value = String(t);
            seek.dispatchEvent(new Event("input", { bubbles: true }));
        }""",
        info["start_t_s"] + 0.5,
    )
    page.wait_for_function("document.getElementById('alarm').hidden")
    page.click("#tl-live")
    page.wait_for_function("state.playback === null")

    # A new run on the default floor: the alarm goes away.
    assert service.http.put("/api/scenario", json={}).status_code == 200
    page.wait_for_function("document.getElementById('alarm').hidden", timeout=30000)
    page.wait_for_function("document.getElementById('line-main').textContent === 'line locked'")
    assert page.console_errors == []


STANDSTILL_TEXT = "stopped to read the gyro's drift at rest"
GUIDE_LINE_ROW = (
    "[...document.querySelectorAll('#readout tbody tr')]"
    ".find((r) => r.textContent.startsWith('guide line'))"
)
LATEST_T = "live.t1"  # the latest frame's simulated time


def test_switched_on_after_a_conventional_drive_it_stands_still_first(
    service: Service, page: Any
) -> None:
    """The correction off for 10 simulated seconds, then on: the estimate's heading has grown
    too uncertain for the next nail, so the vehicle stops while the gyro's drift is read at
    rest (the readout says so), then drives on."""
    open_dashboard(service, page)
    assert service.http.put("/api/sim/speed", json={"speed": 2.0}).status_code == 200
    page.wait_for_function(f"{LATEST_T} > 1")
    assert service.http.put("/api/mode", json={"mode": "conventional"}).status_code == 200
    switched_off_at = service.get("/api/state")["t_s"]
    page.wait_for_function(f"{LATEST_T} > {switched_off_at + 10.0}", timeout=30000)
    assert service.http.put("/api/mode", json={"mode": "improved"}).status_code == 200
    page.wait_for_function(
        f"{GUIDE_LINE_ROW}.textContent.includes({STANDSTILL_TEXT!r})", timeout=30000
    )
    readout = page.locator("#readout tbody tr", has_text="guide line").locator("td").first
    assert readout.inner_text().startswith(f"degraded · {STANDSTILL_TEXT}")
    # It drives on once the drift is read.
    page.wait_for_function(
        f"!{GUIDE_LINE_ROW}.textContent.includes({STANDSTILL_TEXT!r})", timeout=30000
    )
    assert service.get("/api/state")["navigation"]["line"]["response"] != "standstill"
    assert page.console_errors == []


def test_a_fault_of_the_loop_fills_the_banner(service: Service, page: Any) -> None:
    page.add_init_script(FRAME_HOOK)
    open_dashboard(service, page)
    page.wait_for_function("live.tracks.main && live.tracks.main.length > 10")
    assert page.locator("#alarm").is_hidden()
    # What the service sends when the twin fails: a loop event, then frames in the fault state.
    page.evaluate(
        """() => {
            const now = live.tracks.main.t.at(-1);
            window.rewrite = (f) => (f.type === "telemetry" ? { ...f, state: "fault" } : f);
            window.deliver({ type: "event", id: 0, twin: "main", wall_time: 0, t_s: now, run: state.run,
              kind: "loop", data: { state: "fault", reason: "TwinDivergedError: non-finite pose" } });
        }"""
    )
    page.wait_for_function(f"{ALARM_TEXT}.includes('simulation fault')")
    assert "TwinDivergedError: non-finite pose — reset to recover" in page.inner_text("#alarm")
    page.wait_for_function(f"{EVENT_KINDS}.includes('loop')")
    row = page.locator("#events tbody tr[data-kind=loop]").first
    assert "fault: TwinDivergedError" in row.inner_text()
    page.wait_for_function("document.title === 'agv-twin — fault'")
    # Recovered: the banner goes.
    page.evaluate(
        """() => {
            window.rewrite = null;
            window.deliver({ type: "event", id: 0, twin: "main", wall_time: 0,
              t_s: live.tracks.main.t.at(-1), run: state.run, kind: "loop",
              data: { state: "recovered", after: "TwinDivergedError: non-finite pose" } });
        }"""
    )
    page.wait_for_function("document.getElementById('alarm').hidden")
    page.wait_for_function("document.title === 'agv-twin — running'")
    assert page.console_errors == []
