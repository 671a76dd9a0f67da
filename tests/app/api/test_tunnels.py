"""The streaming tunnel API: create, post detections, final matches, tracks, the SSE stream,
bad input answered 4xx with nothing stored, and a restart that resumes from the database."""

from __future__ import annotations

import base64
import json
import threading
import time

import cv2
import httpx
import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from engine.sim.tunnel_stream import camera_names, simulate_chain
from tests.app.live import ThreadServer

CAMS = camera_names(3)


def _b64sig(sig) -> str:
    return base64.b64encode(np.asarray(sig, "<f4").tobytes()).decode()


def _events(seed=0, duration=150.0):
    return simulate_chain(3, 1.0, duration, 500.0, seed)


def _payload(evs, form="b64"):
    out = []
    for e in evs:
        sig = _b64sig(e.signature) if form == "b64" else e.signature.tolist()
        out.append({"camera": e.camera, "id": e.id, "t": e.t, "speed_kmh": e.speed_kmh, "signature": sig})
    return {"events": out}


def _tunnel(c) -> str:
    r = c.post(
        "/v1/tunnels",
        json={"name": "A1 north", "cameras": [{"id": cam, "position_m": 500.0 * k} for k, cam in enumerate(CAMS)]},
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _flush(c, tid):
    return c.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": x, "t": 1e6} for x in CAMS]})


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


# --- smoke ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_post_detections_and_read_final_matches_and_tracks(client):
    tid = _tunnel(client)
    evs = _events()
    for i in range(0, len(evs), 40):
        r = client.post(f"/v1/tunnels/{tid}/events", json=_payload(evs[i : i + 40], "b64" if i % 80 else "list"))
        assert r.status_code == 202, r.text
    assert _flush(client, tid).status_code == 202
    ms = client.get(f"/v1/tunnels/{tid}/matches").json()
    veh = {e.id: e.vehicle for e in evs}
    need = {(e.vehicle, e.camera) for e in evs}
    wanted = sum((e.vehicle, CAMS[CAMS.index(e.camera) - 1]) in need for e in evs if e.camera != CAMS[0])
    assert len(ms) == wanted
    assert sum(veh[m["from"]["id"]] == veh[m["to"]["id"]] for m in ms) >= 0.95 * wanted
    assert [m["seq"] for m in ms] == sorted(m["seq"] for m in ms)
    later = client.get(f"/v1/tunnels/{tid}/matches", params={"since": ms[4]["seq"]}).json()
    assert later == ms[5:]
    tracks = client.get(f"/v1/tunnels/{tid}/tracks").json()
    assert any(len(t["sightings"]) == 3 for t in tracks)
    for t in tracks:  # consecutive cameras, in road order
        k = CAMS.index(t["sightings"][0]["camera"])
        assert [s["camera"] for s in t["sightings"]] == CAMS[k : k + len(t["sightings"])]
    info = client.get(f"/v1/tunnels/{tid}").json()
    assert info["events"] == len(evs) and info["matches"] == len(ms) and len(info["pairs"]) == 2


def test_image_events_keep_their_crop(client, shared_data):
    tid = _tunnel(client)
    root = shared_data / "cycles-dev" / "tunnel"
    timing = json.loads((root / "timing.json").read_text())["vehicles"]
    vid = sorted(timing)[0]
    png = (root / "cam1" / f"{vid}.png").read_bytes()
    r = client.post(
        f"/v1/tunnels/{tid}/events",
        json={
            "events": [
                {
                    "camera": CAMS[0],
                    "id": vid,
                    "t": timing[vid]["t_exit_cam1"],
                    "image_b64": base64.b64encode(png).decode(),
                }
            ]
        },
    )
    assert r.status_code == 202 and r.json()["accepted"] == 1
    crop = client.get(f"/v1/tunnels/{tid}/cameras/{CAMS[0]}/crops/{vid}")
    assert crop.status_code == 200 and crop.content == png
    (ev,) = client.get(f"/v1/tunnels/{tid}/events").json()
    assert ev["has_crop"] and ev["id"] == vid


# --- exceptions -----------------------------------------------------------------------------


def _one(**kw):
    ev = {"camera": CAMS[0], "id": "x1", "t": 5.0, "speed_kmh": 80.0, "signature": _b64sig(np.ones((4, 40)))}
    ev.update(kw)
    return {"events": [ev]}


@pytest.mark.parametrize(
    "body",
    [
        _one(camera="nope"),
        _one(signature="***"),
        _one(signature=base64.b64encode(b"abc").decode()),
        _one(signature=[[0.1] * 40] * 3),
        _one(signature=None, image_b64=base64.b64encode(b"not an image").decode()),
        _one(image_b64=base64.b64encode(cv2.imencode(".png", np.zeros((20, 20), np.uint8))[1]).decode()),
        _one(signature=[[float("nan")] * 40] * 4),
        {"events": [_one()["events"][0], _one()["events"][0]]},
        {"events": [_one()["events"][0], _one(id="x2", signature=_b64sig(np.ones((4, 50))))["events"][0]]},
        _one(speed_kmh=-5),
        {"heartbeats": [{"camera": "nope", "t": 3.0}]},
    ],
)
@pytest.mark.slow
def test_bad_events_are_4xx_and_store_nothing(client, body):
    tid = _tunnel(client)
    r = client.post(
        f"/v1/tunnels/{tid}/events",
        content=json.dumps(body),  # NaN written as NaN
        headers={"Content-Type": "application/json"},
    )
    assert 400 <= r.status_code < 500 and isinstance(r.json()["detail"], str)
    assert client.get(f"/v1/tunnels/{tid}").json()["events"] == 0


@pytest.mark.parametrize(
    "body",
    [
        {"name": "x", "cameras": [{"id": "a", "position_m": 0}]},
        {"name": "x", "cameras": [{"id": "a", "position_m": 0}, {"id": "a", "position_m": 5}]},
        {"name": "x", "cameras": [{"id": "a", "position_m": 0}, {"id": "b", "position_m": 0}]},
        {"name": "x", "cameras": [{"id": "a", "position_m": 0}, {"id": "b", "position_m": 9}], "v_min_kmh": 200},
        {"name": "x", "cameras": [{"id": "a", "position_m": 0}, {"id": "b", "position_m": 9}], "directions": 3},
    ],
)
def test_bad_tunnels_are_4xx(client, body):
    r = client.post("/v1/tunnels", json=body)
    assert 400 <= r.status_code < 500 and isinstance(r.json()["detail"], str)


def test_unknown_tunnel_is_404(client):
    for path in ("", "/matches", "/tracks", "/events", "/stream"):
        assert client.get(f"/v1/tunnels/nope{path}").status_code == 404
    assert client.post("/v1/tunnels/nope/events", json=_one()).status_code == 404


# --- cardinality ----------------------------------------------------------------------------


@pytest.mark.slow
def test_resent_batches_are_duplicates_not_new_detections(client):
    tid = _tunnel(client)
    evs = _events(duration=60.0)
    first = client.post(f"/v1/tunnels/{tid}/events", json=_payload(evs)).json()
    again = client.post(f"/v1/tunnels/{tid}/events", json=_payload(evs)).json()
    assert first["accepted"] == len(evs) and again == {"accepted": 0, "duplicates": len(evs), "late": 0, "decided": 0}


# --- features -------------------------------------------------------------------------------


@pytest.mark.slow
def test_restart_resumes_from_the_database_with_the_same_matches(settings, tmp_path):
    evs = _events(seed=2)
    half = len(evs) // 2
    with TestClient(create_app(settings)) as c:
        tid = _tunnel(c)
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs))
        _flush(c, tid)
        straight = [(m["from"]["id"], m["to"]["id"]) for m in c.get(f"/v1/tunnels/{tid}/matches").json()]
    other = settings.model_copy(
        update={"data_dir": tmp_path / "other", "database_url": f"sqlite:///{tmp_path / 'other.db'}"}
    )
    with TestClient(create_app(other)) as c:
        tid = _tunnel(c)
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs[:half]))
    with TestClient(create_app(other)) as c:  # a new process on the same database
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs[half - 10 :]))  # overlapping resend
        _flush(c, tid)
        resumed = [(m["from"]["id"], m["to"]["id"]) for m in c.get(f"/v1/tunnels/{tid}/matches").json()]
    assert sorted(resumed) == sorted(straight)


