"""Drawing the vehicle box by dragging on an upload preview (attachBoxDrawing in static/app.js):
the x,y,w,h input gets the box in the image's natural pixels, for the Match reference, the
Recognize probe and gallery enrolment; a click sets nothing, Clear box and Escape clear it,
a typed box is drawn, and a Match sends the dragged box to the server."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from tests.app.conftest import render_shot
from tests.browser.conftest import screenshot
from tests.browser.test_viewer import _wait_status

pytestmark = pytest.mark.browser

W, H = 640, 480  # the test image; its preview is shown much smaller (max-height 180 px)
TOL = 2  # px, in natural pixels


@pytest.fixture(scope="module")
def images(tmp_path_factory):
    d = tmp_path_factory.mktemp("box-images")
    img = np.zeros((H, W, 3), np.uint8)
    img[:] = (90, 120, 150)
    cv2.rectangle(img, (200, 150), (440, 330), (30, 30, 200), -1)
    big = d / "big.png"
    cv2.imwrite(str(big), img)
    small = d / "small.png"
    cv2.imwrite(str(small), cv2.resize(img, (320, 240)))
    car = d / "car.png"
    car.write_bytes(render_shot(size=(320, 240)).png)
    car2 = d / "car2.png"
    car2.write_bytes(render_shot(azimuth=55, elevation=10, light=(0.1, -0.7, -0.7), size=(320, 240), seed=4).png)
    return {"big": str(big), "small": str(small), "car": str(car), "car2": str(car2)}


def _geometry(page, img):
    """The preview's box on screen and its natural size (img: a selector or a locator)."""
    loc = page.locator(img) if isinstance(img, str) else img
    loc.wait_for(state="visible")
    page.wait_for_function("i => i.complete && i.naturalWidth > 0", arg=loc.element_handle())
    return loc.evaluate(
        "i => { const r = i.getBoundingClientRect();"
        " return {x: r.left, y: r.top, w: r.width, h: r.height,"
        " nw: i.naturalWidth, nh: i.naturalHeight}; }"
    )


def _expected(g, a, b):
    """The natural-pixel box [x, y, w, h] that a drag between screen points a and b should give."""

    def nat(p):
        return (
            min(max((p[0] - g["x"]) * g["nw"] / g["w"], 0), g["nw"]),
            min(max((p[1] - g["y"]) * g["nh"] / g["h"], 0), g["nh"]),
        )

    (ax, ay), (bx, by) = nat(a), nat(b)
    x0, y0, x1, y1 = min(ax, bx), min(ay, by), max(ax, bx), max(ay, by)
    return [round(x0), round(y0), round(x1 - x0), round(y1 - y0)]


def _drag(page, img, frac_a, frac_b):
    """Drag with the mouse between two points given as fractions of the displayed preview;
    returns the box expected in the input."""
    g = _geometry(page, img)
    a = (g["x"] + frac_a[0] * g["w"], g["y"] + frac_a[1] * g["h"])
    b = (g["x"] + frac_b[0] * g["w"], g["y"] + frac_b[1] * g["h"])
    page.mouse.move(*a)
    page.mouse.down()
    page.mouse.move(*b, steps=6)
    page.mouse.up()
    return _expected(g, a, b)


def _box(text):
    vals = [int(v) for v in text.split(",")]
    assert len(vals) == 4, text
    return vals


def _assert_close(got, want, tol=TOL):
    assert all(abs(g - w) <= tol for g, w in zip(got, want)), (got, want)


def _overlay_in_pixels(page, img):
    """Where the drawn overlay lies, converted back to natural pixels (None when hidden)."""
    loc = page.locator(img) if isinstance(img, str) else img
    return loc.evaluate(
        "i => { const o = i.parentElement.querySelector('.box'); if (o.hidden) return null;"
        " const r = i.getBoundingClientRect(), b = o.getBoundingClientRect();"
        " const sx = i.naturalWidth / r.width, sy = i.naturalHeight / r.height;"
        " return [(b.left - r.left) * sx, (b.top - r.top) * sy, b.width * sx, b.height * sy]; }"
    )


