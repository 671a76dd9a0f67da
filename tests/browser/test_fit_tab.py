"""The Fit tab on a real-photo-like image (apollo-dev/galleries, an ApolloCar3D car rendered in a
street scene), fitted for real: the template overlay and the re-render beside the input, the
category with its runners-up and scores, the pose, the shape, the confidence with a plain
reading, the paint swatch and the fit JSON (which carries the box that was typed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.photometry.paint import srgb_to_lab
from tests.browser.conftest import screenshot
from tests.browser.test_viewer import _wait_status

pytestmark = pytest.mark.browser

LOADED = "s => { const i = document.querySelector(s); return i.complete && i.naturalWidth > 32; }"


def test_fit_tab_on_an_apollo_image(page, shared_data):
    root = shared_data / "apollo-dev" / "galleries"
    box = json.loads((root / "boxes.json").read_text())["a0/a0_0.png"]
    page.goto("/#fit")
    page.set_input_files("#fit-image", str(root / "a0" / "a0_0.png"))
    page.locator("#panel-fit details.opts summary").click()
    page.fill("#fit-bbox", ",".join(f"{v:.0f}" for v in box))
    page.click("#fit-button")
    _wait_status(page, "Fitted")
    for sel in ("#fit-input", "#fit-overlay", "#fit-rerendered"):
        page.wait_for_function(LOADED, arg=sel)
    assert "/previews/" in page.get_attribute("#fit-overlay", "src")
    pose = page.text_content("#fit-pose")
    assert "azimuth" in pose and "elevation" in pose and "distance" in pose
    conf = page.text_content("#fit-confidence")
    assert "%" in conf and "such fits have the right view" in conf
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
