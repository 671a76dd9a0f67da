"""Per-texel albedo on the template's render mesh (beyond Hou et al.'s uniform albedo).

A texel is one triangle of the render mesh (the renderer's ``tri`` buffer says which triangle
each pixel shows). Albedo of a pixel = image / recovered shading (``sum_k sh_k Y_k(n)``, the
lighting of engine.photometry.lighting), kept only where the pixel is lit: shading above
``floor_fraction`` of the 95th percentile of the visible shading (dividing by a near-zero
shading would amplify noise), and not clipped. A texel's value is the median of its pixels
(robust to a highlight on a few of them); texels no pixel reached stay NaN (never guessed)
and ``count`` says how many pixels each value rests on.

All parts get texels (windows, wheels and lights too), under the same |s| = 1 normalisation as
engine.photometry.reflectance, so a uniformly painted body reads its uniform albedo on every body texel.
Worked number: a pixel of value 0.30 where the shading is 0.50 gives albedo 0.60.

Also here: raw texel colours (image values, no shading removed: the "no illumination"
comparison of Guo et al.) and the left-right mirror map used to fill unseen raw texels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from engine.core.mesh import PART_BODY, LabeledMesh
from engine.core.sh import shading
from engine.render.renderer import RenderOutput

from .reflectance import SATURATED


@dataclass
class TexelMap:
    """Per-triangle values (F, C) float32, NaN where unseen, and pixel counts (F,) int32."""

    values: np.ndarray
    count: np.ndarray

    @property
    def known(self) -> np.ndarray:
        """Texels at least one pixel saw."""
        return self.count > 0

    @property
    def coverage(self) -> float:
        """Fraction of triangles with a value."""
        return float(self.known.mean()) if len(self.count) else 0.0


def group_median(keys: np.ndarray, values: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Median per group: keys (M,) ints in [0, n_groups), values (M, C) >= 0 (negatives
    count as 0) -> (n_groups, C) with NaN for empty groups, and counts (n_groups,).
    O(M log M), no Python loop over groups."""
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 1:
        v = v[:, None]
    C = v.shape[1]
    out = np.full((n_groups, C), np.nan)
    count = np.bincount(keys, minlength=n_groups).astype(np.int32)
    if len(keys) == 0:
        return out, count
    starts = np.concatenate([[0], np.cumsum(count)[:-1]])
    has = count > 0
    lo = starts[has] + (count[has] - 1) // 2
    hi = starts[has] + count[has] // 2
    kf = keys.astype(np.float64)
    for c in range(C):
        # One float sort instead of a lexsort: key + a monotone squash of the value into
        # [0, 0.999) keeps groups contiguous and values ordered inside them.
        x = np.clip(v[:, c], 0.0, None)
        comp = np.sort(kf + 0.999 * x / (1.0 + x))
        q = (comp - np.floor(comp)) / 0.999
        sv = q / np.maximum(1.0 - q, 1e-12)
        out[has, c] = 0.5 * (sv[lo] + sv[hi])
    return out, count


