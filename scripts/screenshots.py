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


def main(*, out_dir: Path = ROOT / "docs" / "img", chromium: str = "/usr/bin/chromium", runtime: str = "sim",
         settle_s: float = 1.2) -> int:  # fmt: skip
    """Start the stack, launch a ball, capture the console mid-flight and the dashboard after a few balls."""
    sys.path.insert(0, str(ROOT))
    from playwright.sync_api import Error as PlaywrightError
    from playwright.sync_api import sync_playwright

    from cyboracket_console.runtime import commands as cmd
    from tests.console_stack import console_stack

    out_dir.mkdir(parents=True, exist_ok=True)
    with console_stack(Path(tempfile.mkdtemp()), runtime_kind=runtime, perception="noisy") as (rt, console, api, curl):
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 900})
            page.goto(curl, wait_until="domcontentloaded")
            page.get_by_role("button", name="Launch", exact=True).wait_for(timeout=60_000)
            time.sleep(3.0)  # meshes streamed and drawn
            # Headless chromium renders WebGL in software, and viser says so in a toast: close it.
            for close in page.locator(".mantine-Notification-closeButton").all():
                try:
                    close.click(timeout=2_000)
                except PlaywrightError:  # the toast closed itself meanwhile
                    pass
            rt.submit(cmd.Launch(preset="easy"))
            time.sleep(settle_s)  # the ball in flight: estimate, ellipsoids, prediction on screen
            page.screenshot(path=str(out_dir / "console.png"), timeout=60_000)
            log.info("wrote %s", out_dir / "console.png")
            rt.submit(cmd.Launch(preset="easy", count=3, interval_s=2.0))
            dash = browser.new_page(viewport={"width": 1400, "height": 820})
            dash.goto(f"{api}/dashboard")
            time.sleep(8.0)
            dash.screenshot(path=str(out_dir / "dashboard.png"), timeout=60_000)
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
