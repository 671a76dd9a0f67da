"""The recognition report page in headless Chromium, served by the service (app.main, which
includes the reports router): every plot loads (naturalWidth > 0), the rates table is there,
and the report is listed by /v1/reports."""

from __future__ import annotations

import pytest

from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser


@pytest.fixture(scope="module")
def report_server(tmp_path_factory):
    from app.core.config import Settings
    from app.main import create_app
    from tests.app.api.test_reports import make_report  # one report builder for both tests
    from tests.app.live import ThreadServer

    base = tmp_path_factory.mktemp("report-browser")
    make_report(base / "reports", "recognition-browser")
    settings = Settings(
        data_dir=base / "data", database_url=None, api_key=None, job_workers=1, reports_dir=base / "reports"
    )
    with ThreadServer(create_app(settings)) as srv:
        yield srv


def test_report_page_shows_its_plots(browser, report_server):
    ctx = browser.new_context(viewport={"width": 1200, "height": 900}, base_url=report_server.url)
    page = ctx.new_page()
    failed, foreign = [], []
    page.on("requestfailed", lambda req: failed.append(req.url))
    page.on("request", lambda r: None if r.url.startswith(report_server.url) else foreign.append(r.url))
    try:
        listed = page.request.get("/v1/reports").json()
        assert [r["url"] for r in listed] == ["/reports/recognition-browser/"]
        resp = page.goto(listed[0]["url"].rstrip("/"), wait_until="load")
        assert resp is not None and resp.ok
        assert page.url.endswith("/reports/recognition-browser/")  # redirected, for the relative links
        page.wait_for_function("Array.from(document.images).every(i => i.complete)")
        imgs = page.eval_on_selector_all("img", "els => els.map(e => [e.getAttribute('src'), e.naturalWidth])")
        widths = dict(imgs)
        for plot in (
            "recognition_vs_gallery_size.png",
            "cmc_k1.png",
            "similarity_full.png",
            "similarity_no_illumination.png",
        ):
            assert widths.get(plot, 0) > 0, (plot, imgs)
        assert all(w > 0 for _, w in imgs), imgs  # thumbnails too
        assert not failed and not foreign, (failed, foreign)
        header = page.inner_text("table.rates tr")
        assert "k=1" in header and "rank-5" in header
        assert page.locator("table.rates tr").count() == 3  # header + two methods
        screenshot(page, "recognition-report")
    finally:
        ctx.close()


def test_reports_tab_lists_and_opens_the_report(browser, report_server):
    """The viewer's Reports tab lists the folder `vmatch evaluate` wrote (the same report writer),
    shows its plots (loaded), and its link opens the report page."""
    ctx = browser.new_context(viewport={"width": 1200, "height": 900}, base_url=report_server.url)
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto("/#reports")
        page.wait_for_selector("#panel-reports.active .report[data-name=recognition-browser]")
        assert page.locator("#reports-empty").is_hidden()
        card = page.locator(".report[data-name=recognition-browser]")
        assert "recognition" in card.inner_text()
        page.wait_for_function(
            "Array.from(document.querySelectorAll('.report-plots img')).every(i => i.complete && i.naturalWidth > 0)"
        )
        names = card.locator(".report-plots img").evaluate_all("els => els.map(e => e.alt)")
        assert "cmc_k1.png" in names and "recognition_vs_gallery_size.png" in names, names
        screenshot(page, "reports-tab")
        card.locator("a.report-open").click()
        page.wait_for_url("**/reports/recognition-browser/")
        assert page.locator("table.rates tr").count() == 3
        assert not errors, errors
    finally:
        ctx.close()
