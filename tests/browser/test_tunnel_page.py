"""The live tunnel page (static/tunnel.html): detections arriving, final matches with both crops
and their confidence, fed over HTTP while the page is open."""

from __future__ import annotations

import base64
import json

import httpx
import pytest

from tests.browser.conftest import screenshot

pytestmark = pytest.mark.browser


def test_live_tunnel_page_shows_detections_and_matches(page, live, shared_data):
    root = shared_data / "cycles-dev" / "tunnel"
    timing = json.loads((root / "timing.json").read_text())["vehicles"]
    ids = sorted(timing, key=lambda i: timing[i]["t_exit_cam1"])[:8]
    c = httpx.Client(base_url=live.url, timeout=60)
    tid = c.post(
        "/v1/tunnels",
        json={
            "name": "browser tunnel",
            "cameras": [{"id": "cam1", "position_m": 0}, {"id": "cam2", "position_m": 500}],
        },
    ).json()["id"]
    page.goto(f"/static/tunnel.html?id={tid}")
    page.wait_for_function("document.getElementById('status').textContent.startsWith('Live')")

    def ev(cam, i):
        e = {"camera": cam, "id": i, "image_b64": base64.b64encode((root / cam / f"{i}.png").read_bytes()).decode()}
        if cam == "cam1":
            e["t"] = timing[i]["t_exit_cam1"]
        else:
            e.update(t=timing[i]["t_enter_cam2"], speed_kmh=timing[i]["speed_kmh_cam2"])
        return e

    events = sorted([ev("cam1", i) for i in ids] + [ev("cam2", i) for i in ids], key=lambda e: e["t"])
    assert c.post(f"/v1/tunnels/{tid}/events", json={"events": events}).status_code == 202
    page.wait_for_function("document.querySelectorAll('#events li').length === 16", timeout=20_000)
    c.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": x, "t": 1e6} for x in ("cam1", "cam2")]})
    n = len(c.get(f"/v1/tunnels/{tid}/matches").json())
    assert n >= 6
    page.wait_for_function(f"document.querySelectorAll('#matches tr').length === {n}", timeout=20_000)
    row = page.locator("#matches tr").first
    assert row.locator("img").count() == 2
    assert (
        row.locator("img").first.evaluate(
            "i => new Promise(r => i.complete ? r(i.naturalWidth) : "
            "i.addEventListener('load', () => r(i.naturalWidth)))"
        )
        > 0
    )
    assert "%" in row.text_content()
    assert f"16 detections, {n} final matches" in page.text_content("#counts")
    screenshot(page, "tunnel")


def test_create_tunnel_form(page, live):
    """The page offers a form instead of "POST one": a bad camera list is refused in place, a
    good one creates the tunnel, selects it and goes live."""
    page.goto("/static/tunnel.html")
    page.fill("#create-name", "form tunnel")
    page.fill("#create-cameras", "cam1:0")
    page.click("#create-button")
    page.wait_for_function("document.getElementById('create-error').textContent.includes('two or more')")
    page.fill("#create-cameras", "west:0, east:750.5")
    page.click("#create-button")
    page.wait_for_function(
        "document.getElementById('status').textContent.includes('tunnel')"
        " && document.getElementById('create-error').textContent === ''"
    )
    made = [t for t in httpx.get(f"{live.url}/v1/tunnels").json() if t["name"] == "form tunnel"]
    assert len(made) == 1
    assert [(c["id"], c["position_m"]) for c in made[0]["cameras"]] == [("west", 0), ("east", 750.5)]
    page.wait_for_function(f"document.getElementById('tunnel').value === '{made[0]['id']}'")
    assert "form tunnel (2 cameras)" in page.inner_text("#tunnel")
    assert page.url.endswith(f"?id={made[0]['id']}")
