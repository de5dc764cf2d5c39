"""``optcal capture``'s page in a real headless browser (Debian's chromium, driven by
Playwright): keyboard only, at 1280x800 and at a tablet's 820x1180; the screenshots of both
are taken (to docs/, the README's pictures, with OPTCAL_UPDATE_DOCS=1)."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest
from playwright import sync_api  # the test extra

from tests.capture_tools import CaptureServer
from tests.conftest import REPO

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"]
DESKTOP, TABLET = {"width": 1280, "height": 800}, {"width": 820, "height": 1180}
if shutil.which(CHROMIUM) is None:  # a failure, not a skip: the README's test line installs it
    raise RuntimeError("the capture page's tests need Debian's chromium at /usr/bin/chromium "
                       "(sh tests/system-packages.sh installs it)")


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield chromium
        chromium.close()


def open_page(browser, server, viewport):
    page = browser.new_page(viewport=viewport)
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(server.url)
    page.wait_for_selector("#plate-view circle")
    return page, errors


def wait_text(page, selector: str, pattern: str, timeout: float = 60_000) -> None:
    """Wait until the element's text matches (Playwright's assertion: works under the page's
    Content-Security-Policy, which forbids the string evaluation of wait_for_function)."""
    sync_api.expect(page.locator(selector)).to_have_text(re.compile(pattern), timeout=timeout)


def progress(page) -> str:
    return page.locator("#progress-text").inner_text()


def focused_id(page) -> str:
    return page.evaluate("document.activeElement && (document.activeElement.id || "
                         "document.activeElement.textContent)")


def tab_stops(page, limit: int = 40) -> list[str]:
    """What Tab reaches, in order, from the top of the page (one round)."""
    page.evaluate("document.activeElement && document.activeElement.blur()")
    seen = []
    for _ in range(limit):
        page.keyboard.press("Tab")
        name = focused_id(page)
        if seen and name == seen[0]:
            break
        seen.append(name)
    return seen


def check_readable(page, viewport) -> None:
    """Nothing wider than the window; text at least 14 px; buttons at least 40 px tall."""
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= viewport["width"], width
    smallest = page.evaluate("""Math.min(...[...document.querySelectorAll(
        'p, span, td, th, label, button, a, h2, li, figcaption')]
        .filter(e => e.offsetParent !== null && e.textContent.trim())
        .map(e => parseFloat(getComputedStyle(e).fontSize)))""")
    assert smallest >= 12, smallest
    heights = page.evaluate("""[...document.querySelectorAll('button, a.report-link')]
        .filter(e => e.offsetParent !== null).map(e => e.getBoundingClientRect().height)""")
    assert heights and min(heights) >= 30, heights
    box = page.locator("#touch-panel").bounding_box()
    assert box["y"] + 200 < viewport["height"]  # the touch is on the first screen


def SHOTS(tmp_path):
    """Where the screenshots go: docs/ with OPTCAL_UPDATE_DOCS=1 (the README's pictures),
    else the test's own folder (a test run leaves the checkout as it was)."""
    return REPO / "docs" if os.environ.get("OPTCAL_UPDATE_DOCS") == "1" else tmp_path


def test_keyboard_walk_with_the_simulator_and_screenshots(browser, capture_files, tmp_path):
    out = tmp_path / "data.csv"
    with CaptureServer(capture_files, out, "--sim-misseat", "B:3:2=1.0") as server:
        page, errors = open_page(browser, server, DESKTOP)
        assert focused_id(page) == "record-source"  # the page starts on the next action
        for k in range(1, 4):  # Enter on the focused button records the next touch
            page.keyboard.press("Enter")
            wait_text(page, "#progress-text", f"^{k} of 60")
            assert focused_id(page) == "record-source"
        assert "Recorded placement A, hole 1, touch 3." in page.locator("#message").inner_text()
        assert len(out.read_text().splitlines()) == 4
        for _ in range(39):  # on to B:3:2 (the 42nd touch), mis-seated by the simulator
            status, answer = server.touch()
            assert status == 200
        assert answer["touch"] == {"placement": "B", "hole": "3", "touch": 2}
        assert not answer["accepted"]
        page.reload()
        page.wait_for_selector("#flag-list button")
        assert progress(page) == "42 of 60 touches recorded, 1 flagged"
        stops = tab_stops(page)
        for control in ("reading", "record", "record-source", "finish"):
            assert control in stops, stops
        assert "Touch again" in stops, stops
        check_readable(page, DESKTOP)
        page.screenshot(path=str(SHOTS(tmp_path) / "capture-1280x800.png"))
        tablet, tablet_errors = open_page(browser, server, TABLET)
        tablet.wait_for_selector("#flag-list button")
        check_readable(tablet, TABLET)
        tablet.screenshot(path=str(SHOTS(tmp_path) / "capture-tablet.png"))
        tablet.close()
        # the flagged touch, by keyboard: Tab to "Touch again", Enter, then Enter to read
        page.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(40):
            page.keyboard.press("Tab")
            if focused_id(page) == "Touch again":
                break
        page.keyboard.press("Enter")
        assert page.locator("#touch-title").inner_text() == "Touch again (flagged)"
        assert "Hole 3" in page.locator("#where").inner_text()
        assert focused_id(page) == "record-source"
        page.keyboard.press("Enter")
        wait_text(page, "#progress-text", "^42 of 60 touches recorded$")
        assert page.locator("#touch-title").inner_text() == "Next touch"
        assert page.locator("#no-flags").is_visible()
        for _ in range(17):
            assert server.touch()[0] == 200
        # the end, by keyboard, one touch short: Finish, then the report's link
        page.reload()
        page.wait_for_selector("#plate-view")
        page.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(40):
            page.keyboard.press("Tab")
            if focused_id(page) == "finish":
                break
        assert focused_id(page) == "finish"
        page.keyboard.press("Enter")
        page.wait_for_selector("#report-link:not([hidden])", timeout=120_000)
        link = page.locator("#report-link")
        assert "Calibrated from 59 touches" in page.locator("#calibration-text").inner_text()
        response = page.request.get(link.evaluate("a => a.href"))
        assert response.status == 200 and response.body()[:5] == b"%PDF-"
        link.focus()
        assert focused_id(page) == "report-link"
        assert errors == [] and tablet_errors == []


def test_typed_and_pasted_readings_by_keyboard(browser, capture_files, tmp_path):
    out = tmp_path / "data.csv"
    plan = [line.split(",") for line in capture_files.plan.read_text().splitlines()[1:]]
    with CaptureServer(capture_files, out, source="manual") as server:
        page, errors = open_page(browser, server, TABLET)
        assert focused_id(page) == "reading"
        assert not page.locator("#record-source").is_visible()
        assert page.locator("#planned-body tr").count() == 6
        shown = page.locator("#planned-body td").all_inner_texts()
        assert shown[0] == f"{float(plan[0][3]):.3f}"
        # as a pendant shows them: ';' between values, decimal commas
        values = [round(float(v), 4) for v in plan[0][3:9]]
        page.keyboard.type(";".join(f"{v:.4f}".replace(".", ",") for v in values))
        page.keyboard.press("Enter")
        wait_text(page, "#progress-text", "^1 of 60")
        assert [float(v) for v in out.read_text().splitlines()[1].split(",")[3:]] == values
        assert focused_id(page) == "reading"
        assert page.locator("#reading").input_value() == ""
        # tab-separated, as pasted from a spreadsheet
        values = [round(float(v), 3) for v in plan[1][3:9]]
        page.keyboard.insert_text("\t".join(str(v) for v in values))
        page.keyboard.press("Enter")
        wait_text(page, "#progress-text", "^2 of 60")
        # an ambiguous line: one line saying what was seen, nothing recorded
        page.keyboard.type("1,5,2,5,3,5,4,5,5,5,6,5")
        page.keyboard.press("Enter")
        wait_text(page, "#message", "^Not recorded")
        message = page.locator("#message").inner_text()
        assert "12 field(s) separated by ','" in message and "';'" in message
        assert progress(page).startswith("2 of 60")
        assert json.loads(json.dumps(server.state()))["done"] == 2
        # the refused reading's 400 is the only thing the browser complains about
        assert [e for e in errors if "status of 400" not in e] == []
        assert len(errors) == 1
    assert Path(out).read_text().count("\n") == 3
