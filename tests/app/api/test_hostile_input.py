"""Issue #23's reproductions, each kept fixed: numbers at their extremes answer 4xx sentences
(never a hang or a 500), one tunnel never blocks another, a poisoned tunnel state is refused,
a 500 keeps the connection and is logged once, uploads are all checked before any fit, and the
Host header is checked."""

from __future__ import annotations

import http.client
import json
import logging
import threading
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.main import create_app
from tests.app.conftest import known_pose_fields
from tests.app.live import ThreadServer

SIG = {"vertical": [0.5] * 20, "horizontal": [0.5] * 20, "diagonal": [0.5] * 20, "antidiagonal": [0.5] * 20}


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as c:
        yield c


def _tunnel(c) -> str:
    r = c.post(
        "/v1/tunnels", json={"name": "t", "cameras": [{"id": "c1", "position_m": 0}, {"id": "c2", "position_m": 500}]}
    )
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _sentence(r, code=None):
    assert 400 <= r.status_code < 500 if code is None else r.status_code == code, (r.status_code, r.text[:300])
    detail = r.json()["detail"]
    assert isinstance(detail, str) and len(detail) < 700
    return detail


def _sentence_l(r, code=None):
    return _sentence(r, code).lower()


# --- defect 1: tunnels at huge times --------------------------------------------------------


def test_events_and_heartbeats_at_1e17_are_refused_at_once(client):
    tid = _tunnel(client)
    t0 = time.monotonic()
    body = {
        "events": [
            {"camera": "c1", "id": "a", "t": 1e17, "signature": [[0.5] * 20] * 4},
            {"camera": "c2", "id": "a", "t": 1.0000000000000002e17, "speed_kmh": 80, "signature": [[0.5] * 20] * 4},
        ],
        "heartbeats": [{"camera": "c1", "t": 1.00000000000001e17}, {"camera": "c2", "t": 1.00000000000001e17}],
    }
    detail = _sentence(client.post(f"/v1/tunnels/{tid}/events", json=body), 422)
    assert "t" in detail and "1000000000000" in detail  # names the field and its bound
    assert time.monotonic() - t0 < 5
    assert client.get(f"/v1/tunnels/{tid}").json()["events"] == 0


def test_a_poisoned_stored_state_is_refused_with_a_sentence(settings):
    from app.db.models import TunnelPair

    with TestClient(create_app(settings)) as c:
        tid = _tunnel(c)
        services = c.app.state.services
        with services.sessions.begin() as s:  # what an earlier version persisted after t ~ 1e17
            s.add(
                TunnelPair(
                    tunnel_id=tid,
                    upstream="c1",
                    downstream="c2",
                    state={"last_step": 1e17, "up_clock": 1e17, "down_clock": 1e17},
                )
            )
    with TestClient(create_app(settings)) as c:  # a restart: the matcher is rebuilt from the database
        t0 = time.monotonic()
        r = c.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": "c1", "t": 5.0}]})
        assert "corrupt" in _sentence(r, 400)
        assert time.monotonic() - t0 < 5
        assert c.get(f"/v1/tunnels/{tid}").json()["events"] == 0


def test_one_tunnel_busy_never_blocks_another(client):
    a, b = _tunnel(client), _tunnel(client)
    svc = client.app.state.services.extras["tunnels"]
    held, release = threading.Event(), threading.Event()

    def hold():
        with svc._lock(a):
            held.set()
            release.wait(10)

    th = threading.Thread(target=hold)
    th.start()
    held.wait(5)
    try:
        t0 = time.monotonic()
        assert client.get(f"/v1/tunnels/{b}").status_code == 200
        r = client.post(f"/v1/tunnels/{b}/events", json={"heartbeats": [{"camera": "c1", "t": 1.0}]})
        assert r.status_code == 202
        assert time.monotonic() - t0 < 5
    finally:
        release.set()
        th.join()


# --- defect 2: handover at camera_distance 1e308 ----------------------------------------------


@pytest.mark.parametrize(
    "field,value",
    [("camera_distance_m", 1e308), ("camera_distance_m", 1e20), ("v_min_kmh", 1e-300), ("v_max_kmh", 1e308)],
)
def test_handover_with_extreme_gate_numbers_answers_at_once(client, field, value):
    body = {
        field: value,
        "templates": [{"id": "t", "t_enter": 30.0, "speed_kmh": 80, "signature": SIG}],
        "candidates": [{"id": "c", "t_exit": 8.0, "signature": SIG}],
    }
    t0 = time.monotonic()
    assert field in _sentence(client.post("/v1/handover", json=body), 422)
    assert time.monotonic() - t0 < 5


# --- defect 3: 500s -------------------------------------------------------------------------


