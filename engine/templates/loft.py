"""Closed lofted meshes: rings of cross-sections (in the y-z plane) at stations along x, closed
at both ends by rings shrunk to a pole; plus revolved wheels and boxes. ``Detail`` sets the
mesh density (``RENDER`` ~20k triangles for reflectance, ``SEARCH`` <= 2000 for pose search).
Every closed piece is wound counter-clockwise seen from outside (outward normals), checked
by its signed volume: a unit cube ``box((0, 0, 0), (1, 1, 1))`` has signed volume +1.0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from engine.core.mesh import PART_BODY, PART_WINDOW

# Cross-section segments (labels of the quads between ring points).
SEG_BOTTOM, SEG_BOTTOM_ARC, SEG_SIDE, SEG_SLANT, SEG_TOP_ARC, SEG_TOP, SEG_CAP = range(7)


@dataclass(frozen=True)
class Detail:
    """Sampling density of one level of detail."""

    ds: float  # target spacing along x and around sections (m)
    arc_top: int  # segments on the roof/hood edge rounding
    arc_bottom: int  # segments on the sill rounding
    arch: int  # stations across a wheel arch
    plan: int  # stations across a plan-view corner rounding
    cap_rings: int  # rings closing each end
    wheel_segments: int  # segments around a wheel
    max_section_seg: int = 99  # cap on samples per straight section segment
    lite_arc: int = 2  # segments on the roundings of lite pieces (panels, boxes)
    lite_cap_rings: int = 2  # rings closing the ends of lite pieces


RENDER = Detail(ds=0.08, arc_top=5, arc_bottom=3, arch=12, plan=6, cap_rings=5, wheel_segments=36)
SEARCH = Detail(
    ds=0.6,
    arc_top=3,
    arc_bottom=1,
    arch=4,
    plan=4,
    cap_rings=1,
    wheel_segments=8,
    max_section_seg=1,
    lite_arc=1,
    lite_cap_rings=0,
)


@dataclass
class Loft:
    """One lofted piece: a symmetric cross-section swept along x (see module docstring).

    Profiles are lists of (x, z) points, x from front (+) to rear (-); linear in between.
    """

    x_front: float
    x_rear: float
    top: list  # (x, z) of the roof-line (centre of the top)
    bottom: list  # (x, z) of the underside before wheel arches
    half_width: float
    y_center: float = 0.0
    belt: list | None = None  # (x, z) of the beltline; None = no greenhouse (box-like sides)
    tumble: float = 0.0  # inward lean of the glass sides (dy per dz)
    r_top: float = 0.06  # rounding of the top edge
    r_bottom: float = 0.05  # rounding of the bottom edge
    crown: float = 0.0  # how much the top's centre rises above its edges
    plan_r_front: float = 0.0  # plan-view corner radius at the front end
    plan_r_rear: float = 0.0
    arches: list = field(default_factory=list)  # (x_axle, radius) cut up into the bottom
    windows: dict = field(default_factory=dict)  # 'side': [(x0, x1)], 'top': [(x0, x1)]
    min_upper: float = 0.07  # least height of the slant segment (hood shoulder)
    axle_z: float = 0.0  # wheel-centre height: the arches are circles about it
    lite: bool = False  # small edge radii (panels, boxes): fewer samples on the roundings
    ds_scale: float = 1.0  # coarser sampling for pieces mostly hidden (chassis, bed floor)

    # ---- profile functions -------------------------------------------------------------
    def z_top(self, x):
        """Height of the roof line at ``x``."""
        p = np.asarray(self.top, float)
        return np.interp(x, p[::-1, 0], p[::-1, 1])

    def z_bottom(self, x):
        """Height of the underside at ``x`` (wheel arches cut in)."""
        p = np.asarray(self.bottom, float)
        z = np.interp(x, p[::-1, 0], p[::-1, 1])
        for xa, r in self.arches:
            dx = np.asarray(x, float) - xa
            inside = np.abs(dx) < r
            arch = np.where(inside, np.sqrt(np.maximum(r * r - dx * dx, 0.0)), 0.0)
            z = np.where(inside, np.maximum(z, self.axle_z + arch), z)
        return z

    def z_shoulder(self, x):
        """Height of the belt line at ``x`` (below the roof by ``min_upper`` without one)."""
        zt = self.z_top(x)
        if self.belt is None:
            return zt - self.min_upper
        p = np.asarray(self.belt, float)
        zb = np.interp(x, p[::-1, 0], p[::-1, 1])
        return np.minimum(zb, zt - self.min_upper)

    def w(self, x):
        """Half-width at station x, rounded in plan view near both ends."""
        w = np.full_like(np.asarray(x, float), self.half_width)
        for end, r, sgn in ((self.x_front, self.plan_r_front, 1), (self.x_rear, self.plan_r_rear, -1)):
            if r <= 0:
                continue
            d = sgn * (end - np.asarray(x, float))  # distance in from that end
            inside = d < r
            phi = np.arccos(np.clip(1 - d / r, -1, 1))
            w = np.where(inside, self.half_width - r + r * np.sin(phi), w)
        return w

    # ---- sampling ------------------------------------------------------------------------
    def stations(self, det: Detail) -> np.ndarray:
        """x of every cross-section, front to rear: the profile's kinks, window limits and
        arch ends exactly (creases and labels sit on them), samples of the arches and the
        plan-view corners, and a uniform fill about ``ds`` apart."""
        must = {self.x_front, self.x_rear}
        for px, _ in list(self.top) + list(self.bottom) + list(self.belt or []):
            must.add(px)
        for rngs in self.windows.values():
            for a, b in rngs:
                must.update((a, b))
        nice = set()
        for xa, r in self.arches:
            # The sill steps up into the arch: a station just outside keeps the step upright.
            must.update((xa - r, xa + r, xa - r - 0.02, xa + r + 0.02))
            nice.update(xa + r * np.cos(np.linspace(0, math.pi, det.arch + 1)[1:-1]))
        for end, r, sgn in ((self.x_front, self.plan_r_front, 1), (self.x_rear, self.plan_r_rear, -1)):
            if r > 0:
                phi = np.linspace(0, math.pi / 2, det.plan + 1)
                nice.update(end - sgn * r * (1 - np.cos(phi)))
        tol = 0.012
        must_a = np.array(sorted(must))
        nice = {x for x in nice if np.abs(must_a - x).min() > tol}
        inside = [x for x in must | nice if self.x_rear - 1e-9 <= x <= self.x_front + 1e-9]
        xs = _merge_close(np.array(sorted(inside))[::-1], tol, keep=must)
        # Fill long gaps uniformly so triangles stay about ds long.
        out = [xs[0]]
        for a, b in zip(xs[:-1], xs[1:]):
            n = max(1, int(math.ceil((a - b) / det.ds - 1e-6)))
            out.extend(a - (a - b) * np.arange(1, n + 1) / n)
        return np.array(out)

    def counts(self, det: Detail, xs: np.ndarray) -> tuple:
        """Samples per straight section segment (constant along the piece)."""

        def n(length):
            return int(min(det.max_section_seg, max(1, math.ceil(length / det.ds - 1e-6))))

        zb, zt, zsh = self.z_bottom(xs), self.z_top(xs), self.z_shoulder(xs)
        wmax = float(self.w(xs).max())
        return (
            n(wmax - self.r_bottom),
            n(float((zsh - zb).max()) - self.r_bottom),
            n(float((zt - zsh).max()) - self.r_top),
            n(wmax - self.r_top),
        )

    def section(self, x: float, det: Detail, counts: tuple) -> tuple[np.ndarray, np.ndarray]:
        """Ring (N, 2) of (y, z) around the section at x, and the segment label of each point."""
        n_bot, n_side, n_slant, n_top = counts
        zb, zt, zsh, W = float(self.z_bottom(x)), float(self.z_top(x)), float(self.z_shoulder(x)), float(self.w(x))
        rb = min(self.r_bottom, 0.3 * (zsh - zb), 0.45 * W)
        rt = min(self.r_top, 0.8 * (zt - zsh), 0.45 * W)
        wt = W - self.tumble * max(zt - rt - zsh, 0.0)
        ztop_edge = zt - self.crown
        pts, lab = [], []

        def seg(p0, p1, n, label):
            for i in range(n):
                s = i / n
                pts.append((p0[0] + (p1[0] - p0[0]) * s, p0[1] + (p1[1] - p0[1]) * s))
                lab.append(label)

        def arc(c, r, a0, a1, n, label):
            for i in range(n):
                a = a0 + (a1 - a0) * i / n
                pts.append((c[0] + r * math.cos(a), c[1] + r * math.sin(a)))
                lab.append(label)

        # Right half (y < 0) from the bottom centre round to the top centre.
        seg((0.0, zb), (-(W - rb), zb), n_bot, SEG_BOTTOM)
        arc((-(W - rb), zb + rb), rb, -math.pi / 2, -math.pi, det.arc_bottom, SEG_BOTTOM_ARC)
        seg((-W, zb + rb), (-W, zsh), n_side, SEG_SIDE)
        seg((-W, zsh), (-wt, ztop_edge - rt), n_slant, SEG_SLANT)
        arc((-(wt - rt), ztop_edge - rt), rt, math.pi, math.pi / 2, det.arc_top, SEG_TOP_ARC)
        for i in range(n_top + 1):  # crowned top, ending on the centre line
            y = -(wt - rt) * (1 - i / n_top)
            pts.append((y, zt - self.crown * (y / (wt - rt)) ** 2))
            lab.append(SEG_TOP)
        right = np.array(pts)
        lab = np.array(lab)
        left = right[-2:0:-1] * np.array([-1.0, 1.0])
        ring = np.vstack([right, left])
        ring[:, 0] += self.y_center
        # A quad (j, j+1) takes the label of its lower right-half index (see build()).
        return ring, lab

    def detail(self, det: Detail) -> Detail:
        """This piece's sampling: ``det`` adjusted for lite pieces and ``ds_scale``."""
        if self.lite:
            det = replace(det, arc_top=det.lite_arc, arc_bottom=1, cap_rings=det.lite_cap_rings)
        return replace(det, ds=det.ds * self.ds_scale)

    def build(self, det: Detail):
        """Vertices, faces, per-face labels (segment id) and per-face x mid-station."""
        det = self.detail(det)
        xs = self.stations(det)
        cnt = self.counts(det, xs)
        rings = []
        for x in xs:
            r2, lab = self.section(float(x), det, cnt)
            rings.append(np.column_stack([np.full(len(r2), x), r2]))
        n_half = len(lab)
        # Right-half index of every ring point, for quad labels.
        ridx = np.r_[np.arange(n_half), np.arange(n_half - 2, 0, -1)]
        quad_lab = lab[np.minimum(ridx, np.roll(ridx, -1))]

        # End caps: rings shrunk towards the section centre, then a pole.
        def cap(ring, x):
            c = np.array([x, self.y_center, 0.5 * (ring[:, 2].min() + ring[:, 2].max())])
            k = det.cap_rings
            return [c + (ring - c) * (1 - i / (k + 1)) for i in range(1, k + 1)] + [c]

        front = cap(rings[0], xs[0])[::-1]
        rear = cap(rings[-1], xs[-1])
        seq = front + rings + rear
        V, F, band, j = ring_chain(seq)
        on_body = (band >= len(front)) & (band < len(front) + len(rings) - 1)
        seg = np.where(on_body, quad_lab[j], SEG_CAP)
        x_of = np.array([np.atleast_2d(r)[0, 0] for r in seq])
        xm = 0.5 * (x_of[band] + x_of[band + 1])
        return V, orient_outward(V, F), seg, xm

    def parts(self, seg: np.ndarray, xm: np.ndarray) -> np.ndarray:
        """Part id per face: windows from the window x-ranges, the rest body."""
        parts = np.full(len(seg), PART_BODY, np.int8)
        for a, b in self.windows.get("side", []):
            parts[(seg == SEG_SLANT) & (xm < max(a, b)) & (xm > min(a, b))] = PART_WINDOW
        for a, b in self.windows.get("top", []):
            parts[(seg == SEG_TOP) & (xm < max(a, b)) & (xm > min(a, b))] = PART_WINDOW
        return parts


