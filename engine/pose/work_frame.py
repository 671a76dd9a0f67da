"""The work frame: the image around one box, cropped with a margin and resized so the vehicle
is ``WORK_SIZE`` px across, with its two-level edge pyramid (``K`` cropped and scaled, so a
pose means the same in both frames). Worked number: a 300 px wide box is scaled by 0.5, so
a 2.0 px work distance is 4.0 px in the photo.

A vehicle cut by the image border (a traffic camera's close rear view, a car filling a photo)
has a box that touches that border: its amodal extent goes on beyond it (``open_sides``,
``amodal_boxes``). The frame then reaches past the image (``reach``): the pixels there are
*unseen*, with no edges to find; a model point that falls on them costs ``UNSEEN_FRAC`` of
the truncation distance instead of all of it (what a point that is neither matched nor
missing should cost), so a pose is not pushed to shrink inside the visible part.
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
# Truncated vehicles. A box side within BORDER_FRAC of the box's size (at least BORDER_PX) of
# the image border is open: the vehicle may go on past it. The amodal hypotheses stretch the
# open sides by EXTEND of the box's size along that axis.
BORDER_PX = 2.0
BORDER_FRAC = 0.01
EXTEND = (0.3, 0.6)
UNSEEN_FRAC = 0.5  # model points off the image cost this fraction of tau
# The frame of a truncated box reaches OPEN_REACH of the box's size past each open side
# (``open_reach``): a view placed by the closed sides alone (engine.pose.coarse.anchored_layout)
# may be far larger than the visible part. On 12 of our renders cut 60 % off on the left
# (tests/engine/pose/test_work_frame.py) the stretched hypotheses alone kept 4 within 20 deg,
# the anchored views in the hypotheses' own reach (0.6) 4, in a reach of 1.5 11.
OPEN_REACH = 1.5


@dataclass
class WorkFrame:
    """The image around one box at work resolution, with its edge pyramid."""

    K: Intrinsics  # work-frame intrinsics (full level)
    scale: float  # work px per caller px
    box: tuple[float, float, float, float]  # the box in work px
    levels: list  # [(EdgeMap, Intrinsics, tau)] coarse -> fine
    seen: np.ndarray | None = None  # (h, w) bool at the full level: pixels inside the image (None: all)
    origin: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)  # (x0, y0, sx, sy): caller -> work px
    image_size: tuple[int, int] = (0, 0)  # the caller's image (W, H)

    @property
    def image_rect(self) -> tuple[float, float, float, float]:
        """The caller's whole image in work px (the frame may reach beyond it)."""
        return self.to_work((0.0, 0.0, self.image_size[0], self.image_size[1]))

    def to_work(self, box) -> tuple[float, float, float, float]:
        """A caller-px box [x, y, w, h] in work px (pixel centres kept, as ``Intrinsics.scaled``)."""
        return _to_work(self.origin, box)

    @property
    def fine(self) -> tuple[EdgeMap, Intrinsics, float]:
        """The finest pyramid level: (edge map, intrinsics, tau)."""
        return self.levels[-1]


def _to_work(origin, box) -> tuple[float, float, float, float]:
    x0, y0, sx, sy = origin
    x, y, w, h = (float(v) for v in box)
    return ((x - x0 + 0.5) * sx - 0.5, (y - y0 + 0.5) * sy - 0.5, w * sx, h * sy)


def open_sides(box, width: int, height: int) -> tuple[bool, bool, bool, bool]:
    """Which sides (left, top, right, bottom) of ``box`` [x, y, w, h] touch the image border.

    Worked number: in a 530 x 433 image the box (10, 0, 490, 275) is open at the top only
    (its left side is 10 px in, beyond max(2, 0.01 * 490) = 4.9 px)."""
    x, y, w, h = (float(v) for v in box)
    tol = max(BORDER_PX, BORDER_FRAC * max(w, h))
    return (x <= tol, y <= tol, x + w >= width - tol, y + h >= height - tol)


def open_reach(box, sides, f: float = OPEN_REACH) -> tuple[float, float, float, float]:
    """``box`` [x, y, w, h] pushed ``f`` of its size past each open side (left, top, right,
    bottom), when no axis is open on both sides: a box open on both sides of an axis holds a
    vehicle wider (or taller) than the image, near the camera, whose extent the amodal
    hypotheses' own reach holds (vehicle-rear's camera 2, open left, top and right: with
    this reach there too, 3 of its 3 frames 40-60 deg off, without it 1). Worked number:
    (0, 10, 60, 40) open on the left, f 1.5: (-90, 10, 150, 40); open on the left and right
    as well, the box itself."""
    x, y, w, h = (float(v) for v in box)
    left, top, right, bottom = (float(bool(s)) for s in sides)
    if (left and right) or (top and bottom):
        return (x, y, w, h)
    return (x - f * w * left, y - f * h * top, w * (1 + f * (left + right)), h * (1 + f * (top + bottom)))