def lit_pixels(
    gbuf: RenderOutput,
    sh: np.ndarray,
    floor_fraction: float = 0.2,
    basis: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices (M,) of vehicle pixels whose shading (every channel) is above the floor,
    and their shading (M, C). ``basis`` (H*W, 9) replaces the basis of ``gbuf.normals``
    (area-averaged basis images of a finer render); ``valid`` (H, W) restricts the pixels."""
    mask = gbuf.mask if valid is None else (gbuf.mask & valid)
    idx = np.flatnonzero(mask.reshape(-1))
    if basis is None:
        S = shading(gbuf.normals.reshape(-1, 3)[idx], sh)  # (M, C)
    else:
        S = basis[idx] @ np.asarray(sh, dtype=np.float64).reshape(-1, 9).T
    if len(idx) == 0:
        return idx, S
    ref = np.percentile(S, 95, axis=0)
    ok = (S > floor_fraction * np.maximum(ref, 1e-6)).all(axis=1)
    return idx[ok], S[ok]


def estimate_albedo_map(
    image: np.ndarray,
    gbuf: RenderOutput,
    sh: np.ndarray,
    n_triangles: int,
    floor_fraction: float = 0.2,
    basis: np.ndarray | None = None,
    valid: np.ndarray | None = None,
) -> TexelMap:
    """Per-triangle albedo (F, C) of the mesh ``gbuf`` was rendered from (``basis`` and
    ``valid`` as in ``lit_pixels``)."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[..., None]
    C = img.shape[2]
    idx, S = lit_pixels(gbuf, sh, floor_fraction, basis, valid)
    vals = img.reshape(-1, C)[idx]
    ok = (vals < SATURATED).all(axis=1)
    idx, S, vals = idx[ok], S[ok], vals[ok]
    tri = gbuf.tri.reshape(-1)[idx]
    med, count = group_median(tri, vals / S, n_triangles)
    return TexelMap(med.astype(np.float32), count)


def raw_texel_colours(image: np.ndarray, gbuf: RenderOutput, n_triangles: int) -> TexelMap:
    """Per-triangle median of the image values themselves (no shading removed)."""
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 2:
        img = img[..., None]
    idx = np.flatnonzero(gbuf.mask.reshape(-1))
    med, count = group_median(gbuf.tri.reshape(-1)[idx], img.reshape(-1, img.shape[2])[idx], n_triangles)
    return TexelMap(med.astype(np.float32), count)


def mirror_map(mesh: LabeledMesh) -> np.ndarray:
    """For each triangle, the triangle whose centroid is nearest to its centroid mirrored
    left-right (vehicle frame y -> -y). A symmetric mesh maps each side onto the other."""
    cen = mesh.vertices[mesh.faces].mean(axis=1)
    mirrored = cen * np.array([1.0, -1.0, 1.0])
    _, j = cKDTree(cen).query(mirrored)
    return j.astype(np.int64)


def fill_mirrored(tm: TexelMap, mirror: np.ndarray) -> TexelMap:
    """Fill unseen texels from their mirror texel where that one was seen (Guo et al.).

    Filled texels get the mirror's count negated, so callers can still tell observed
    (count > 0) from mirrored (count < 0) texels; ``count == 0`` stays unknown."""
    vals = tm.values.copy()
    count = tm.count.copy()
    fill = (tm.count <= 0) & (tm.count[mirror] > 0)
    vals[fill] = tm.values[mirror[fill]]
    count[fill] = -tm.count[mirror[fill]]
    return TexelMap(vals, count)


def uniform_texels(albedo: np.ndarray, face_parts: np.ndarray, part: int = 0) -> np.ndarray:
    """(F, C) texels holding ``albedo`` on faces of ``part`` (body) and NaN elsewhere: the
    paper's uniform-albedo model expressed as a texel map."""
    a = np.asarray(albedo, dtype=np.float32).reshape(-1)
    out = np.full((len(face_parts), len(a)), np.nan, np.float32)
    out[face_parts == part] = a
    return out


# ----------------------------------------------------------------------------- regularised map
#
# Why: on a template that does not fit the vehicle exactly, each texel lands on different
# paint from view to view (a few cm of misalignment, a window edge, a clear-coat reflection),
# so raw texels compared texel by texel are mostly noise. The regularised map keeps what
# survives that: each part's colour (count-weighted over its texels) plus the texel pattern
# smoothed over mesh neighbours and shrunk towards the part colour by how much evidence it
# rests on (empirical Bayes). Measured on the Cycles development galleries (known poses,
# nearest-neighbour rate of "full"): raw texels 0.60, + mirror fill and part-colour fill 0.80,
# + shrinkage 0.975-1.0 (bench/bench_methods_cycles.py).

SMOOTH_RINGS = 8  # normalised-convolution steps over shared-vertex neighbours
PATTERN_PRIOR = 10.0  # mean pixels per texel a neighbourhood needs to move half-way off its part colour


def face_adjacency(mesh: LabeledMesh):
    """Sparse (F, F) 0/1 matrix: triangles sharing a vertex (positions merged to 10 um) and
    belonging to the same part; the diagonal is empty."""
    import scipy.sparse as sp

    F = mesh.n_triangles
    vid = np.unique(np.round(mesh.vertices, 5), axis=0, return_inverse=True)[1].reshape(-1)
    fv = vid[mesh.faces]
    inc = sp.csr_matrix((np.ones(3 * F), (np.repeat(np.arange(F), 3), fv.reshape(-1))), shape=(F, int(fv.max()) + 1))
    A = (inc @ inc.T).tocoo()
    keep = (A.row != A.col) & (mesh.face_parts[A.row] == mesh.face_parts[A.col])
    return sp.csr_matrix((np.ones(int(keep.sum())), (A.row[keep], A.col[keep])), shape=(F, F))


def _smoothing_operator(mesh: LabeledMesh):
    """Row-normalised (A + I): one step averages a triangle with its neighbours (cached)."""
    import scipy.sparse as sp

    hit = _smoothers.get(mesh.key)
    if hit is None or hit[0] is not mesh:
        A = face_adjacency(mesh) + sp.eye(mesh.n_triangles, format="csr")
        deg = np.asarray(A.sum(axis=1)).reshape(-1)
        hit = (mesh, (sp.diags(1.0 / deg) @ A).tocsr())
        _smoothers[mesh.key] = hit
    return hit[1]


_smoothers: dict = {}
_mirror_maps: dict = {}


def cached_mirror_map(mesh: LabeledMesh) -> np.ndarray:
    """``mirror_map(mesh)`` computed once per mesh."""
    hit = _mirror_maps.get(mesh.key)
    if hit is None or hit[0] is not mesh:
        hit = (mesh, mirror_map(mesh))
        _mirror_maps[mesh.key] = hit
    return hit[1]


def regularised_albedo(
    tm: TexelMap,
    mesh: LabeledMesh,
    body_albedo: np.ndarray | None = None,
    rings: int = SMOOTH_RINGS,
    prior: float = PATTERN_PRIOR,
) -> np.ndarray:
    """The albedo map made comparable across views (F, C) float32, NaN only on a part no pixel saw.

    1. Unseen texels take their left-right mirror texel (``fill_mirrored``).
    2. Part colour ``m_p``: pixel-count-weighted mean of the part's texels (a body nobody
       saw takes ``body_albedo``, the uniform albedo, when given).
    3. Pattern: normalised convolution over ``rings`` steps of shared-vertex neighbours
       (sum of count x albedo over sum of count): ``s_f``, resting on ``w_f`` pixels per
       texel on average around f.
    4. Shrinkage: ``rho_f = m_p + w_f / (w_f + prior) * (s_f - m_p)``.
    Worked number: a texel whose neighbourhood reads 0.8 from 10 pixels per texel, on a part
    of colour 0.4, gets 0.4 + 10 / 20 * 0.4 = 0.6 with prior = 10.
    """
    filled = fill_mirrored(tm, cached_mirror_map(mesh))
    n = np.abs(filled.count).astype(np.float64)
    vals = np.where(n[:, None] > 0, np.nan_to_num(filled.values.astype(np.float64)), 0.0)
    n = np.where(np.isfinite(filled.values).all(axis=1), n, 0.0)
    C = vals.shape[1]
    parts = mesh.face_parts
    part_colour = np.full((len(n), C), np.nan)
    for p in np.unique(parts):
        sel = parts == p
        w = n[sel].sum()
        if w > 0:
            part_colour[sel] = (n[sel] @ vals[sel]) / w
        elif p == PART_BODY and body_albedo is not None:
            part_colour[sel] = np.asarray(body_albedo, np.float64).reshape(-1)
    P = _smoothing_operator(mesh)
    Y = np.hstack([n[:, None] * vals, n[:, None]])
    for _ in range(rings):
        Y = P @ Y
    nbr = Y[:, -1]
    with np.errstate(invalid="ignore", divide="ignore"):
        smooth = Y[:, :C] / nbr[:, None]
        gain = np.where(nbr > 0, nbr / (nbr + prior), 0.0)[:, None]
    out = part_colour + gain * (np.nan_to_num(smooth) - np.nan_to_num(part_colour))
    return out.astype(np.float32)
