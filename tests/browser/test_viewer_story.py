"""One story per answer, advice from state (#28), with the server's answers stood in for (no
fit runs; the shapes are the contract's): the box warning only when no box was given, the
confidence warning at the calibrated floor (0.80 under the packaged visible calibration:
((0.9 - 0.5) / (1 - 0.5))^1) whatever the path, Recognize never saying "not enrolled" when
rank 1's calibrated decision is "same", and the parts table's shares over disjoint parts
summing to 100 %."""

from __future__ import annotations

import json
import re

import pytest

from tests.app.conftest import render_shot
from tests.browser.test_box_drawing import _drag
from tests.browser.test_viewer import RED, _wait_status, _write

pytestmark = pytest.mark.browser

PIXEL = "data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg=="  # noqa: E501


@pytest.fixture(scope="module")
def photo(tmp_path_factory):
    shot = render_shot(azimuth=35, elevation=12, light=(0.3, -0.6, -0.7), size=(320, 240), **RED)
    return _write(tmp_path_factory.mktemp("story"), "red", shot)


def _fit(confidence, azimuth=30.0):
    return {
        "model": "sedan",
        "category": "sedan",
        "confidence": confidence,
        "albedo": [0.6, 0.1, 0.1],
        "spectrum": "visible",
        "pose": {"azimuth_deg": azimuth, "elevation_deg": 10.0, "distance_m": 9.0},
        "timings_ms": {"total": 800.0},
    }


def _stub(page, url, answer):
    page.route(url, lambda route: route.fulfill(status=200, content_type="application/json", body=json.dumps(answer)))


REGIONS = {
    "body": {"value": 0.2, "pixels": 3000, "share": 0.9},
    "roof": {"value": 0.3, "pixels": 500, "share": 0.3},
    "bonnet_boot": {"value": 0.1, "pixels": 700, "share": 0.1},
    "sides": {"value": 0.15, "pixels": 1500, "share": 0.4},
    "ends": {"value": None, "pixels": 12, "share": 0.06},
    "glass_wheels_lights": {"value": 0.25, "pixels": 800, "share": 0.3},
}


def _match(page, photo, ref_conf, tgt_conf, box_on_ref: bool, ref_extra=None, tgt_extra=None):
    answer = {
        "nmd": 0.2,
        "decision": "unsure",
        "p_same": 0.5,
        "reference": {**_fit(ref_conf), **(ref_extra or {})},
        "target": {**_fit(tgt_conf), **(tgt_extra or {})},
        "residuals": {"regions": REGIONS, "most_different": "roof"},
        "previews": {
            k: PIXEL for k in ("relit", "target_rerendered", "reference_overlay", "target_overlay", "residual")
        },
    }
    _stub(page, "**/v1/match", answer)
    page.goto("/")
    page.set_input_files("#match-reference", photo)
    page.set_input_files("#match-target", photo)
    if box_on_ref:
        page.wait_for_function("document.querySelector('#match-reference-preview').naturalWidth > 0")
        _drag(page, "#match-reference-preview", (0.2, 0.2), (0.8, 0.8))
        assert page.input_value("[name=reference_bbox]")
    page.click("#match-button")
    _wait_status(page, "Matched")
    return page.text_content("#match-ref-fit"), page.text_content("#match-tgt-fit"), page.text_content("#match-why")


def test_box_warning_only_without_a_box(page, photo):
    ref, _, why = _match(page, photo, 0.3, 0.95, box_on_ref=True)
    assert "Uncertain fit" in ref and "draw the vehicle's box" not in ref
    assert "box was given" in ref and "draw the vehicle's box" not in why
    ref, _, why = _match(page, photo, 0.3, 0.95, box_on_ref=False)
    assert "draw the vehicle's box on the reference image" in ref
    note = page.text_content("#match-relit-note")  # the relit preview says it may mislead
    assert "reference fit is uncertain" in note and "Grey checker" in note
    assert "draw the vehicle's box on the reference" in why


def test_confidence_warning_at_the_calibrated_floor(page, photo):
    # 0.70 is over the old fixed 0.5 but under the calibrated 0.80: warned, with a box or without.
    for box in (False, True):
        ref, tgt, _ = _match(page, photo, 0.70, 0.85, box_on_ref=box)
        assert "Uncertain fit (confidence 70 %, below the 80 %" in ref, ref
        assert "Uncertain fit" not in tgt, tgt


