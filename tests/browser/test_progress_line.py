"""The stage line under the bar (static/progress.js): during a real match of two apollo-dev
images with their boxes the Match tab names the stage it is in, "n of 8", and an estimate of the
time left; it goes away with the answer. An enrolment job of two images is followed image by
image past its 202. The spectrum choice is explained in one line."""

from __future__ import annotations

import json
import re

import pytest

from tests.app.conftest import render_shot
from tests.browser.test_viewer import RED, _wait_status

pytestmark = pytest.mark.browser

# Every text the stage line shows, collected as it changes (the line is rewritten every 0.7 s).
COLLECT = """(sel) => { window.__lines = []; const el = document.querySelector(sel);
  new MutationObserver(() => { const t = el.textContent;
    if (t && window.__lines.at(-1) !== t) window.__lines.push(t); })
    .observe(el, { childList: true, characterData: true, subtree: true }); }"""
# A stage of either fit, "n of 8", and the time left (a fit may end between two polls: any of
# the four fit stages will do).
ESTIMATE = re.compile(r"^Fitting the (reference|target): .+, stage [3-6] of 8 — about \d+ s left")


def test_the_stage_line_names_the_stage_and_the_time_left_during_a_match(page, shared_data):
    root = shared_data / "apollo-dev" / "galleries"
    boxes = json.loads((root / "boxes.json").read_text())
    page.goto("/#match")
    page.evaluate(COLLECT, "#match-stage .stage-line")
    page.set_input_files("#match-reference", str(root / "a1" / "a1_0.png"))
    page.set_input_files("#match-target", str(root / "a1" / "a1_1.png"))
    page.locator("#panel-match details.opts summary").first.click()
    page.locator("#panel-match details.opts summary").nth(1).click()
    page.fill("[name=reference_bbox]", ",".join(f"{v:.0f}" for v in boxes["a1/a1_0.png"]))
    page.fill("[name=target_bbox]", ",".join(f"{v:.0f}" for v in boxes["a1/a1_1.png"]))
    page.click("#match-button")
    page.wait_for_selector("#match-stage:not([hidden])", timeout=30_000)
    # The line under the bar reaches a fit with its estimate while the match runs.
    page.wait_for_function(
        "() => window.__lines.some(t => t.startsWith('Fitting the') && t.includes(' left'))", timeout=240_000
    )
    _wait_status(page, "Matched", timeout_ms=600_000)
    lines = page.evaluate("window.__lines")
    assert any(ESTIMATE.match(t) for t in lines), lines
    assert any(t.startswith("Fitting the target") for t in lines) or any("stage 5" in t for t in lines), lines
    assert page.locator("#match-stage").is_hidden()  # the answer replaced it


def test_visible_and_nir_are_explained_where_they_are_chosen(page):
    page.goto("/")
    hints = page.locator(".spectrum-hint")
    assert hints.count() == 4  # match, fit, recognize, new gallery
    for i in range(hints.count()):
        text = hints.nth(i).text_content()
        assert "visible:" in text and "colour" in text and "nir:" in text and "near-infrared" in text


def test_an_enrolment_job_names_the_image_it_is_fitting(page, tmp_path):
    paths = []
    for i, az in enumerate((30, 50)):
        p = tmp_path / f"red_{i}.png"
        p.write_bytes(render_shot(azimuth=az, size=(320, 240), seed=i, **RED).png)
        paths.append(str(p))
    page.goto("/#galleries")
    page.fill("#gallery-name", "Followed")
    page.click("#gallery-create")
    card = page.locator(".gallery", has=page.locator(".g-name", has_text="Followed"))
    card.wait_for()
    page.evaluate(COLLECT, ".gallery .g-stage .stage-line")
    card.locator("input[type=file]").set_input_files(paths)
    card.locator("button[type=submit]").click()
    _wait_status(page, "Enrolled", timeout_ms=600_000)
    lines = page.evaluate("window.__lines")
    assert any(re.match(r"^Image [12] of 2: .*, stage \d of 8 — ", t) for t in lines), lines
    assert card.locator(".g-stage").is_hidden()
