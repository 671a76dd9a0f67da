"""``POST /v1/signatures`` and ``POST /v1/handover``: answers, schemas and 4xx for bad input.

Most tests use a minimal app holding only these two routers (plus the project's error
handlers); one goes through the full ``create_app`` to check they are plugged in.
"""

from __future__ import annotations

import base64
import json

import cv2
import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient

from app.api.routes import handover, signatures
from app.core.errors import install_error_handlers


@pytest.fixture(scope="module")
def api():
    app = FastAPI()
    install_error_handlers(app)
    app.include_router(signatures.router)
    app.include_router(handover.router)
    with TestClient(app) as c:
        yield c


@pytest.fixture(scope="module")
def tunnel(shared_data):
    root = shared_data / "cycles-dev" / "tunnel"
    return root, json.loads((root / "timing.json").read_text())["vehicles"]


def _png(arr) -> bytes:
    return cv2.imencode(".png", np.asarray(arr, np.uint8))[1].tobytes()


def _b64(path) -> str:
    return base64.b64encode(path.read_bytes()).decode()


def _assert_4xx(r, code=None):
    assert 400 <= r.status_code < 500, r.text
    if code is not None:
        assert r.status_code == code, r.text
    assert isinstance(r.json()["detail"], str) and r.json()["detail"]


