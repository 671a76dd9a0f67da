"""The NMD of a probe against many compact references, with the target's sums folded onto the
search mesh.

``nmd_from_sums`` is linear in the target's per-triangle sums (engine.photometry.relight.
TriangleSums), and a compact reference holds one value per *search* triangle for all the render
triangles it stands for (engine.retrieval.compact). So the sums of the render triangles that map
to one search triangle add up, and scoring R references costs R x F_search x C products instead
of R x F_render x C: the same number as ``nmd_against_many`` on the CompactFits (to rounding,
about 1e-12), some ten times faster. E.g. a probe's view of the sedan covers about 9,000 render
triangles and 900 search triangles.

``score_stack(probe, model, texels, mean_colour)``: references of one template as arrays,
``texels`` (R, F_search, C) (float16 is fine), ``mean_colour`` (R, C); returns the "full"
distance ``sqrt(d_p^2 + w d_c^2)`` (R,), inf where too little is shared.
``compact_nmd_many(probe, compacts)`` does the same for a list of CompactFits of any templates.
"""

from __future__ import annotations

import numpy as np

from engine.core.errors import InputError
from engine.matching.fit import Fit, resolve_template
from engine.matching.match import DEFAULT_COMPARE, FULL_COLOUR_WEIGHT, drawn_mesh, target_sums, with_colour
from engine.photometry.relight import TriangleSums, nmd_from_sums, nmd_uniform_from_sums

from .compact import CompactFit, render_to_search

CHUNK = 4096  # references scored per array product (R x J x C float64 temporaries)


def folded_sums(probe: Fit, model: str, compare: str = DEFAULT_COMPARE) -> TriangleSums:
    """The probe's "full" sums for references on ``model``, on its search triangles."""
    cache = probe._cache.setdefault("folded", {})
    key = (model, compare)
    if key not in cache:
        t = resolve_template(model)
        s = target_sums(probe, drawn_mesh(t, probe), "full", compare)
        tris, inv = np.unique(render_to_search(t)[s.tris], return_inverse=True)
        J = len(tris)
        fold = lambda a: np.stack([np.bincount(inv, a[:, c], J) for c in range(a.shape[1])], 1)  # noqa: E731
        cache[key] = TriangleSums(tris, fold(s.si), fold(s.ss), np.bincount(inv, s.ii, J), np.bincount(inv, s.n, J))
    return cache[key]


def colour_sums(probe: Fit, model: str, compare: str = DEFAULT_COMPARE) -> TriangleSums:
    cache = probe._cache.setdefault("colour_sums", {})
    key = (model, compare)
    if key not in cache:
        cache[key] = target_sums(probe, drawn_mesh(resolve_template(model), probe), "average_texture", compare)
    return cache[key]


def score_stack(
    probe: Fit,
    model: str,
    texels: np.ndarray,
    mean_colour: np.ndarray,
    compare: str = DEFAULT_COMPARE,
    colour_weight: float = FULL_COLOUR_WEIGHT,
) -> np.ndarray:
    """ "full" NMD of R references of template ``model`` (module docstring), (R,)."""
    texels = np.asarray(texels)
    R = len(texels)
    if texels.ndim != 3 or texels.shape[2] != probe.channels or len(mean_colour) != R:
        raise InputError(f"texels must be (R, F_search, {probe.channels}) with one mean colour each")
    out = np.full(R, np.inf)
    fs = folded_sums(probe, model, compare)
    if len(fs.tris):
        for i in range(0, R, CHUNK):
            out[i : i + CHUNK] = nmd_from_sums(fs, texels[i : i + CHUNK][:, fs.tris])
    if colour_weight > 0:
        cs = colour_sums(probe, model, compare)
        d_c = np.full(R, np.inf)
        if len(cs.tris):
            d_c = nmd_uniform_from_sums(cs, np.ones(len(cs.tris), bool), np.asarray(mean_colour))
        out = with_colour(out, d_c, colour_weight)
    return out


def compact_nmd_many(
    probe: Fit, refs: list[CompactFit], compare: str = DEFAULT_COMPARE, colour_weight: float = FULL_COLOUR_WEIGHT
) -> np.ndarray:
    """``nmd_against_many(probe, refs, "full")`` for CompactFits, by ``score_stack`` per template."""
    out = np.full(len(refs), np.inf)
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(refs):
        if r.spectrum != probe.spectrum:
            raise InputError(f"cannot compare a {r.spectrum} image with a {probe.spectrum} image")
        groups.setdefault(r.model, []).append(i)
    for model, idx in groups.items():
        out[idx] = score_stack(
            probe,
            model,
            np.stack([refs[i].search_albedo for i in idx]),
            np.stack([refs[i].mean_colour for i in idx]),
            compare,
            colour_weight,
        )
    return out
