"""The operator's page in a real browser: Debian's headless chromium driven by Playwright,
against ``cfstream hmi`` and a daemon streaming in real time on the in-process plant.

One session walks what an operator does: load the page, log in, submit a job file (a refusal
quoting markup is shown as text), confirm, watch the progress and the plot move, stop mid-move
and see the state become held with the reason, then read the move's figures and download its cycle
log. Without chromium or Playwright the tests skip, saying why; .ci/run sets
CFSTREAM_REQUIRE_BROWSER=1, which makes that a failure (tests/hmi_support.py).
"""

from __future__ import annotations

import csv

import hmi_support
import pytest
from daemon_support import DaemonProcess, wait_until
from hmi_support import PASSWORD, HmiProcess, launch_chromium, sync_playwright

#: a job of 8 m at 0.339 m/s: about 27 s, long enough to watch and stop mid-move
LONG_JOB = "axis: trolley\ndistance: 8.0\n"
#: a job whose refusal's reason quotes markup (the axis it names): the page must show it as
#: text (job names themselves are kept plain by the daemon)
MARKUP_AXIS = "<img src=x id=injected>"
MARKUP_JOB = f'axis: "{MARKUP_AXIS}"\ndistance: 1.0\n'


@pytest.fixture
def stack(tmp_path):
    daemon = DaemonProcess(tmp_path, speed="realtime").start()
    hmi = HmiProcess(tmp_path, daemon.state_dir).start()
    yield daemon, hmi
    hmi.close()
    daemon.close()


@pytest.fixture
def browser():
    with sync_playwright() as playwright:
        context = launch_chromium(playwright)
        yield context
        context.close()


def _number(page, selector, attribute):
    value = page.get_attribute(selector, attribute)
    return float(value) if value else 0.0


def test_operate_a_move_from_the_page(stack, browser, tmp_path):
    daemon, hmi = stack
    page = browser.new_page()
    problems: list[str] = []
    page.on("pageerror", lambda error: problems.append(str(error)))
    page.on("console", lambda m: problems.append(m.text) if "Content Security" in m.text
            else None)
    page.goto(hmi.url)
    page.wait_for_selector("#link[data-connected=true]", timeout=30_000)
    assert page.text_content("#state") == "idle"
    assert page.is_disabled("#stop")  # read-only until logged in

    page.fill("#password", "wrong")
    page.press("#password", "Enter")
    page.wait_for_function(
        "() => document.getElementById('message').textContent.includes('wrong')")
    assert page.is_disabled("#stop")
    page.fill("#password", PASSWORD)
    page.press("#password", "Enter")
    page.wait_for_selector("#stop:enabled")

    page.set_input_files("#job-file", {"name": "markup.yaml", "mimeType": "text/yaml",
                                       "buffer": MARKUP_JOB.encode()})
    page.click("#submit")
    page.click("#confirm-yes")
    page.wait_for_function("() => document.getElementById('message').textContent"
                           ".includes('refused')")
    assert MARKUP_AXIS in page.text_content("#message")  # the reason as text ...
    page.wait_for_function("() => document.getElementById('results-body').textContent"
                           ".includes('rejected')")
    assert MARKUP_AXIS in page.text_content("#results-body")
    assert page.query_selector("#injected") is None  # ... never as markup

    page.set_input_files("#job-file", {"name": "long.yaml", "mimeType": "text/yaml",
                                       "buffer": LONG_JOB.encode()})
    page.click("#submit")
    assert page.is_visible("#confirm") and "crane moves" in page.text_content("#confirm-text")
    page.click("#confirm-yes")
    page.wait_for_selector("#state[data-state=running]", timeout=30_000)
    assert "long" in page.text_content("#job")

    page.wait_for_function(
        "() => Number(document.getElementById('progress').dataset.progress) > 0.05",
        timeout=30_000)
    first = _number(page, "#progress", "data-progress")
    points = _number(page, "#plot-velocity", "data-points")
    assert _number(page, "#plot-velocity", "data-planned") > 100  # the plan is drawn
    page.wait_for_function(
        f"() => Number(document.getElementById('progress').dataset.progress) > {first + 0.05}",
        timeout=30_000)
    assert _number(page, "#plot-velocity", "data-points") > points  # the plot goes on
    assert page.evaluate("document.querySelector('#plot-velocity canvas').width") > 0
    progress = _number(page, "#progress", "data-progress")
    assert progress < 0.8, "stopped too late to be mid-move"

    page.click("#stop")  # no confirmation: stopping is never delayed
    page.wait_for_selector("#state[data-state=held]", timeout=30_000)
    held = daemon.request("status")["held"]
    assert held and "stop" in held  # the reason, as the daemon gives it
    page.wait_for_function("() => document.getElementById('held').textContent.length > 6")
    assert page.text_content("#held") == f"held: {held}"
    page.wait_for_function(
        "() => document.getElementById('m-status').textContent.startsWith('cancelled')",
        timeout=30_000)
    assert page.text_content("#results-body tr td:nth-child(3)") == "cancelled"
    assert page.is_enabled("#resume")
    with page.expect_download() as download:
        page.click("#download")
    with open(download.value.path(), encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    assert rows and 0.0 < float(rows[-1]["position"]) < 8.0  # stopped on the way
    assert problems == []
    assert "cancelled" in [r["event"] for r in daemon.journal()]


def test_the_page_fits_a_tablet(stack, browser):
    _, hmi = stack
    page = browser.new_page()
    page.set_viewport_size({"width": 800, "height": 1280})
    page.goto(hmi.url)
    page.wait_for_selector("#link[data-connected=true]", timeout=30_000)
    wait_until(lambda: _number(page, "#plot-velocity", "data-points") > 5, 30, "ticks")
    assert page.evaluate("document.documentElement.scrollWidth") <= 800
    stop = page.query_selector("#stop").bounding_box()
    assert stop["height"] >= 44 and stop["width"] >= 44  # a finger's target


def test_without_chromium_the_tests_skip_saying_why_or_fail_where_required(monkeypatch):
    monkeypatch.setattr(hmi_support, "CHROMIUM", "/nonexistent/chromium")
    monkeypatch.delenv("CFSTREAM_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="is not installed"):
        launch_chromium(None)
    monkeypatch.setenv("CFSTREAM_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="browser tests required"):
        launch_chromium(None)
