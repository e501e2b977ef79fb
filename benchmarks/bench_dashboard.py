"""The dashboard's chart redraw rate in headless Chromium (software WebGL), over minutes.

Starts ``agv-twin serve`` with its viser scene on free ports, opens the dashboard in Debian's
Chromium (``--disable-gpu``: the scene renders with software WebGL, as on the review machine)
and counts the charts' repaints: every ``clearRect`` on a chart canvas (``canvas[id^=chart-]``)
is one, so the figure does not depend on how the dashboard schedules its drawing. It prints
the repaints per second per chart over a window at the start and after ``--minutes``, and how
many telemetry frames per second the page received (the charts cannot redraw more often than
new data arrives: 50 frames a second), and the machine's load average (other work on the
CPUs slows the page as much as anything in it), for each placement of the 3-D scene:

- ``embedded``: the scene in the dashboard's own page (its iframe loaded, ``?scene=embed``);
- ``window``: the scene in a second page of the same browser (the dashboard's link);
- ``none``: no scene at all.

Prints the figures; asserts nothing. ``python benchmarks/bench_dashboard.py --help``.
"""

import argparse
import os
from pathlib import Path
from typing import Any

from service import free_port, service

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
PLACEMENTS = ("embedded", "window", "none")

#: Counts the repaints of chart canvases and the telemetry frames received, from page load on.
COUNTERS = """
(() => {
  const stats = { repaints: 0, frames: 0 };
  window.__bench = stats;
  const clear = CanvasRenderingContext2D.prototype.clearRect;
  CanvasRenderingContext2D.prototype.clearRect = function (...args) {
    if (this.canvas && this.canvas.id && this.canvas.id.startsWith("chart-")) stats.repaints++;
    return clear.apply(this, args);
  };
  const Native = window.WebSocket;
  window.WebSocket = class extends Native {
    constructor(...args) {
      super(...args);
      this.addEventListener("message", (m) => {
        if (typeof m.data === "string" && m.data.includes('"type":"telemetry"')) stats.frames++;
      });
    }
  };
})();
"""


def sample(page: Any, seconds: float) -> tuple[float, float]:
    """Repaints per chart per second and telemetry frames per second, over ``seconds``."""
    charts = page.evaluate("document.querySelectorAll('canvas[id^=chart-]').length") or 1
    first = page.evaluate("({...window.__bench, t: performance.now()})")
    page.wait_for_timeout(seconds * 1000)
    last = page.evaluate("({...window.__bench, t: performance.now()})")
    wall = (last["t"] - first["t"]) / 1000.0
    repaints = (last["repaints"] - first["repaints"]) / charts / wall
    frames = (last["frames"] - first["frames"]) / wall
    return repaints, frames


def run(placement: str, base: str, viser_url: str, minutes: float, window_s: float) -> None:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1500, "height": 1000})
            context.add_init_script(COUNTERS)
            page = context.new_page()
            query = {"embedded": "?scene=embed", "window": "?scene=link", "none": "?scene=off"}
            page.goto(f"{base}/{query[placement]}")
            page.wait_for_function("document.getElementById('conn').textContent === 'live'")
            scene_page = None
            if placement == "embedded":
                embed = page.locator("#scene-embed")
                if embed.count() and embed.is_visible():
                    embed.click()
                page.wait_for_function(
                    "document.getElementById('viser') && document.getElementById('viser').src"
                )
            elif placement == "window":
                scene_page = context.new_page()
                scene_page.goto(viser_url)
                page.bring_to_front()
            else:
                page.evaluate(
                    "(() => { const f = document.getElementById('viser');"
                    " if (f) { f.removeAttribute('src'); f.remove(); } })()"
                )
            page.wait_for_timeout(3000)
            start = sample(page, window_s)
            remaining = minutes * 60.0 - 3.0 - window_s
            if remaining > 0:
                page.wait_for_timeout(remaining * 1000)
            end = sample(page, window_s)
            load = os.getloadavg()[0]
            print(
                f"{placement:>9}: start {start[0]:5.1f} redraws/s ({start[1]:4.1f} frames/s)"
                f"   after {minutes:g} min {end[0]:5.1f} redraws/s ({end[1]:4.1f} frames/s)"
                f"   load average {load:.1f} on {os.cpu_count()} CPUs",
                flush=True,
            )
            if scene_page is not None:
                scene_page.close()
            context.close()
        finally:
            browser.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=2.0, help="when to measure (default 2)")
    parser.add_argument("--window", type=float, default=10.0, help="seconds per sample")
    parser.add_argument("--speed", type=float, default=4.0, help="the twin's speed factor")
    parser.add_argument(
        "--static",
        type=Path,
        default=None,
        help="serve this dashboard folder instead (to compare with another version's static/)",
    )
    parser.add_argument(
        "--placement",
        choices=(*PLACEMENTS, "all"),
        default="all",
        help="where the 3-D scene is (default: each in turn)",
    )
    args = parser.parse_args()
    viser_port = free_port()
    serve_args = ["--viser-port", str(viser_port), "--speed", str(args.speed)]
    serve_args += ["--log-level", "warning"]
    env = {} if args.static is None else {"AGV_TWIN_STATIC_DIR": str(args.static.resolve())}
    with service(serve_args, env=env, startup_s=60.0) as served:
        print(
            f"dashboard redraws per chart per second, Chromium {CHROMIUM} with software WebGL,"
            f" speed ×{args.speed:g}, {args.window:g} s windows",
            flush=True,
        )
        placements = PLACEMENTS if args.placement == "all" else (args.placement,)
        for placement in placements:
            run(
                placement,
                served.base,
                f"http://127.0.0.1:{viser_port}/",
                args.minutes,
                args.window,
            )


if __name__ == "__main__":
    main()
