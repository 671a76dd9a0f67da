"""``GET /v1/progress/{id}`` with ``X-Progress-Id`` (app.api.routes.progress, app.services.progress):
smoke (a followed fit ends done), exception (bad ids, unknown ids, a failed request), cardinality
(hostile ids never grow the store past its bound) and feature (the stages of a real match of
two apollo-dev images with their boxes advance in the plan's order while it runs; an enrolment
job is followed past its 202 answer)."""

from __future__ import annotations

import json
import threading
import time

import pytest

from app.services.progress import MAX_ENTRIES, PLANS
from tests.app.api.test_jobs import wait_job
from tests.app.conftest import known_pose_fields


def _follow(client, pid: str, stop: threading.Event, seen: list) -> None:
    """Poll ``pid`` until it ends or ``stop`` is set, keeping every distinct (stage, done) answer."""
    while not stop.is_set():
        r = client.get(f"/v1/progress/{pid}")
        if r.status_code == 200:
            p = r.json()
            if not seen or (seen[-1]["stage"], seen[-1]["stages_done"]) != (p["stage"], p["stages_done"]):
                seen.append(p)
            if p["state"] != "running":
                return
        time.sleep(0.02)


def _followed(client, pid: str, post):
    """Run ``post()`` while a thread follows ``pid``; returns (response, answers seen)."""
    stop, seen = threading.Event(), []
    th = threading.Thread(target=_follow, args=(client, pid, stop, seen), daemon=True)
    th.start()
    try:
        r = post()
    finally:
        time.sleep(0.05)
        stop.set()
        th.join(timeout=60)
    return r, seen


# ----------------------------------------------------------------------------- smoke


def test_a_followed_fit_ends_done_with_every_stage_counted(client, shot):
    pid = "smoke-fit-0001"
    r = client.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot), headers={"X-Progress-Id": pid})
    assert r.status_code == 200, r.text
    p = client.get(f"/v1/progress/{pid}").json()
    assert p["id"] == pid and p["kind"] == "fit" and p["state"] == "done"
    assert p["stages_done"] == p["stages_total"] == len(PLANS["fit"])
    assert p["eta_ms"] == 0 and p["elapsed_ms"] >= 0


def test_a_request_without_the_header_is_not_tracked(client, shot):
    before = len(client.app.state.services.progress)
    assert client.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot)).status_code == 200
    assert len(client.app.state.services.progress) == before


# ----------------------------------------------------------------------------- exception


def test_an_unknown_id_is_404_with_a_sentence(client):
    r = client.get("/v1/progress/never-sent-0001")
    assert r.status_code == 404
    assert "never-sent-0001" in r.json()["detail"] and "known" in r.json()["detail"]


@pytest.mark.parametrize("bad", ["short", "x" * 65, "has%20a%20space", "semi;colon;id"])
def test_a_bad_id_in_the_path_is_a_422_sentence(client, bad):
    r = client.get(f"/v1/progress/{bad}")
    assert r.status_code == 422 and "progress_id" in r.json()["detail"]


@pytest.mark.parametrize("bad", ["short", "a" * 65, "two words!", "../../etc"])
def test_a_bad_header_is_refused_before_the_request_runs(client, bad):
    r = client.post("/v1/galleries", json={"name": "not made"}, headers={"X-Progress-Id": bad})
    assert r.status_code == 400 and "X-Progress-Id" in r.json()["detail"]
    assert client.get("/v1/galleries").json() == []  # the request did not run


def test_a_refused_request_ends_failed(client, shot):
    pid = "failed-fit-0001"
    r = client.post("/v1/fit", files=[shot.part()], data={"bbox": "0,0,99999,5"}, headers={"X-Progress-Id": pid})
    assert r.status_code in (400, 422), r.text
    p = client.get(f"/v1/progress/{pid}").json()
    assert p["state"] == "failed" and p["stage"] == "failed"


def test_an_id_may_be_sent_again_once_its_request_ended(client, shot):
    pid = "reused-id-0001"
    for _ in range(2):
        r = client.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot), headers={"X-Progress-Id": pid})
        assert r.status_code == 200, r.text
    assert client.get(f"/v1/progress/{pid}").json()["state"] == "done"


# ----------------------------------------------------------------------------- cardinality


