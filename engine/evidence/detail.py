"""Detail evidence: the vehicle's own edges and fine reflectance, mapped onto the template surface.

The NMD compares a regularised, smoothed albedo map, so lamp outlines, the grille, the window
line, trim strips and wheel designs are mostly smoothed away. ``detail_of(fit)`` keeps them,
as a few numbers per coarse *surface cell*, and ``detail_distance(a, b)`` compares two fits
over the cells both saw.

Cells (``cell_of_faces``): every face of a template's render mesh falls in one cell by its
centroid in box-normalised coordinates, ``x / (L/2)`` in ``GRID[0]`` bins along the length,
``|y| / (W/2)`` in ``GRID[1]`` bins (the left and right halves fold onto one: a car is
mirror-symmetric, so a left and a right view compare), ``z / H`` in ``GRID[2]`` bins, and by
which way its normal points (front, rear, side, top, bottom). So the cell ids are the same for
every template (``N_CELLS`` = 12 x 3 x 6 x 5 = 1080 ids, a few hundred occupied on a car) and
a cell is the same piece of every vehicle under one template; views of the SAME template
(``fit.template_views``) compare cell for cell (module ``detail_distance``).

Features per cell (``FEATURES``), each free of the unknown lighting scale and of the view's
foreshortening:

* ``tv_along`` and ``tv_up``: the total variation density of ln luminance along the cell's
  two surface axes (side cells: length and height; front and rear: width and height; top and
  bottom: length and width), ``sum_px |J^T grad ln Y| / |det J| / sum_px 1 / |det J|``, where J
  (px / m) is the face's projection Jacobian onto the two axes (in the face plane). So a
  step edge of contrast c and length l on the surface adds c * l / area whatever the
  distance or the angle it is seen at (a door gap: ``tv_along``; the beltline: ``tv_up``).
  Read as ln(tv + TV_FLOOR) less its median over the view's cells (the image's sharpness
  cancels). Worked number: a side cell 0.4 x 0.3 m holding the 0.4 m window line of
  contrast ln 3 = 1.10: tv_up = 1.10 * 0.4 / 0.12 = 3.7 / m.
* ``level``: the cell's mean ln luminance less the median over the body pixels whose faces
  fall in the same normal class (a flat panel's shading is nearly one value, so this is a
  ratio of reflectances, with no lighting estimate needed: the fit's SH came out different
  for one synthetic shot under a light 0.45 times as strong, where this ratio does not move):
  a white car's dark grille reads ln 0.1 = -2.3, its paint 0.
* ``dark``: the share of the cell's pixels below ``DARK_RATIO`` of that reference (lamps,
  grille, trim, tyres, glass).

Pixels within ``ERODE_PX`` of the rendered silhouette are left out (there the template
overhangs the background), and faces seen at a cosine below ``MIN_COS`` (grazing). A cell
counts as seen with ``MIN_PIXELS`` pixels.

Distance (``view_distance``, ``detail_distance``): over the cells both saw, per feature the
differences less their weighted mean (one image's exposure or sharpness is no detail), scaled
by ``SCALES``, a ``sqrt(min(pixels))``-weighted mean over cells; over the templates both fits
hold a view of, the least (the best-registered template). Invariant to the light's strength
(the feature test's shot under 0.45 times the light: distance 0.004 against 1.39 to another
texture of one paint).

Measured (``python -m bench.bench_detail --sets apollo,traffic,cycles --workers 1``, the
sets' boxes, default recipe, not quiet; 2 shared cores). AUC same against different pairs, all
pairs / same-vehicle against different vehicles of one true colour: apollo-dev galleries 0.727
/ 0.723, apollo-dev/traffic 0.700 / 0.613, cycles-dev 0.724 / 0.810 (the colour cue 0.937 /
0.635, 0.835 / 0.543, 0.912 / 0.611; the NMD 0.883 / 0.528, 0.711 / 0.551, 0.853 / 0.462).
Rank-1 of the cue alone at gallery size 1 / 4 (a gallery's least distance): 40 / 57 %,
23 / 45 %, 33 / 46 % (the NMD alone 66 / 71 %, 18 / 22 %, 71 / 85 %). Added to the fusion
(nmd + colour + shape; the gallery's detail distance its best view's, the least), fitted on
cycles-dev: apollo-dev rank-1 k=1 71.6 -> 74.6 %, k=4 75.9 -> 88.0 %, EER 15.3 -> 14.0 %;
traffic 21.5 -> 31.2 %, 24.8 -> 50.5 %, EER 26.6 -> 27.0 %; fitted on apollo-dev: cycles-dev
77.5 -> 79.6 %, 92.8 -> 95.0 %, EER 16.6 -> 16.2 % (the median over the members instead: k=4
84.4, 39.7, 95.4 %). ``detail_of`` 30-70 ms wall per fit (median; four template views rendered at the crop),
``detail_distance`` ~0.1 ms a pair. Tried and left out: per-cell chromaticity (ln R/G, ln
B/G against the body's) raises the AUC over all pairs (0.77 / 0.72 / 0.80) but lowers it
for one colour (0.59 / 0.60 / 0.66): it repeats the colour cue; the mean over templates
instead of the least; a one-bin shift search along the length and a front-rear flip (better
on apollo-dev, worse on cycles-dev); coarser (8 x 2 x 4, 6 x 2 x 3) or finer (16 x 3 x 8)
cells (within 0.03; these four with the mean over templates). A second cheap cue, a
histogram of the body pixels in CIELAB (L* less its median, a*, b*; 8 x 8 x 8 bins,
Hellinger distance; a scratch run, not built): AUC 0.840 / 0.686 / 0.871, one colour 0.626 /
0.570 / 0.520: mostly the colour cue again.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from engine.core.errors import InputError

GRID = (12, 3, 6)  # bins along x / (L/2) in [-1, 1], |y| / (W/2) in [0, 1], z / H in [0, 1]
N_CLASSES = 5  # normal class: 0 front (+x), 1 rear (-x), 2 side (|y|), 3 top (+z), 4 bottom (-z)
N_CELLS = GRID[0] * GRID[1] * GRID[2] * N_CLASSES
FEATURES = ("tv_along", "tv_up", "level", "dark")
SCALES = np.array([0.5, 0.5, 0.5, 0.25])  # per feature: a typical same-vehicle |difference|
MIN_PIXELS = 6  # crop pixels for a cell to count as seen
MIN_COMMON = 8  # cells both fits saw for a distance
ERODE_PX = 2
MIN_COS = 0.2
TV_FLOOR = 0.5  # 1 / m: below this a cell is flat (shading alone)
DARK_RATIO = 0.5
LUMA = np.array([0.2126, 0.7152, 0.0722])
_CELLS: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def cell_of_faces(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Per face of ``mesh`` (engine.core.mesh.LabeledMesh): its cell id (F,) in [0, N_CELLS)
    (module docstring) and its two unit surface axes in the vehicle frame (F, 3, 2), the
    cell class's axes projected into the face plane. Cached per mesh key."""
    hit = _CELLS.get(mesh.key)
    if hit is not None:
        return hit
    v = mesh.vertices
    c = v[mesh.faces].mean(axis=1)
    lo, hi = v.min(0), v.max(0)
    half = np.maximum((hi - lo) / 2, 1e-6)
    mid = (hi + lo) / 2
    u = np.stack(
        [
            (c[:, 0] - mid[0]) / half[0] * 0.5 + 0.5,
            np.abs(c[:, 1] - mid[1]) / half[1],
            (c[:, 2] - lo[2]) / (2 * half[2]),
        ],
        1,
    )
    idx = [np.clip((u[:, k] * GRID[k]).astype(np.int64), 0, GRID[k] - 1) for k in range(3)]
    n = mesh.face_normals
    a = np.abs(n)
    dom = a.argmax(1)
    cls = np.where(dom == 0, np.where(n[:, 0] > 0, 0, 1), np.where(dom == 1, 2, np.where(n[:, 2] > 0, 3, 4)))
    cell = ((idx[0] * GRID[1] + idx[1]) * GRID[2] + idx[2]) * N_CLASSES + cls
    ex, ey, ez = np.eye(3)
    t1 = np.where((cls == 0)[:, None] | (cls == 1)[:, None], ey, ex)
    t2 = np.where((cls >= 3)[:, None], ey, ez)
    t1 = t1 - (t1 * n).sum(1, keepdims=True) * n
    t1 /= np.maximum(np.linalg.norm(t1, axis=1, keepdims=True), 1e-9)
    t2 = t2 - (t2 * n).sum(1, keepdims=True) * n - (t2 * t1).sum(1, keepdims=True) * t1
    t2 /= np.maximum(np.linalg.norm(t2, axis=1, keepdims=True), 1e-9)
    out = (cell.astype(np.int64), np.stack([t1, t2], axis=2))
    _CELLS[mesh.key] = out
    return out


