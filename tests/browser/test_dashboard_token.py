"""The dashboard's token prompt, in Debian's Chromium, against a server that needs a token
(a server of its own: the session's service runs without one)."""

import shutil

import httpx
import pytest

from tests.browser.conftest import CHROMIUM, CHROMIUM_ARGS
from tests.server.conftest import wait_for
from tests.server.procs import serve

TOKEN = "dashboard-token-1"


@pytest.mark.skipif(shutil.which(CHROMIUM) is None, reason=f"no browser at {CHROMIUM}")
def test_the_dashboard_asks_for_the_token_on_a_401_and_keeps_it() -> None:
    from playwright.sync_api import sync_playwright

    args = ["--no-scene", "--log-level", "warning"]
    with (
        serve(args, env={"AGV_TWIN_TOKEN": TOKEN}) as served,
        sync_playwright() as playwright,
    ):
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page()
            page.goto(f"{served.base}/")
            page.wait_for_function(
                "document.getElementById('loop-state').textContent === 'running'"
            )
            assert page.locator("#token-box").is_hidden()

            def paused() -> bool:
                value: bool = httpx.get(f"{served.base}/api/sim").json()["paused"]
                return value

            page.click("#btn-pause")
            page.wait_for_selector("#token-box", state="visible")
            assert "401" in (page.locator("#error-text").text_content() or "")
            assert not paused()  # refused: nothing changed
            page.fill("#token-input", TOKEN)
            page.click("#token-save")
            wait_for(paused, what="the pause, retried with the token")
            assert page.evaluate("sessionStorage.getItem('agv-twin-token')") == TOKEN
            assert page.locator("#token-box").is_hidden()
            page.click("#btn-resume")  # the kept token: no new prompt
            wait_for(lambda: not paused(), what="the resume")
            assert page.locator("#token-box").is_hidden()
        finally:
            browser.close()