@pytest.mark.slow
def test_the_stream_sends_each_final_match_once(settings):
    app = create_app(settings)
    with ThreadServer(app) as srv:
        c = httpx.Client(base_url=srv.url, timeout=30)
        tid = _tunnel(c)
        got, ready = [], threading.Event()

        def listen():
            with httpx.stream("GET", f"{srv.url}/v1/tunnels/{tid}/stream", timeout=30) as r:
                assert r.headers["content-type"].startswith("text/event-stream")
                ready.set()
                try:
                    for line in r.iter_lines():
                        if line.startswith("data: "):
                            got.append(json.loads(line[6:]))
                        if len(got) >= want[0]:
                            return
                except httpx.TransportError:  # the server shutting down ends the stream
                    return

        want = [10**9]
        th = threading.Thread(target=listen, daemon=True)
        th.start()
        ready.wait(10)
        evs = _events(seed=1, duration=100.0)
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs))
        _flush(c, tid)
        ms = c.get(f"/v1/tunnels/{tid}/matches").json()
        want[0] = len(ms)
        t_end = time.monotonic() + 20
        while len(got) < len(ms) and time.monotonic() < t_end:
            time.sleep(0.05)
        assert [m["seq"] for m in got] == [m["seq"] for m in ms]
        assert [m["evidence"] for m in got] == [m["evidence"] for m in ms]  # issue 25: the stream's too
        # a reconnecting client resumes after the last id it saw
        with httpx.stream(
            "GET", f"{srv.url}/v1/tunnels/{tid}/stream", headers={"Last-Event-ID": str(ms[-2]["seq"])}, timeout=30
        ) as r:
            for line in r.iter_lines():
                if line.startswith("data: "):
                    assert json.loads(line[6:])["seq"] == ms[-1]["seq"]
                    break