def _jacobians(centres: np.ndarray, axes: np.ndarray, pose, K) -> np.ndarray:
    """(F, 2, 2) px / m: how a step along each surface axis at each face centre moves in the image."""
    Xc = centres @ pose.R.T + pose.t
    z = np.maximum(Xc[:, 2], 1e-6)
    D = np.zeros((len(Xc), 2, 3))
    D[:, 0, 0] = K.fx / z
    D[:, 0, 2] = -K.fx * Xc[:, 0] / z**2
    D[:, 1, 1] = K.fy / z
    D[:, 1, 2] = -K.fy * Xc[:, 1] / z**2
    return D @ pose.R @ axes


@dataclass
class DetailView:
    """One template's detail map of one image, over the cells it saw only (a few hundred
    bytes a view): ``cells`` (n,) increasing cell ids, ``features`` (n, len(FEATURES)) and
    ``pixels`` (n,) the crop pixels behind each."""

    template: str
    cells: np.ndarray
    features: np.ndarray
    pixels: np.ndarray

    @property
    def seen(self) -> int:
        return int(len(self.cells))


@dataclass
class DetailDescriptor:
    """The detail maps of one fit, per template id (its template views, else its own
    template; ``own`` names the fit's own), and the milliseconds ``detail_of`` took."""

    views: dict[str, DetailView]
    own: str
    ms: float = 0.0

    @property
    def main(self) -> DetailView:
        """The own template's view, else the first one."""
        return self.views.get(self.own) or next(iter(self.views.values()))

    @property
    def cells_seen(self) -> int:
        """Cells the main view saw."""
        return self.main.seen


