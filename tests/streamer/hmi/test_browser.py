"""The operator's page in real browsers, each test run in both: Debian's headless chromium
(Playwright) and Debian's headless firefox-esr (Marionette), against ``cfstream hmi`` and a
daemon streaming in real time on the in-process plant (tests/browser_support.py says why these
drivers).

One session walks what an operator does: load the page, log in, submit a job file (a refusal
quoting markup is shown as text), confirm, watch the progress and the plot move, stop mid-move
and see the state become held with the reason, then read the move's figures and download its cycle
log. A tablet, upright then turned, lays the page out without horizontal scrolling, with every
button within reach and the plots the panel's width. Neither may raise a script error or a
Content-Security-Policy violation, which a broken page shows each browser reports. Without a
browser or its driver the tests skip, saying why; .ci/run sets CFSTREAM_REQUIRE_BROWSER=1,
which makes that a failure (tests/hmi_support.py).
"""

from __future__ import annotations

import csv
import functools
import http.server
import threading
from pathlib import Path

import browser_support
import hmi_support
import pytest
from browser_support import BROWSERS, BrowserPage, open_page, png_size
from daemon_support import DaemonProcess, wait_until
from hmi_support import PASSWORD, HmiProcess

#: a job of 8 m at 0.339 m/s: about 27 s, long enough to watch and stop mid-move
LONG_JOB = "axis: trolley\ndistance: 8.0\n"
#: a job whose refusal's reason quotes markup (the axis it names): the page must show it as
#: text (job names themselves are kept plain by the daemon)
MARKUP_AXIS = "<img src=x id=injected>"
MARKUP_JOB = f'axis: "{MARKUP_AXIS}"\ndistance: 1.0\n'
#: a tablet upright, then turned (CSS pixels)
TABLET = [(768, 1024), (1024, 768)]
#: a finger's target, in CSS pixels
FINGER = 44
#: the page's layout as the browser computes it: what scrolls, the box of every visible
#: control (button, field, file chooser) and whether a tap at its centre reaches it (scrolled
#: into view first), each plot's canvas
LAYOUT = """(() => {
  const box = (e) => { const r = e.getBoundingClientRect();
    return { left: r.left, right: r.right, width: r.width, height: r.height }; };
  const controls = [...document.querySelectorAll("button, input")]
    .filter((b) => b.getClientRects().length > 0)
    .map((b) => { b.scrollIntoView({ block: "center", inline: "center" });
      const r = b.getBoundingClientRect();
      const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
      return { name: b.id || b.textContent.trim(), reached: b.contains(hit), ...box(b) }; });
  window.scrollTo(0, 0);
  const plots = [...document.querySelectorAll(".plot")].map((p) => ({ name: p.id,
    container: box(p), canvas: box(p.querySelector("canvas")) }));
  const root = document.documentElement;
  return { width: innerWidth, height: innerHeight, client: root.clientWidth,
    scrollX: root.scrollWidth, scrollY: root.scrollHeight, controls, plots };
})()"""


@pytest.fixture
def stack(tmp_path):
    daemon = DaemonProcess(tmp_path, speed="realtime").start()
    hmi = HmiProcess(tmp_path, daemon.state_dir).start()
    yield daemon, hmi
    hmi.close()
    daemon.close()


@pytest.fixture(params=BROWSERS)
def page(request, tmp_path):
    with open_page(request.param, tmp_path / f"{request.param}.log") as opened:
        yield opened


def _progress(page: BrowserPage) -> float:
    return page.number("#progress", "progress")