@pytest.mark.slow
def test_a_cameras_start_is_its_first_post_and_survives_a_restart(settings):
    evs = [e for e in _events(seed=3, duration=90.0) if e.t >= 5.0]
    with TestClient(create_app(settings)) as c:
        tid = _tunnel(c)
        c.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": x, "t": 1.0} for x in CAMS]})
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs[: len(evs) // 2]))
        cams = {x["id"]: x for x in c.get(f"/v1/tunnels/{tid}").json()["cameras"]}
        assert all(cams[x]["started_t"] == 1.0 for x in CAMS)  # later posts keep it
        assert _starts(c, tid) == {CAMS[0]: 1.0, CAMS[1]: 1.0}  # not the first detections (>= 5 s)
    with TestClient(create_app(settings)) as c:  # a new process rebuilds its matchers
        c.post(f"/v1/tunnels/{tid}/events", json=_payload(evs[len(evs) // 2 :]))
        assert _starts(c, tid) == {CAMS[0]: 1.0, CAMS[1]: 1.0}


def _starts(c, tid) -> dict:
    """Each pair's upstream start as its matcher holds it."""
    svc = c.app.state.services.extras["tunnels"]
    return {up: pm.up_start for up, pm in svc._matchers[tid].items()}


def test_each_match_record_carries_its_decisions_evidence(client):
    """Issue 25: /matches (and so the stream, which sends the same records) names each
    decision's evidence: timing z, signature score, re-rank nats, the margin to the runner-up."""
    tid = _tunnel(client)
    evs = _events(seed=4, duration=30.0)
    assert client.post(f"/v1/tunnels/{tid}/events", json=_payload(evs)).status_code == 202
    _flush(client, tid)
    ms = client.get(f"/v1/tunnels/{tid}/matches", params={"unmatched": True}).json()
    matched = [m for m in ms if m["from"]["id"] is not None]
    assert matched
    for m in matched:
        ev = m["evidence"]
        assert ev["pair"] == m["from"]["id"]
        assert {
            "timing_r",
            "timing_z",
            "timing_nats",
            "signature_score",
            "signature_nats",
            "rerank",
            "rerank_nats",
            "no_match_nats",
            "margin_nats",
        } <= set(ev)
        assert ev["signature_score"] == pytest.approx(m["score"], abs=1e-3)
    assert all("no_match_nats" in m["evidence"] for m in ms if m["from"]["id"] is None)
