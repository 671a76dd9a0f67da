"""Headless Chromium (Debian's /usr/bin/chromium) driven by Python playwright; the service runs
in uvicorn on a thread with a temporary data folder. A missing chromium skips these tests, except
under ``make test`` (``VMATCH_REQUIRE_BROWSER=1``), where it fails them: every test must run."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
ARTIFACTS = Path(__file__).resolve().parents[1] / "artifacts"


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        why = "/usr/bin/chromium is missing (apt-get install -y chromium, or `make test-deps`)"
        if os.environ.get("VMATCH_REQUIRE_BROWSER") == "1":
            pytest.fail(why)
        pytest.skip(why)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    from app.core.config import Settings
    from app.main import create_app
    from tests.app.live import ThreadServer

    settings = Settings(
        data_dir=tmp_path_factory.mktemp("browser-data"), database_url=None, api_key=None, job_workers=1
    )
    with ThreadServer(create_app(settings)) as srv:
        yield srv


@pytest.fixture
def page(browser, live):
    ctx = browser.new_context(viewport={"width": 1280, "height": 900}, base_url=live.url)
    pg = ctx.new_page()
    errors: list[str] = []
    pg.on("pageerror", lambda e: errors.append(str(e)))
    # Nothing beyond our server: any other request fails the test.
    foreign: list[str] = []
    pg.on(
        "request",
        lambda r: None if r.url.startswith(live.url) or r.url.startswith(("blob:", "data:")) else foreign.append(r.url),
    )
    yield pg
    ctx.close()
    assert not errors, errors
    assert not foreign, foreign


def screenshot(page, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / f"viewer-{name}.png"
    page.screenshot(path=str(path), full_page=True)
    return path