def _merge_close(xs: np.ndarray, tol: float, keep=frozenset()) -> np.ndarray:
    """Drop stations closer than ``tol`` to the previous one, never one of ``keep``."""
    out = [xs[0]]
    for x in xs[1:]:
        if abs(out[-1] - x) > tol:
            out.append(x)
        elif x in keep and out[-1] not in keep:
            out[-1] = x
    return np.array(out)


def signed_volume(V: np.ndarray, F: np.ndarray) -> float:
    """Signed volume of a closed triangle mesh (positive for outward faces)."""
    v = V[F]
    return float(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6.0)


def orient_outward(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Flip a closed piece's faces when its signed volume is negative (inside-out)."""
    return F[:, ::-1].copy() if signed_volume(V, F) < 0 else F


def wheel(x: float, y: float, radius: float, width: float, segments: int):
    """A tyre with a recessed hub, axis along y, standing on z = 0 (a vertex at the bottom)."""
    R, hw = radius, width / 2
    # (radial, axial) profile from the outer face's centre round to the inner face's centre.
    prof = [
        (0.0, hw - 0.04),
        (0.55 * R, hw - 0.04),
        (0.68 * R, hw - 0.01),
        (0.9 * R, hw),
        (R, hw - 0.05),
        (R, -hw + 0.05),
        (0.9 * R, -hw),
        (0.5 * R, -hw),
        (0.0, -hw),
    ]
    if segments < 16:  # search level of detail: the hub recess, the rim and the tread
        prof = [prof[0], prof[1], prof[2], prof[3], prof[4], prof[5], prof[8]]
    side = 1.0 if y > 0 else -1.0
    ang = -math.pi / 2 + 2 * math.pi * np.arange(segments) / segments  # vertex at the bottom
    rings = []
    for r, a in prof:
        if r == 0:
            rings.append(np.array([x, y + side * a, R]))
        else:
            rings.append(np.column_stack([x + r * np.cos(ang), np.full(segments, y + side * a), R + r * np.sin(ang)]))
    V, F, _, _ = ring_chain(rings)
    return V, orient_outward(V, F)


def ring_chain(seq):
    """Close a sequence of rings (N, 3) and poles (3,) into triangles, quads split in two.

    Returns vertices, faces, and per face its band (index of the ring pair it joins) and its
    position j around the ring. The winding follows the ring order; ``orient_outward``
    fixes it once the piece is closed.
    """
    V, F, band, pos, base, off = [], [], [], [], [], 0
    for r in seq:
        r = np.atleast_2d(r)
        base.append(off)
        V.append(r)
        off += len(r)
    for i in range(len(seq) - 1):
        a, b = np.atleast_2d(seq[i]), np.atleast_2d(seq[i + 1])
        ba, bb = base[i], base[i + 1]
        N = max(len(a), len(b))
        j = np.arange(N)
        jn = (j + 1) % N
        if len(a) == 1:  # pole -> ring
            tris, js = [np.column_stack([np.full(N, ba), bb + jn, bb + j])], [j]
        elif len(b) == 1:  # ring -> pole
            tris, js = [np.column_stack([ba + j, ba + jn, np.full(N, bb)])], [j]
        else:
            tris = [np.column_stack([ba + j, ba + jn, bb + jn]), np.column_stack([ba + j, bb + jn, bb + j])]
            js = [j, j]
        F.extend(tris)
        pos.extend(js)
        band.extend(np.full(N, i) for _ in tris)
    return np.vstack(V), np.vstack(F), np.concatenate(band), np.concatenate(pos)


def box(lo, hi):
    """Axis-aligned box (8 vertices, 12 outward triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    c = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], float)
    V = lo + c * (hi - lo)
    F = np.array(
        [
            [0, 1, 3],
            [0, 3, 2],
            [4, 6, 7],
            [4, 7, 5],
            [0, 4, 5],
            [0, 5, 1],
            [2, 3, 7],
            [2, 7, 6],
            [0, 2, 6],
            [0, 6, 4],
            [1, 5, 7],
            [1, 7, 3],
        ]
    )
    return V, orient_outward(V, F)
