"""The recognition report page in headless Chromium, served by the service (app.main, which
includes the reports router): every plot loads (naturalWidth > 0), the rates table is there,
and the report is listed by /v1/reports; the Reports tab opens it, and opens a report that
`vmatch evaluate recognition` wrote itself (the CLI run on a small synthetic set)."""

from __future__ import annotations

import contextlib
import io

import pytest

from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser


@contextlib.contextmanager
def serving_reports(base):
    """The service on a thread with ``base/reports`` as its reports folder."""
    from app.core.config import Settings
    from app.main import create_app
    from tests.app.live import ThreadServer

    settings = Settings(
        data_dir=base / "data", database_url=None, api_key=None, job_workers=1, reports_dir=base / "reports"
    )
    with ThreadServer(create_app(settings)) as srv:
        yield srv


@pytest.fixture(scope="module")
def report_server(tmp_path_factory):
    from tests.app.api.test_reports import make_report  # one report builder for both tests

    base = tmp_path_factory.mktemp("report-browser")
    make_report(base / "reports", "recognition-browser")
    with serving_reports(base) as srv:
        yield srv


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A report that `vmatch evaluate recognition` itself wrote: the CLI on a small synthetic
    set (three vehicles, two images each, known poses, two methods)."""
    from app.cli import main
    from engine.sim.galleries import paper_vehicles, simulate_gallery_set

    base = tmp_path_factory.mktemp("evaluated")
    g = simulate_gallery_set(base / "galleries", vehicles=paper_vehicles()[:3], images_per_vehicle=2, size=(120, 90))
    argv = ["evaluate", "recognition", str(g), "--known-poses", "--workers", "1"]
    argv += ["--methods", "average_texture,no_illumination", "--out", str(base / "reports" / "recognition-cli")]
    with pytest.MonkeyPatch.context() as mp, contextlib.redirect_stdout(io.StringIO()) as out:
        mp.setenv("VMATCH_CACHE_DIR", str(base / "cache"))
        code = main(argv)
    assert code == 0, out.getvalue()[-2000:]
    with serving_reports(base) as srv:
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


@pytest.mark.parametrize(
    "server, name, plots",
    [
        ("report_server", "recognition-browser", ("cmc_k1.png", "recognition_vs_gallery_size.png")),
        ("evaluated", "recognition-cli", ("cmc_k1.png",)),
    ],
)
def test_reports_tab_lists_and_opens_the_report(browser, request, server, name, plots):
    """The viewer's Reports tab lists the folder, shows its plots (loaded), and its link opens the
    report page with one rates row per method: a report from the writer `vmatch evaluate` uses,
    and one `vmatch evaluate recognition` wrote itself."""
    srv = request.getfixturevalue(server)
    ctx = browser.new_context(viewport={"width": 1200, "height": 900}, base_url=srv.url)
    page = ctx.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        page.goto("/#reports")
        page.wait_for_selector(f"#panel-reports.active .report[data-name={name}]")
        assert page.locator("#reports-empty").is_hidden()
        card = page.locator(f".report[data-name={name}]")
        assert "recognition" in card.inner_text()
        page.wait_for_function(
            "Array.from(document.querySelectorAll('.report-plots img')).every(i => i.complete && i.naturalWidth > 0)"
        )
        names = card.locator(".report-plots img").evaluate_all("els => els.map(e => e.alt)")
        assert all(p in names for p in plots), names
        screenshot(page, "reports-tab" if server == "report_server" else "reports-tab-cli")
        card.locator("a.report-open").click()
        page.wait_for_url(f"**/reports/{name}/")
        assert page.locator("table.rates tr").count() == 3  # header + two methods
        assert not errors, errors
    finally:
        ctx.close()
