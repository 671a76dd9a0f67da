"""End to end through the API with the real fitting path (model choice + pose search, no pose
given): enroll several vehicles (different templates and colours), recognise held-back views of
each (other pose and light), and the right gallery ranks first for most of them."""

from __future__ import annotations

import time

import pytest

from tests.app.conftest import render_shot

pytestmark = pytest.mark.slow

# (gallery, template, body colour); two enrolled views each and one held-back probe.
VEHICLES = [
    ("red sedan", "sedan", (0.72, 0.1, 0.08)),
    ("blue suv", "suv", (0.1, 0.22, 0.7)),
    ("white pickup", "pickup", (0.85, 0.85, 0.82)),
    ("green compact", "compact", (0.15, 0.5, 0.2)),
]
ENROLL_VIEWS = [
    dict(azimuth=30.0, elevation=12.0, light=(0.3, -0.6, -0.7)),
    dict(azimuth=145.0, elevation=15.0, light=(-0.3, -0.6, -0.7)),
]
PROBE_VIEW = dict(azimuth=55.0, elevation=10.0, light=(-0.5, -0.5, -0.7))


def _wait(client, job_id, timeout=600):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if job["state"] in ("done", "failed"):
            return job
        time.sleep(0.2)
    raise AssertionError("enrollment job did not finish")


@pytest.fixture
def client(tmp_path):
    """SQLite only: the storage is covered on PostgreSQL by the other API tests; this one is
    about recognition and costs about a dozen full fits."""
    from fastapi.testclient import TestClient

    from app.core.config import Settings
    from app.main import create_app

    with TestClient(create_app(Settings(data_dir=tmp_path, database_url=None, api_key=None))) as c:
        yield c


def test_recognition_end_to_end_without_given_poses(client):
    for i, (name, model, colour) in enumerate(VEHICLES):
        gid = client.post("/v1/galleries", json={"name": name}).json()["id"]
        shots = [
            render_shot(model, albedo=colour, size=(320, 240), background="gradient", seed=10 * i + k, **v)
            for k, v in enumerate(ENROLL_VIEWS)
        ]
        r = client.post(f"/v1/galleries/{gid}/images", files=[s.part(filename=f"{k}.png") for k, s in enumerate(shots)])
        assert r.status_code == 202, r.text
        job = _wait(client, r.json()["job"])
        assert job["state"] == "done", job
        assert len(job["result"]["images"]) >= 1, job

    hits = []
    for i, (name, model, colour) in enumerate(VEHICLES):
        probe = render_shot(model, albedo=colour, size=(320, 240), background="gradient", seed=100 + i, **PROBE_VIEW)
        r = client.post("/v1/recognize", files=[probe.part("probe")], data={"top_k": "4"})
        assert r.status_code == 200, r.text
        body = r.json()
        ranked = [m["gallery_name"] for m in body["matches"]]
        assert len(ranked) == len(VEHICLES) and body["compared"] >= len(VEHICLES)
        assert body["matches"][0]["previews"]["relit"].startswith("/previews/")
        hits.append(ranked[0] == name)
    assert sum(hits) >= 3, hits
