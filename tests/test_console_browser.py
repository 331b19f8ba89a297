"""Headless-browser test of the 3D console and the dashboard: Launch, see estimate and plan, tune a slider, review and back to live."""
from __future__ import annotations

import json
import time
import urllib.request
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking"]  # fmt: skip

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="needs /usr/bin/chromium (apt install chromium)"),
]


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as r:
        return json.load(r)


@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    from tests.console_stack import console_stack

    with console_stack(tmp_path_factory.mktemp("browser"), runtime_kind="fake") as s:
        yield s


def test_launch_shows_estimate_and_plan_and_slider_tunes(browser, stack, tmp_path):
    runtime, console, api_url, console_url = stack
    page = browser.new_page(viewport={"width": 900, "height": 560})
    page.goto(console_url, wait_until="domcontentloaded")
    launch = page.get_by_role("button", name="Launch", exact=True)
    launch.wait_for(timeout=120_000)  # bounded, generous: the GUI arrives slowly on a loaded 2-core VM
    n_before = len(runtime.submitted)
    t_start = time.perf_counter()
    launch.click(timeout=120_000, no_wait_after=True)
    deadline = time.time() + 60
    state = _get(f"{api_url}/api/state")
    while not (state["ball"] and state["ball"]["p_world"] and state["plan"] and state["plan"]["valid"]):
        assert time.time() < deadline, f"no estimate and plan 60 s after Launch: {state['ball']} {state['plan']}"
        time.sleep(0.1)
        state = _get(f"{api_url}/api/state")
    print(f"estimate and plan {time.perf_counter() - t_start:.1f} s after Launch")
    assert any(type(c).__name__ == "Launch" for c in runtime.submitted[n_before:])
    # the console drew them: the estimate marker and the planned contact leave their hidden spot below the floor
    deadline = time.time() + 30
    while not (console.scene.estimate.position[2] > -50 and console.scene.hit_marker.position[2] > -50):
        assert time.time() < deadline, "the console never drew the estimate and the plan"
        time.sleep(0.02)

    # move the hit-height slider with the keyboard; the runtime's parameter follows, seen through the API
    page.get_by_text("Parameters", exact=True).click(timeout=120_000, no_wait_after=True)
    thumb = page.locator("xpath=//*[normalize-space(text())='hit height z0 [m]']"
                         "/ancestor::*[.//*[@role='slider']][1]//*[@role='slider']").first  # fmt: skip
    thumb.wait_for(timeout=120_000)
    before = _get(f"{api_url}/api/params")["values"]["hit_height"]
    thumb.focus()
    for _ in range(5):
        page.keyboard.press("ArrowRight")
    deadline = time.time() + 60
    after = before
    while abs(after - (before + 0.05)) > 1e-6 and time.time() < deadline:
        time.sleep(0.1)
        after = _get(f"{api_url}/api/params")["values"]["hit_height"]
    assert after == pytest.approx(before + 0.05, abs=1e-6)
    print(f"slider applied {time.perf_counter() - t_start:.1f} s after Launch")
    page.screenshot(path=str(tmp_path / "console.png"), timeout=30_000)
    print(f"screenshot done {time.perf_counter() - t_start:.1f} s after Launch")
    assert (tmp_path / "console.png").stat().st_size > 10_000
    page.close()


def test_dashboard_receives_telemetry(browser, stack, tmp_path):
    runtime, console, api_url, console_url = stack
    page = browser.new_page(viewport={"width": 1280, "height": 800})
    page.goto(f"{api_url}/dashboard")
    page.wait_for_function("window.cyboracketDashboard && window.cyboracketDashboard.frames > 20", timeout=15_000)
    assert page.get_by_text("live", exact=True).is_visible()
    link = page.get_by_role("link", name="Open the 3D console →")
    assert link.get_attribute("href") == console_url
    last = page.evaluate("window.cyboracketDashboard.last")
    assert last["state"] == runtime.snapshot().state.value and "lat_med" in last
    # The Mahalanobis plot: each measurement once, accepted ones (series 0) below the gate, gated ones apart.
    from cyboracket_console.runtime import commands as C

    runtime.submit(C.Start())
    runtime.submit(C.Launch())
    page.wait_for_function("window.cyboracketDashboard.plots.d2.series[1].t.length >= 2", timeout=20_000)
    accepted, gated = page.evaluate("window.cyboracketDashboard.plots.d2.series.map((s) => [s.t, s.y])")
    assert len(accepted[0]) > 10 * len(gated[0]) / 2
    assert max(accepted[1]) < 13.93 < min(gated[1])
    times = accepted[0] + gated[0]
    assert len(set(times)) == len(times)
    page.screenshot(path=str(tmp_path / "dashboard.png"))
    page.close()