def _gbuf(fit):
    g = fit._cache.get("gbuf")
    if g is not None:
        return g
    from engine.render.renderer import get_renderer

    return get_renderer().render(fit.template.render, fit.pose, fit.crop_intrinsics)


def _luminance(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, np.float64)
    return a[..., :3] @ LUMA if a.shape[-1] >= 3 else a[..., 0]


def view_detail(fit) -> DetailView:
    """The detail map (module docstring) of ``fit`` under its own template and pose."""
    from scipy.ndimage import binary_erosion

    mesh = fit.template.render
    cell, axes = cell_of_faces(mesh)
    g = _gbuf(fit)
    tri = g.tri
    Y = _luminance(fit.crop)
    inside = tri >= 0
    feats = np.full((N_CELLS, len(FEATURES)), np.nan)
    pixels = np.zeros(N_CELLS)
    if inside.sum() < MIN_PIXELS:
        return _sparse(fit.template.id, feats, pixels)
    eps = 0.05 * max(float(np.median(Y[inside])), 1e-4)
    L = np.log(Y + eps)
    gy, gx = np.gradient(L)
    keep = binary_erosion(inside, iterations=ERODE_PX)
    ys, xs = np.nonzero(keep)
    f = tri[ys, xs]
    faces, inv = np.unique(f, return_inverse=True)
    centres = mesh.vertices[mesh.faces[faces]].mean(axis=1)
    J = _jacobians(centres, axes[faces], fit.pose, fit.crop_intrinsics)
    det = np.abs(np.linalg.det(J))
    # Grazing faces: |det J| against the face seen head-on (the product of the axis lengths).
    cos = det / np.maximum(np.linalg.norm(J[:, :, 0], axis=1) * np.linalg.norm(J[:, :, 1], axis=1), 1e-12)
    Xc = centres @ fit.pose.R.T + fit.pose.t
    zz = np.maximum(Xc[:, 2], 1e-6)
    head_on = (fit.crop_intrinsics.fx * fit.crop_intrinsics.fy) / zz**2
    cos = np.minimum(cos, det / head_on)
    ok_face = cos >= MIN_COS
    ok = ok_face[inv]
    inv, f = inv[ok], f[ok]
    grad = np.stack([gx[ys[ok], xs[ok]], gy[ys[ok], xs[ok]]], 1)
    Jp = J[inv]
    gs = np.abs(np.einsum("nij,ni->nj", Jp, grad))  # J^T g per pixel: 1 / m along each axis
    w = 1.0 / np.maximum(det[inv], 1e-9)  # m^2 of surface per pixel
    c = cell[f]
    pixels = np.bincount(c, minlength=N_CELLS).astype(np.float64)
    W = np.bincount(c, weights=w, minlength=N_CELLS)
    tv = np.stack([np.bincount(c, weights=w * gs[:, k], minlength=N_CELLS) for k in range(2)], 1)
    seen = pixels >= MIN_PIXELS
    with np.errstate(invalid="ignore", divide="ignore"):
        ltv = np.log(tv / W[:, None] + TV_FLOOR)
    ltv[~seen] = np.nan
    ltv -= np.nanmedian(ltv[seen], axis=0) if seen.any() else 0.0
    feats[:, :2] = ltv
    # Reflectance level and dark share: ln luminance against the median over the body pixels
    # whose faces point the same way (one normal class: a flat panel's shading is nearly one
    # value, so the ratio is the reflectance's, with no lighting estimate needed).
    la = L[ys[ok], xs[ok]]
    body = mesh.face_parts[f] == 0
    if body.sum() >= MIN_PIXELS:
        cls = c % N_CLASSES
        ref = np.full(N_CLASSES, float(np.median(la[body])))
        for k in range(N_CLASSES):
            sel = body & (cls == k)
            if sel.sum() >= MIN_PIXELS:
                ref[k] = float(np.median(la[sel]))
        la = la - ref[cls]
        ll = np.bincount(c, weights=la, minlength=N_CELLS)
        dk = np.bincount(c, weights=(la < math.log(DARK_RATIO)).astype(np.float64), minlength=N_CELLS)
        feats[seen, 2] = ll[seen] / pixels[seen]
        feats[seen, 3] = dk[seen] / pixels[seen]
    return _sparse(fit.template.id, feats, pixels)


