"""The viewer's answers in headless Chromium: two images of one vehicle read "Same vehicle",
two different vehicles "Different vehicles", each with p_same, the per-part table and the
residual heat map; Recognize says "Not enrolled" above the ranked list when the probe's
vehicle is not enrolled.

Images: our synthetic renders (engine.sim.synth through tests.app.conftest.render_shot), on
which the pose search is reliable (fit confidence ~1; measured: the same red sedan from 35 and
55 degrees gives NMD 0.004, p_same 1.0; red sedan against blue SUV NMD 1.63, p_same 0.001
under the packaged calibration)."""

from __future__ import annotations

import pytest

from tests.app.conftest import render_shot
from tests.browser.conftest import screenshot
from tests.browser.test_viewer import BLUE, RED, _wait_status, _write

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    d = tmp_path_factory.mktemp("decision-photos")
    shots = {
        "red_a": render_shot(azimuth=35, elevation=12, light=(0.3, -0.6, -0.7), size=(320, 240), **RED),
        "red_probe": render_shot(azimuth=55, elevation=10, light=(0.1, -0.7, -0.7), size=(320, 240), seed=4, **RED),
        "blue_a": render_shot(azimuth=40, elevation=12, light=(0.3, -0.6, -0.7), size=(320, 240), seed=3, **BLUE),
    }
    return {k: _write(d, k, v) for k, v in shots.items()}


def _match(page, ref, tgt) -> dict:
    page.set_input_files("#match-reference", ref)
    page.set_input_files("#match-target", tgt)
    page.click("#match-button")
    _wait_status(page, "Matched")
    page.wait_for_function("document.querySelector('#match-residual').naturalWidth > 32")
    return {
        "decision": page.text_content("#match-decision"),
        "p_same": float(page.text_content("#match-psame")),
        "verdict_class": page.get_attribute("#match-verdict", "class"),
        "parts": page.locator("#match-parts tbody tr").count(),
        "worst": page.locator("#match-parts tr.worst").count(),
        "why": page.text_content("#match-why"),
    }


def test_same_and_different_verdicts_with_p_same_and_heat_map(page, photos):
    page.goto("/")
    same = _match(page, photos["red_a"], photos["red_probe"])
    assert same["decision"] == "Same vehicle" and "same" in same["verdict_class"]
    assert same["p_same"] >= 0.9
    assert same["parts"] == 5 and same["worst"] == 1  # the disjoint parts (body is their union)
    screenshot(page, "decision-same")
    diff = _match(page, photos["red_a"], photos["blue_a"])
    assert diff["decision"] == "Different vehicles" and "different" in diff["verdict_class"]
    assert diff["p_same"] <= 0.1
    assert "differ most" in diff["why"]
    # The evidence behind it, cue by cue (app.services.evidence): the red and the blue paint pull apart.
    rows = page.locator("#match-evidence tbody tr")
    assert page.is_visible("#match-evidence") and rows.count() >= 3
    colour = page.locator("#match-evidence tbody tr", has_text="paint colour")
    assert "for different" in colour.text_content()
    # Each cue's row says what it measures; the paint's says its ΔE is the cue's, not the swatches'.
    assert "swatches" in colour.locator("td").first.get_attribute("title")
    assert "Weighing every cue" in diff["why"]
    # The heat map is a served PNG next to the relit reference and the re-rendered target.
    for sel in ("#match-relit", "#match-tgt-rerendered", "#match-ref-overlay", "#match-tgt-overlay"):
        page.wait_for_function(f"document.querySelector('{sel}').naturalWidth > 32")
    assert "/previews/" in page.get_attribute("#match-residual", "src")
    # The legend tells the truth: each scored part's chip colour is drawn in the heat map.
    chips = page.eval_on_selector_all("#match-parts .chip", "els => els.map(e => getComputedStyle(e).backgroundColor)")
    assert chips
    drawn = page.evaluate(
        """cols => { const i = document.querySelector('#match-residual');
      const c = document.createElement('canvas'); c.width = i.naturalWidth; c.height = i.naturalHeight;
      const g = c.getContext('2d'); g.drawImage(i, 0, 0); const d = g.getImageData(0, 0, c.width, c.height).data;
      return cols.map(col => { const [r, gg, b] = col.match(/\\d+/g).map(Number); let n = 0;
        for (let k = 0; k < d.length; k += 4) if (Math.abs(d[k] - r) <= 2 && Math.abs(d[k + 1] - gg) <= 2
          && Math.abs(d[k + 2] - b) <= 2) n++; return n; }); }""",
        chips,
    )
    assert all(n > 0 for n in drawn), (chips, drawn)
    assert "p_same" in page.text_content("#status")
    screenshot(page, "decision-different")


def test_recognize_says_not_enrolled_and_still_ranks(page, photos):
    page.goto("/#galleries")
    page.fill("#gallery-name", "Blue SUV only")
    page.click("#gallery-create")
    card = page.locator(".gallery", has=page.locator(".g-name", has_text="Blue SUV only"))
    card.locator("input[type=file]").set_input_files([photos["blue_a"]])
    card.locator("button[type=submit]").click()
    _wait_status(page, "Enrolled 1")
    page.click("#tab-recognize")
    page.set_input_files("#recognize-probe", photos["red_probe"])
    page.click("#recognize-button")
    _wait_status(page, "Best match")
    text = page.text_content("#recognize-openset")
    assert text.startswith("Not enrolled") and "p_same" in text
    assert page.locator("#recognize-list li").count() >= 1  # the ranked list is still shown
    assert "Not enrolled" in page.text_content("#status")
    screenshot(page, "recognize-not-enrolled")


def test_an_unsure_answer_says_why(page, photos):
    """The server's answer stood in for (no fit runs): an uncertain reference fit gives "Unsure"
    and the sentence asks for the vehicle's box."""
    import json

    pixel = "data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg=="  # noqa: E501

    def fit(confidence):
        return {
            "model": "sedan",
            "category": "sedan",
            "confidence": confidence,
            "albedo": [0.6, 0.1, 0.1],
            "pose": {"azimuth_deg": 30.0, "elevation_deg": 10.0, "distance_m": 9.0},
            "timings_ms": {"total": 800.0},
        }

    regions = {
        k: {"value": v, "pixels": 400, "share": 0.2}
        for k, v in (
            ("body", 0.1),
            ("roof", 0.3),
            ("bonnet_boot", 0.1),
            ("sides", 0.05),
            ("ends", None),
            ("glass_wheels_lights", 0.08),
        )
    }
    answer = {
        "nmd": 0.12,
        "decision": "unsure",
        "p_same": 0.55,
        "reference": fit(0.2),
        "target": fit(0.9),
        "residuals": {"regions": regions, "most_different": "roof"},
        "previews": {
            k: pixel for k in ("relit", "target_rerendered", "reference_overlay", "target_overlay", "residual")
        },
    }
    page.route(
        "**/v1/match", lambda route: route.fulfill(status=200, content_type="application/json", body=json.dumps(answer))
    )
    page.goto("/")
    page.set_input_files("#match-reference", photos["red_a"])
    page.set_input_files("#match-target", photos["red_probe"])
    page.click("#match-button")
    _wait_status(page, "Matched: unsure")
    assert page.text_content("#match-decision") == "Unsure" and page.text_content("#match-psame") == "0.550"
    why = page.text_content("#match-why")
    assert "reference is uncertain" in why and "roof" in why
    assert page.locator("#match-parts tr.worst td").first.text_content() == "roof"
