"""Enrollment jobs: several images answer 202 and a job with progress; failures per image;
jobs cut off by a restart read failed with a reason."""

from __future__ import annotations

import time

import pytest

from tests.app.conftest import known_pose_fields


def wait_job(client, job_id: str, timeout: float = 60.0) -> dict:
    t_end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < t_end:
        job = client.get(f"/v1/jobs/{job_id}").json()
        seen.append((job["state"], job["done"]))
        if job["state"] in ("done", "failed"):
            job["_seen"] = seen
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} did not finish: {seen[-3:]}")


def test_enroll_several_images_runs_a_job(client, shot):
    g = client.post("/v1/galleries", json={"name": "red sedan"}).json()
    # Known model + pose apply to every image of the request: send two copies of one view.
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename="a.png"), shot.part(filename="b.png")],
        data=known_pose_fields(shot),
    )
    assert r.status_code == 202, r.text
    job_id = r.json()["job"]
    assert r.headers["location"] == f"/v1/jobs/{job_id}"
    job = wait_job(client, job_id)
    assert job["state"] == "done" and job["done"] == job["total"] == 2 and "error" not in job
    assert job["gallery_id"] == g["id"] and job["kind"] == "enroll"
    ids = [x["id"] for x in job["result"]["images"]]
    assert [x["filename"] for x in job["result"]["images"]] == ["a.png", "b.png"]
    assert job["result"]["errors"] == []
    listed = client.get(f"/v1/galleries/{g['id']}/images").json()
    assert sorted(x["id"] for x in listed) == sorted(ids)
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 2


def test_job_keeps_good_images_and_reports_bad_ones(client, shot):
    g = client.post("/v1/galleries", json={"name": "partly"}).json()
    broken = bytearray(shot.png)
    broken[60:400] = b"\x00" * 340  # header and IEND intact (passes the checks), pixels damaged
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename="good.png"), ("image", ("bad.png", bytes(broken), "image/png"))],
        data=known_pose_fields(shot),
    )
    assert r.status_code == 202
    job = wait_job(client, r.json()["job"])
    assert job["state"] == "done" and job["done"] == 2
    assert [x["filename"] for x in job["result"]["images"]] == ["good.png"]
    (err,) = job["result"]["errors"]
    assert err["index"] == 1 and err["filename"] == "bad.png" and "not a readable image" in err["detail"]
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 1


def test_job_that_enrolls_nothing_fails_with_the_reason(client, shot):
    g = client.post("/v1/galleries", json={"name": "nothing"}).json()
    # A pose that puts the vehicle behind the camera fails every image's fit.
    behind = '{"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0, 0, -20]}'
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename="1.png"), shot.part(filename="2.png")],
        data={"model": "sedan", "pose": behind},
    )
    assert r.status_code == 202
    job = wait_job(client, r.json()["job"])
    assert job["state"] == "failed" and job["done"] == 2
    assert "None of the 2 images could be enrolled" in job["error"] and "behind the camera" in job["error"]
    assert [e["filename"] for e in job["result"]["errors"]] == ["1.png", "2.png"]
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 0


def test_bbox_count_must_match(client, shot):
    g = client.post("/v1/galleries", json={"name": "boxes"}).json()
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(), shot.part(), shot.part()],
        data={**known_pose_fields(shot), "bbox": ["1,1,50,50", "1,1,50,50"]},
    )
    assert r.status_code == 400 and "one bbox for all images or one per image" in r.json()["detail"]


def test_restart_marks_unfinished_jobs_failed(client_factory, settings):
    from app.db.models import Job
    from app.db.session import make_engine, make_session_factory

    c = client_factory()
    g = c.post("/v1/galleries", json={"name": "kept"}).json()
    c.__exit__(None, None, None)
    engine = make_engine(settings.resolved_database_url)
    with make_session_factory(engine).begin() as s:
        s.add(Job(id="a" * 32, kind="enroll", state="running", gallery_id=g["id"], done=3, total=5))
        s.add(Job(id="b" * 32, kind="enroll", state="queued", gallery_id=g["id"], done=0, total=2))
    engine.dispose()
    c2 = client_factory()
    for jid, done in (("a" * 32, 3), ("b" * 32, 0)):
        job = c2.get(f"/v1/jobs/{jid}").json()
        assert job["state"] == "failed"
        assert job["error"].startswith("The server stopped before this job finished")
        assert f"({done} processed)" in job["error"] and job["result"]["images"] == []
    assert c2.get(f"/v1/galleries/{g['id']}").json()["name"] == "kept"


@pytest.mark.slow
def test_graceful_shutdown_ends_a_running_job_as_failed(client_factory, shot):
    c = client_factory()
    g = c.post("/v1/galleries", json={"name": "stopped"}).json()
    n = 30
    r = c.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename=f"{i}.png") for i in range(n)],
        data=known_pose_fields(shot),
    )
    job_id = r.json()["job"]
    t_end = time.monotonic() + 60
    while c.get(f"/v1/jobs/{job_id}").json()["done"] < 1 and time.monotonic() < t_end:
        time.sleep(0.02)
    c.__exit__(None, None, None)  # lifespan ends: the runner stops between two images
    c2 = client_factory()
    job = c2.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "failed" and 1 <= job["done"] < n
    assert job["error"] == (
        f"The server was stopped after {job['done']} of {n} images "
        f"({job['done']} enrolled); send the remaining images again."
    )
    assert c2.get(f"/v1/galleries/{g['id']}").json()["image_count"] == job["done"]


def test_deleting_the_gallery_ends_its_job(client, shot):
    g = client.post("/v1/galleries", json={"name": "short-lived"}).json()
    n = 30
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename=f"{i}.png") for i in range(n)],
        data=known_pose_fields(shot),
    )
    job_id = r.json()["job"]
    t_end = time.monotonic() + 60
    while client.get(f"/v1/jobs/{job_id}").json()["done"] < 1 and time.monotonic() < t_end:
        time.sleep(0.02)
    assert client.delete(f"/v1/galleries/{g['id']}").status_code == 204
    job = wait_job(client, job_id)
    assert job["state"] == "failed" and job["done"] < n
    assert job["error"] == "The gallery was deleted while its images were being enrolled."
    assert "gallery_id" not in job  # the foreign key was cleared with the gallery
    assert client.get(f"/v1/galleries/{g['id']}").status_code == 404
