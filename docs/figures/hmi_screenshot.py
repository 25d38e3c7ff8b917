"""Take docs/hmi.md's screenshot: the operator's page mid-move, in Debian's headless chromium.

A daemon streaming in real time on the in-process plant (config.yaml), `cfstream hmi` beside
it with a throw-away password, and the page logged in; examples/jobs/trolley-4m.yaml is
submitted from the page and the shot taken at about 60 % of the move. The daemon and the HMI
are started by the tests' own harnesses (tests/daemon_support.py, tests/hmi_support.py).

    .venv/bin/python docs/figures/hmi_screenshot.py     # writes hmi.png

Needs chromium (/usr/bin/chromium) and Playwright (the [test] extra).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests"))

from daemon_support import DaemonProcess  # noqa: E402  (the tests' folder, added above)
from hmi_support import PASSWORD, HmiProcess, launch_chromium, sync_playwright  # noqa: E402

OUT = Path(__file__).resolve().parent / "hmi.png"
JOB = ROOT / "examples" / "jobs" / "trolley-4m.yaml"
#: the share of the move done when the shot is taken
AT_PROGRESS = 0.6


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="cfstream-shot-") as where:
        root = Path(where)
        daemon = DaemonProcess(root, speed="realtime").start()
        hmi = HmiProcess(root, daemon.state_dir).start()
        try:
            with sync_playwright() as playwright:
                browser = launch_chromium(playwright)
                page = browser.new_page()
                page.set_viewport_size({"width": 1280, "height": 900})
                page.goto(hmi.url)
                page.wait_for_selector("#link[data-connected=true]", timeout=30_000)
                page.fill("#password", PASSWORD)
                page.press("#password", "Enter")
                page.wait_for_selector("#stop:enabled")
                page.set_input_files("#job-file", str(JOB))
                page.click("#submit")
                page.click("#confirm-yes")
                page.wait_for_function(
                    "() => Number(document.getElementById('progress').dataset.progress) >= "
                    f"{AT_PROGRESS}", timeout=60_000)
                page.screenshot(path=str(OUT), full_page=True)
                browser.close()
        finally:
            hmi.close()
            daemon.close()
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
