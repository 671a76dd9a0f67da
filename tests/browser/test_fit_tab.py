"""The Fit tab on a real photograph (vehicle-rear, a traffic camera's frame) and on a
real-photo-like image (apollo-dev/galleries, an ApolloCar3D car rendered in a street scene),
fitted for real. The apollo-dev one, in full: the template overlay and the re-render beside the
input, the category with its runners-up and scores, the pose, the shape, the confidence with a
plain reading, the paint swatch and the fit JSON (which carries the box that was typed)."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from engine.photometry.paint import srgb_to_lab
from tests.browser.conftest import screenshot
from tests.browser.test_progress_line import COLLECT
from tests.browser.test_viewer import _wait_status

pytestmark = pytest.mark.browser

LOADED = "s => { const i = document.querySelector(s); return i.complete && i.naturalWidth > 32; }"


def _fitted(page) -> tuple[str, str]:
    """Wait for the fit; the three pictures loaded, the pose and the confidence shown as the fit
    JSON has them (the number with a plain reading); returns their texts."""
    _wait_status(page, "Fitted", timeout_ms=600_000)
    for sel in ("#fit-input", "#fit-overlay", "#fit-rerendered"):
        page.wait_for_function(LOADED, arg=sel)
    assert "/previews/" in page.get_attribute("#fit-overlay", "src")
    pose = page.text_content("#fit-pose")
    assert "azimuth" in pose and "elevation" in pose and "distance" in pose
    conf = page.text_content("#fit-confidence")
    fit = json.loads(page.text_content("#fit-json"))
    assert f"{round(100 * fit['confidence'])} %: " in conf
    assert f"azimuth {round(fit['pose']['azimuth_deg']) % 360}°" in pose
    return pose, conf


def test_fit_tab_on_an_apollo_image(page, shared_data):
    root = shared_data / "apollo-dev" / "galleries"
    box = json.loads((root / "boxes.json").read_text())["a0/a0_0.png"]
    page.goto("/#fit")
    page.set_input_files("#fit-image", str(root / "a0" / "a0_0.png"))
    page.locator("#panel-fit details.opts summary").click()
    page.fill("#fit-bbox", ",".join(f"{v:.0f}" for v in box))
    page.click("#fit-button")
    pose, conf = _fitted(page)
    assert "such fits have the right view" in conf
    assert "draw the vehicle's box" not in conf  # the box was given
    runners = page.locator("#fit-runners li")
    assert runners.count() >= 3 and "(chosen)" in runners.first.text_content()
    assert "m (length × width × height)" in page.text_content("#fit-shape")
    assert page.locator("#fit-paint .swatch").count() == 1
    fit = json.loads(page.text_content("#fit-json"))
    # The swatch is drawn in the colour of the contract's paint (CIELAB -> sRGB in the page), with its name.
    rgb = [int(v) / 255 for v in page.get_attribute("#fit-paint .swatch", "data-rgb").split(",")]
    assert np.allclose(srgb_to_lab(rgb), fit["paint"]["lab"], atol=1.5), (rgb, fit["paint"])
    assert fit["paint"]["name"] and fit["paint"]["name"] in page.text_content("#fit-paint")
    assert fit["model"] in page.text_content("#fit-category") and "previews" not in fit
    assert [round(v) for v in fit["bbox"]] == [round(v) for v in box] or abs(fit["bbox"][0] - box[0]) < 2
    page.click("#fit-copy")
    page.wait_for_function("document.getElementById('status').textContent.includes('fit JSON')")
    screenshot(page, "fit")


def test_fit_tab_on_a_real_photo(page, shared_data):
    """A real photograph (vehicle-rear's car1_1.png: a white VW Gol seen from behind by a traffic
    camera, ~530 x 440 px), no box: the overlay, pose and confidence are shown, and while it ran
    the stage line named the fit's stage with an estimate (static/progress.js)."""
    page.goto("/#fit")
    page.evaluate(COLLECT, "#fit-stage .stage-line")
    page.set_input_files("#fit-image", str(shared_data / "vehicle-rear" / "car1_1.png"))
    page.click("#fit-button")
    _fitted(page)
    lines = page.evaluate("window.__lines")
    # Each poll shows one of the fit's three stages with the time left (a stage may pass between
    # polls; on a busy machine a poll can land while the upload is still being received).
    labels = (
        "Receiving the upload",
        "Reading the image",
        "Fitting the image: pose search, paint and light",
        "Drawing the overlay",
    )
    shown = [t for t in lines if re.match(r"^.+, stage [1-3] of 3 — about \d+ s left", t)]
    assert shown and all(t.startswith(labels) for t in shown), lines
