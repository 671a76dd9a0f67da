"""Errors where the user is looking: an enrolment refused on a gallery card far down the page is
written on that card, and the status line stays in view (sticky) while the page is scrolled."""

from __future__ import annotations

import httpx
import pytest

pytestmark = pytest.mark.browser

IN_VIEW = (
    "el => { const r = el.getBoundingClientRect();"
    " return r.height > 0 && r.top >= 0 && r.bottom <= window.innerHeight; }"
)


def test_enrol_error_on_a_low_card_is_in_view(page, live, tmp_path):
    with httpx.Client(base_url=live.url) as c:
        for i in range(8):
            assert c.post("/v1/galleries", json={"name": f"errors {i}", "spectrum": "visible"}).status_code == 201
    bad = tmp_path / "notes.png"
    bad.write_text("this is not an image")
    page.set_viewport_size({"width": 1280, "height": 600})
    page.goto("/#galleries")
    page.wait_for_function("document.querySelectorAll('.gallery').length >= 8")
    last = page.locator(".gallery").last
    last.scroll_into_view_if_needed()
    last.locator("input[type=file]").set_input_files(str(bad))
    last.locator("button[type=submit]").click()
    page.wait_for_selector("#status.error")
    msg = last.locator(".g-progress-text")
    assert "not a PNG, JPEG, WebP or BMP image" in msg.text_content()
    assert "error-inline" in msg.get_attribute("class")
    assert msg.evaluate(IN_VIEW)
    assert page.evaluate("window.scrollY") > 0  # the card is below the first screen
    assert page.locator("#status").evaluate(IN_VIEW)  # sticky: visible though the page is scrolled
