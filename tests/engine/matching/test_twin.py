"""The turned-round twin of a flip-ambiguous fit: kept, stored, fitted, compared both ways."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching import match as match_module
from engine.matching.fit import Fit, fit_image
from engine.matching.fit_inputs import TWIN_P, kept_twin, twin_json, twin_of
from engine.matching.match import match_fits, nmd_against_many
from engine.matching.twin import twin_fit
from engine.sim.synth import render_image
from engine.templates.registry import get_template


def _image(az, light=(30, 40), seed=0):
    K = Intrinsics.default(320, 240)
    sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, 0.25), 3, axis=0)
    pose = look_at(az, 15, 9.0)
    s = render_image(
        get_template("sedan"), pose, K, (0.6, 0.2, 0.1), sh, background="clutter", noise_std=0.003, seed=seed
    )
    return s.image, pose


@pytest.fixture(scope="module")
def pair():
    """A reference fitted at its true pose (azimuth 35) and a target of the same car (azimuth
    50) fitted turned round (azimuth 230) whose twin is its true pose."""
    img_r, pose_r = _image(35)
    img_t, pose_t = _image(50, light=(60, 30), seed=1)
    ref = fit_image(img_r, "visible", model="sedan", pose=pose_r)
    turned = fit_image(img_t, "visible", model="sedan", pose=look_at(230, 15, 9.0))
    turned.twin = {"model": "sedan", "pose": pose_t}
    return ref, turned, pose_t


# ----------------------------------------------------------------------------- smoke


def test_kept_twin_worked_numbers():
    pose = look_at(215, 12, 9.0)
    details = {"front_rear": {"view": "front", "p": 0.62}, "twin": {"model": "suv", "pose": pose, "cost": 3.0}}
    assert kept_twin(details) == {"model": "suv", "pose": pose}
    details["front_rear"]["p"] = 0.93
    assert kept_twin(details) is None
    assert kept_twin({"front_rear": {"p": 0.5}, "twin": None}) is None
    assert 0.5 < TWIN_P < 1.0


def test_twin_json_round_trip():
    pose = look_at(215, 12, 9.0)
    back = twin_of({"twin": json.loads(json.dumps(twin_json({"model": "suv", "pose": pose})))})
    assert back["model"] == "suv" and np.allclose(back["pose"].R, pose.R) and np.allclose(back["pose"].t, pose.t)
    assert twin_json(None) is None and twin_of({}) is None


# ----------------------------------------------------------------------------- cardinality


def test_a_sure_fit_keeps_no_twin(pair):
    ref, _, _ = pair
    assert ref.twin is None  # a given pose is sure (p 1.0)
    assert twin_fit(ref) is None
    assert Fit.loads(ref.dumps()).twin is None


def test_dumps_keeps_the_twin_and_old_blobs_load_without_it(pair):
    _, turned, pose_t = pair
    back = Fit.loads(turned.dumps())
    assert back.twin["model"] == "sedan" and np.allclose(back.twin["pose"].t, pose_t.t)
    # A blob stored before twins existed: no "twin" in its meta.
    z = dict(np.load(io.BytesIO(turned.dumps())))
    meta = json.loads(bytes(z["meta"]).decode())
    meta.pop("twin")
    z["meta"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    buf = io.BytesIO()
    np.savez_compressed(buf, **z)
    assert Fit.loads(buf.getvalue()).twin is None


# ----------------------------------------------------------------------------- feature


def test_the_twin_fit_is_the_image_at_the_twins_pose_and_is_cached(pair):
    _, turned, pose_t = pair
    t = twin_fit(turned)
    assert isinstance(t, Fit) and t.model == "sedan" and t.twin is None
    assert abs(t.pose.azimuth_deg - 50.0) < 1e-6
    assert twin_fit(turned) is t


def test_a_turned_round_target_is_compared_at_its_twin(pair, monkeypatch):
    """The reference against the turned target: the twin's way is the true pose, and its NMD
    is lower than the turned fit's alone; with the twin ways off (the default: TWIN_WAYS) the
    turned NMD stands."""
    ref, turned, _ = pair
    monkeypatch.setattr(match_module, "TWIN_WAYS", True)
    both = float(nmd_against_many(turned, [ref])[0])
    assert match_fits(ref, turned).nmd == pytest.approx(both, rel=1e-6)
    monkeypatch.setattr(match_module, "TWIN_WAYS", False)
    one_way = float(nmd_against_many(turned, [ref])[0])
    at_twin = float(nmd_against_many(twin_fit(turned), [ref])[0])
    assert both == pytest.approx(min(one_way, at_twin))
    assert at_twin < one_way, (at_twin, one_way)
    # The same pair the other way round: the turned fit as the reference, its twin relit into the target.
    rev_one_way = float(nmd_against_many(ref, [turned])[0])
    monkeypatch.setattr(match_module, "TWIN_WAYS", True)
    rev = float(nmd_against_many(ref, [turned])[0])
    assert rev == pytest.approx(min(rev_one_way, float(nmd_against_many(ref, [twin_fit(turned)])[0])))
    assert rev < rev_one_way
