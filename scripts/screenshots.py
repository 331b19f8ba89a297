"""README screenshots of the 3D console and the dashboard, taken with headless chromium into docs/img/."""
from __future__ import annotations

import argparse
import logging
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-gl=swiftshader", "--enable-unsafe-swiftshader",
                 "--disable-background-networking"]  # fmt: skip
log = logging.getLogger("screenshots")


def _scene_shows_everything(console) -> bool:
    """The caption's promise, checked on the scene's handles: ball in flight with its estimate and ellipsoids,
    predicted trajectory, hit plane and planned base pose."""
    sc = console.scene
    x_ball = float(sc.estimate.position[0])
    return (sc.estimate.position[2] > -50 and 3.0 < x_ball < 7.5  # near enough for its ellipsoids to read and sc.ellipsoids[1].position[2] > -50 and len(sc.trajectory.points) > 5
            and sc.hit_plane.visible and float(sc.footprint.points.reshape(-1, 3)[:, 2].min()) > -50)  # fmt: skip


SHOT_CAMERA = ((-2.0, -2.4, 2.1), (4.0, 0.3, 0.9))  # (position, look-at) [m]: behind the robot, down the ball's path


def _close_toasts(page, PlaywrightError) -> None:
    """Headless chromium renders WebGL in software, and viser says so in a toast (at any time): hide them all."""
    try:
        page.add_style_tag(content=".mantine-Notifications-root, .mantine-Notification-root {display: none !important}")
    except PlaywrightError:
        pass
    time.sleep(0.5)


def _frame_the_play(console) -> None:
    """Every connected client's camera on the robot and the ball's last metres (closer than the default view)."""
    position, look_at = SHOT_CAMERA
    for client in console.server.get_clients().values():
        client.camera.position = position
        client.camera.look_at = look_at


def _wait(predicate, timeout_s: float, poll_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(poll_s)
    return False


def main(*, out_dir: Path = ROOT / "docs" / "img", chromium: str = "/usr/bin/chromium", runtime: str = "sim",
         settle_s: float = 1.2, tries: int = 4) -> int:  # fmt: skip
    """Start the stack; launch standard balls until one is in flight with estimate, ellipsoids, trajectory, hit plane
    and plan on screen, pause there, capture the console; then the outcome label and the dashboard after a few balls."""
    sys.path.insert(0, str(ROOT))
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import sync_playwright

    from cyboracket_console.runtime import commands as cmd
    from tests.console_stack import console_stack

    out_dir.mkdir(parents=True, exist_ok=True)
    with console_stack(Path(tempfile.mkdtemp()), runtime_kind=runtime, perception="noisy") as (rt, console, api, curl):
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.goto(curl, wait_until="domcontentloaded")
            page.get_by_role("button", name="Launch", exact=True).wait_for(timeout=120_000)
            time.sleep(3.0)  # meshes streamed and drawn
            _close_toasts(page, PlaywrightError)
            _frame_the_play(console)
            for attempt in range(tries):
                trials = rt.snapshot().stats.trials
                rt.submit(cmd.Launch(preset="standard"))
                shown = _wait(lambda: _scene_shows_everything(console) or rt.snapshot().stats.trials > trials, 60.0)
                if shown and _scene_shows_everything(console):
                    rt.submit(cmd.Pause())  # freeze the ball in flight while the software renderer catches up
                    _wait(lambda: rt.snapshot().state.value == "paused", 10.0)
                    seq = rt.snapshot().seq
                    _wait(lambda: console.scene.last_seq is not None and console.scene.last_seq >= seq, 10.0)
                    break
                log.info("try %d: the ball ended before the scene showed everything; launching another", attempt + 1)
                _wait(lambda: rt.snapshot().stats.trials > trials, 30.0)
            else:
                log.error("no ball showed estimate, ellipsoids, trajectory, hit plane and plan in %d tries", tries)
                return 1
            time.sleep(settle_s)
            _close_toasts(page, PlaywrightError)
            page.screenshot(path=str(out_dir / "console.png"), timeout=120_000)
            log.info("wrote %s", out_dir / "console.png")
            trials = rt.snapshot().stats.trials
            rt.submit(cmd.Resume())
            if _wait(lambda: console.scene.outcome_label.visible and rt.snapshot().stats.trials > trials, 60.0):
                time.sleep(settle_s)
                _close_toasts(page, PlaywrightError)
                page.screenshot(path=str(out_dir / "console_outcome.png"), timeout=120_000)
                log.info("wrote %s", out_dir / "console_outcome.png")
            rt.submit(cmd.Launch(preset="standard", count=3, interval_s=2.0))
            dash = browser.new_page(viewport={"width": 1400, "height": 820})
            dash.goto(f"{api}/dashboard")
            time.sleep(8.0)
            dash.screenshot(path=str(out_dir / "dashboard.png"), timeout=120_000)
            log.info("wrote %s", out_dir / "dashboard.png")
            browser.close()
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out-dir", type=Path, default=ROOT / "docs" / "img")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    parser.add_argument("--runtime", choices=("sim", "fake"), default="sim", help="real runtime on the simulation, or the test fake")
    parser.add_argument("--settle-s", type=float, default=1.2, help="seconds after the launch before the console shot")
    a = parser.parse_args()
    sys.exit(main(out_dir=a.out_dir, chromium=a.chromium, runtime=a.runtime, settle_s=a.settle_s))
