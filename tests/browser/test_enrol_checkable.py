"""Enrolment a person can check (#28): a mixed batch (two renders and a text file) enrols the
two and lists the refused one with its reason on the card; the box drawn on the first image
reaches that image's fit and no other; each enrolled image's card shows its fitted box, model,
azimuth and confidence; a fit below the calibrated floor is flagged."""

from __future__ import annotations

import json

import httpx
import pytest

from tests.browser.test_box_drawing import _box, _drag
from tests.browser.test_viewer import BLUE, RED, _wait_status, _write

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from tests.app.conftest import render_shot

    d = tmp_path_factory.mktemp("enrol")
    bad = d / "notes.png"
    bad.write_text("this is not an image")
    return {
        "red": _write(d, "red", render_shot(azimuth=35, elevation=12, size=(320, 240), **RED)),
        "blue": _write(d, "blue", render_shot(azimuth=50, elevation=15, size=(320, 240), seed=3, **BLUE)),
        "bad": str(bad),
    }


def test_mixed_batch_with_a_box_per_image(page, live, files):
    page.goto("/#galleries")
    page.fill("#gallery-name", "Mixed batch")
    page.click("#gallery-create")
    card = page.locator(".gallery", has=page.locator(".g-name", has_text="Mixed batch"))
    card.wait_for()
    card.locator("input[type=file]").set_input_files([files["red"], files["bad"], files["blue"]])
    assert card.locator(".enroll-preview").count() == 3
    card.locator(".enroll-preview").first.evaluate("i => i.complete || new Promise(r => i.onload = r)")
    _drag(page, card.locator(".enroll-preview").first, (0.1, 0.15), (0.9, 0.9))
    drawn = _box(card.locator(".per-box").first.input_value())
    card.locator("button[type=submit]").click()
    status = _wait_status(page, "Enrolled 2 of 3")
    assert "refused: notes.png" in status and "not a PNG, JPEG, WebP or BMP image" in status
    assert "notes.png" in card.locator(".g-refused").text_content()
    page.wait_for_function("document.querySelectorAll('.gallery .thumb').length === 2")
    gid = card.get_attribute("data-id")
    fits = {i["filename"]: i["fit"] for i in httpx.get(f"{live.url}/v1/galleries/{gid}/images").json()}
    assert [round(v) for v in fits["red.png"]["bbox"]] == drawn  # the drawn box reached this image's fit
    assert [round(v) for v in fits["blue.png"]["bbox"]] != drawn
    for thumb in card.locator(".thumb").all():
        cap = thumb.locator("figcaption").text_content()
        assert "°" in cap and "confidence" in cap, cap
        assert thumb.locator(".fit-box").count() == 1
        pic = thumb.locator("img")
        assert "/overlay.png" in pic.get_attribute("src")  # the fitted template's edges over the image
        assert pic.evaluate("i => i.complete && i.naturalWidth || new Promise(r => i.onload = () => r(i.naturalWidth))")


def test_low_confidence_enrolled_fit_is_flagged(page, live):
    gid = httpx.post(f"{live.url}/v1/galleries", json={"name": "Flagged", "spectrum": "visible"}).json()["id"]

    def image(i, conf):
        return {
            "id": f"img{i}",
            "gallery_id": gid,
            "filename": f"f{i}.png",
            "width": 320,
            "height": 240,
            "created_at": "2026-12-23T00:00:00Z",
            "thumbnail": "/static/favicon.svg",
            "fit": {
                "model": "truck",
                "category": "truck",
                "confidence": conf,
                "bbox": [10, 20, 200, 150],
                "spectrum": "visible",
                "albedo": [0.5, 0.5, 0.5],
                "pose": {"azimuth_deg": 88.0, "elevation_deg": 10.0, "distance_m": 9.0},
            },
        }

    page.route(
        f"**/v1/galleries/{gid}/images",
        lambda route: route.fulfill(
            status=200, content_type="application/json", body=json.dumps([image(0, 0.42), image(1, 0.93)])
        ),
    )
    page.goto("/#galleries")
    card = page.locator(f".gallery[data-id='{gid}']")
    page.wait_for_function(f"document.querySelectorAll(\".gallery[data-id='{gid}'] .thumb\").length === 2")
    low = card.locator(".thumb.low-confidence")
    assert low.count() == 1 and low.get_attribute("data-image") == "img0"
    assert "truck" in low.text_content() and "88°" in low.text_content() and "uncertain" in low.text_content()
    assert "uncertain" not in card.locator(".thumb[data-image=img1]").text_content()


def test_refit_an_enrolled_image_with_a_drawn_box(page, live, files):
    """One click on an enrolled image opens its original to draw on; the refit replaces the
    image with one fitted in that box (the gallery keeps one image)."""
    gid = httpx.post(f"{live.url}/v1/galleries", json={"name": "Refit", "spectrum": "visible"}).json()["id"]
    with open(files["red"], "rb") as fh:
        assert (
            httpx.post(
                f"{live.url}/v1/galleries/{gid}/images", files={"image": ("red.png", fh, "image/png")}, timeout=300
            ).status_code
            == 201
        )
    page.goto("/#galleries")
    card = page.locator(f".gallery[data-id='{gid}']")
    card.locator(".thumb .refit-open").click()
    pic = card.locator(".refit .refit-preview")
    pic.evaluate("i => i.complete && i.naturalWidth || new Promise(r => i.onload = r)")
    _drag(page, pic, (0.15, 0.2), (0.85, 0.85))
    drawn = _box(card.locator(".refit-box").input_value())
    card.locator(".refit-go").click()
    _wait_status(page, "Refitted red.png with the box")
    page.wait_for_function(f"document.querySelectorAll(\".gallery[data-id='{gid}'] .thumb\").length === 1")
    assert card.locator(".refit").count() == 0
    imgs = httpx.get(f"{live.url}/v1/galleries/{gid}/images").json()
    assert len(imgs) == 1 and [round(v) for v in imgs[0]["fit"]["bbox"]] == drawn
