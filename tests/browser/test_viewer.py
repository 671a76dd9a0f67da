"""The viewer in headless Chromium: match two uploads, create galleries and enroll with the
progress bar, recognize a probe; one screenshot per page under tests/artifacts/."""

from __future__ import annotations

import re

import pytest

from tests.app.conftest import render_shot
from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser

RED = dict(model="sedan", albedo=(0.7, 0.12, 0.1))
BLUE = dict(model="suv", albedo=(0.12, 0.25, 0.7))


def _wait_status(page, prefix: str, timeout_ms: int = 180_000) -> str:
    """Wait until the status line reports success or an error; assert it is the success."""
    page.wait_for_function(
        "p => { const s = document.querySelector('#status');"
        " return s.classList.contains('error') || s.textContent.startsWith(p); }",
        arg=prefix,
        timeout=timeout_ms,
    )
    text = page.text_content("#status")
    assert text.startswith(prefix), text
    return text


def _write(tmp_path, name, shot):
    p = tmp_path / f"{name}.png"
    p.write_bytes(shot.png)
    return str(p)


@pytest.fixture(scope="module")
def photos(tmp_path_factory):
    d = tmp_path_factory.mktemp("photos")
    shots = {
        "red_a": render_shot(azimuth=35, elevation=12, light=(0.3, -0.6, -0.7), size=(320, 240), **RED),
        "red_b": render_shot(azimuth=35, elevation=14, light=(-0.4, -0.5, -0.75), size=(320, 240), seed=2, **RED),
        "red_probe": render_shot(azimuth=55, elevation=10, light=(0.1, -0.7, -0.7), size=(320, 240), seed=4, **RED),
        "blue_a": render_shot(azimuth=40, elevation=12, light=(0.3, -0.6, -0.7), size=(320, 240), seed=3, **BLUE),
    }
    return {k: _write(d, k, v) for k, v in shots.items()}


def test_match_page(page, photos):
    page.goto("/")
    assert page.title().startswith("vmatch")
    page.set_input_files("#match-reference", photos["red_a"])
    page.set_input_files("#match-target", photos["red_probe"])
    page.click("#match-button")
    _wait_status(page, "Matched")
    nmd = float(page.text_content("#match-nmd"))
    assert 0 <= nmd < 1.0
    # Searched fits: each car template fitted too, and the page says how the NMD used them
    # (our renders: clear templates, the own one).
    assert "each car template (compact, sedan, suv, pickup)" in page.text_content("#match-templates")
    for sel in ("#match-relit", "#match-tgt-rerendered", "#match-ref-overlay", "#match-tgt-overlay"):
        page.wait_for_function(f"document.querySelector('{sel}').naturalWidth > 32")
    assert "model" in page.text_content("#match-ref-fit")
    screenshot(page, "match")