def test_review_mode_shows_a_banner_and_back_to_live_ends_it(browser, stack, tmp_path):
    """#19: after Load session the scene drew the recording with nothing saying so and no way back."""
    import mujoco
    import numpy as np

    from cyboracket_console.runtime import commands as cmd
    from tests.test_viser_scene import _record_session

    runtime, console, api_url, console_url = stack
    runtime.submit(cmd.Pause())  # a live swing would end review by itself (tested without a browser)
    deadline = time.time() + 20
    while runtime.snapshot().state.value != "paused":
        assert time.time() < deadline, "the session never paused"
        time.sleep(0.05)
    sessions = Path(console.config.sessions_dir)
    sessions.mkdir(parents=True, exist_ok=True)
    _record_session(sessions / "review_me.mcap")

    page = browser.new_page(viewport={"width": 1200, "height": 900})
    page.goto(console_url, wait_until="domcontentloaded")
    page.get_by_role("button", name="Launch", exact=True).wait_for(timeout=60_000)  # the GUI has arrived
    page.get_by_text("Review", exact=True).first.click(timeout=120_000, no_wait_after=True)
    page.get_by_role("button", name="Refresh list").click(timeout=120_000, no_wait_after=True)  # waits are generous:
    # on the loaded 2-core VM the folder takes tens of seconds to open (the old Launch test times out there too)
    deadline = time.time() + 30
    while console.review_panel.session.value != "review_me.mcap":
        assert time.time() < deadline, f"the session list never showed the recording: {console.review_panel.session.options}"
        time.sleep(0.1)
    page.get_by_role("button", name="Load session").click(timeout=120_000, no_wait_after=True)
    banner = page.get_by_text("REVIEW MODE")
    banner.wait_for(state="visible", timeout=120_000)
    assert console.review_panel.active and "review_me.mcap" in console.review_panel.banner.content

    page.get_by_role("button", name="Back to live").click(timeout=120_000, no_wait_after=True)
    banner.wait_for(state="hidden", timeout=120_000)
    assert not console.review_panel.active and console.review_panel.last_exit_reason == "operator"
    layer = console.scene.robot
    pelvis = mujoco.mj_name2id(layer.model, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    live = runtime.snapshot().robot.T_world_pelvis[:3, 3]
    deadline = time.time() + 10
    while not np.allclose(layer.data.xpos[pelvis], live, atol=1e-6):
        assert time.time() < deadline, f"the scene still draws {layer.data.xpos[pelvis]}, live pelvis {live}"
        time.sleep(0.05)
    page.close()
    runtime.submit(cmd.Resume())


def test_a_launch_produces_a_visible_outcome_label(browser, stack):
    """#19: nothing said what happened to the last ball; now a label where it ended and the recent-balls list."""
    runtime, console, api_url, console_url = stack
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(console_url, wait_until="domcontentloaded")
    launch = page.get_by_role("button", name="Launch", exact=True)
    launch.wait_for(timeout=60_000)
    trials_before = runtime.snapshot().stats.trials
    launch.click(timeout=120_000, no_wait_after=True)
    deadline = time.time() + 60  # the fake ball flies a few seconds of (real-time) simulated time
    while runtime.snapshot().stats.trials <= trials_before:
        assert time.time() < deadline, "the launched ball never ended"
        time.sleep(0.1)
    outcome = runtime.snapshot().stats.last_outcome
    word = {"return": "return", "late": "late"}[outcome["outcome"]]
    # the scene's label: shown, saying the outcome, above the court
    deadline = time.time() + 30
    label = console.scene.outcome_label
    while not (label.visible and label.text.startswith(word)):
        assert time.time() < deadline, f"no outcome label: visible={label.visible} text={label.text!r}"
        time.sleep(0.05)
    assert label.position[2] > 0.0
    # the browser shows the ball in the recent-balls list with its outcome and why
    row = page.locator("xpath=//td[normalize-space(.)='" + word + "']").first
    row.wait_for(state="visible", timeout=120_000)
    page.close()


def test_what_if_panel_produces_a_per_ball_comparison(browser, stack):
    """#19: "what would this slider have done on the last balls?" from the console, in a separate process."""
    from tests.test_whatif import write_ballistic_session

    runtime, console, api_url, console_url = stack
    sessions = Path(console.config.sessions_dir)
    sessions.mkdir(parents=True, exist_ok=True)
    write_ballistic_session(sessions / "whatif_ball.mcap")  # sorts first in the (newest-first) list
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(console_url, wait_until="domcontentloaded")
    page.get_by_role("button", name="Launch", exact=True).wait_for(timeout=60_000)
    page.get_by_text("What if", exact=True).first.click(timeout=120_000, no_wait_after=True)
    page.get_by_role("button", name="Refresh sessions").click(timeout=120_000, no_wait_after=True)
    deadline = time.time() + 60
    while console.whatif_panel.session.value != "whatif_ball.mcap":
        assert time.time() < deadline, f"the what-if list never showed the session: {console.whatif_panel.session.options}"
        time.sleep(0.1)
    page.get_by_role("button", name="Run what-if").click(timeout=120_000, no_wait_after=True)
    page.get_by_text("Replayed the measurements").wait_for(state="visible", timeout=240_000)
    report = console.whatif_panel.last_report
    assert report is not None and len(report["balls"]) == 1 and report["changes"] == {"hit_height": 1.0}
    # one row per ball in the browser: ball 0, its recorded outcome, and what the changed planner would have sent
    page.locator("xpath=//tr[td[1][normalize-space(.)='0'] and td[2][normalize-space(.)='late']]").first.wait_for(
        state="visible", timeout=60_000)
    page.close()
