"""Durability: ``kill -9`` of ``vmatch serve`` in the middle of an enrollment job loses no
committed gallery, leaves no half-enrolled image, and the job reads failed after a restart."""

from __future__ import annotations

import signal
import sqlite3
import time

import httpx
import pytest

from tests.app.conftest import known_pose_fields
from tests.app.live import free_port, start_serve


@pytest.mark.slow
def test_kill_during_enrollment_then_restart(tmp_path, shot):
    data = tmp_path / "data"
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    proc = start_serve(data, port)
    try:
        g = httpx.post(f"{url}/v1/galleries", json={"name": "survivor"}).json()
        other = httpx.post(f"{url}/v1/galleries", json={"name": "bystander", "spectrum": "nir"}).json()
        one = httpx.post(
            f"{url}/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot), timeout=60
        )
        assert one.status_code == 201
        n = 40
        files = [shot.part(filename=f"{i:02d}.png") for i in range(n)]
        r = httpx.post(f"{url}/v1/galleries/{g['id']}/images", files=files, data=known_pose_fields(shot), timeout=60)
        assert r.status_code == 202
        job_id = r.json()["job"]
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end:
            job = httpx.get(f"{url}/v1/jobs/{job_id}").json()
            if job["done"] >= 2:
                break
            time.sleep(0.02)
        assert job["state"] == "running" and job["done"] < n, job
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()

    # Straight from the file, before any restart: every stored image is whole, and the job's
    # progress counts exactly the images committed with it (one transaction each).
    db = sqlite3.connect(data / "vmatch.db")
    rows = db.execute(
        "SELECT length(fit_blob), length(original), length(thumbnail), fit_json FROM images WHERE gallery_id = ?",
        (g["id"],),
    ).fetchall()
    state, done = db.execute("SELECT state, done FROM jobs WHERE id = ?", (job_id,)).fetchone()
    staged = db.execute("SELECT count(*) FROM job_inputs WHERE job_id = ?", (job_id,)).fetchone()[0]
    db.close()
    assert state == "running"  # nobody could mark it: the process died
    assert len(rows) == 1 + done and done >= 2
    assert all(b > 1000 and o == len(shot.png) and t > 100 and '"model": "sedan"' in j for b, o, t, j in rows)
    assert staged == n - done  # the uploads not yet enrolled were still staged

    proc = start_serve(data, port)
    try:
        job = httpx.get(f"{url}/v1/jobs/{job_id}").json()
        assert job["state"] == "failed"
        assert job["error"].startswith("The server stopped before this job finished")
        assert f"{done} of {n} images were enrolled ({done} processed)" in job["error"]
        # the result says which inputs were enrolled and which never ran
        assert [x["index"] for x in job["result"]["images"]] == list(range(done))
        assert job["result"]["not_processed"] == list(range(done, n)) and job["result"]["errors"] == []
        names = sorted(x["name"] for x in httpx.get(f"{url}/v1/galleries").json())
        assert names == ["bystander", "survivor"]
        assert httpx.get(f"{url}/v1/galleries/{g['id']}").json()["image_count"] == 1 + done
        assert httpx.get(f"{url}/v1/galleries/{other['id']}").json()["image_count"] == 0
        # The server works normally after the restart.
        r = httpx.post(
            f"{url}/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot), timeout=60
        )
        assert r.status_code == 201
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=20)
    assert proc.returncode is not None
