"""The work frame: the image around one box, cropped with a margin and resized so the vehicle
is ``WORK_SIZE`` px across, with its two-level edge pyramid (``K`` cropped and scaled, so a
pose means the same in both frames). Worked number: a 300 px wide box is scaled by 0.5, so
a 2.0 px work distance is 4.0 px in the photo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics

from .edges import EdgeMap, edge_map

WORK_SIZE = 150.0  # px: the vehicle box's larger side in the work frame
MARGIN = 0.3  # crop margin around the box, fraction of its larger side
TAU_FRAC = 0.06  # truncation distance as a fraction of the vehicle size (px / px)
# Canny's high threshold in the work frame: the gradient exceeded by this fraction of its
# pixels (engine.pose.edges.auto_canny; 0.11 elsewhere). A work frame is mostly vehicle, and at
# 0.11 the strong edges of saturated clutter beside it took the budget: a red or dark green
# body's window and panel lines fell below the threshold. Synthetic gallery set with boxes,
# 0.11 -> 0.22: right template 48 -> 51 of 54, azimuth within 15 deg 94 -> 100 %, full
# rank-1 0.895 -> 0.951; bench cases (250, two seeds) unchanged within noise (template
# 92.8 -> 93.6 %, azimuth within 15 deg 97.2 -> 96.8 %).
WORK_STRONG_FRACTION = 0.22
# A box enlarged more than UPSCALED times holds no finer detail than the photo: its weaker
# gradients are noise and compression blocks magnified, so it keeps the usual budget (on the
# KITTI cars, 30-43 px wide, 0.22 turned 2 of 3 azimuths within 20 deg into 1 of 3).
UPSCALED = 1.5
UPSCALED_STRONG_FRACTION = 0.11


@dataclass
class WorkFrame:
    """The image around one box at work resolution, with its edge pyramid."""

    K: Intrinsics  # work-frame intrinsics (full level)
    scale: float  # work px per caller px
    box: tuple[float, float, float, float]  # the box in work px
    levels: list  # [(EdgeMap, Intrinsics, tau)] coarse -> fine

    @property
    def fine(self) -> tuple[EdgeMap, Intrinsics, float]:
        return self.levels[-1]


def make_work_frame(image: np.ndarray, K: Intrinsics, box, work_size: float = WORK_SIZE) -> WorkFrame:
    """Crop ``image`` around ``box`` [x, y, w, h] (caller px) with a margin, resize so the
    box's larger side is ``work_size`` px, and compute edges at two pyramid levels."""
    H, W = image.shape[:2]
    x, y, w, h = (float(v) for v in box)
    side = max(w, h, 4.0)
    m = MARGIN * side
    x0 = int(max(0, math.floor(x - m)))
    y0 = int(max(0, math.floor(y - m)))
    x1 = int(min(W, math.ceil(x + w + m)))
    y1 = int(min(H, math.ceil(y + h + m)))
    s = work_size / side
    crop = image[y0:y1, x0:x1]
    cw, ch = max(1, int(round((x1 - x0) * s))), max(1, int(round((y1 - y0) * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    work = cv2.resize(np.ascontiguousarray(crop), (cw, ch), interpolation=interp)
    if work.ndim == 2:
        work = work[:, :, None]
    Kc = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H).cropped(x0, y0, x1 - x0, y1 - y0)
    sx, sy = cw / (x1 - x0), ch / (y1 - y0)
    Kw = Intrinsics(Kc.fx * sx, Kc.fy * sy, (Kc.cx + 0.5) * sx - 0.5, (Kc.cy + 0.5) * sy - 0.5, cw, ch)
    boxw = ((x - x0 + 0.5) * sx - 0.5, (y - y0 + 0.5) * sy - 0.5, w * sx, h * sy)
    tau = TAU_FRAC * work_size
    levels = []
    half = cv2.resize(work, (max(1, cw // 2), max(1, ch // 2)), interpolation=cv2.INTER_AREA)
    Kh = Kw.scaled(0.5)
    Kh = Intrinsics(Kh.fx, Kh.fy, Kh.cx, Kh.cy, half.shape[1], half.shape[0])
    frac = WORK_STRONG_FRACTION if s <= UPSCALED else UPSCALED_STRONG_FRACTION
    levels.append((edge_map(half, truncate=tau / 2, blur_sigma=0.7, strong_fraction=frac), Kh, tau / 2))
    levels.append((edge_map(work, truncate=tau, strong_fraction=frac), Kw, tau))
    return WorkFrame(Kw, float(np.sqrt(sx * sy)), boxw, levels)


def grow_box(box, frac):
    x, y, w, h = box
    return (x - frac * w, y - frac * h, w * (1 + 2 * frac), h * (1 + 2 * frac))
