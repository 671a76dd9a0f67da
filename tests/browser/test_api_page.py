"""The API page (/docs, /redoc) with the network cut: every request that does not go to our
loopback server is aborted, and Swagger UI still renders its operation list (its assets are
served by the app from the fastapi-offline package, not a CDN). Also the favicon."""

from __future__ import annotations

import pytest

from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser


def _cut_network(page, base: str) -> list[str]:
    aborted: list[str] = []

    def handle(route):
        url = route.request.url
        if url.startswith(base) or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            aborted.append(url)
            route.abort()

    page.route("**/*", handle)
    return aborted


def test_api_page_renders_operations_offline(page, live):
    aborted = _cut_network(page, live.url)
    page.goto("/docs")
    page.wait_for_selector(".opblock", timeout=20_000)
    paths = page.eval_on_selector_all(".opblock-summary-path", "els => els.map(e => e.textContent.trim())")
    assert "/v1/match" in " ".join(paths) and len(paths) >= 20, paths
    assert page.locator(".opblock-tag").count() >= 5  # the routers' tags
    assert not aborted, aborted
    screenshot(page, "api")


def test_redoc_and_favicon_offline(browser, live):
    # Own context: ReDoc's sidebar asks the vendor's CDN for its "by Redocly" logo, which is
    # aborted here (a decoration; the page must render without it).
    ctx = browser.new_context(viewport={"width": 1280, "height": 900}, base_url=live.url)
    page = ctx.new_page()
    try:
        aborted = _cut_network(page, live.url)
        page.goto("/redoc")
        page.wait_for_function(
            "document.querySelectorAll('[data-section-id^=\"operation/\"]').length >= 20", timeout=20_000
        )
        assert all(u.endswith("logo-mini.svg") for u in aborted), aborted
        assert page.request.get("/favicon.ico").headers["content-type"].startswith("image/svg")
        page.goto("/")
        href = page.get_attribute("link[rel=icon]", "href")
        assert page.request.get(href).ok
    finally:
        ctx.close()