def test_huge_boxes_are_400_on_every_image_endpoint(client, shot):
    bad = "1e308,0,1e308,10"
    assert "bbox" in _sentence_l(client.post("/v1/fit", files=[shot.part()], data={"bbox": bad}), 400)
    r = client.post("/v1/match", files=[shot.part("reference"), shot.part("target")], data={"reference_bbox": bad})
    assert "bbox" in _sentence_l(r, 400)
    gid = client.post("/v1/galleries", json={"name": "g"}).json()["id"]
    assert "bbox" in _sentence_l(
        client.post(f"/v1/galleries/{gid}/images", files=[shot.part()], data={"bbox": bad}), 400
    )
    r = client.post(f"/v1/galleries/{gid}/images", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 201
    assert "bbox" in _sentence_l(client.post("/v1/recognize", files=[shot.part("probe")], data={"bbox": bad}), 400)


@pytest.mark.parametrize(
    "pose",
    [
        "[" * 100_000,
        '{"azimuth_deg":0,"elevation_deg":5,"distance_m":9,"target":[1,2]}',
        '{"azimuth_deg":0,"elevation_deg":5,"distance_m":9,"target":"abc"}',
        '{"azimuth_deg":0,"elevation_deg":5,"distance_m":1e308}',
        '{"azimuth_deg":1e308,"elevation_deg":5,"distance_m":9}',
    ],
)
def test_bad_poses_are_400(client, shot, pose):
    r = client.post("/v1/fit", files=[shot.part()], data={"model": "sedan", "pose": pose})
    detail = _sentence_l(r, 400)
    assert "pose" in detail or "distance" in detail or "azimuth" in detail


@pytest.mark.parametrize("path", ["matches", "events", "stream"])
@pytest.mark.parametrize("since", ["9223372036854775808", "-1", "1e400"])
def test_cursors_out_of_range_are_422(client, path, since):
    tid = _tunnel(client)
    _sentence(client.get(f"/v1/tunnels/{tid}/{path}", params={"since": since}), 422)


def test_the_largest_cursor_answers(client):
    tid = _tunnel(client)
    r = client.get(f"/v1/tunnels/{tid}/matches", params={"since": str(2**63 - 1)})
    assert r.status_code == 200 and r.json() == []


# --- defect 4: a 500 keeps the connection and is logged once ------------------------------------


def test_a_500_keeps_the_connection_usable_and_logs_once(settings, caplog):
    app = create_app(settings)

    @app.get("/boom")
    def boom():
        raise RuntimeError("simulated bug")

    with ThreadServer(app) as srv, caplog.at_level(logging.ERROR):
        conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=10)
        codes = []
        for i in range(10):
            conn.request("GET", "/boom" if i % 2 == 0 else "/healthz")
            resp = conn.getresponse()
            codes.append(resp.status)
            body = json.loads(resp.read())
            assert "simulated bug" not in json.dumps(body)
        conn.close()
    assert codes == [500, 200] * 5
    logged = [
        r
        for r in caplog.records
        if "simulated bug" in (r.exc_text or "") or (r.exc_info and "simulated bug" in str(r.exc_info[1]))
    ]
    assert len(logged) == 5  # once per failing request


# --- defect 7: smaller ----------------------------------------------------------------------


def test_recognize_with_nothing_enrolled_reads_the_probe_first(client):
    r = client.post("/v1/recognize", files=[("probe", ("p.png", b"\x89PNG\r\n\x1a\nbroken", "image/png"))])
    assert _sentence(r, 400)


def test_match_checks_the_target_before_fitting_the_reference(client, shot, monkeypatch):
    import app.services.matching as matching

    fitted = []
    real = matching.fit_prepared
    monkeypatch.setattr(matching, "fit_prepared", lambda *a, **k: fitted.append(1) or real(*a, **k))
    r = client.post(
        "/v1/match",
        files=[shot.part("reference"), shot.part("target")],
        data={**known_pose_fields(shot, "reference_"), "target_bbox": "1,2,3"},
    )
    assert "target" in _sentence_l(r, 400) and fitted == []
    broken = shot.png[:200] + b"\x00" * 50 + shot.png[-12:]  # header and IEND intact, pixels not
    r = client.post(
        "/v1/match",
        files=[shot.part("reference"), ("target", ("b.png", broken, "image/png"))],
        data=known_pose_fields(shot, "reference_"),
    )
    assert "target 'b.png'" in _sentence_l(r, 400) and fitted == []


def test_error_sentences_never_echo_unbounded_input(client):
    name = "a" * 1500 + "-middle-" + "z" * 1500 + ".png"
    r = client.post("/v1/fit", files=[("image", (name, b"GIF89a not ours", "image/gif"))])
    detail = _sentence(r, 400)
    # the name is cut to its head and tail around "...": still recognisable, never 3,000 characters
    assert len(detail) < 200 and "aaaaaaaaaa..." in detail and "zzzz.png" in detail and "-middle-" not in detail


