"""bench.gallery_scale.changed_paint: the paint an enrolled bulk image's evidence carries."""

import dataclasses

import numpy as np

from bench.gallery_scale import changed_paint
from engine.core.mesh import PART_BODY, PART_WINDOW
from engine.evidence.cues import MISSING
from engine.photometry.paint import paint_estimate, srgb_to_lab


def _faces(seed=0, n_body=200, n_window=40):
    rng = np.random.default_rng(seed)
    body = np.clip(np.array([0.55, 0.12, 0.10]) + rng.normal(0, 0.03, (n_body, 3)), 0, 1)
    win = np.clip(np.array([0.15, 0.16, 0.18]) + rng.normal(0, 0.01, (n_window, 3)), 0, 1)
    raw = np.concatenate([body, win]).astype(np.float32)
    parts = np.array([PART_BODY] * n_body + [PART_WINDOW] * n_window)
    count = np.full(len(raw), 5.0)
    return raw, count, parts


def _evidence(raw, count, parts):
    lab = srgb_to_lab(np.asarray(paint_estimate(raw, count, parts)[0]))
    return dataclasses.replace(MISSING, confidence=0.9, lab=lab, paint_reliability=1.0)


# smoke


def test_no_change_keeps_the_paint():
    raw, count, parts = _faces()
    ev = _evidence(raw, count, parts)
    out = changed_paint(ev, raw, count, parts, np.ones_like(raw))
    assert np.allclose(out.lab, ev.lab, atol=1e-6)


# exception


def test_unknown_paint_stays_unknown():
    raw, count, parts = _faces()
    assert changed_paint(MISSING, raw, count, parts, np.full_like(raw, 2.0)) is MISSING


# cardinality


def test_only_the_paint_changes():
    raw, count, parts = _faces()
    ev = dataclasses.replace(_evidence(raw, count, parts), shape="shape", detail="detail")
    out = changed_paint(ev, raw, count, parts, np.full_like(raw, 0.5))
    assert out.lab.shape == (3,)
    assert (out.shape, out.detail, out.confidence, out.paint_reliability) == ("shape", "detail", 0.9, 1.0)


# feature


def test_body_change_moves_the_paint_its_way():
    raw, count, parts = _faces()
    ev = _evidence(raw, count, parts)
    fac = np.ones_like(raw)
    fac[parts == PART_BODY] = (1.4, 0.9, 1.0)  # redder body
    redder = changed_paint(ev, raw, count, parts, fac)
    fac[parts == PART_BODY] = 0.5  # darker body
    darker = changed_paint(ev, raw, count, parts, fac)
    assert redder.lab[1] > ev.lab[1] + 2
    assert darker.lab[0] < ev.lab[0] - 5
