"""engine.handover.baselines: 2-D correlation, eigenimages and SIFT scores (Table 1's comparisons)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.baselines import EigenImages, correlation_2d, sift_features, sift_scores


def _textured(seed: int, h: int = 90, w: int = 110) -> np.ndarray:
    """A crop with blobs and corners SIFT can find."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 0.2, np.float32)
    for _ in range(14):
        x, y = int(rng.integers(5, w - 20)), int(rng.integers(5, h - 20))
        cv2.rectangle(
            img, (x, y), (x + int(rng.integers(5, 18)), y + int(rng.integers(5, 18))), float(rng.uniform(0.4, 1.0)), -1
        )
    return cv2.GaussianBlur(img, (0, 0), 0.8)


def test_correlation_2d_is_one_for_the_same_crop_under_gain_and_size_change():
    a = _textured(0)
    b = cv2.resize(0.5 * a + 0.1, (150, 120))  # another camera: bigger and darker
    c = _textured(1)
    s = correlation_2d([a], [b, c])
    assert s.shape == (1, 2)
    assert s[0, 0] > 0.97 and s[0, 0] > s[0, 1] + 0.3


def test_eigenimages_trained_on_other_crops_rank_the_same_vehicle_first():
    train = [_textured(s) for s in range(100, 140)]
    model = EigenImages.fit(train, n_components=20)
    assert model.basis.shape == (20, 32 * 32)
    tpl = [_textured(s) for s in range(5)]
    cand = [np.clip(t * 0.8 + 0.05, 0, 1) for t in tpl]
    s = model.scores(tpl, cand)
    assert s.shape == (5, 5)
    assert (s.argmax(axis=1) == np.arange(5)).all()
    with pytest.raises(InputError):
        EigenImages.fit(train[:1])


def test_sift_counts_matches_only_for_the_pairs_asked():
    a, b = _textured(3), _textured(4)
    feats = sift_features([a, np.zeros((20, 20), np.float32)])
    assert feats[0] is not None and feats[0].shape[1] == 128
    assert feats[1] is None  # a flat crop has no keypoints
    want = np.array([[True, True], [False, True]])
    s, n = sift_scores([a, b], [a, b], want)
    assert n == 3
    assert s[0, 0] > s[0, 1] and s[1, 1] > s[0, 1]
    assert s[1, 0] == -np.inf