def amodal_boxes(box, width: int, height: int) -> list[tuple[float, float, float, float]]:
    """``box`` and, when it touches the image border, its stretched amodal hypotheses: the
    open sides of each axis (and of both) pushed out by each EXTEND fraction of the box's
    size along that axis. Worked number: (10, 0, 490, 275), open at the top, gives the box
    itself, (10, -82.5, 490, 357.5) and (10, -165, 490, 440)."""
    x, y, w, h = (float(v) for v in box)
    left, top, right, bottom = open_sides(box, width, height)
    out = [(x, y, w, h)]
    axes = []
    if left or right:
        axes.append("x")
    if top or bottom:
        axes.append("y")
    if len(axes) == 2:
        axes.append("xy")
    for f in EXTEND:
        for ax in axes:
            x0, y0, x1, y1 = x, y, x + w, y + h
            if "x" in ax:
                share = f * w / (left + right)
                x0, x1 = x0 - share * left, x1 + share * right
            if "y" in ax:
                share = f * h / (top + bottom)
                y0, y1 = y0 - share * top, y1 + share * bottom
            out.append((x0, y0, x1 - x0, y1 - y0))
    return out


def make_work_frame(image: np.ndarray, K: Intrinsics, box, work_size: float = WORK_SIZE, reach=None) -> WorkFrame:
    """Crop ``image`` around ``box`` [x, y, w, h] (caller px) with a margin, resize so the
    box's larger side is ``work_size`` px, and compute edges at two pyramid levels.

    ``reach`` [x, y, w, h] (caller px, may leave the image): a larger region the frame must
    cover as well (the amodal hypotheses of a truncated box); where the frame leaves the
    image its pixels are unseen (``seen`` False; see UNSEEN_FRAC)."""
    H, W = image.shape[:2]
    x, y, w, h = (float(v) for v in box)
    side = max(w, h, 4.0)
    m = MARGIN * side
    x0 = int(max(0, math.floor(x - m)))
    y0 = int(max(0, math.floor(y - m)))
    x1 = int(min(W, math.ceil(x + w + m)))
    y1 = int(min(H, math.ceil(y + h + m)))
    if reach is not None:
        rx, ry, rw, rh = (float(v) for v in reach)
        rm = 0.5 * MARGIN * max(rw, rh)
        x0, y0 = min(x0, int(math.floor(rx - rm))), min(y0, int(math.floor(ry - rm)))
        x1, y1 = max(x1, int(math.ceil(rx + rw + rm))), max(y1, int(math.ceil(ry + rh + rm)))
    s = work_size / side
    pads = (max(0, -y0), max(0, y1 - H), max(0, -x0), max(0, x1 - W))  # top, bottom, left, right
    crop = image[max(0, y0) : min(H, y1), max(0, x0) : min(W, x1)]
    seen_full = None
    if any(pads):
        # Replicated pixels carry no edges; the unseen mask marks them.
        crop = cv2.copyMakeBorder(np.ascontiguousarray(crop), *pads, cv2.BORDER_REPLICATE)
        if crop.ndim == 2 and image.ndim == 3:
            crop = crop[:, :, None]
        seen_full = np.zeros(crop.shape[:2], np.uint8)
        seen_full[pads[0] : crop.shape[0] - pads[1], pads[2] : crop.shape[1] - pads[3]] = 1
    cw, ch = max(1, int(round((x1 - x0) * s))), max(1, int(round((y1 - y0) * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    work = cv2.resize(np.ascontiguousarray(crop), (cw, ch), interpolation=interp)
    if work.ndim == 2:
        work = work[:, :, None]
    Kc = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H).cropped(x0, y0, x1 - x0, y1 - y0)
    sx, sy = cw / (x1 - x0), ch / (y1 - y0)
    Kw = Intrinsics(Kc.fx * sx, Kc.fy * sy, (Kc.cx + 0.5) * sx - 0.5, (Kc.cy + 0.5) * sy - 0.5, cw, ch)
    origin = (float(x0), float(y0), sx, sy)
    tau = TAU_FRAC * work_size
    levels = []
    half = cv2.resize(work, (max(1, cw // 2), max(1, ch // 2)), interpolation=cv2.INTER_AREA)
    Kh = Kw.scaled(0.5)
    Kh = Intrinsics(Kh.fx, Kh.fy, Kh.cx, Kh.cy, half.shape[1], half.shape[0])
    frac = WORK_STRONG_FRACTION if s <= UPSCALED else UPSCALED_STRONG_FRACTION
    levels.append((edge_map(half, truncate=tau / 2, blur_sigma=0.7, strong_fraction=frac), Kh, tau / 2))
    levels.append((edge_map(work, truncate=tau, strong_fraction=frac), Kw, tau))
    seen = None
    if seen_full is not None:
        seen = cv2.resize(seen_full, (cw, ch), interpolation=cv2.INTER_NEAREST) > 0
        for em, _Kl, t in levels:
            _mark_unseen(
                em,
                cv2.resize(seen.astype(np.uint8), em.shape[::-1], interpolation=cv2.INTER_NEAREST) > 0,
                UNSEEN_FRAC * t,
            )
    return WorkFrame(Kw, float(np.sqrt(sx * sy)), _to_work(origin, box), levels, seen, origin, (W, H))


def _mark_unseen(em: EdgeMap, seen: np.ndarray, cost: float) -> None:
    """Edges off the image (none are real) removed and the distances there capped at ``cost``."""
    em.edges[~seen] = False
    em.orient_bin[~seen] = -1
    em.dt[~seen] = np.minimum(em.dt[~seen], cost)
    em.odt[:, ~seen] = np.minimum(em.odt[:, ~seen], cost)
    em.__dict__.pop("odt_padded", None)  # the cached padded copy is stale now


def grow_box(box, frac):
    """``box`` [x, y, w, h] grown by ``frac`` of its size on every side."""
    x, y, w, h = box
    return (x - frac * w, y - frac * h, w * (1 + 2 * frac), h * (1 + 2 * frac))