def test_drag_on_match_reference_fills_the_box_in_natural_pixels(page, images):
    page.goto("/")
    page.set_input_files("#match-reference", images["big"])
    img, field = "#match-reference-preview", "[name=reference_bbox]"
    g = _geometry(page, img)
    assert (g["nw"], g["nh"]) == (W, H) and g["w"] < W / 2  # shown scaled down
    hint = page.locator("#match-form .hint").first.inner_text()
    assert "Drag on the image to draw the vehicle's box (optional)" in hint

    want = _drag(page, img, (0.3, 0.25), (0.7, 0.75))
    got = _box(page.input_value(field))
    _assert_close(got, want)
    _assert_close(got, [192, 120, 256, 240], tol=4)  # and roughly the middle of the 640x480 image
    _assert_close(_overlay_in_pixels(page, img), got)
    screenshot(page, "box-drawn")

    # Dragged backwards and beyond the image: corners swap, the box is clamped to the image.
    want = _drag(page, img, (0.9, 0.8), (1.4, -0.3))
    got = _box(page.input_value(field))
    _assert_close(got, want)
    assert got[0] + got[2] == W and got[1] == 0

    # A click (no drag) keeps the box.
    before = page.input_value(field)
    g = _geometry(page, img)
    page.mouse.click(g["x"] + 0.5 * g["w"], g["y"] + 0.5 * g["h"])
    page.mouse.move(g["x"] + 10, g["y"] + 10)
    page.mouse.down()
    page.mouse.move(g["x"] + 12, g["y"] + 40)  # 2 px wide: still a click
    page.mouse.up()
    assert page.input_value(field) == before

    # The overlay stays on the box when the preview is shown at another size: taller previews,
    # then a narrower window (the preview is then as wide as its column).
    page.add_style_tag(content=".upload-preview { max-height: 360px !important; }")
    wide = _geometry(page, img)["w"]
    assert wide > g["w"] * 1.3
    _assert_close(_overlay_in_pixels(page, img), _box(before))
    page.set_viewport_size({"width": 600, "height": 900})
    assert _geometry(page, img)["w"] < wide * 0.8
    _assert_close(_overlay_in_pixels(page, img), _box(before))

    # Clear box empties the input and hides the overlay.
    page.locator("#match-form .drop").first.locator(".box-clear").click()
    assert page.input_value(field) == ""
    assert _overlay_in_pixels(page, img) is None

    # Typing a box draws it; Escape on the image clears it.
    assert page.locator("#match-form details").first.get_attribute("open") is not None  # opened by the drag
    page.fill(field, "100,50,200,300")
    _assert_close(_overlay_in_pixels(page, img), [100, 50, 200, 300], tol=1)
    page.locator("#match-form .boxframe").first.focus()
    page.keyboard.press("Escape")
    assert page.input_value(field) == ""
    assert _overlay_in_pixels(page, img) is None


def test_drag_on_recognize_probe_mouse_and_touch(page, images):
    page.goto("/#recognize")
    page.set_input_files("#recognize-probe", images["small"])
    img, field = "#recognize-probe-preview", "#recognize-form [name=bbox]"
    want = _drag(page, img, (0.1, 0.2), (0.6, 0.9))
    got = _box(page.input_value(field))
    _assert_close(got, want)
    assert page.locator("#recognize-form details").get_attribute("open") is not None  # the numbers are shown

    # A touch drag (pointer events from touch) draws a box too.
    g = _geometry(page, img)
    a, b = (g["x"] + 0.2 * g["w"], g["y"] + 0.1 * g["h"]), (g["x"] + 0.8 * g["w"], g["y"] + 0.5 * g["h"])
    cdp = page.context.new_cdp_session(page)
    cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": [{"x": a[0], "y": a[1]}]})
    for t in (0.25, 0.5, 0.75, 1.0):
        pt = {"x": a[0] + t * (b[0] - a[0]), "y": a[1] + t * (b[1] - a[1])}
        cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": [pt]})
    cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
    _assert_close(_box(page.input_value(field)), _expected(g, a, b))

    page.locator("#recognize-form .box-clear").click()
    assert page.input_value(field) == ""