def _sparse(template: str, feats: np.ndarray, pixels: np.ndarray) -> DetailView:
    keep = np.flatnonzero(np.all(np.isfinite(feats), axis=1) & (pixels > 0))
    return DetailView(template, keep, feats[keep], pixels[keep].astype(np.float64))


def detail_of(fit) -> DetailDescriptor:
    """The fit's detail descriptor: a ``DetailView`` per template view (``fit.template_views``;
    without views, the fit's own template), memoised in ``fit._cache["detail"]``. Raises
    InputError for an object that is not a fit with a crop, pose and template."""
    cache = getattr(fit, "_cache", None)
    if cache is None or not all(hasattr(fit, k) for k in ("crop", "pose", "crop_intrinsics", "albedo_map")):
        raise InputError("detail_of needs a vmatch Fit (with crop, crop_intrinsics, pose, template and albedo map)")
    hit = cache.get("detail")
    if hit is not None:
        return hit
    t0 = time.perf_counter()
    sources = dict(fit.template_views or {}) or {fit.template.id: fit}
    views = {tid: view_detail(v) for tid, v in sources.items()}
    out = DetailDescriptor(views, fit.template.id, 1e3 * (time.perf_counter() - t0))
    cache["detail"] = out
    return out


def view_distance(a: DetailView, b: DetailView, features=None) -> tuple[float, float]:
    """(distance, weight) of two detail maps over the cells both saw, weights
    ``w = sqrt(min(pixels))``: per feature the differences ``fa - fb`` less their weighted
    mean (a global offset, the exposure or the sharpness of one image, is no detail), then the
    weighted mean over cells of ``mean_k |d_k| / SCALES_k``; the weight is ``sum w``. (NaN, 0)
    under ``MIN_COMMON`` common cells. ``features``: column indices to use (default all).
    Worked number: two cells of equal weight, level differences 0.3 and -0.1 (mean 0.1):
    centred 0.2 and -0.2, |d| / 0.5 = 0.4 on that feature."""
    _, ia, ib = np.intersect1d(a.cells, b.cells, assume_unique=True, return_indices=True)
    if len(ia) < MIN_COMMON:
        return math.nan, 0.0
    cols = slice(None) if features is None else list(features)
    d = a.features[ia][:, cols] - b.features[ib][:, cols]
    w = np.sqrt(np.minimum(a.pixels[ia], b.pixels[ib]))
    d = d - (w[:, None] * d).sum(0) / w.sum()
    cell = (np.abs(d) / SCALES[cols]).mean(axis=1)
    return float((w * cell).sum() / w.sum()), float(w.sum())


def detail_distance(a: DetailDescriptor, b: DetailDescriptor, features=None) -> float:
    """Distance of two detail descriptors (lower = more alike; a median ~0.55 for two images
    of one apollo-dev car, ~0.65 for two cars): the least ``view_distance`` over the templates
    both hold a view of (cell for cell on the same surface; the template that registers both
    images best shows their details best, and a view whose pose came out turned round
    compares noise); when they share none, their own templates' maps (the cells are
    box-normalised, so they still roughly correspond). NaN when too little is seen by both.
    ``features``: the feature columns to compare (default all).
    Worked number: templates sedan 0.62 and suv 0.70 known to both: 0.62.
    (The mean over the templates instead: AUC 0.687 / 0.650 / 0.697 on apollo-dev
    galleries / traffic / cycles-dev, against 0.727 / 0.700 / 0.724 with the least.)"""
    common = [t for t in a.views if t in b.views]
    pairs = [(a.views[t], b.views[t]) for t in common] or [(a.main, b.main)]
    ds = [view_distance(x, y, features)[0] for x, y in pairs]
    ds = [d for d in ds if math.isfinite(d)]
    return float(min(ds)) if ds else math.nan
