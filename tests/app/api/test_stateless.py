"""Two API processes on one database and one store (two apps, each with its own services,
caches and calibrations in memory, as two uvicorn processes have): what one changes, the
other answers correctly."""

from __future__ import annotations

import pytest

from tests.app.conftest import known_pose_fields, render_shot

pytestmark = pytest.mark.slow


def _recognize(client, probe) -> list[str]:
    r = client.post("/v1/recognize", files=[probe.part("probe")], data={**known_pose_fields(probe), "top_k": "5"})
    assert r.status_code in (200, 404), r.text
    return [m["gallery_name"] for m in r.json().get("matches", [])]


def test_a_gallery_deleted_through_one_process_is_gone_for_the_other(client_factory, shot, shot2):
    a, b = client_factory(), client_factory()
    blue = render_shot(azimuth=40.0, albedo=(0.1, 0.25, 0.7), light=(0.5, -0.5, -0.7), seed=3)
    ids = {}
    for name, s in (("red", shot), ("blue", blue)):
        g = a.post("/v1/galleries", json={"name": name}).json()
        assert a.post(f"/v1/galleries/{g['id']}/images", files=[s.part()], data=known_pose_fields(s)).status_code == 201
        ids[name] = g["id"]
    assert _recognize(b, shot2) == ["red", "blue"]  # b's fit cache now holds both galleries' fits
    assert a.delete(f"/v1/galleries/{ids['red']}").status_code == 204
    assert _recognize(b, shot2) == ["blue"]
    assert b.get(f"/v1/galleries/{ids['red']}").status_code == 404
    assert [g["name"] for g in b.get("/v1/galleries").json()] == ["blue"]


def test_an_image_deleted_through_one_process_is_not_ranked_by_the_other(client_factory, shot, shot2):
    a, b = client_factory(), client_factory()
    g = a.post("/v1/galleries", json={"name": "red"}).json()
    r = a.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot))
    image_id = r.json()["images"][0]["id"]
    assert _recognize(b, shot2) == ["red"]
    assert a.delete(f"/v1/images/{image_id}").status_code == 204
    assert _recognize(b, shot2) == []  # nothing of the spectrum is enrolled any more


def test_a_calibration_put_through_one_process_is_in_force_in_the_other(client_factory):
    a, b = client_factory(calibration_ttl_s=0), client_factory(calibration_ttl_s=0)
    default = b.get("/v1/calibrations/visible").json()
    assert default["origin"] != "uploaded"
    record = dict(default["calibration"])
    record["source"] = {**record.get("source", {}), "note": "uploaded through process a"}
    r = a.put("/v1/calibrations/visible", json=record)
    assert r.status_code == 200, r.text
    got = b.get("/v1/calibrations/visible").json()
    assert got["origin"] == "uploaded" and got["calibration"]["source"]["note"] == "uploaded through process a"
    assert a.delete("/v1/calibrations/visible").status_code == 200
    assert b.get("/v1/calibrations/visible").json()["origin"] == default["origin"]


def test_a_preview_written_by_one_process_is_served_by_the_other(client_factory, tmp_path, shot):
    store = tmp_path / "store"
    a, b = client_factory(store_dir=store), client_factory(store_dir=store)
    r = a.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 200, r.text
    url = r.json()["previews"]["overlay"]
    assert (store / "previews" / url.rsplit("/", 1)[1]).is_file()
    got = b.get(url)
    assert got.status_code == 200 and got.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_two_real_server_processes_agree_after_a_deletion(tmp_path, shot, shot2):
    """The same with two ``vmatch serve`` processes on one SQLite file, as in a deployment
    (queue backend: a server starting fails no job; no job is sent here, so no broker is needed)."""
    import httpx

    from tests.app.live import free_port, start_serve

    env = {
        "VMATCH_JOB_BACKEND": "celery",
        "VMATCH_BROKER_URL": "redis://127.0.0.1:9/0",
        "VMATCH_STORE_DIR": str(tmp_path / "store"),
    }
    procs = []
    try:
        urls = []
        for _ in range(2):
            port = free_port()
            procs.append(start_serve(tmp_path / "data", port, extra_env=env))
            urls.append(f"http://127.0.0.1:{port}")
        a, b = (httpx.Client(base_url=u, timeout=120) for u in urls)
        g = a.post("/v1/galleries", json={"name": "red"}).json()
        assert (
            a.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).status_code
            == 201
        )
        assert _recognize(b, shot2) == ["red"]
        assert a.delete(f"/v1/galleries/{g['id']}").status_code == 204
        assert _recognize(b, shot2) == []
        assert b.get(f"/v1/galleries/{g['id']}").status_code == 404
    finally:
        for p in procs:
            p.terminate()
            p.wait(timeout=20)