def test_hostile_ids_never_grow_the_store_past_its_bound(client):
    store = client.app.state.services.progress
    for i in range(MAX_ENTRIES + 40):
        assert client.get("/healthz", headers={"X-Progress-Id": f"hostile-{i:06d}"}).status_code == 200
    assert len(store) == MAX_ENTRIES
    assert client.get(f"/v1/progress/hostile-{MAX_ENTRIES + 39:06d}").status_code == 200  # the newest kept
    assert client.get("/v1/progress/hostile-000000").status_code == 404  # the oldest evicted


# ----------------------------------------------------------------------------- feature


def _assert_in_plan_order(seen: list[dict], kind: str) -> None:
    plan_keys = [k for k, _ in PLANS[kind]]
    done = [p["stages_done"] for p in seen]
    assert done == sorted(done), seen  # never goes back
    for p in seen:
        if p["stage"] in plan_keys:
            assert plan_keys[p["stages_done"]] == p["stage"], p


def test_the_stages_of_a_real_match_advance_while_it_runs(client, shared_data):
    root = shared_data / "apollo-dev" / "galleries"
    boxes = json.loads((root / "boxes.json").read_text())
    ref, tgt = "a0/a0_0.png", "a0/a0_1.png"
    files = [
        ("reference", ("a0_0.png", (root / ref).read_bytes(), "image/png")),
        ("target", ("a0_1.png", (root / tgt).read_bytes(), "image/png")),
    ]
    data = {"reference_bbox": ",".join(map(str, boxes[ref])), "target_bbox": ",".join(map(str, boxes[tgt]))}
    pid = "apollo-match-0001"
    r, seen = _followed(
        client, pid, lambda: client.post("/v1/match", files=files, data=data, headers={"X-Progress-Id": pid})
    )
    assert r.status_code == 200, r.text
    stages = [p["stage"] for p in seen]
    # Both fits were seen running (each takes seconds), the reference's before the target's.
    fits = [p for p in seen if p["stage"] == "fit"]
    assert len(fits) >= 2 and fits[0]["stages_done"] < fits[-1]["stages_done"], stages
    assert all(p["label"].startswith("fitting the reference") for p in fits if p["stages_done"] == 2)
    _assert_in_plan_order(seen, "match")
    running = [p for p in seen if p["state"] == "running" and p["kind"] == "match"]
    assert running and all(p["stages_total"] == len(PLANS["match"]) and p["eta_ms"] is not None for p in running)
    end = client.get(f"/v1/progress/{pid}").json()
    assert end["state"] == "done" and end["stages_done"] == end["stages_total"]
    # Every stage that ran is now measured on this server: the next estimate uses them.
    medians = client.app.state.services.progress.medians
    assert all(medians.estimate("match", k)[1] for k in ("decode", "fit", "views", "compare", "previews"))


def test_recognition_skips_nothing_it_runs_and_ends_done(client, shot, shot2):
    g = client.post("/v1/galleries", json={"name": "red sedan"}).json()
    assert client.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).is_success
    pid = "recognize-0001"
    r, seen = _followed(
        client,
        pid,
        lambda: client.post(
            "/v1/recognize", files=[shot2.part("probe")], data=known_pose_fields(shot2), headers={"X-Progress-Id": pid}
        ),
    )
    assert r.status_code == 200, r.text
    _assert_in_plan_order(seen, "recognize")
    end = client.get(f"/v1/progress/{pid}").json()
    assert end["kind"] == "recognize" and end["state"] == "done" and end["stages_done"] == len(PLANS["recognize"])


def test_an_enrolment_job_is_followed_past_its_202(client, shot):
    g = client.post("/v1/galleries", json={"name": "two"}).json()
    pid = "enrol-job-0001"
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename="a.png"), shot.part(filename="b.png")],
        data=known_pose_fields(shot),
        headers={"X-Progress-Id": pid},
    )
    assert r.status_code == 202, r.text
    job = wait_job(client, r.json()["job"], timeout=300)
    assert job["state"] == "done"
    t_end = time.monotonic() + 60
    while (p := client.get(f"/v1/progress/{pid}").json())["state"] == "running" and time.monotonic() < t_end:
        time.sleep(0.05)  # the job's thread finishes the tracker just after the job's last commit
    assert p["kind"] == "enrol" and p["state"] == "done" and p["stages_total"] == 8 and p["stages_done"] == 8