def test_galleries_and_recognize_pages(page, photos):
    page.goto("/#galleries")
    page.wait_for_selector("#galleries-empty:not([hidden])")
    for name in ("Red sedan", "Blue SUV"):
        page.fill("#gallery-name", name)
        page.click("#gallery-create")
        page.wait_for_selector(f".gallery .g-name:text-is('{name}')")
    red = page.locator(".gallery", has=page.locator(".g-name", has_text="Red sedan"))
    blue = page.locator(".gallery", has=page.locator(".g-name", has_text="Blue SUV"))
    # Two images: an enrollment job with a progress bar.
    red.locator("input[type=file]").set_input_files([photos["red_a"], photos["red_b"]])
    red.locator("button[type=submit]").click()
    page.wait_for_selector(".gallery progress:not([hidden])")
    _wait_status(page, "Enrolled 2")
    blue = page.locator(".gallery", has=page.locator(".g-name", has_text="Blue SUV"))
    blue.locator("input[type=file]").set_input_files([photos["blue_a"]])
    blue.locator("button[type=submit]").click()
    _wait_status(page, "Enrolled 1")
    red = page.locator(".gallery", has=page.locator(".g-name", has_text="Red sedan"))
    page.wait_for_function("document.querySelectorAll('.thumb img').length === 3")
    page.wait_for_function("[...document.querySelectorAll('.thumb img')].every(i => i.naturalWidth > 0)")
    assert red.locator(".g-count").text_content() == "2 images"
    screenshot(page, "galleries")

    page.click("#tab-recognize")
    page.set_input_files("#recognize-probe", photos["red_probe"])
    page.click("#recognize-button")
    _wait_status(page, "Best match")
    rows = page.locator("#recognize-list li")
    assert rows.count() == 2
    assert rows.nth(0).locator(".who b").text_content() == "Red sedan"
    assert "best" in rows.nth(0).get_attribute("class")
    nmds = [float(re.search(r"NMD ([0-9.]+)", rows.nth(i).text_content()).group(1)) for i in range(2)]
    assert nmds[0] < nmds[1]
    page.wait_for_function("document.querySelector('#recognize-list li img.relit').naturalWidth > 32")
    assert page.text_content("#status").startswith("Best match: “Red sedan”")
    screenshot(page, "recognize")

    # Deleting a gallery from the page (confirm dialog accepted).
    page.click("#tab-galleries")
    page.on("dialog", lambda d: d.accept())
    page.locator(".gallery", has=page.locator(".g-name", has_text="Blue SUV")).locator(".g-delete").click()
    page.wait_for_function("document.querySelectorAll('.gallery').length === 1")


def test_errors_show_a_sentence(page, tmp_path):
    bad = tmp_path / "notes.png"
    bad.write_text("this is not an image")
    page.goto("/")
    page.set_input_files("#match-reference", str(bad))
    page.set_input_files("#match-target", str(bad))
    page.click("#match-button")
    page.wait_for_selector("#status.error")
    assert "not a PNG, JPEG, WebP or BMP image" in page.text_content("#status")


def test_an_uncertain_fit_asks_for_a_box(page, photos):
    """A fit below the viewer's confidence threshold says so and invites the user to draw a
    box; a confident one does not; a fit whose template was stretched names its adapted height
    and size. The server's answer is stood in for (no fit is run): its
    shape is the contract's, its previews one-pixel data URLs."""
    import json

    pixel = "data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8BQDwAEhQGAhKmMIQAAAABJRU5ErkJggg=="  # noqa: E501

    def fit(confidence, height_scale=1.0):
        return {
            "model": "sedan",
            "category": "sedan",
            "confidence": confidence,
            "albedo": [0.6, 0.1, 0.1],
            "pose": {"azimuth_deg": 30.0, "elevation_deg": 10.0, "distance_m": 9.0},
            "shape": {
                "params": {"length_scale": 1.0, "width_scale": 1.0, "height_scale": height_scale},
                "dimensions_m": [4.708, 1.8, 1.45 * height_scale],
            },
            "timings_ms": {"total": 800.0},
        }

    answer = {
        "nmd": 0.12,
        "reference": fit(0.2, 1.4),
        "target": fit(0.9),
        "previews": {k: pixel for k in ("relit", "target_rerendered", "reference_overlay", "target_overlay")},
    }
    page.route(
        "**/v1/match", lambda route: route.fulfill(status=200, content_type="application/json", body=json.dumps(answer))
    )
    page.goto("/")
    page.set_input_files("#match-reference", photos["red_a"])
    page.set_input_files("#match-target", photos["red_b"])
    page.click("#match-button")
    _wait_status(page, "Matched")
    assert "Uncertain fit" in page.text_content("#match-ref-fit")
    assert "confidence 20 %" in page.text_content("#match-ref-fit")
    assert "Uncertain fit" not in page.text_content("#match-tgt-fit")
    assert "confidence 90 %" in page.text_content("#match-tgt-fit")
    # The adapted shape is named where the template was stretched, not otherwise.
    assert "1.4× its height: 4.71 × 1.80 × 2.03 m" in page.text_content("#match-ref-fit")
    assert "its height" not in page.text_content("#match-tgt-fit")
