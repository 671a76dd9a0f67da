"""A short vector per fit whose distance follows the "full" NMD, for the vector index.

The "full" NMD (engine.matching.match) is ``sqrt(d_p^2 + d_c^2)``: ``d_p`` a scale-invariant
chord distance ``sqrt(2 - 2 cos)`` between the relit albedo maps over the pixels both show,
``d_c`` the same between the mean body colours. The descriptor mirrors both, in the vehicle
frame so it needs no view:

  * layout (``N_CELLS`` x C): the search mesh's body cut into ``X_BINS`` slices along the
    length, ``Z_BINS`` along the height and ``Y_BINS`` sides (normalised by the template's
    extent), plus windows, wheels and lights per side; each cell's area-weighted mean albedo
    times sqrt(cell area share), the whole block scaled to unit length (a brightness factor
    does not move it; block distances are chords, as d_p is).
  * colour (C): the mean body colour scaled to unit length, times sqrt(colour weight).
  * template (``TEMPLATE_SLOTS``): ``TEMPLATE_WEIGHT`` in the slot crc32(model) % slots; two
    templates apart adds sqrt(2) x 0.25 = 0.35 (about a typical NMD between vehicles).

Size: 22 x 3 + 3 + 8 = 77 float32 for a visible fit (308 bytes stored), 22 + 1 + 8 = 31 for nir.
Cells with nothing known count as zero.

The probe sees only part of the vehicle, and its NMD counts only those pixels, so the search
weights each layout cell k by the share ``q_k`` of it the probe saw (``visibility``; 1 for the
colour and template dims): distance ``sum_k q_k |x_k - y_k|^2 + |rest_x - rest_y|^2``. An
inner-product index computes it exactly: enrolled ``index_vectors(y) = [y, |y_g|^2 per group]``
(groups: the cells, then the rest; 77 + 23 = 100 dims), the probe's ``query_vector(fit) =
[2 q x, -q]``, whose inner product is ``sum_g q_g |x_g|^2`` minus the weighted distance. On a
100,000-image bench gallery (bench/gallery_scale.py, 60 probes) the exhaustive NMD top-1 was
among the 300 nearest for 95 % of probes unweighted and 100 % weighted.
"""

from __future__ import annotations

import threading
import zlib

import numpy as np

from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL, PART_WINDOW, Template
from engine.matching.match import FULL_COLOUR_WEIGHT

from .compact import CompactFit, render_to_search

X_BINS, Z_BINS, Y_BINS = 4, 2, 2
N_BODY = X_BINS * Z_BINS * Y_BINS
N_CELLS = N_BODY + 3 * Y_BINS
TEMPLATE_SLOTS = 8
TEMPLATE_WEIGHT = 0.25
_cells: dict[str, np.ndarray] = {}
_lock = threading.Lock()


def dimension(channels: int) -> int:
    """Descriptor length for ``channels`` (3: 77, 1: 31)."""
    return N_CELLS * channels + channels + TEMPLATE_SLOTS


def cell_of(template: Template) -> np.ndarray:
    """(F_search,) the layout cell of each search triangle (module docstring)."""
    mesh = template.search
    c = mesh.trimesh.triangles_center
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    u = (c - lo) / np.maximum(hi - lo, 1e-9)
    xb = np.minimum((u[:, 0] * X_BINS).astype(int), X_BINS - 1)
    zb = np.minimum((u[:, 2] * Z_BINS).astype(int), Z_BINS - 1)
    yb = np.minimum((u[:, 1] * Y_BINS).astype(int), Y_BINS - 1)
    parts = mesh.face_parts
    cell = np.where(parts == PART_BODY, (xb * Z_BINS + zb) * Y_BINS + yb, 0)
    for k, p in enumerate((PART_WINDOW, PART_WHEEL, PART_LIGHT)):
        cell = np.where(parts == p, N_BODY + k * Y_BINS + yb, cell)
    return cell