def test_hosts_outside_the_allowed_list_are_refused(settings_factory, shot):
    with TestClient(create_app(settings_factory(allowed_hosts=None))) as c:  # default: loopback names only
        r = c.get("/healthz", headers={"Host": "evil.example"})
        assert r.status_code == 400 and "evil.example" in r.json()["detail"]
        for host in ("localhost:8000", "127.0.0.1", "[::1]:8000"):
            assert c.get("/healthz", headers={"Host": host}).status_code == 200, host
    with TestClient(create_app(settings_factory(allowed_hosts=None, api_key="k"))) as c:  # a keyed server: any
        assert c.get("/healthz", headers={"Host": "vmatch.example.org"}).status_code == 200
    with TestClient(create_app(settings_factory(allowed_hosts="*.example.org"))) as c:
        assert c.get("/healthz", headers={"Host": "api.example.org"}).status_code == 200
        assert c.get("/healthz", headers={"Host": "example.com"}).status_code == 400


def test_downloads_say_nosniff(client, shot):
    r = client.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 200
    png = client.get(r.json()["previews"]["overlay"])
    assert png.status_code == 200 and png.headers["x-content-type-options"] == "nosniff"
    assert client.get("/healthz").headers["x-content-type-options"] == "nosniff"


# --- defect 5: a large image is fitted reduced, answered in its own pixels ------------------------


def test_a_large_image_is_fitted_reduced_and_answered_in_its_pixels(settings_factory, shot):
    import cv2

    from engine.core.imageio import encode_png

    big = cv2.resize(shot.image, (1024, 768), interpolation=cv2.INTER_CUBIC)
    with TestClient(create_app(settings_factory(fit_max_side=320))) as c:
        small = c.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot)).json()
        r = c.post(
            "/v1/fit", files=[("image", ("big.png", encode_png(big), "image/png"))], data=known_pose_fields(shot)
        )
        assert r.status_code == 200, r.text
        fit = r.json()
        assert fit["intrinsics"]["fx"] == pytest.approx(1.2 * 1024)
        assert np.allclose(fit["bbox"], [4 * v for v in small["bbox"]], atol=6)
        assert c.get(fit["previews"]["overlay"]).status_code == 200


def test_crops_over_the_crop_cap_are_told_so(client):
    import base64

    import cv2

    big = cv2.imencode(".png", np.zeros((2100, 2000), np.uint8))[1].tobytes()
    r = client.post("/v1/signatures", files=[("image", ("crop.png", big, "image/png"))])
    assert "at most 4 MP" in _sentence(r, 400)
    tid = _tunnel(client)
    r = client.post(
        f"/v1/tunnels/{tid}/events",
        json={"events": [{"camera": "c1", "id": "a", "t": 1.0, "image_b64": base64.b64encode(big).decode()}]},
    )
    assert "at most 4 MP" in _sentence(r, 400)


@pytest.mark.parametrize("value", ["-9223372036854775809", "1e308", "-1"])
def test_signature_values_far_from_grey_means_are_refused_or_safe(client, value):
    # found by bench/fuzz_api.py's edge sweep: a negative mean crashed the level's logarithm (500)
    row = "[" + ", ".join([value] + ["0.5"] * 19) + "]"
    odd = f'{{"vertical": {row}, "horizontal": {row}, "diagonal": {row}, "antidiagonal": {row}}}'
    body = (
        f'{{"templates": [{{"id": "t", "t_enter": 30.0, "speed_kmh": 80, "signature": {odd}}}], '
        f'"candidates": [{{"id": "c", "t_exit": 8.0, "signature": {json.dumps(SIG)}}}]}}'
    )
    r = client.post("/v1/handover", content=body, headers={"Content-Type": "application/json"})
    assert r.status_code == (200 if value == "-1" else 400), r.text
    tid = _tunnel(client)
    ev = f'{{"events": [{{"camera": "c1", "id": "a", "t": 1.0, "signature": [{row}, {row}, {row}, {row}]}}]}}'
    r = client.post(f"/v1/tunnels/{tid}/events", content=ev, headers={"Content-Type": "application/json"})
    assert r.status_code == (202 if value == "-1" else 400), r.text


def test_a_view_prior_is_checked_and_echoed(client, shot):
    detail = _sentence_l(client.post("/v1/fit", files=[shot.part()], data={"view": "backwards"}), 400)
    assert "view must be one of front, rear, side" in detail
    r = client.post("/v1/fit", files=[shot.part()], data={"view": "front"})  # the shot is seen at 35 deg
    assert r.status_code == 200, r.text
    assert r.json()["view_prior"] == "front" and abs(r.json()["pose"]["azimuth_deg"]) <= 90
