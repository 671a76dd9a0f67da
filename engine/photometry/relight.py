"""Relighting (Hou et al. Eq. 1.9) and the normalized matching distance NMD (Eq. 1.10).

Relighting: ``I_relit = B_r l_t`` - the reference's albedo (uniform or per texel) on the
reference's template drawn in the TARGET's pose and intrinsics, times the harmonic basis of
those normals (Eq. 1.7) and the target's lighting ``l_t``. As in the paper the relit image is
compared with the target image itself (not with a re-rendering of it).

NMD, as implemented (we could not obtain the paper's exact Eq. 1.10, so we use a documented
normalized distance that ignores a global intensity scale of either image, which the
albedo/intensity ambiguity of engine.photometry.reflectance makes unknowable between two cameras):

    NMD(a, b) = || a / ||a|| - b / ||b|| ||_2 = sqrt(2 - 2 cos(a, b))

over the pixels p of the common set P and all channels, ``a`` the relit reference and ``b``
the target image. 0 = identical up to scale, sqrt(2) = nothing in common (for non-negative
images). Worked number: a = 2 b gives 0; a = (1, 0), b = (1, 1) gives
sqrt(2 - 2 / sqrt(2)) = 0.765. Fewer than ``MIN_COMMON_PIXELS`` common pixels -> +inf.

Because the relit pixel is ``rho[f_p] * S_p`` (texel f_p, shading S_p), every sum above splits
by triangle, so one target can be scored against many references with a few matrix products
(``TriangleSums``, ``nmd_from_sums``): that is what makes recognition over 1,000 fits fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.core.sh import shading
from engine.render.renderer import RenderOutput

MIN_COMMON_PIXELS = 50


def relight_texels(texels: np.ndarray, gbuf: RenderOutput, sh: np.ndarray | None) -> np.ndarray:
    """Draw per-triangle albedo ``texels`` (F, C) through ``gbuf``, shaded by ``sh`` (C, 9)
    (None: unshaded). Returns (H, W, C) float32 with NaN where no known texel is drawn."""
    tx = np.asarray(texels, dtype=np.float32)
    C = tx.shape[1]
    H, W = gbuf.tri.shape
    out = np.full((H * W, C), np.nan, np.float32)
    idx = np.flatnonzero(gbuf.mask.reshape(-1))
    vals = tx[gbuf.tri.reshape(-1)[idx]]
    if sh is not None:
        vals = vals * shading(gbuf.normals.reshape(-1, 3)[idx], sh).astype(np.float32)
    out[idx] = vals
    return out.reshape(H, W, C)


def nmd(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Eq. 1.10 as defined in the module docstring, between images a and b (H, W, C) over
    ``mask`` (H, W) bool (default: where both are finite)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.ndim == 2:
        a, b = a[..., None], b[..., None]
    m = np.isfinite(a).all(-1) & np.isfinite(b).all(-1)
    if mask is not None:
        m &= mask
    if m.sum() < MIN_COMMON_PIXELS:
        return float("inf")
    x, y = a[m].ravel(), b[m].ravel()
    nx, ny = np.linalg.norm(x), np.linalg.norm(y)
    if nx < 1e-12 or ny < 1e-12:
        return float("inf")
    return float(np.sqrt(max(0.0, 2.0 - 2.0 * float(x @ y) / (nx * ny))))


@dataclass
class TriangleSums:
    """Per-triangle sums of one target view over its usable pixels, for ``nmd_from_sums``.

    For the pixels of triangle ``tris[j]``: ``si[j, c] = sum S_pc I_pc``,
    ``ss[j, c] = sum S_pc^2``, ``ii[j] = sum_c I_pc^2``, ``n[j]`` = number of pixels.
    """

    tris: np.ndarray  # (J,) triangle ids of the reference's template
    si: np.ndarray
    ss: np.ndarray
    ii: np.ndarray
    n: np.ndarray

    @classmethod
    def build(cls, image: np.ndarray, gbuf: RenderOutput, sh: np.ndarray | None, valid: np.ndarray) -> TriangleSums:
        """``image`` (H, W, C) the target, ``gbuf`` the reference's template in the target's
        pose, ``sh`` the target's lighting (None: S = 1), ``valid`` (H, W) usable pixels."""
        img = np.asarray(image, dtype=np.float64)
        if img.ndim == 2:
            img = img[..., None]
        C = img.shape[2]
        idx = np.flatnonzero((valid & gbuf.mask).reshape(-1))
        tri = gbuf.tri.reshape(-1)[idx]
        I = img.reshape(-1, C)[idx]
        if sh is None:
            S = np.ones_like(I)
        else:
            S = shading(gbuf.normals.reshape(-1, 3)[idx], sh)
        tris, inv = np.unique(tri, return_inverse=True)
        J = len(tris)
        si = np.stack([np.bincount(inv, S[:, c] * I[:, c], J) for c in range(C)], 1)
        ss = np.stack([np.bincount(inv, S[:, c] ** 2, J) for c in range(C)], 1)
        ii = np.bincount(inv, (I**2).sum(1), J)
        n = np.bincount(inv, minlength=J).astype(np.float64)
        return cls(tris, si, ss, ii, n)


def nmd_from_sums(sums: TriangleSums, texels: np.ndarray) -> np.ndarray:
    """NMD of many references at once: ``texels`` (R, J, C) albedo of each reference on
    ``sums.tris`` (NaN = unseen, left out). Returns (R,) with +inf where fewer than
    ``MIN_COMMON_PIXELS`` pixels are shared."""
    t = np.asarray(texels, dtype=np.float64)
    known = np.isfinite(t).all(-1)  # (R, J)
    t = np.where(known[..., None], t, 0.0)
    ab = np.einsum("rjc,jc->r", t, sums.si)
    aa = np.einsum("rjc,jc->r", t * t, sums.ss)
    bb = known.astype(np.float64) @ sums.ii
    npx = known.astype(np.float64) @ sums.n
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = ab / np.sqrt(aa * bb)
        d = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * cos))
    bad = (npx < MIN_COMMON_PIXELS) | ~(aa > 1e-24) | ~(bb > 1e-24)
    d[bad] = np.inf
    return d


def nmd_uniform_from_sums(sums: TriangleSums, select: np.ndarray, albedo: np.ndarray) -> np.ndarray:
    """As ``nmd_from_sums`` for uniform albedo: every triangle with ``select[j]`` (J,) bool
    (the body) holds the reference's ``albedo`` (R, C); the others are left out."""
    rho = np.asarray(albedo, dtype=np.float64).reshape(len(albedo), -1)
    si, ss = sums.si[select].sum(0), sums.ss[select].sum(0)  # (C,)
    ii, npx = float(sums.ii[select].sum()), float(sums.n[select].sum())
    ab = rho @ si
    aa = (rho * rho) @ ss
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.sqrt(np.maximum(0.0, 2.0 - 2.0 * ab / np.sqrt(aa * ii)))
    d[(npx < MIN_COMMON_PIXELS) | ~(aa > 1e-24) | (ii <= 1e-24)] = np.inf
    return d
