"""Screenshots of each viewer tab with real data, for docs/screenshots/ (small PNGs: 256 colours).

    .venv/bin/python scripts/screenshots.py [--reports DIR] [--out docs/screenshots]

Runs the service on a temporary data folder (uvicorn in a thread), drives Debian's Chromium
(as tests/browser do) and uses ../shared/data in place: apollo-dev/galleries (fit, match,
three galleries enrolled with their manifest boxes, a recognized probe), cycles-dev/tunnel
(a live tunnel fed eight vehicles) and ``--reports`` (a folder holding a report that
``vmatch evaluate recognition`` wrote, e.g. ``--out DIR/recognition-apollo-dev``).
"""

from __future__ import annotations

import argparse
import base64
import io
import json
import sys
import tempfile
import time
from pathlib import Path

import httpx
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.core.config import Settings  # noqa: E402
from app.main import create_app  # noqa: E402
from tests.app.live import ThreadServer  # noqa: E402
from tests.browser.conftest import ARGS, CHROMIUM  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
GAL = DATA / "apollo-dev" / "galleries"
BOXES = json.loads((GAL / "boxes.json").read_text()) if (GAL / "boxes.json").exists() else {}


def box(rel: str) -> str:
    return ",".join(f"{v:.0f}" for v in BOXES[rel])


def save(page, out: Path, name: str, full: bool = False) -> None:
    png = page.screenshot(full_page=full)
    img = Image.open(io.BytesIO(png)).convert("RGB")
    if img.width > 1100:
        img = img.resize((1100, round(img.height * 1100 / img.width)), Image.LANCZOS)
    img.quantize(256, method=Image.Quantize.MEDIANCUT).save(out / f"{name}.png", optimize=True)
    print(f"{out / name}.png {(out / f'{name}.png').stat().st_size // 1024} KB")


def wait_status(page, prefix: str, timeout_ms: int = 240_000) -> None:
    page.wait_for_function(
        "p => { const s = document.querySelector('#status');"
        " return s.classList.contains('error') || s.textContent.startsWith(p); }",
        arg=prefix,
        timeout=timeout_ms,
    )


def enrol(c: httpx.Client, name: str, files: list[str]) -> None:
    gid = c.post("/v1/galleries", json={"name": name, "spectrum": "visible"}).json()["id"]
    parts = [("image", (Path(f).name, (GAL / f).read_bytes(), "image/png")) for f in files]
    r = c.post(f"/v1/galleries/{gid}/images", files=parts, data={"bbox": [box(f) for f in files]})
    if r.status_code == 202:
        while c.get(f"/v1/jobs/{r.json()['job']}").json()["state"] not in ("done", "failed"):
            time.sleep(0.5)


def feed_tunnel(c: httpx.Client) -> str:
    root = DATA / "cycles-dev" / "tunnel"
    timing = json.loads((root / "timing.json").read_text())["vehicles"]
    ids = sorted(timing, key=lambda i: timing[i]["t_exit_cam1"])[:8]
    tid = c.post(
        "/v1/tunnels",
        json={
            "name": "cycles-dev tunnel",
            "cameras": [{"id": "cam1", "position_m": 0}, {"id": "cam2", "position_m": 500}],
        },
    ).json()["id"]
    events = []
    for cam in ("cam1", "cam2"):
        for i in ids:
            e = {"camera": cam, "id": i, "image_b64": base64.b64encode((root / cam / f"{i}.png").read_bytes()).decode()}
            if cam == "cam1":
                e["t"] = timing[i]["t_exit_cam1"]
            else:
                e.update(t=timing[i]["t_enter_cam2"], speed_kmh=timing[i]["speed_kmh_cam2"])
            events.append(e)
    c.post(f"/v1/tunnels/{tid}/events", json={"events": sorted(events, key=lambda e: e["t"])})
    c.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": x, "t": 1e6} for x in ("cam1", "cam2")]})
    return tid


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reports", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "screenshots")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        settings = Settings(
            data_dir=Path(tmp) / "data",
            database_url=None,
            api_key=None,
            job_workers=1,
            reports_dir=args.reports or Path(tmp) / "reports",
        )
        with ThreadServer(create_app(settings)) as srv, sync_playwright() as p:
            c = httpx.Client(base_url=srv.url, timeout=600)
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)
            page = browser.new_page(viewport={"width": 1280, "height": 900}, base_url=srv.url)

            page.goto("/#fit")
            page.set_input_files("#fit-image", str(GAL / "a0" / "a0_0.png"))
            page.locator("#panel-fit details.opts summary").click()
            page.fill("#fit-bbox", box("a0/a0_0.png"))
            page.click("#fit-button")
            wait_status(page, "Fitted")
            page.locator("#fit-result").scroll_into_view_if_needed()
            page.wait_for_timeout(500)
            save(page, args.out, "fit", full=True)

            page.goto("/")
            for side, rel in (("reference", "a1/a1_0.png"), ("target", "a1/a1_3.png")):
                page.set_input_files(f"#match-{side}", str(GAL / rel))
                page.locator(f"#match-form [name={side}_bbox]").evaluate(
                    "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", box(rel)
                )
            page.click("#match-button")
            wait_status(page, "Matched")
            page.wait_for_timeout(800)
            save(page, args.out, "match", full=True)

            enrol(c, "a1 white sedan", ["a1/a1_0.png", "a1/a1_1.png", "a1/a1_2.png"])
            enrol(c, "a3 black car", ["a3/a3_0.png", "a3/a3_1.png"])
            enrol(c, "a7 yellow car", ["a7/a7_0.png", "a7/a7_1.png"])
            page.goto("/#galleries")
            page.wait_for_function("document.querySelectorAll('.gallery .thumb').length === 7")
            page.wait_for_timeout(800)
            save(page, args.out, "galleries", full=True)

            page.goto("/#recognize")
            page.set_input_files("#recognize-probe", str(GAL / "a1" / "a1_4.png"))
            page.locator("#recognize-form [name=bbox]").evaluate(
                "(el, v) => { el.value = v; el.dispatchEvent(new Event('input')); }", box("a1/a1_4.png")
            )
            page.click("#recognize-button")
            wait_status(page, "Best match")
            page.wait_for_timeout(800)
            save(page, args.out, "recognize", full=True)

            page.goto("/#reports")
            page.wait_for_timeout(1500)
            save(page, args.out, "reports")

            tid = feed_tunnel(c)
            page.goto(f"/static/tunnel.html?id={tid}")
            page.wait_for_function("document.querySelectorAll('#matches tr').length > 0", timeout=60_000)
            page.wait_for_timeout(800)
            save(page, args.out, "tunnel")

            page.goto("/docs")
            page.wait_for_selector(".opblock")
            save(page, args.out, "api")
            browser.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