def cell_weights(template: Template) -> np.ndarray:
    """(N_CELLS, F_search) float64 ``W`` with ``W @ albedo`` = each cell's area-weighted mean
    albedo times sqrt(its share of the whole area): ``W[k, f] = area_f / sqrt(A_k A)`` for the
    triangles f of cell k (A_k its area, A the mesh's); e.g. a cell of a quarter of the area,
    uniform albedo 0.6, gives 0.6 x 0.5 = 0.3. Cached per search mesh."""
    key = template.search.key
    w = _cells.get(key)
    if w is not None:
        return w
    cell = cell_of(template)
    mesh = template.search
    area = mesh.trimesh.area_faces
    w = np.zeros((N_CELLS, len(cell)))
    w[cell, np.arange(len(cell))] = area
    w = w / area.sum()  # area shares: row sums = cell share a_k
    w = w / np.sqrt(np.maximum(w.sum(1, keepdims=True), 1e-12))  # mean x sqrt(a_k) = sum/sqrt(a_k)
    with _lock:
        _cells[key] = w
    return w


def template_slot(model: str) -> int:
    return zlib.crc32(model.encode()) % TEMPLATE_SLOTS


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    return np.where(n > 1e-12, x / np.maximum(n, 1e-12), 0.0)


def describe_many(
    template: Template, texels: np.ndarray, mean_colour: np.ndarray, colour_weight: float = FULL_COLOUR_WEIGHT
) -> np.ndarray:
    """Descriptors (R, D) float32 of R references on ``template``: ``texels`` (R, F_search, C)
    search-mesh albedo, ``mean_colour`` (R, C)."""
    t = np.asarray(texels, np.float32)
    R, _, C = t.shape
    w = cell_weights(template).astype(np.float32)
    known = np.isfinite(t).all(-1)
    lay = np.matmul(w, np.where(known[..., None], t, 0.0))  # (K, F) @ (R, F, C) -> (R, K, C)
    # A cell part-unknown: rescale by the known share so the mean stays a mean.
    share = (known.astype(np.float32) @ w.T) / np.maximum(w.sum(1), 1e-12)
    lay = lay / np.maximum(share, 1e-6)[..., None]
    out = np.zeros((R, dimension(C)), np.float32)
    out[:, : N_CELLS * C] = _unit(lay.reshape(R, -1))
    out[:, N_CELLS * C : N_CELLS * C + C] = np.sqrt(colour_weight) * _unit(np.asarray(mean_colour, np.float32))
    out[:, N_CELLS * C + C + template_slot(template.id)] = TEMPLATE_WEIGHT
    return out


def describe(fit) -> np.ndarray:
    """The descriptor (D,) of a Fit or CompactFit."""
    c = fit if isinstance(fit, CompactFit) else CompactFit.from_fit(fit)
    return describe_many(c.template, c.search_albedo[None], np.asarray(c.mean_colour)[None])[0]


def _groups(channels: int) -> np.ndarray:
    """(D,) group of each descriptor dim: its cell for the layout, N_CELLS for the rest."""
    g = np.full(dimension(channels), N_CELLS)
    g[: N_CELLS * channels] = np.repeat(np.arange(N_CELLS), channels)
    return g


def index_vectors(descriptors: np.ndarray) -> np.ndarray:
    """(R, D + N_CELLS + 1) float32: the descriptors and their squared norm per group."""
    y = np.asarray(descriptors, np.float32)
    C = (y.shape[1] - TEMPLATE_SLOTS) // (N_CELLS + 1)
    norms = np.zeros((len(y), N_CELLS + 1), np.float32)
    np.add.at(norms.T, _groups(C), (y * y).T)
    return np.concatenate([y, norms], axis=1)


def visibility(fit) -> np.ndarray:
    """(N_CELLS,) share of each layout cell's area the fit saw (render triangles with albedo
    samples, ``Fit.albedo_count > 0``); all ones for a fit without counts (a CompactFit)."""
    count = getattr(fit, "albedo_count", None)
    if count is None:
        return np.ones(N_CELLS, np.float32)
    t = fit.template
    m = render_to_search(t)
    area = t.render.trimesh.area_faces
    S = t.search.n_triangles
    seen = np.bincount(m, area * (np.asarray(count) > 0), S)
    cell = cell_of(t)
    total = np.bincount(cell, np.bincount(m, area, S), N_CELLS)
    return (np.bincount(cell, seen, N_CELLS) / np.maximum(total, 1e-12)).astype(np.float32)


def query_vector(fit) -> np.ndarray:
    """(D + N_CELLS + 1,) float32 probe query for an inner-product index of ``index_vectors``."""
    x = describe(fit)
    C = fit.channels
    q = np.append(visibility(fit), 1.0).astype(np.float32)
    return np.concatenate([2.0 * q[_groups(C)] * x, -q])
