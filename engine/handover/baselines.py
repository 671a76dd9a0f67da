"""Handover baselines of Jelača et al.'s Table 1: 2-D correlation, eigenimages and SIFT.

Each turns two lists of grey crops (templates, candidates) into a score matrix (T, C) where
higher means "more alike"; the same gated Hungarian step (engine.handover.assignment.assign) follows.

* ``correlation_2d``: crops resized to one size (64 x 64 by default), correlation coefficient
  of the pixel vectors (Eq. 5 in 2-D). Range [-1, 1].
* ``eigenimages``: PCA (Turk & Pentland) trained on a *disjoint* set of crops, resized to
  32 x 32 and z-normalised; the score is minus the Euclidean distance of the projections.
* ``sift``: cv2.SIFT on crops resized to a width of 160 px, FLANN kd-tree (5 trees, 32 checks),
  Lowe's ratio test (0.8); the score is the number of matches that pass. Only the pairs asked
  for (the gated ones) are scored; the others stay at -inf.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.errors import InputError


def _resized(crops: list[np.ndarray], size: tuple[int, int]) -> np.ndarray:
    """Grey crops -> (n, h * w) float32, each resized to size = (w, h) with area averaging."""
    out = np.empty((len(crops), size[0] * size[1]), np.float32)
    for i, c in enumerate(crops):
        out[i] = cv2.resize(np.asarray(c, np.float32), size, interpolation=cv2.INTER_AREA).ravel()
    return out


def _znorm_rows(x: np.ndarray) -> np.ndarray:
    x = x - x.mean(axis=1, keepdims=True)
    n = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(n, 1e-9)


def correlation_2d(
    templates: list[np.ndarray], candidates: list[np.ndarray], size: tuple[int, int] = (64, 64)
) -> np.ndarray:
    """Correlation coefficients (T, C) of size-normalised crops."""
    A = _znorm_rows(_resized(templates, size))
    B = _znorm_rows(_resized(candidates, size))
    return A @ B.T


@dataclass
class EigenImages:
    """A PCA basis of size-normalised crops: ``mean`` (d,), ``basis`` (k, d)."""

    size: tuple[int, int]
    mean: np.ndarray
    basis: np.ndarray

    @classmethod
    def fit(cls, crops: list[np.ndarray], n_components: int = 40, size: tuple[int, int] = (32, 32)) -> EigenImages:
        """Train on crops that are NOT among the ones later compared."""
        if len(crops) < 2:
            raise InputError("eigenimages need at least 2 training crops")
        X = _znorm_rows(_resized(crops, size)).astype(np.float64)
        mean = X.mean(axis=0)
        _, _, vt = np.linalg.svd(X - mean, full_matrices=False)
        k = max(1, min(n_components, vt.shape[0] - 1))
        return cls(size, mean.astype(np.float32), vt[:k].astype(np.float32))

    def project(self, crops: list[np.ndarray]) -> np.ndarray:
        X = _znorm_rows(_resized(crops, self.size))
        return (X - self.mean) @ self.basis.T

    def scores(self, templates: list[np.ndarray], candidates: list[np.ndarray]) -> np.ndarray:
        """Minus the Euclidean distance (T, C) between eigenspace projections."""
        a, b = self.project(templates), self.project(candidates)
        d2 = (a * a).sum(1)[:, None] + (b * b).sum(1)[None, :] - 2.0 * a @ b.T
        return -np.sqrt(np.maximum(d2, 0.0))


_SIFT_WIDTH = 160


def sift_features(crops: list[np.ndarray]) -> list[np.ndarray | None]:
    """SIFT descriptors (n_i, 128) per crop (None when it has fewer than 2 keypoints)."""
    sift = cv2.SIFT_create()
    out = []
    for c in crops:
        c = np.asarray(c, np.float32)
        h, w = c.shape
        scale = _SIFT_WIDTH / w
        img = cv2.resize(c, (_SIFT_WIDTH, max(8, int(round(h * scale)))), interpolation=cv2.INTER_LINEAR)
        u8 = np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)
        _, desc = sift.detectAndCompute(u8, None)
        out.append(desc if desc is not None and len(desc) >= 2 else None)
    return out


def sift_scores(
    templates: list[np.ndarray], candidates: list[np.ndarray], pairs: np.ndarray | None = None, ratio: float = 0.8
) -> tuple[np.ndarray, int]:
    """Ratio-test match counts (T, C) for the pairs where ``pairs`` is True (all when None).

    Returns (scores, number of pairs scored); unscored pairs are -inf. A FLANN kd-tree index
    is built once per candidate and queried by the template's descriptors.
    """
    ft, fc = sift_features(templates), sift_features(candidates)
    nT, nC = len(templates), len(candidates)
    want = np.ones((nT, nC), bool) if pairs is None else np.asarray(pairs, bool)
    out = np.full((nT, nC), -np.inf)
    index_params = {"algorithm": 1, "trees": 5}  # FLANN_INDEX_KDTREE
    search_params = {"checks": 32}
    n = 0
    for j in range(nC):
        rows = np.flatnonzero(want[:, j])
        if len(rows) == 0:
            continue
        if fc[j] is None:
            out[rows, j] = 0.0
            n += len(rows)
            continue
        flann = cv2.FlannBasedMatcher(index_params, search_params)
        flann.add([fc[j]])
        flann.train()
        for i in rows:
            n += 1
            if ft[i] is None:
                out[i, j] = 0.0
                continue
            good = 0
            for m in flann.knnMatch(ft[i], k=2):
                if len(m) == 2 and m[0].distance < ratio * m[1].distance:
                    good += 1
            out[i, j] = float(good)
    return out, n
