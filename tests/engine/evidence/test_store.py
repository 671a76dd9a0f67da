"""A fit's evidence as bytes (engine.evidence.store): a round trip keeps every value the
fusion reads, stale or foreign bytes are refused (never built into objects), and attached
evidence is what ``fit_evidence`` then answers, without recomputing."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from engine.evidence.cues import fit_evidence, pair_cues
from engine.evidence.store import (
    FORMAT,
    StaleEvidence,
    attach_evidence,
    evidence_from_bytes,
    evidence_to_bytes,
    evidence_version,
)
from engine.matching.fit import Fit, fit_image
from tests.app.conftest import render_shot


@pytest.fixture(scope="module")
def fit():
    shot = render_shot(model="sedan", azimuth=35.0, albedo=(0.6, 0.08, 0.07), size=(320, 240))
    return fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json))


def _fresh(fit: Fit) -> Fit:
    """The same fit as a database would give it back: no memo."""
    return Fit.loads(fit.dumps())


# --------------------------------------------------------------------------- smoke


def test_smoke_round_trip_keeps_the_evidence(fit):
    ev = fit_evidence(fit)
    back = evidence_from_bytes(evidence_to_bytes(ev))
    assert type(back) is type(ev)
    assert back.confidence == pytest.approx(ev.confidence)
    np.testing.assert_allclose(back.lab, ev.lab)
    assert back.paint_reliability == pytest.approx(ev.paint_reliability)
    if ev.shape is not None:
        assert back.shape.values.keys() == ev.shape.values.keys()
        for k, v in ev.shape.values.items():
            assert back.shape.values[k] == pytest.approx(v, nan_ok=True)


# --------------------------------------------------------------------------- exception


@pytest.mark.parametrize("data", [b"", b"not an npz", b"PK\x03\x04broken"])
def test_exception_unreadable_bytes_are_stale(data):
    with pytest.raises(StaleEvidence):
        evidence_from_bytes(data)


def test_exception_another_version_is_stale(fit):
    ev = fit_evidence(fit)
    data = evidence_to_bytes(ev)
    with np.load(io.BytesIO(data)) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays.pop("meta").tobytes())
    meta["version"] = "0" * 16
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays)
    with pytest.raises(StaleEvidence, match="another version"):
        evidence_from_bytes(buf.getvalue())


def test_exception_a_class_outside_the_evidence_package_is_never_built():
    meta = {"format": FORMAT, "version": evidence_version(), "tree": {"__dc__": "Popen", "f": {"args": "true"}}}
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(json.dumps(meta).encode(), np.uint8))
    with pytest.raises(StaleEvidence, match="unknown evidence class"):
        evidence_from_bytes(buf.getvalue())


def test_exception_attach_of_stale_bytes_leaves_the_fit_to_compute(fit):
    fresh = _fresh(fit)
    assert attach_evidence(fresh, b"junk") is False
    assert "evidence" not in fresh._cache
    assert attach_evidence(fresh, None) is False


# --------------------------------------------------------------------------- feature


def test_feature_attached_evidence_answers_without_recomputing(fit, monkeypatch):
    data = evidence_to_bytes(fit_evidence(fit))
    a, b = _fresh(fit), _fresh(fit)
    assert attach_evidence(a, data) and attach_evidence(b, data)

    def boom(*_):
        raise AssertionError("evidence recomputed although it was attached")

    monkeypatch.setattr("engine.evidence.cues.paint_of", boom)
    monkeypatch.setattr("engine.evidence.cues.shape_of", boom)
    cues = pair_cues(a, b, nmd=0.05)
    assert cues["colour"]["value"] == pytest.approx(0.0, abs=1e-9)