def test_parts_shares_sum_to_100_over_disjoint_parts(page, photo):
    _match(page, photo, 0.95, 0.95, box_on_ref=False)
    rows = page.locator("#match-parts tbody tr")
    parts = [rows.nth(i).get_attribute("data-part") for i in range(rows.count())]
    assert "body" not in parts and len(parts) == 5  # body is the union of four rows: no row of its own
    shares = [
        int(m.group(1)) for m in (re.match(r"(\d+) %", t) for t in rows.locator("td.share").all_text_contents()) if m
    ]
    assert len(shares) == 4 and abs(sum(shares) - 100) <= 1, shares
    ends = page.locator("#match-parts tr[data-part=ends]").text_content()
    assert "too few pixels" in ends and "%" not in ends  # no share without a value
    # The caption's combined value is these rows' own: sqrt(sum n v^2 / sum n).
    n_v = [(r["pixels"], r["value"]) for k, r in REGIONS.items() if k != "body" and r["value"] is not None]
    combined = (sum(n * v * v for n, v in n_v) / sum(n for n, _ in n_v)) ** 0.5
    assert f"{combined:.3f} over these parts" in page.text_content("#match-parts caption")
    # Each row's chip is the heat colour of its value (advice.js heatRGB, residuals.py _heat_colour).
    chip = page.locator("#match-parts tr[data-part=roof] .chip").evaluate("e => getComputedStyle(e).backgroundColor")
    assert chip == "rgb(236, 121, 32)"  # 0.3 / HEAT_MAX 0.4 = 0.75: halfway from yellow to red
    assert "alike" in page.text_content(".heat-legend") and "different" in page.text_content(".heat-legend")


def _recognize(page, photo, decisions):
    matches = [
        {
            "gallery_id": f"g{i}",
            "gallery_name": f"Gallery {i}",
            "nmd": 0.1 + 0.05 * i,
            "image_id": f"i{i}",
            "p_same": p,
            "decision": d,
            "previews": {"relit": None},
        }
        for i, (d, p) in enumerate(decisions)
    ]
    d0, p0 = decisions[0]
    answer = {
        "probe": _fit(0.9, azimuth=359.7),
        "matches": matches,
        "compared": 6,
        "method": "full",
        "open_set": {
            "enrolled": d0 == "same",
            "decision": d0,
            "p_same": p0,
            "gallery_id": "g0",
            "gallery_name": "Gallery 0",
        },
        "timings_ms": {"rank": 12.0, "total": 900.0},
    }
    _stub(page, "**/v1/recognize", answer)
    page.route("**/v1/images/*/thumbnail.png", lambda route: route.fulfill(status=404, body=""))
    page.goto("/#recognize")
    page.set_input_files("#recognize-probe", photo)
    page.click("#recognize-button")
    _wait_status(page, "Best match")
    return (
        page.text_content("#recognize-openset"),
        page.text_content("#status"),
        page.text_content("#recognize-result"),
    )


def test_recognize_tells_one_story(page, photo):
    head, status, whole = _recognize(page, photo, [("same", 0.97), ("different", 0.02)])
    assert head.startswith("Enrolled: this is “Gallery 0”") and "0.970" in head
    assert "not enrolled" not in (whole + status).lower()
    assert status.endswith("Enrolled.")
    assert page.locator("#recognize-list li").first.locator(".verdict-pill").text_content() == "Same vehicle"
    assert "azimuth 0°" in whole and "360°" not in whole and ".." not in whole

    head, status, whole = _recognize(page, photo, [("unsure", 0.6), ("different", 0.05)])
    assert head.startswith("Unsure: the nearest gallery is “Gallery 0”")
    assert "not enrolled" not in (whole + status).lower()

    head, status, _ = _recognize(page, photo, [("different", 0.03)])
    assert head.startswith("Not enrolled") and status.endswith("Not enrolled.")


def test_waiting_shows_seconds_and_the_last_duration(page, photo):
    """While a match runs the status ticks the seconds elapsed; the next one names how long the
    last one took."""
    import time

    answer = {
        "nmd": 0.2,
        "decision": "same",
        "p_same": 0.95,
        "reference": _fit(0.95),
        "target": _fit(0.95),
        "previews": {k: PIXEL for k in ("relit", "target_rerendered", "reference_overlay", "target_overlay")},
    }

    def slow(route):
        time.sleep(2.5)
        route.fulfill(status=200, content_type="application/json", body=json.dumps(answer))

    page.route("**/v1/match", slow)
    page.goto("/")
    page.evaluate("""() => { window.__seen = []; new MutationObserver(() => window.__seen.push(
        document.querySelector('#status').textContent)).observe(document.querySelector('#status'),
        {childList: true, characterData: true, subtree: true}); }""")
    for _ in range(2):
        page.set_input_files("#match-reference", photo)
        page.set_input_files("#match-target", photo)
        page.click("#match-button")
        _wait_status(page, "Matched")
    seen = page.evaluate("window.__seen")
    assert any(re.search(r"[12] s elapsed", t) for t in seen), seen
    assert any("the last one took 3 s" in t or "the last one took 2 s" in t for t in seen), seen


def test_a_fit_that_could_be_turned_round_says_so(page, photo):
    ref, tgt, _ = _match(
        page,
        photo,
        0.95,
        0.95,
        box_on_ref=False,
        ref_extra={"front_rear": {"view": "rear", "p": 0.62}},
        tgt_extra={"front_rear": {"view": "front", "p": 0.97}},
    )
    assert "sees the rear, but could be turned round (p 0.62" in ref, ref
    assert "sees the front (p 0.97)" in tgt and "turned round" not in tgt, tgt
