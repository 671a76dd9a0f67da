"""Answers from all the evidence (app.services.evidence): a full-method match and recognition
say each cue and its LLR and decide by their sum; enrolled images keep their evidence; the
paper's methods and VMATCH_EVIDENCE=false keep the NMD calibration and the lowest-NMD order."""

from __future__ import annotations

import math

import pytest
from sqlalchemy import select

from tests.app.conftest import known_pose_fields, render_shot


def _match(client, a, b, **extra):
    r = client.post(
        "/v1/match",
        files=[a.part("reference"), b.part("target")],
        data={**known_pose_fields(a, "reference_"), **known_pose_fields(b, "target_"), **extra},
    )
    assert r.status_code == 200, r.text
    return r.json()


# --------------------------------------------------------------------------- smoke


def test_smoke_a_match_says_each_cue_and_decides_by_their_sum(client, shot, shot2):
    body = _match(client, shot, shot2)
    ev = body["evidence"]
    assert {"nmd", "colour", "shape"} <= set(ev["cues"])
    assert ev["cues"]["nmd"]["value"] == pytest.approx(body["nmd"])
    assert ev["model"]["format"] == "vmatch-evidence-1"
    total = sum(c["llr"] for c in ev["cues"].values())  # the packaged prior 0.5: logit 0
    assert body["p_same"] == pytest.approx(1 / (1 + math.exp(-total)), abs=1e-3)
    th = ev["model"]["thresholds"]
    want = "same" if body["p_same"] >= th["same"] else "different" if body["p_same"] <= th["different"] else "unsure"
    assert body["decision"] == want
    assert set(ev["nmd_only"]) == {"p_same", "decision"}


# --------------------------------------------------------------------------- feature


def test_feature_a_paper_method_is_decided_by_the_nmd_calibration(client, shot, shot2):
    body = _match(client, shot, shot2, method="uniform_albedo")
    assert body["evidence"] is None and body["method"] == "uniform_albedo"
    assert 0.0 <= body["p_same"] <= 1.0


def test_feature_evidence_off_gives_the_nmd_answer(client_factory, shot, shot2):
    on = _match(client_factory(), shot, shot2)
    off = _match(client_factory(evidence=False), shot, shot2)
    assert off["evidence"] is None
    assert off["nmd"] == pytest.approx(on["nmd"])
    assert {"p_same": off["p_same"], "decision": off["decision"]} == on["evidence"]["nmd_only"]


def test_feature_a_red_and_a_white_car_of_one_shape_are_told_apart_by_colour(client, shot):
    white = render_shot(azimuth=40.0, albedo=(0.8, 0.8, 0.8), seed=4)
    body = _match(client, shot, white)
    colour = body["evidence"]["cues"]["colour"]
    assert colour["value"] > 20 and colour["llr"] < 0, colour


@pytest.mark.slow
def test_feature_enrolled_images_keep_their_evidence_and_rank_by_it(client, shot, shot2):
    from app.db.models import Image
    from engine.evidence.store import evidence_from_bytes

    blue = render_shot(azimuth=40.0, albedo=(0.1, 0.25, 0.7), light=(0.5, -0.5, -0.7), seed=3)
    for name, s in (("red", shot), ("blue", blue)):
        g = client.post("/v1/galleries", json={"name": name}).json()
        r = client.post(f"/v1/galleries/{g['id']}/images", files=[s.part()], data=known_pose_fields(s))
        assert r.status_code == 201, r.text
    services = client.app.state.services
    with services.sessions() as s:
        blobs = s.execute(select(Image.evidence)).scalars().all()
    assert len(blobs) == 2 and all(blobs)
    for b in blobs:
        assert math.isfinite(float(evidence_from_bytes(b).lab[0]))
    r = client.post("/v1/recognize", files=[shot2.part("probe")], data=known_pose_fields(shot2))
    assert r.status_code == 200, r.text
    matches = r.json()["matches"]
    assert [m["gallery_name"] for m in matches] == ["red", "blue"]
    assert matches[0]["p_same"] >= matches[1]["p_same"]
    assert all(m["evidence"]["cues"]["nmd"]["value"] == pytest.approx(m["nmd"]) for m in matches)
    best = r.json()["open_set"]
    assert best["decision"] == matches[0]["decision"] and best["enrolled"] == (matches[0]["decision"] == "same")