def test_drag_on_enrolment_preview_and_the_box_is_sent(page, images):
    page.goto("/#galleries")
    page.fill("#gallery-name", "Box test")
    page.click("#gallery-create")
    card = page.locator(".gallery", has=page.locator(".g-name", has_text="Box test"))
    card.wait_for()
    card.locator("input[type=file]").set_input_files([images["big"], images["small"]])
    assert card.locator(".enroll-preview").count() == 2  # one preview (and one box) per file
    img = card.locator(".enroll-preview").first
    g = _geometry(page, img)
    assert (g["nw"], g["nh"]) == (W, H)  # the first selected file
    want = _drag(page, img, (0.2, 0.3), (0.8, 0.7))
    got = _box(card.locator(".per-box").first.input_value())
    _assert_close(got, want)
    _assert_close(_overlay_in_pixels(page, img), got)
    screenshot(page, "box-enroll")

    # The enrol request carries that box (answered here, without fitting: the form is what is tested).
    sent = []

    def fake_enrol(route):
        sent.append(route.request.post_data_buffer)
        route.fulfill(status=202, content_type="application/json", body=json.dumps({"job": "nope"}))

    page.route(
        "**/v1/galleries/*/images",
        lambda route: fake_enrol(route) if route.request.method == "POST" else route.continue_(),
    )
    page.route(
        "**/v1/jobs/nope",
        lambda route: route.fulfill(
            status=200,
            content_type="application/json",
            body=json.dumps({"state": "done", "done": 2, "total": 2, "result": {"errors": []}}),
        ),
    )
    card.locator("button[type=submit]").click()
    _wait_status(page, "Enrolled 2", timeout_ms=20_000)
    assert len(sent) == 1
    # One box per image, in order: the drawn one, then a blank one (the second image: no box).
    assert b'name="bbox"\r\n\r\n' + ",".join(map(str, got)).encode() + b"\r\n" in sent[0]
    assert b'name="bbox"\r\n\r\n\r\n' in sent[0] and sent[0].count(b'name="bbox"') == 2
    assert sent[0].count(b'name="image"') == 2
    assert card.locator(".enroll-preview").count() == 0  # files enrolled: the previews go

    card.locator("input[type=file]").set_input_files([images["small"]])
    _drag(page, card.locator(".enroll-preview").first, (0.2, 0.3), (0.8, 0.7))
    assert card.locator(".per-box").first.input_value() != ""
    card.locator(".box-clear").click()
    assert card.locator(".per-box").first.input_value() == ""


def test_match_sends_the_dragged_box(page, images):
    page.goto("/")
    page.set_input_files("#match-reference", images["car"])
    page.set_input_files("#match-target", images["car2"])
    want = _drag(page, "#match-reference-preview", (0.05, 0.1), (0.95, 0.9))
    box = page.input_value("[name=reference_bbox]")
    _assert_close(_box(box), want)
    assert page.input_value("[name=target_bbox]") == ""
    sent = []  # the request body, seen on its way (request events carry no multipart body with files)
    page.route("**/v1/match", lambda route: (sent.append(route.request.post_data_buffer), route.continue_()))
    with page.expect_response(lambda r: r.url.endswith("/v1/match")) as info:
        page.click("#match-button")
    resp = info.value
    assert len(sent) == 1
    assert b'name="reference_bbox"\r\n\r\n' + box.encode() + b"\r\n" in sent[0]
    assert resp.ok, resp.text()
    assert resp.json()["reference"]["bbox"] == _box(box)  # the fit used the dragged box
    _wait_status(page, "Matched")
