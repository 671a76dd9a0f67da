"""Image edges for chamfer matching: Canny with image-chosen thresholds, orientations and
(truncated, oriented) distance transforms.

Conventions: images are the engine's float (H, W, C) in [0, 1] (engine.core.imageio); pixel
(u, v) = (column, row) with (0, 0) at the top-left pixel's centre. An edge's orientation is
the direction *along* the edge in [0, 180) degrees, measured from image +u towards image +v
(down): a horizontal edge (a roof line) is 0 deg, a vertical one (a pillar) is 90 deg.
Worked number: with ``N_ORIENT = 6`` bins of 30 deg, an edge at 100 deg falls in bin 3
(90-120 deg); its oriented distance is read from the union of bins 2, 3 and 4.

Thresholds: Canny's high threshold is a fixed *fraction of the gradient-magnitude
distribution* (the ``strong_fraction`` strongest gradients), the low one ``low_ratio`` of
it, so a dim and a bright photo of one scene give the same edges.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

N_ORIENT = 6  # orientation bins over [0, 180)
LOOKUP_PAD = 16  # px of far value around the padded oriented distance maps


def to_gray(image: np.ndarray) -> np.ndarray:
    """Float image (H, W, C) or (H, W) in [0, 1] -> float32 grey (H, W) (OpenCV RGB weights)."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        return a
    if a.shape[2] == 1:
        return a[:, :, 0]
    return cv2.cvtColor(a[:, :, :3], cv2.COLOR_RGB2GRAY)


@dataclass
class EdgeMap:
    """Edges of one image and their distance transforms (all (H, W), pixels).

    ``dt`` is the Euclidean distance to the nearest edge pixel, ``odt`` (N_ORIENT, H, W) the
    distance to the nearest edge of a similar orientation (own bin +- 1), both truncated at
    ``truncate`` when that is set. ``orient_bin`` is the bin of each edge pixel (-1 elsewhere).
    """

    edges: np.ndarray
    orient_bin: np.ndarray
    dt: np.ndarray
    odt: np.ndarray
    thresholds: tuple[float, float]
    truncate: float | None

    @property
    def shape(self) -> tuple[int, int]:
        """(H, W) of the edge image."""
        return self.edges.shape

    @cached_property
    def odt_padded(self) -> tuple[np.ndarray, int, int, int]:
        """(flat padded odt, padded H, padded W, pad): ``odt`` framed by ``LOOKUP_PAD`` px of
        the far value, so that lookups need one clip instead of bounds masks."""
        far = self.truncate if self.truncate is not None else float(np.hypot(*self.shape))
        p = LOOKUP_PAD
        padded = np.pad(self.odt, ((0, 0), (p, p), (p, p)), constant_values=far)
        return padded.reshape(-1), padded.shape[1], padded.shape[2], p

    @property
    def points(self) -> np.ndarray:
        """(M, 2) float (u, v) of the edge pixels."""
        v, u = np.nonzero(self.edges)
        return np.stack([u, v], axis=1).astype(np.float64)


def _gradients(image: np.ndarray, blur_sigma: float) -> tuple[np.ndarray, np.ndarray]:
    """Sobel gradients (gx, gy) of the grey image on the [0, 255] scale.

    Grey, not per-channel maxima: with camera noise in every channel the maximum over
    channels inflates noise gradients more than it finds colour-only edges."""
    g = np.nan_to_num(to_gray(image), nan=0.0, posinf=1.0, neginf=0.0) * 255.0
    if blur_sigma > 0:
        g = cv2.GaussianBlur(g, (0, 0), blur_sigma)
    return cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)


def auto_canny(
    image: np.ndarray, strong_fraction: float = 0.11, low_ratio: float = 0.4, blur_sigma: float = 1.0
) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Canny edges with thresholds taken from the image's own gradient distribution.

    ``image`` is grey (H, W) or colour (H, W, C) in [0, 1]. The high threshold is the gradient magnitude exceeded by
    ``strong_fraction`` of the pixels (never below 4x the median, so a flat noisy image gives
    few edges); the low one is ``low_ratio`` of it. Returns (edges bool, orientation in
    degrees [0, 180) along the edge, (low, high) on the Sobel scale of a [0, 255] image).
    """
    gx, gy = _gradients(image, blur_sigma)
    mag = cv2.magnitude(gx, gy)
    med = float(np.median(mag))
    # The floor only guards exactly flat images (0.5 on the 0-255 Sobel scale is far below
    # any visible edge); the real floor is the noise level, 4x the median gradient.
    high = max(float(np.quantile(mag, 1.0 - strong_fraction)), 4.0 * med, 0.5)
    low = low_ratio * high
    # Canny on the exact gradients we measured (int16, as OpenCV wants) keeps the thresholds
    # on one scale with ``mag``; L2 magnitude matches cv2.magnitude.
    # Stretched to use the int16 range, so a dim image loses no precision to rounding.
    peak = float(max(np.abs(gx).max(initial=0.0), np.abs(gy).max(initial=0.0)))
    scale = 16000.0 / peak if peak > 0 else 1.0
    dx = np.round(gx * scale).astype(np.int16)
    dy = np.round(gy * scale).astype(np.int16)
    edges = cv2.Canny(dx, dy, low * scale, high * scale, L2gradient=True) > 0
    # Gradient direction + 90 deg is the direction along the edge.
    orient = (np.degrees(np.arctan2(gy, gx)) + 90.0) % 180.0
    return edges, orient.astype(np.float32), (low, high)


def orientation_bin(angle_deg: np.ndarray, n_bins: int = N_ORIENT) -> np.ndarray:
    """Orientation(s) in degrees (any range, mod 180) -> bin index in [0, n_bins)."""
    a = np.mod(np.asarray(angle_deg, dtype=np.float64), 180.0)
    return np.minimum((a * (n_bins / 180.0)).astype(np.int64), n_bins - 1)


def distance_transform(edges: np.ndarray, truncate: float | None = None) -> np.ndarray:
    """Euclidean distance (float32, pixels) from every pixel to the nearest True of ``edges``.

    With no edge at all every distance is ``truncate`` (or the image diagonal).
    """
    edges = np.asarray(edges, dtype=bool)
    H, W = edges.shape
    if not edges.any():
        return np.full((H, W), truncate if truncate is not None else float(np.hypot(H, W)), np.float32)
    src = np.where(edges, 0, 255).astype(np.uint8)
    dt = cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    if truncate is not None:
        np.minimum(dt, truncate, out=dt)
    return dt


def edge_map(
    image: np.ndarray,
    truncate: float | None = None,
    n_bins: int = N_ORIENT,
    strong_fraction: float = 0.11,
    blur_sigma: float = 1.0,
) -> EdgeMap:
    """Edges, orientations and (oriented) distance transforms of an engine image."""
    edges, orient, thr = auto_canny(image, strong_fraction=strong_fraction, blur_sigma=blur_sigma)
    bins = np.full(edges.shape, -1, np.int16)
    bins[edges] = orientation_bin(orient[edges], n_bins)
    dt = distance_transform(edges, truncate)
    # Oriented distance: to the nearest edge whose orientation is within one bin (a model
    # edge at 100 deg is not explained by a clutter edge at 10 deg).
    per_bin = [edges & (bins == b) for b in range(n_bins)]
    odt = np.empty((n_bins,) + edges.shape, np.float32)
    for b in range(n_bins):
        near = per_bin[b] | per_bin[(b - 1) % n_bins] | per_bin[(b + 1) % n_bins]
        odt[b] = distance_transform(near, truncate)
    return EdgeMap(edges, bins, dt, odt, thr, truncate)
