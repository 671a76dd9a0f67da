"""Comparing two fits: relight the reference into the target's view and measure NMD.

Methods (``METHODS``; NMD and the common pixel set as engine.photometry.relight):
  * ``full``: the reference's per-texel albedo made comparable across views (``Fit.match_albedo``,
    engine.photometry.albedo_map.regularised_albedo: unseen texels from their mirror texel, each part's
    colour, the texel pattern smoothed over mesh neighbours and shrunk towards the part
    colour) x the target's SH on the reference template's normals in the target pose
    (Eq. 1.9 with our texel map), all parts: the pattern distance ``d_p``. Combined with the
    colour distance ``d_c`` (the ``average_texture`` NMD) as
    ``sqrt(d_p^2 + colour_weight * d_c^2)`` (``FULL_COLOUR_WEIGHT``). Why: our templates do
    not fit real (or toy) vehicles texel for texel, so raw texels land on other paint in
    every view; on the Cycles development galleries (40 images, known poses,
    nearest-neighbour / rank-1 at one gallery image) raw texels scored 0.60 / 0.53, the
    regularised map 1.00 / 0.961, with the colour term 1.00 / 0.975 (average texture
    0.975 / 0.969, uniform albedo 0.925 / 0.899; bench/bench_methods_cycles.py).
  * ``uniform_albedo``: the paper's: the reference's uniform body albedo x the target's SH;
    body pixels only (windows, wheels and lights are other materials).
  * ``average_texture``: no albedo estimation: the reference's mean body colour (raw image
    average) as uniform albedo x the target's SH; body pixels only.
  * ``no_illumination``: the reference's raw texel colours (no shading removed; unseen texels
    filled from their left-right mirror texel, as Guo et al.) drawn in the target pose and
    compared with the target's raw appearance directly (no lighting anywhere); all parts.

Compared with (``compare``): ``"rerendered"`` (default) the target drawn by its own model for
the same method (its texels times its SH in its pose), or ``"image"`` the target image itself
(the paper's wording). Why the default: the image carries what no Lambertian model explains
(clear-coat reflections of the sky, specular highlights), and under the scale-invariant NMD
those pull every comparison towards grey references; on the Cycles development galleries (40
images, nearest-neighbour same-vehicle rate, known poses, before the regularised map)
uniform albedo went from 0.65 (image) to 0.95 (rerendered), average texture 0.65 -> 0.975,
full (raw texels) 0.575 -> 0.65, no illumination 0.90 both; full as now: 0.80 -> 1.00.
The common pixels: vehicle in both the target's own template and the
reference's template drawn in the target pose, off the renderers' edges (mixed with background
or other parts), not clipped, lit in the target (its shading above the albedo-map floor; not
for no_illumination), with the reference texel known and (rerendered) the target texel known.
The reference's template is drawn in the target pose once per distinct template and reused
(``nmd_against_many``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.core.errors import InputError
from engine.core.mesh import PART_BODY, LabeledMesh, Template
from engine.photometry.albedo_map import TexelMap, cached_mirror_map, fill_mirrored, lit_pixels
from engine.photometry.reflectance import SATURATED
from engine.photometry.relight import TriangleSums, nmd, nmd_from_sums, nmd_uniform_from_sums, relight_texels
from engine.render.renderer import RenderOutput, get_renderer
from engine.templates.shape import base_key

from .fit import Fit
from .previews import checker, filled_texels
from .template_views import SHARED_TEMPLATES, blend, mean_finite, pair_weight, shares_templates
from .twin import twin_fit

METHODS = ("full", "uniform_albedo", "average_texture", "no_illumination")
COMPARE = ("rerendered", "image")
DEFAULT_COMPARE = "rerendered"
_UNIFORM = ("uniform_albedo", "average_texture")
# Weight of the colour distance in "full" (module docstring). Cycles development galleries,
# rank-1 at one gallery image: 0.961 without it, 0.975 at 1 (nearest neighbour 1.000 both);
# 1 keeps the texel pattern an equal partner of the colour.
FULL_COLOUR_WEIGHT = 1.0
# Flip-ambiguous fits compared both ways (``_twin_ways``, engine.matching.twin): off. Measured
# (full method, machine loaded, fits of the same search): apollo-dev galleries with boxes
# rank-1 k=1 65.3 -> 64.2 %, k=4 69.8 -> 64.2 %, EER 20.8 -> 21.4 %: the lower of two NMDs
# favours the pairs of other vehicles as much as the same one's.
TWIN_WAYS = False


@dataclass
class MatchResult:
    """``nmd`` (inf when fewer than MIN_COMMON_PIXELS pixels are shared); images at the
    target's crop resolution, NaN outside: ``relit`` over the common ``mask``,
    ``target_rerendered`` (the target's own albedo map and SH) over the target's vehicle."""

    nmd: float
    relit: np.ndarray
    target_rerendered: np.ndarray
    mask: np.ndarray
    method: str
    own_nmd: float | None = None  # under the reference's own template, when both fits have template views
    shared_weight: float = 0.0  # the weight of the shared-template distance in ``nmd`` (template_views)

    @property
    def common_pixels(self) -> int:
        """Pixels compared (known in both the relit reference and the target)."""
        return int(self.mask.sum())

    def template_fields(self) -> dict:
        """The answer's template-view fields: ``own_template_nmd`` (null when not finite),
        ``template_views`` (both fits had them) and ``shared_weight``."""
        own = self.nmd if self.own_nmd is None else self.own_nmd
        return {
            "own_template_nmd": float(own) if np.isfinite(own) else None,
            "template_views": self.own_nmd is not None,
            "shared_weight": float(self.shared_weight),
        }


def _check(method: str) -> None:
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")


def reference_texels(ref: Fit, method: str) -> np.ndarray:
    """The reference's per-triangle albedo (F, C) for ``method`` (NaN = unknown)."""
    _check(method)
    cache = ref._cache.setdefault("texels", {})
    t = cache.get(method)
    if t is None:
        parts = ref.template.render.face_parts
        if method == "full":
            t = np.asarray(ref.comparable_albedo(), dtype=np.float32)
        elif method in _UNIFORM:
            a = ref.albedo if method == "uniform_albedo" else ref.mean_colour
            t = np.full((len(parts), len(a)), np.nan, np.float32)
            t[parts == PART_BODY] = np.asarray(a, np.float32)
        else:
            t = fill_mirrored(TexelMap(ref.raw_texels, ref.raw_count), cached_mirror_map(ref.template.render)).values
        cache[method] = t
    return t


def _texels_at(ref: Fit, method: str, tris: np.ndarray) -> np.ndarray:
    """``reference_texels(ref, method)[tris]`` without building the whole map (J, C)."""
    if method != "no_illumination" or "texels" in ref._cache and method in ref._cache["texels"]:
        return reference_texels(ref, method)[tris]
    t = ref.raw_texels[tris].astype(np.float32)
    miss = ref.raw_count[tris] <= 0
    if miss.any():
        mt = cached_mirror_map(ref.template.render)[tris[miss]]
        t[miss] = np.where((ref.raw_count[mt] > 0)[:, None], ref.raw_texels[mt], np.nan)
    return t


def drawn_mesh(reference_template: Template, target: Fit) -> LabeledMesh:
    """The mesh a reference of ``reference_template`` is drawn with in the target's pose: the
    target's own when both are one template at two adapted heights (engine.templates.shape:
    the same triangles, so the reference's texels index it), else the reference's. Why: the
    fitted height of one vehicle varies from image to image as its template does, and drawn
    at its own height the reference's outline would not meet the target's pixels; the shape
    is the target's estimate for the image it is in."""
    own = target.template
    return own.render if base_key(reference_template) == base_key(own) else reference_template.render


def view_of(target: Fit, mesh: LabeledMesh) -> RenderOutput:
    """``mesh`` drawn in the target's pose at the target's crop (cached on the target)."""
    if mesh is target.template.render:
        return target.crop_gbuf()
    views = target._cache.setdefault("views", {})
    g = views.get(mesh.key)
    if g is None or g[0] is not mesh:
        g = (mesh, get_renderer().render(mesh, target.pose, target.crop_intrinsics))
        views[mesh.key] = g
    return g[1]


def _target_valid(target: Fit, method: str) -> np.ndarray:
    """Target pixels usable for ``method`` (its own template's view; see module docstring)."""
    cache = target._cache.setdefault("valid", {})
    key = "body" if method in _UNIFORM else ("raw" if method == "no_illumination" else "all")
    v = cache.get(key)
    if v is None:
        g = target.crop_gbuf()
        v = g.mask & ~g.edges & (target.crop < SATURATED).all(-1)
        if method != "no_illumination":
            lit = np.zeros(g.mask.size, bool)
            lit[lit_pixels(g, target.sh)[0]] = True
            v &= lit.reshape(g.mask.shape)
        if method in _UNIFORM:
            v &= g.part == PART_BODY
        cache[key] = v
    return v


def target_side(target: Fit, method: str, compare: str) -> np.ndarray:
    """What the relit reference is compared with, (h, w, C) at the target's crop: the target
    image itself (``"image"``) or the target drawn by its own model for ``method``
    (``"rerendered"``: its texels - albedo map, uniform albedo, mean colour or raw texels -
    times its SH, in its pose; NaN where its texel is unknown)."""
    if compare not in COMPARE:
        raise InputError(f"compare must be one of {', '.join(COMPARE)}, got {compare!r}")
    if compare == "image":
        return target.crop
    cache = target._cache.setdefault("side", {})
    t = cache.get(method)
    if t is None:
        if method == "no_illumination":
            tx = TexelMap(target.raw_texels, target.raw_count).values
        else:
            tx = reference_texels(target, method)
        sh = None if method == "no_illumination" else target.sh
        t = relight_texels(tx, target.crop_gbuf(), sh)
        cache[method] = t
    return t


def _common(target: Fit, g: RenderOutput, method: str, side: np.ndarray | None = None) -> np.ndarray:
    v = _target_valid(target, method) & g.mask & ~g.edges
    if side is not None:
        v &= np.isfinite(side).all(-1)
    if method in _UNIFORM:
        v &= g.part == PART_BODY
    return v


def _same_spectrum(a: Fit, b: Fit) -> None:
    if a.spectrum != b.spectrum:
        raise InputError(f"cannot compare a {a.spectrum} image with a {b.spectrum} image")


def with_colour(d_pattern, d_colour, colour_weight: float):
    """``sqrt(d_p^2 + w d_c^2)`` ("full", module docstring); inf stays inf."""
    return np.sqrt(np.square(d_pattern) + colour_weight * np.square(d_colour))


def _check_weight(colour_weight: float) -> None:
    if not (np.isfinite(colour_weight) and colour_weight >= 0):
        raise InputError(f"colour_weight must be a finite number >= 0, got {colour_weight!r}")


def match_fits(
    reference: Fit,
    target: Fit,
    method: str = "full",
    compare: str = DEFAULT_COMPARE,
    colour_weight: float = FULL_COLOUR_WEIGHT,
) -> MatchResult:
    """Relight ``reference`` into ``target``'s view and compare (see module docstring);
    ``colour_weight`` only matters for "full" (0: the texel pattern alone).

    When both fits carry template views (engine.matching.template_views) ``nmd`` blends in their
    shared-template distance (``shared_weight`` of the pair) and ``own_nmd`` is the one under the
    reference's own template, which the images (``relit``, ``mask``) always show."""
    _check(method)
    _check_weight(colour_weight)
    _same_spectrum(reference, target)
    res = _match_own(reference, target, method, compare, colour_weight)
    if shares_templates(reference, target):
        res.own_nmd = res.nmd
        res.shared_weight = lam = pair_weight(reference, target)
        if lam > 0:
            shared = _shared_nmd_many(target, [reference], method, compare, colour_weight)
            res.nmd = float(blend(res.nmd, shared, lam)[0])
    res.nmd = float(_twin_ways(target, [reference], np.array([res.nmd]), method, compare, colour_weight)[0])
    return res


def _twin_ways(target, references: list, out: np.ndarray, method: str, compare: str, colour_weight: float):
    """``out`` (R,) lowered where a flip-ambiguous fit's twin (engine.matching.twin) compares
    better: the references relit into the target's twin, each reference's twin into the target."""
    if not TWIN_WAYS:
        return out
    out = np.array(out, float)
    tt = twin_fit(target)
    if tt is not None:
        out = np.fmin(out, _nmd_own_many(tt, references, method, compare, colour_weight))
    rt = [twin_fit(r) for r in references]
    idx = [i for i, r in enumerate(rt) if r is not None]
    if idx:
        d = _nmd_own_many(target, [rt[i] for i in idx], method, compare, colour_weight)
        out[idx] = np.fmin(out[idx], d)
    return out


def _match_own(reference: Fit, target: Fit, method: str, compare: str, colour_weight: float) -> MatchResult:
    side = target_side(target, method, compare)
    g = view_of(target, drawn_mesh(reference.template, target))
    common = _common(target, g, method, side)
    sh = None if method == "no_illumination" else target.sh
    relit = relight_texels(reference_texels(reference, method), g, sh)
    common &= np.isfinite(relit).all(-1)
    relit[~common] = np.nan
    d = nmd(relit, side, common)
    if method == "full" and colour_weight > 0:
        d = float(with_colour(d, _match_own(reference, target, "average_texture", compare, 0.0).nmd, colour_weight))
    own = target.crop_gbuf()
    rer = relight_texels(filled_texels(target), own, target.sh)
    return MatchResult(d, relit, rer, common, method)


def target_sums(target: Fit, mesh: LabeledMesh, method: str = "full", compare: str = DEFAULT_COMPARE) -> TriangleSums:
    """The target's per-triangle pixel sums for references on ``mesh`` (engine.photometry.relight.
    TriangleSums over the common pixels of ``method``; ``tris`` are triangles of ``mesh``).
    ``nmd_from_sums(target_sums(t, m), texels[:, sums.tris])`` is ``nmd_against_many``'s pattern
    distance; engine.retrieval folds the same sums onto a coarser mesh."""
    _check(method)
    side = target_side(target, method, compare)
    g = view_of(target, mesh)
    sh = None if method == "no_illumination" else target.sh
    return TriangleSums.build(np.nan_to_num(side), g, sh, _common(target, g, method, side))


def nmd_against_many(
    target: Fit,
    references: list[Fit],
    method: str = "full",
    compare: str = DEFAULT_COMPARE,
    colour_weight: float = FULL_COLOUR_WEIGHT,
) -> np.ndarray:
    """NMD of every reference against one target, (R,) (inf where too little is shared);
    ``colour_weight`` as ``match_fits``.

    The target's view of each distinct reference template is rendered once; per template the
    target's pixel sums are folded per triangle (engine.photometry.relight.TriangleSums) and all of its
    references are scored with a few array products. References that share template views with
    the target (engine.matching.template_views) get their own-template NMD blended with the mean
    of their per-template NMDs by the pair's ``pair_weight`` (0: the own-template NMD alone), so
    one ranking may mix both: a reference without views is a pair of weight 0.
    """
    _check(method)
    _check_weight(colour_weight)
    out = _nmd_own_many(target, references, method, compare, colour_weight)
    lam = np.array([pair_weight(r, target) for r in references])
    shared = np.flatnonzero(lam > 0)
    if len(shared):
        d = _shared_nmd_many(target, [references[i] for i in shared], method, compare, colour_weight)
        out[shared] = blend(out[shared], d, lam[shared])
    return _twin_ways(target, references, out, method, compare, colour_weight)


def _shared_nmd_many(target: Fit, references: list, method: str, compare: str, colour_weight: float) -> np.ndarray:
    """Mean over the shared car templates of each reference's NMD against the target, view
    against view (all of one template at once: the target's view renders its mesh once)."""
    per_t = [
        _nmd_own_many(
            target.template_views[t], [r.template_views[t] for r in references], method, compare, colour_weight
        )
        for t in SHARED_TEMPLATES
    ]
    return mean_finite(np.stack(per_t))


def drop_rendered_views(fit: Fit | None) -> None:
    """Forget the renders of other templates' meshes a target fit cached while compared (a few
    MB each): a memory bound for callers done with a target (None: nothing). Its template views
    never hold such renders: a view is only ever compared with views of its own template."""
    cache = getattr(fit, "_cache", None)
    if isinstance(cache, dict):
        cache.pop("views", None)


def _nmd_own_many(target: Fit, references: list, method: str, compare: str, colour_weight: float) -> np.ndarray:
    """``nmd_against_many`` under each reference's own template."""
    out = np.full(len(references), np.inf)
    groups: dict[int, list[int]] = {}
    meshes: dict[int, LabeledMesh] = {}
    for i, ref in enumerate(references):
        _same_spectrum(ref, target)
        mesh = drawn_mesh(ref.template, target)
        groups.setdefault(id(mesh), []).append(i)
        meshes[id(mesh)] = mesh
    for key, idx in groups.items():
        sums = target_sums(target, meshes[key], method, compare)
        if len(sums.tris) == 0:
            continue
        if method in _UNIFORM:
            a = np.stack(
                [references[i].albedo if method == "uniform_albedo" else references[i].mean_colour for i in idx]
            )
            out[idx] = nmd_uniform_from_sums(sums, np.ones(len(sums.tris), bool), a)
        else:
            tx = np.stack([_texels_at(references[i], method, sums.tris) for i in idx])
            out[idx] = nmd_from_sums(sums, tx)
    if method == "full" and colour_weight > 0:
        out = with_colour(out, _nmd_own_many(target, references, "average_texture", compare, 0.0), colour_weight)
    return out


def preview_relit(result: MatchResult, target: Fit) -> np.ndarray:
    """The relit reference over the target crop (dimmed) as an RGB image; pixels of the
    target's vehicle the reference says nothing about show a grey checker."""
    return _over(result.relit, target, result.mask)


def preview_target_rerendered(result: MatchResult, target: Fit) -> np.ndarray:
    """The target re-rendered with its own albedo map and SH over its crop."""
    return _over(result.target_rerendered, target, np.isfinite(result.target_rerendered).all(-1))


def _rgb(a: np.ndarray) -> np.ndarray:
    return np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a[..., :3]


def _over(img: np.ndarray, target: Fit, mask: np.ndarray) -> np.ndarray:
    out = 0.5 * _rgb(target.crop).astype(np.float32)
    veh = target.crop_gbuf().mask
    chk = checker(mask.shape[0], mask.shape[1], cell=6)
    out[veh & ~mask] = chk[veh & ~mask]
    out[mask] = np.clip(_rgb(np.nan_to_num(img))[mask], 0, 1)
    return out
