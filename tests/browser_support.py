"""One way to drive the operator's page in either real browser, so each browser test is written
once and run in both: Debian's chromium through Playwright, and Debian's firefox-esr through
Marionette. Holds no tests.

Why Marionette for Firefox: Playwright's Firefox is a patched build it downloads, and Selenium
needs geckodriver, which Debian does not package and which would be downloaded too; this
machine and CI reach package registries only. Firefox speaks Marionette itself (geckodriver is
a translator in front of it), and ``marionette_driver`` is Mozilla's own Python client for it,
released with Firefox and used by Firefox's own test harnesses: it starts the browser with a
fresh profile and drives it from pytest like the chromium tests. The alternatives weighed: no
maintained Python WebDriver BiDi client is published (one single-author package), the one
geckodriver wheel holds a Windows binary only, and puppeteer-core (Firefox over BiDi) would add
a node toolchain to the tests, whose current release needs a newer node than Debian ships.

:func:`open_page` yields a :class:`BrowserPage` for ``"chromium"`` or ``"firefox"``. Where
the browser or its driver is missing it skips, saying why, unless
``CFSTREAM_REQUIRE_BROWSER=1`` (set by .ci/run) makes that a failure (hmi_support.unavailable).
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import tempfile
import urllib.parse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from daemon_support import wait_until
from hmi_support import launch_chromium, sync_playwright, unavailable

FIREFOX = "/usr/bin/firefox-esr"
BROWSERS = ("chromium", "firefox")
#: Firefox's own preferences for a test profile: downloads saved to a folder without asking
FIREFOX_DOWNLOAD_PREFS = {"browser.download.folderList": 2,
                          "browser.download.useDownloadDir": True,
                          "browser.download.always_ask_before_handling_new_types": False}


def png_size(png: bytes) -> tuple[int, int]:
    """A PNG's width and height (its IHDR chunk), in pixels."""
    assert png[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    width, height = struct.unpack(">II", png[16:24])
    return int(width), int(height)


class BrowserPage:
    """A page in a real browser, by CSS selectors and JavaScript expressions; the helpers
    shared by both browsers are written here once, on each browser's primitives."""

    name = ""

    def goto(self, url: str) -> None:
        raise NotImplementedError

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript ``expression`` in the page (JSON-like)."""
        raise NotImplementedError

    def wait_for(self, expression: str, timeout: float = 30.0) -> None:
        """Wait until ``expression`` is truthy in the page; fails after ``timeout`` s."""
        raise NotImplementedError

    def click(self, selector: str) -> None:
        """A real click (the driver's own: it fails on a hidden or covered element)."""
        raise NotImplementedError

    def type_enter(self, selector: str, text: str) -> None:
        """Type ``text`` into a field, then press Enter."""
        raise NotImplementedError

    def upload(self, selector: str, path: Path) -> None:
        """Choose ``path`` in a file input."""
        raise NotImplementedError

    def set_viewport(self, width: int, height: int) -> None:
        """Make the page's viewport (CSS pixels) ``width`` x ``height``."""
        raise NotImplementedError

    def screenshot(self, path: Path) -> bytes:
        """A PNG of the whole page (written to ``path`` too)."""
        raise NotImplementedError

    def download(self, selector: str, folder: Path) -> Path:
        """Click a download link; the downloaded file."""
        raise NotImplementedError

    def problems(self) -> list[str]:
        """The page's uncaught script errors and Content-Security-Policy violations so far."""
        raise NotImplementedError

    # -- shared helpers -------------------------------------------------------------------

    def element(self, selector: str) -> str:
        """A JavaScript expression for the element ``selector`` names."""
        return f"document.querySelector({json.dumps(selector)})"

    def text(self, selector: str) -> str:
        return str(self.evaluate(f"{self.element(selector)}.textContent"))

    def exists(self, selector: str) -> bool:
        return bool(self.evaluate(f"{self.element(selector)} !== null"))

    def disabled(self, selector: str) -> bool:
        return bool(self.evaluate(f"{self.element(selector)}.disabled"))

    def visible(self, selector: str) -> bool:
        return bool(self.evaluate(f"{self.element(selector)}.getClientRects().length > 0"))

    def number(self, selector: str, data: str) -> float:
        """The number in an element's ``data-*`` attribute (0 when empty)."""
        value = self.evaluate(f"{self.element(selector)}.dataset.{data}")
        return float(value) if value else 0.0

    def wait_for_text(self, selector: str, part: str, timeout: float = 30.0) -> None:
        self.wait_for(f"{self.element(selector)}.textContent.includes({json.dumps(part)})",
                      timeout)


class PlaywrightPage(BrowserPage):
    """Chromium, through Playwright's sync API."""

    name = "chromium"

    def __init__(self, page: Any) -> None:
        self.page = page
        self._problems: list[str] = []
        page.on("pageerror", lambda error: self._problems.append(str(error)))
        page.on("console", lambda m: self._problems.append(m.text)
                if "Content Security" in m.text else None)

    def goto(self, url: str) -> None:
        self.page.goto(url)

    def evaluate(self, expression: str) -> Any:
        return self.page.evaluate(f"() => ({expression})")

    def wait_for(self, expression: str, timeout: float = 30.0) -> None:
        self.page.wait_for_function(f"() => ({expression})", timeout=timeout * 1000)

    def click(self, selector: str) -> None:
        self.page.click(selector)

    def type_enter(self, selector: str, text: str) -> None:
        self.page.fill(selector, text)
        self.page.press(selector, "Enter")

    def upload(self, selector: str, path: Path) -> None:
        self.page.set_input_files(selector, str(path))

    def set_viewport(self, width: int, height: int) -> None:
        self.page.set_viewport_size({"width": width, "height": height})

    def screenshot(self, path: Path) -> bytes:
        return bytes(self.page.screenshot(path=str(path), full_page=True))

    def download(self, selector: str, folder: Path) -> Path:
        with self.page.expect_download() as download:
            self.page.click(selector)
        target = folder / download.value.suggested_filename
        download.value.save_as(str(target))
        return target

    def problems(self) -> list[str]:
        return list(self._problems)


class MarionettePage(BrowserPage):
    """Firefox, through Mozilla's marionette_driver; ``downloads`` is the profile's download
    folder."""

    name = "firefox"

    def __init__(self, client: Any, downloads: Path) -> None:
        from marionette_driver.by import By
        from marionette_driver.keys import Keys
        self.client = client
        self.downloads = downloads
        self.origin = ""  # of the page last opened
        self._by, self._enter = By.CSS_SELECTOR, Keys.ENTER

    def goto(self, url: str) -> None:
        parts = urllib.parse.urlsplit(url)
        self.origin = f"{parts.scheme}://{parts.netloc}/"
        self.client.navigate(url)

    def evaluate(self, expression: str) -> Any:
        return self.client.execute_script(f"return ({expression});")

    def wait_for(self, expression: str, timeout: float = 30.0) -> None:
        from marionette_driver.wait import Wait
        Wait(self.client, timeout=timeout, interval=0.1).until(
            lambda _: self.evaluate(expression), message=f"waiting for {expression}")

    def click(self, selector: str) -> None:
        self.client.find_element(self._by, selector).click()

    def type_enter(self, selector: str, text: str) -> None:
        field = self.client.find_element(self._by, selector)
        field.clear()
        field.send_keys(text + self._enter)

    def upload(self, selector: str, path: Path) -> None:
        self.client.find_element(self._by, selector).send_keys(str(path))

    def set_viewport(self, width: int, height: int) -> None:
        # Marionette sizes the window; the browser's own frame is the difference
        frame_w, frame_h = self.evaluate("[outerWidth - innerWidth, outerHeight - innerHeight]")
        self.client.set_window_rect(width=width + frame_w, height=height + frame_h)
        wait_until(lambda: self.evaluate("[innerWidth, innerHeight]") == [width, height], 10,
                   f"a {width}x{height} viewport in firefox")

    def screenshot(self, path: Path) -> bytes:
        png = self.client.screenshot(full=True, format="binary")
        path.write_bytes(png)
        return bytes(png)

    def download(self, selector: str, folder: Path) -> Path:
        before = set(self.downloads.iterdir())
        self.click(selector)

        def saved() -> list[Path]:  # a download in progress has a .part beside it
            new = set(self.downloads.iterdir()) - before
            return [] if any(p.suffix == ".part" for p in new) else sorted(new)
        wait_until(lambda: saved() != [], 30, "the download in firefox")
        return Path(shutil.copy(saved()[0], folder))

    def problems(self) -> list[str]:
        # Firefox's console service holds the script errors and CSP reports of every page;
        # read in the browser's own (chrome) context, those of this page's origin
        with self.client.using_context("chrome"):
            return list(self.client.execute_script(
                """const [origin] = arguments;
                return Services.console.getMessageArray()
                  .filter((m) => m instanceof Ci.nsIScriptError
                    && m.sourceName.startsWith(origin)
                    && (m.category.startsWith("CSP") || !(m.flags & Ci.nsIScriptError.warningFlag)))
                  .map((m) => m.errorMessage);""", script_args=[self.origin]))


@contextmanager
def _chromium() -> Iterator[BrowserPage]:
    with sync_playwright() as playwright:
        context = launch_chromium(playwright)
        try:
            yield PlaywrightPage(context.new_page())
        finally:
            context.close()


@contextmanager
def _firefox(log: Path) -> Iterator[BrowserPage]:
    if not os.access(FIREFOX, os.X_OK):
        unavailable(f"{FIREFOX} is not installed (apt-get install firefox-esr)")
    try:
        from marionette_driver.marionette import Marionette
    except ImportError:
        unavailable("marionette_driver is not installed (pip install marionette-driver)")
        raise
    downloads = Path(tempfile.mkdtemp(prefix="cfstream-firefox-downloads-"))
    client = None
    try:
        # port 0: a free port; headless; a fresh temporary profile, removed by cleanup()
        prefs = {**FIREFOX_DOWNLOAD_PREFS, "browser.download.dir": str(downloads)}
        client = Marionette(bin=FIREFOX, port=0, headless=True, gecko_log=str(log),
                            startup_timeout=60, prefs=prefs)
        client.start_session()
    except Exception as exc:  # a browser that does not start: skipped (or failed in CI)
        if client is not None:
            _close(client)
        shutil.rmtree(downloads, ignore_errors=True)
        unavailable(f"firefox does not start: {str(exc).splitlines()[0]}")
        raise
    try:
        yield MarionettePage(client, downloads)
    finally:
        _close(client)
        shutil.rmtree(downloads, ignore_errors=True)


def _close(client: Any) -> None:
    """End Firefox and remove its profile."""
    client.cleanup()
    # cleanup() leaves the instance holding a new, empty temporary profile (its profile setter
    # makes one), removed when the instance is freed: freed now, not at the interpreter's exit
    # (where its removal fails and prints a traceback)
    client.instance = None


@contextmanager
def open_page(browser: str, log: Path) -> Iterator[BrowserPage]:
    """A fresh page in ``browser`` ("chromium" or "firefox"), at 1280 x 900; ``log`` takes
    Firefox's own output. Closed, with its profile, on leaving."""
    opened = _chromium() if browser == "chromium" else _firefox(log)
    with opened as page:
        page.set_viewport(1280, 900)
        yield page
