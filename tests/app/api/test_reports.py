"""The reports router: listing report folders and serving their files with safe paths."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.api.routes.reports import router
from engine.evaluation.recognition_eval import load_galleries, recognition_rates
from engine.evaluation.report import write_recognition_report
from engine.sim.galleries import paper_vehicles, simulate_gallery_set

pytestmark = pytest.mark.slow


def make_report(root, name="recognition-demo"):
    """A real recognition report folder from a small synthetic set and made-up NMD matrices."""
    gdir = simulate_gallery_set(
        root.parent / f"gallery-{name}", vehicles=paper_vehicles()[:3], images_per_vehicle=3, size=(96, 72), seed=2
    )
    g = load_galleries(gdir)
    same = g.labels[:, None] == g.labels[None, :]
    rng = np.random.default_rng(0)
    matrices = {
        "full": np.where(same, 0.05, 0.2) + rng.uniform(0, 0.05, same.shape),
        "no_illumination": rng.uniform(0, 0.3, same.shape),
    }
    for D in matrices.values():
        np.fill_diagonal(D, np.nan)
    rates = {m: recognition_rates(D, g.labels) for m, D in matrices.items()}
    result = {
        "methods": {m: r.to_json() for m, r in rates.items()},
        "n_vehicles": 3,
        "n_images": g.n_images,
        "images_per_vehicle": 3,
        "spectrum": "visible",
        "timings_s": {},
    }
    return write_recognition_report(root / name, g, result, matrices, rates).parent


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    base = tmp_path_factory.mktemp("reports-api")
    make_report(base / "reports")
    (base / "reports" / "empty-folder").mkdir()
    (base / "secret.txt").write_text("do not serve")
    return base


@pytest.fixture
def client(base):
    app = FastAPI()
    app.include_router(router)
    app.state.reports_dir = base / "reports"
    return TestClient(app)


@pytest.mark.slow
def test_list_reports(client):
    r = client.get("/v1/reports")
    assert r.status_code == 200
    (rep,) = r.json()
    assert rep["name"] == "recognition-demo" and rep["experiment"] == "recognition"
    assert rep["url"] == "/reports/recognition-demo/" and rep["methods"] == ["full", "no_illumination"]
    assert rep["files"] >= 7


def test_page_and_files(client):
    r = client.get("/reports/recognition-demo", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/reports/recognition-demo/"
    page = client.get("/reports/recognition-demo/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert "similarity_full.png" in page.text and "default-src 'none'" in page.headers["content-security-policy"]
    png = client.get("/reports/recognition-demo/cmc_k1.png")
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
    thumb = client.get("/reports/recognition-demo/thumbs/000.jpg")
    assert thumb.status_code == 200 and thumb.headers["content-type"] == "image/jpeg"
    data = client.get("/reports/recognition-demo/results.json").json()
    assert data["experiment"] == "recognition" and len(data["nmd"]["full"]) == 9


@pytest.mark.parametrize(
    "path",
    [
        "/reports/recognition-demo/..%2F..%2Fsecret.txt",
        "/reports/recognition-demo/%2e%2e/%2e%2e/secret.txt",
        "/reports/..%2Fsecret.txt/",
        "/reports/recognition-demo/.hidden.png",
        "/reports/recognition-demo/nope.png",
        "/reports/recognition-demo/table.md.exe",
        "/reports/empty-folder/",
        "/reports/missing/index.html",
        "/reports/recognition-demo/thumbs",
        "/reports/recognition-demo/thumbs/..%2F..%2F..%2Fsecret.txt",
    ],
)
def test_unsafe_or_missing_paths_answer_404(client, path):
    r = client.get(path)
    assert r.status_code == 404, path
    assert "was not found" in r.json()["detail"]


def test_symlink_out_of_the_report_is_refused(client, base):
    link = base / "reports" / "recognition-demo" / "escape.txt"
    link.symlink_to(base / "secret.txt")
    try:
        assert client.get("/reports/recognition-demo/escape.txt").status_code == 404
    finally:
        link.unlink()


def test_no_reports_dir_lists_nothing(tmp_path):
    app = FastAPI()
    app.include_router(router)
    app.state.reports_dir = tmp_path / "absent"
    assert TestClient(app).get("/v1/reports").json() == []


def test_handover_style_report_is_listed(client, base):
    folder = base / "reports" / "handover-tunnel"
    folder.mkdir()
    try:
        (folder / "table.html").write_text("<!doctype html><title>t</title>")
        (folder / "results.json").write_text(json.dumps({"methods": {"sift": {"accuracy": 0.9, "ms_per_pair": 1}}}))
        names = {r["name"]: r["experiment"] for r in client.get("/v1/reports").json()}
        assert names == {"recognition-demo": "recognition", "handover-tunnel": "handover"}
        assert client.get("/reports/handover-tunnel/").text.startswith("<!doctype html>")
    finally:
        shutil.rmtree(folder)