def test_signatures_of_an_upload(api, tunnel):
    root, _ = tunnel
    data = (root / "cam2" / "tv11907.png").read_bytes()
    r = api.post("/v1/signatures", files={"image": ("v.png", data, "image/png")}, data={"length": "80"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert list(body) == ["vertical", "horizontal", "diagonal", "antidiagonal"]
    assert all(len(v) == 80 for v in body.values())


def test_handover_with_images_and_with_signatures_agree(api, tunnel):
    root, timing = tunnel
    ids = sorted(timing)[:12]
    tpl = [
        {
            "id": i,
            "t_enter": timing[i]["t_enter_cam2"],
            "speed_kmh": timing[i]["speed_kmh_cam2"],
            "image_b64": _b64(root / "cam2" / f"{i}.png"),
        }
        for i in ids
    ]
    cand = [{"id": i, "t_exit": timing[i]["t_exit_cam1"], "image_b64": _b64(root / "cam1" / f"{i}.png")} for i in ids]
    body = {
        "method": "jelaca",
        "camera_distance_m": 500,
        "v_min_kmh": 40,
        "v_max_kmh": 130,
        "speed_tolerance": 0.3,
        "directions": 4,
        "templates": tpl,
        "candidates": cand,
    }
    r = api.post("/v1/handover", json=body)
    assert r.status_code == 200, r.text
    by_image = r.json()
    assert len(by_image["assignments"]) + len(by_image["unmatched"]) == 12
    assert sum(a["template"] == a["candidate"] for a in by_image["assignments"]) >= 8
    # The same request with signatures from /v1/signatures gives the same answer.
    for v, cam in [(t, "cam2") for t in tpl] + [(c, "cam1") for c in cand]:
        data = (root / cam / f"{v['id']}.png").read_bytes()
        v["signature"] = api.post("/v1/signatures", files={"image": ("v.png", data, "image/png")}).json()
        del v["image_b64"]
    r2 = api.post("/v1/handover", json=body)
    assert r2.status_code == 200, r2.text
    assert [(a["template"], a["candidate"]) for a in r2.json()["assignments"]] == [
        (a["template"], a["candidate"]) for a in by_image["assignments"]
    ]


def test_fused_default_on_the_cycles_dev_crops(api, tunnel):
    root, timing = tunnel
    ids = sorted(timing)
    body = {
        "templates": [
            {
                "id": i,
                "t_enter": timing[i]["t_enter_cam2"],
                "speed_kmh": timing[i]["speed_kmh_cam2"],
                "image_b64": _b64(root / "cam2" / f"{i}.png"),
            }
            for i in ids
        ],
        "candidates": [
            {"id": i, "t_exit": timing[i]["t_exit_cam1"], "image_b64": _b64(root / "cam1" / f"{i}.png")} for i in ids
        ],
    }
    res = api.post("/v1/handover", json=body).json()
    paper = api.post("/v1/handover", json={**body, "method": "jelaca"}).json()
    right = sum(a["template"] == a["candidate"] for a in res["assignments"])
    assert right > sum(a["template"] == a["candidate"] for a in paper["assignments"])  # measured 24 vs 19
    assert res["fused"]["stages"]["stage1"] + res["fused"]["stages"]["stage2"] == 30


def test_two_direction_signatures_may_omit_the_diagonals(api):
    rng = np.random.default_rng(0)
    sig = {"vertical": rng.random(50).tolist(), "horizontal": rng.random(50).tolist()}
    body = {
        "method": "jelaca",
        "directions": 2,
        "templates": [{"id": "t", "t_enter": 30.0, "speed_kmh": 80.0, "signature": sig}],
        "candidates": [{"id": "c", "t_exit": 7.5, "signature": sig}],
    }
    r = api.post("/v1/handover", json=body)
    assert r.status_code == 200, r.text
    assert r.json()["assignments"] == [{"template": "t", "candidate": "c", "score": pytest.approx(2**0.5, abs=1e-4)}]
    body["method"] = "fused"  # the default: the same pair, the same score, and its cost and confidence
    (a,) = api.post("/v1/handover", json=body).json()["assignments"]
    assert (a["template"], a["candidate"]) == ("t", "c") and a["score"] == pytest.approx(2**0.5, abs=1e-4)
    assert a["cost"] < 0 and 0.5 < a["confidence"] <= 1
    body["directions"] = 4
    _assert_4xx(api.post("/v1/handover", json=body), 400)


def test_fused_answers_carry_each_decisions_evidence(api):
    """Issue 25: every fused assignment names its evidence; an unmatched template its declined pair."""
    rng = np.random.default_rng(1)
    sig = {d: rng.random(40).tolist() for d in ("vertical", "horizontal", "diagonal", "antidiagonal")}
    other = {d: rng.random(40).tolist() for d in sig}
    body = {
        "templates": [
            {"id": "t", "t_enter": 30.0, "speed_kmh": 80.0, "signature": sig},
            {"id": "u", "t_enter": 60.0, "speed_kmh": 80.0, "signature": other},
        ],
        "candidates": [{"id": "c", "t_exit": 7.5, "signature": sig}],
    }
    r = api.post("/v1/handover", json=body)
    assert r.status_code == 200, r.text
    res = r.json()
    (a,) = res["assignments"]
    ev = a["evidence"]
    assert (a["template"], a["candidate"], ev["pair"]) == ("t", "c", "c")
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
        "runner_up",
    } <= set(ev)
    assert abs(ev["timing_z"]) < 0.1 and ev["signature_score"] == pytest.approx(2.0, abs=1e-3)
    assert ev["runner_up"] is None and ev["margin_nats"] > 0  # "no match" was the only rival
    assert res["unmatched"] == ["u"] and "no_match_nats" in res["fused"]["unmatched_evidence"]["u"]
    body["method"] = "jelaca"  # the paper's method has no evidence to report
    assert "evidence" not in api.post("/v1/handover", json=body).json()["assignments"][0]


def test_everything_gated_out_is_unmatched_not_an_error(api):
    sig = {d: list(np.linspace(0, 1, 40)) for d in ("vertical", "horizontal", "diagonal", "antidiagonal")}
    body = {
        "templates": [{"id": "t", "t_enter": 10.0, "speed_kmh": 80.0, "signature": sig}],
        "candidates": [{"id": "c", "t_exit": 9.0, "signature": sig}],
    }  # 1800 km/h
    for method in ("jelaca", "fused"):
        r = api.post("/v1/handover", json={**body, "method": method})
        assert r.status_code == 200
        res = r.json()
        res.pop("fused", None)
        assert res == {"assignments": [], "unmatched": ["t"]}


def _sig(n=40):
    return {d: list(np.linspace(0, 1, n)) for d in ("vertical", "horizontal", "diagonal", "antidiagonal")}


@pytest.mark.parametrize(
    "mutate",
    [
        lambda b: b["templates"][0].update(image_b64="***not base64***", signature=None),
        lambda b: b["templates"][0].update(image_b64=base64.b64encode(_png(np.zeros((5, 5)))).decode(), signature=None),
        lambda b: b["templates"][0].update(image_b64=base64.b64encode(b"not an image").decode(), signature=None),
        lambda b: b["candidates"][0].update(signature=_sig(60)),  # lengths differ
        lambda b: b["candidates"][0]["signature"]["diagonal"].pop(),  # ragged
        lambda b: b["candidates"].append(dict(b["candidates"][0])),  # duplicate id
        lambda b: b.update(v_min_kmh=150.0),  # v_min above v_max
    ],
)
def test_bad_handover_bodies_are_400(api, mutate):
    body = {
        "templates": [{"id": "t", "t_enter": 30.0, "speed_kmh": 80.0, "signature": _sig()}],
        "candidates": [{"id": "c", "t_exit": 7.5, "signature": _sig()}],
    }
    mutate(body)
    for v in body["templates"] + body["candidates"]:
        if v.get("signature") is None:
            v.pop("signature", None)
    _assert_4xx(api.post("/v1/handover", json=body), 400)


@pytest.mark.parametrize(
    "raw",
    [
        '{"templates": [{"id": "t", "t_enter": 30, "speed_kmh": NaN, "signature": SIG}], "candidates": []}',
        '{"templates": [{"id": "t", "t_enter": NaN, "speed_kmh": 80, "signature": SIG}], "candidates": []}',
        '{"templates": [{"id": "t", "t_enter": 30, "speed_kmh": 80}], "candidates": []}',
        '{"templates": [], "candidates": [{"id": "c", "t_exit": 1, "signature": SIG, "image_b64": "AAAA"}]}',
        '{"templates": [], "candidates": [], "directions": 3}',
        '{"templates": "none", "candidates": []}',
        '{"templates": [], "candidates": [], "speed_tolerance": -1}',
        "not json at all",
    ],
)
def test_malformed_handover_json_is_4xx(api, raw):
    raw = raw.replace("SIG", json.dumps(_sig()))
    r = api.post("/v1/handover", content=raw, headers={"content-type": "application/json"})
    _assert_4xx(r)


def test_bad_signature_uploads_are_400(api):
    _assert_4xx(api.post("/v1/signatures", files={"image": ("t.png", _png(np.zeros((6, 40))), "image/png")}), 400)
    _assert_4xx(api.post("/v1/signatures", files={"image": ("t.png", b"nope", "image/png")}), 400)
    ok = _png(np.full((30, 30), 50))
    _assert_4xx(api.post("/v1/signatures", files={"image": ("t.png", ok, "image/png")}, data={"length": "2"}), 400)
    _assert_4xx(
        api.post("/v1/signatures", files={"image": ("t.png", ok, "image/png")}, data={"interpolation": "cubic"}), 400
    )
    _assert_4xx(api.post("/v1/signatures", files={"image": ("t.png", ok, "image/png")}, data={"length": "abc"}))
    _assert_4xx(api.post("/v1/signatures"))


@pytest.mark.slow
def test_routers_are_in_the_full_app_with_schemas(client):
    spec = client.get("/openapi.json").json()
    assert "/v1/signatures" in spec["paths"] and "/v1/handover" in spec["paths"]
    names = set(spec["components"]["schemas"])
    assert {"HandoverIn", "HandoverOut", "SignaturesOut", "TemplateIn", "CandidateIn"} <= names
    r = client.post("/v1/signatures", files={"image": ("t.png", _png(np.full((5, 5), 9)), "image/png")})
    assert r.status_code == 400 and "8 pixels" in r.json()["detail"]