def test_operate_a_move_from_the_page(stack, page, tmp_path):
    daemon, hmi = stack
    page.goto(hmi.url)
    page.wait_for("document.querySelector('#link').dataset.connected === 'true'")
    assert page.text("#state") == "idle"
    assert page.disabled("#stop")  # read-only until logged in

    page.type_enter("#password", "wrong")
    page.wait_for_text("#message", "wrong")
    assert page.disabled("#stop")
    page.type_enter("#password", PASSWORD)
    page.wait_for("!document.querySelector('#stop').disabled")

    markup = tmp_path / "markup.yaml"
    markup.write_text(MARKUP_JOB)
    page.upload("#job-file", markup)
    page.click("#submit")
    page.click("#confirm-yes")
    page.wait_for_text("#message", "refused")
    assert MARKUP_AXIS in page.text("#message")  # the reason as text ...
    page.wait_for_text("#results-body", "rejected")
    assert MARKUP_AXIS in page.text("#results-body")
    assert not page.exists("#injected")  # ... never as markup

    long = tmp_path / "long.yaml"
    long.write_text(LONG_JOB)
    page.upload("#job-file", long)
    page.click("#submit")
    assert page.visible("#confirm") and "crane moves" in page.text("#confirm-text")
    page.click("#confirm-yes")
    page.wait_for("document.querySelector('#state').dataset.state === 'running'")
    assert "long" in page.text("#job")

    page.wait_for("Number(document.querySelector('#progress').dataset.progress) > 0.05")
    first = _progress(page)
    points = page.number("#plot-velocity", "points")
    assert page.number("#plot-velocity", "planned") > 100  # the plan is drawn
    page.wait_for(f"Number(document.querySelector('#progress').dataset.progress) > {first + 0.05}")
    assert page.number("#plot-velocity", "points") > points  # the plot goes on
    assert page.evaluate("document.querySelector('#plot-velocity canvas').width") > 0
    assert _progress(page) < 0.8, "stopped too late to be mid-move"

    page.click("#stop")  # no confirmation: stopping is never delayed
    page.wait_for("document.querySelector('#state').dataset.state === 'held'")
    held = daemon.request("status")["held"]
    assert held and "stop" in held  # the reason, as the daemon gives it
    page.wait_for("document.querySelector('#held').textContent.length > 6")
    assert page.text("#held") == f"held: {held}"
    page.wait_for("document.querySelector('#m-status').textContent.startsWith('cancelled')")
    assert page.text("#results-body tr td:nth-child(3)") == "cancelled"
    assert not page.disabled("#resume")
    downloaded = page.download("#download", tmp_path)
    with open(downloaded, encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    assert rows and 0.0 < float(rows[-1]["position"]) < 8.0  # stopped on the way
    assert page.problems() == []
    assert "cancelled" in [r["event"] for r in daemon.journal()]


def _check_tablet_layout(page: BrowserPage, width: int, height: int, controls: set[str],
                         shot: Path) -> dict:
    """Size the viewport, then check the page's layout (LAYOUT) in it: no sideways scrolling,
    the ``controls`` (and any other) within reach and a finger's size, the plots the panel's
    width; and a screenshot of the whole page (written to ``shot``) of the page's size."""
    page.set_viewport(width, height)
    # the plots follow the window (their resize handler, run after the browser's next
    # layout), then the layout is measured
    page.wait_for("[...document.querySelectorAll('.plot canvas')].every((c) => {"
                  " const [w, room] = [c.getBoundingClientRect().width,"
                  " c.closest('.plot').clientWidth]; return 0.9 * room <= w && w <= room; })",
                  10)
    layout = page.evaluate(LAYOUT)
    assert (layout["width"], layout["height"]) == (width, height)
    page_width = layout["client"]  # the viewport less a vertical scroll bar, where drawn
    assert width - 20 <= page_width <= width
    assert layout["scrollX"] <= page_width, "the page scrolls sideways"
    assert {c["name"] for c in layout["controls"]} >= controls
    for control in layout["controls"]:
        assert control["reached"], f"{control['name']} is covered at {width}x{height}"
        assert control["left"] >= 0 and control["right"] <= page_width, control
        assert control["height"] >= FINGER and control["width"] >= FINGER, control
    for plot in layout["plots"]:
        canvas, container = plot["canvas"], plot["container"]
        assert canvas["width"] >= 0.9 * container["width"] and canvas["height"] >= 150, plot
        assert canvas["left"] >= 0 and canvas["right"] <= page_width, plot
    # the screenshot of the whole page is the page's width and height: nothing drawn beyond
    # the right edge
    assert png_size(page.screenshot(shot)) == (page_width, layout["scrollY"])
    return layout


def test_the_page_fits_a_tablet_upright_and_turned(stack, page, tmp_path):
    _, hmi = stack
    page.goto(hmi.url)
    page.wait_for("document.querySelector('#link').dataset.connected === 'true'")
    wait_until(lambda: page.number("#plot-velocity", "points") > 5, 30, "ticks")
    (w1, h1), (w2, h2) = TABLET
    _check_tablet_layout(page, w1, h1, {"password", "log in"}, tmp_path / "login.png")
    page.type_enter("#password", PASSWORD)  # real keys, upright
    page.wait_for("!document.querySelector('#stop').disabled")
    operator = {"stop", "cancel", "resume", "job-file", "submit", "logout"}
    upright = _check_tablet_layout(page, w1, h1, operator, tmp_path / f"{w1}x{h1}.png")
    page.click("#stop")  # a real tap, upright: idle, the queue is held
    page.wait_for("document.querySelector('#state').dataset.state === 'held'")
    turned = _check_tablet_layout(page, w2, h2, operator, tmp_path / f"{w2}x{h2}.png")
    assert turned["plots"][0]["canvas"]["width"] > upright["plots"][0]["canvas"]["width"]
    page.click("#resume")  # turned: the confirmation must be reachable too
    page.click("#confirm-yes")
    page.wait_for("document.querySelector('#state').dataset.state === 'idle'")
    assert page.problems() == []


def test_a_script_error_and_a_csp_violation_are_caught(page, tmp_path):
    """What the tests' ``page.problems() == []`` rests on: both browsers report them."""
    (tmp_path / "index.html").write_text(
        "<!doctype html><meta http-equiv='Content-Security-Policy' content=\"script-src 'self'\">"
        "<script>document.title = 'inline ran';</script><script src='broken.js'></script>")
    (tmp_path / "broken.js").write_text("throw new Error('broken on purpose');\n")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(tmp_path))
    with http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler) as server:
        threading.Thread(target=server.serve_forever, daemon=True).start()
        try:
            page.goto(f"http://127.0.0.1:{server.server_port}/")
            wait_until(lambda: len(page.problems()) >= 2, 10, "the page's two problems")
        finally:
            server.shutdown()
    problems = page.problems()
    assert any("broken on purpose" in p for p in problems), problems
    assert any("script-src" in p for p in problems), problems
    assert page.evaluate("document.title") != "inline ran"


@pytest.mark.parametrize("browser", BROWSERS)
def test_without_the_browser_the_tests_skip_saying_why_or_fail_where_required(
        browser, monkeypatch, tmp_path):
    monkeypatch.setattr(hmi_support, "CHROMIUM", "/nonexistent/chromium")
    monkeypatch.setattr(browser_support, "FIREFOX", "/nonexistent/firefox-esr")
    monkeypatch.delenv("CFSTREAM_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="is not installed"), \
            open_page(browser, tmp_path / "log"):
        pass
    monkeypatch.setenv("CFSTREAM_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="browser tests required"), \
            open_page(browser, tmp_path / "log"):
        pass
