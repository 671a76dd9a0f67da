"""A short vector per fit whose Euclidean distance follows the "full" NMD, for the vector index.

The "full" NMD (engine.matching.match) is ``sqrt(d_p^2 + d_c^2)``: ``d_p`` a scale-invariant
chord distance ``sqrt(2 - 2 cos)`` between the relit albedo maps, ``d_c`` the same between the
mean body colours. The descriptor mirrors both, in the vehicle frame so it needs no view:

  * layout (``N_CELLS`` x C): the search mesh's body cut into ``X_BINS`` slices along the
    length and ``Z_BINS`` along the height (normalised by the template's extent), plus one cell
    each for windows, wheels and lights; each cell's area-weighted mean albedo times
    sqrt(cell area share), the whole block scaled to unit length. Two maps that differ by a
    brightness factor get the same block; the block distance is the chord ``sqrt(2 - 2 cos)``
    of the area-weighted cell colours, as d_p is of the pixels.
  * colour (C): the mean body colour scaled to unit length, times sqrt(colour weight).
  * template (``TEMPLATE_SLOTS``): ``TEMPLATE_WEIGHT`` in the slot crc32(model) % slots; two
    templates apart adds sqrt(2) x 0.25 = 0.35 (about a typical NMD between vehicles), so another
    template can still come first when its colours agree much better.

Size: 11 x 3 + 3 + 8 = 44 float32 for a visible fit (176 bytes), 11 + 1 + 8 = 20 for nir.
Cells with nothing known (NaN everywhere) count as zero.
"""

from __future__ import annotations

import threading
import zlib

import numpy as np

from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL, PART_WINDOW, Template
from engine.matching.match import FULL_COLOUR_WEIGHT

from .compact import CompactFit, triangle_areas

X_BINS, Z_BINS = 4, 2
N_CELLS = X_BINS * Z_BINS + 3
TEMPLATE_SLOTS = 8
TEMPLATE_WEIGHT = 0.25
_cells: dict[str, np.ndarray] = {}
_lock = threading.Lock()


def dimension(channels: int) -> int:
    """Descriptor length for ``channels`` (3: 44, 1: 20)."""
    return N_CELLS * channels + channels + TEMPLATE_SLOTS


def cell_weights(template: Template) -> np.ndarray:
    """(N_CELLS, F_search) float64 ``W`` with ``W @ albedo`` = each cell's area-weighted mean
    albedo times sqrt(its share of the whole area): ``W[k, f] = area_f / sqrt(A_k A)`` for the
    triangles f of cell k (A_k its area, A the mesh's); e.g. a cell of a quarter of the area,
    uniform albedo 0.6, gives 0.6 x 0.5 = 0.3. Cached per search mesh."""
    key = template.search.key
    w = _cells.get(key)
    if w is not None:
        return w
    mesh = template.search
    c = mesh.vertices[mesh.faces].mean(axis=1)
    lo, hi = mesh.vertices.min(0), mesh.vertices.max(0)
    u = (c - lo) / np.maximum(hi - lo, 1e-9)
    xb = np.minimum((u[:, 0] * X_BINS).astype(int), X_BINS - 1)
    zb = np.minimum((u[:, 2] * Z_BINS).astype(int), Z_BINS - 1)
    parts = mesh.face_parts
    cell = np.where(parts == PART_BODY, xb * Z_BINS + zb, 0)
    for k, p in enumerate((PART_WINDOW, PART_WHEEL, PART_LIGHT)):
        cell = np.where(parts == p, X_BINS * Z_BINS + k, cell)
    area = triangle_areas(mesh)
    w = np.zeros((N_CELLS, len(parts)))
    w[cell, np.arange(len(parts))] = area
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


def describe_many(template: Template, texels: np.ndarray, mean_colour: np.ndarray,
                  colour_weight: float = FULL_COLOUR_WEIGHT) -> np.ndarray:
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
    out[:, :N_CELLS * C] = _unit(lay.reshape(R, -1))
    out[:, N_CELLS * C:N_CELLS * C + C] = np.sqrt(colour_weight) * _unit(np.asarray(mean_colour, np.float32))
    out[:, N_CELLS * C + C + template_slot(template.id)] = TEMPLATE_WEIGHT
    return out


def describe(fit) -> np.ndarray:
    """The descriptor (D,) of a Fit or CompactFit."""
    c = fit if isinstance(fit, CompactFit) else CompactFit.from_fit(fit)
    return describe_many(c.template, c.search_albedo[None], np.asarray(c.mean_colour)[None])[0]
