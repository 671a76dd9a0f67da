"""Where two vehicles differ: the NMD split over the parts of the vehicle, and a heat map.

Regions (per triangle of the mesh the relit image is drawn with, engine.matching.match.drawn_mesh:
the reference's template, at the target's adapted height when both are one template;
vehicle frame, +x forward, +z up, face normal n, centroid c; ``beltline`` = the lowest
window vertex, 0.7 of the height without windows):
  * ``roof``: body faces looking up (n_z > 0.5) above the beltline;
  * ``bonnet_boot``: body faces looking up below it (front: bonnet, rear: boot);
  * ``sides``: other body faces looking left or right (|n_y| > 0.5);
  * ``ends``: the remaining body faces (front and rear faces, pillars);
  * ``body``: all body faces (the four above together);
  * ``glass_wheels_lights``: windows, wheels and lights.

Residual: over the match's common pixels P, with a = relit / ||relit|| and b = the compared
target side / ||b|| (as the NMD, engine.photometry.relight), each pixel's share of the squared
distance is r_p = |P| * ||a_p - b_p||^2, so that the mean of r over P is NMD^2. A region's
value is sqrt(mean of r_p over its pixels): the NMD the pair would have if the whole vehicle
differed as that region does. Worked number: two images that differ only on the roof, which
holds 10 % of the pixels and all of the squared distance 0.04 (NMD 0.2), give the roof
sqrt(0.04 / 0.1) = 0.632 and every other region 0. For ``full`` this is the texel-pattern
term (the colour term is one number for the whole vehicle).
"""

from __future__ import annotations

import numpy as np

from engine.core.mesh import PART_BODY, PART_WINDOW, LabeledMesh
from engine.matching.fit import Fit
from engine.matching.match import DEFAULT_COMPARE, MatchResult, drawn_mesh, preview_relit, target_side, view_of

REGIONS = ("body", "roof", "bonnet_boot", "sides", "ends", "glass_wheels_lights")
REGION_LABELS = {
    "body": "body",
    "roof": "roof",
    "bonnet_boot": "bonnet / boot",
    "sides": "sides",
    "ends": "front and rear",
    "glass_wheels_lights": "glass, wheels, lights",
}
# Regions that can be "where the two differ most" (body is their union).
LEAF_REGIONS = ("roof", "bonnet_boot", "sides", "ends", "glass_wheels_lights")
MIN_REGION_PIXELS = 20  # fewer common pixels: the region is not scored (null)
HEAT_MAX = 0.4  # region value drawn fully red in the heat map (NMD units)
_LEAF_CODE = {name: k for k, name in enumerate(LEAF_REGIONS)}
_region_cache: dict[str, tuple[LabeledMesh, np.ndarray]] = {}


def face_regions(mesh: LabeledMesh) -> np.ndarray:
    """Leaf region code per face (index into ``LEAF_REGIONS``), cached per mesh key."""
    hit = _region_cache.get(mesh.key)
    if hit is not None and hit[0] is mesh:
        return hit[1]
    v = mesh.vertices
    n = mesh.face_normals
    c = v[mesh.faces].mean(axis=1)
    z0, z1 = float(v[:, 2].min()), float(v[:, 2].max())
    win = mesh.face_parts == PART_WINDOW
    belt = float(v[mesh.faces[win]].reshape(-1, 3)[:, 2].min()) if win.any() else z0 + 0.7 * (z1 - z0)
    body = mesh.face_parts == PART_BODY
    up = n[:, 2] > 0.5
    code = np.full(len(mesh.faces), _LEAF_CODE["glass_wheels_lights"], np.int8)
    code[body] = _LEAF_CODE["ends"]
    code[body & (np.abs(n[:, 1]) > 0.5)] = _LEAF_CODE["sides"]
    code[body & up & (c[:, 2] < belt)] = _LEAF_CODE["bonnet_boot"]
    code[body & up & (c[:, 2] >= belt)] = _LEAF_CODE["roof"]
    _region_cache[mesh.key] = (mesh, code)
    return code


def _pixel_regions(reference: Fit, target: Fit) -> np.ndarray:
    """Leaf region code per pixel of the target crop (-1 off the reference's template), on the
    mesh the relit image was drawn with (``drawn_mesh``)."""
    mesh = drawn_mesh(reference.template, target)
    g = view_of(target, mesh)  # the render the match drew the reference with (cached on the target)
    out = np.full(g.tri.shape, -1, np.int16)
    m = g.mask
    out[m] = face_regions(mesh)[g.tri[m]]
    return out


def residual_map(result: MatchResult, target: Fit, compare: str = DEFAULT_COMPARE) -> np.ndarray:
    """r_p (module docstring) per pixel of the target crop, NaN off the common pixels."""
    side = np.asarray(target_side(target, result.method, compare), np.float64)
    a = np.asarray(result.relit, np.float64)
    m = result.mask & np.isfinite(a).all(-1) & np.isfinite(side).all(-1)
    out = np.full(m.shape, np.nan)
    if not m.any():
        return out
    av, bv = a[m], side[m]
    na, nb = np.linalg.norm(av), np.linalg.norm(bv)
    if na == 0 or nb == 0:
        return out
    out[m] = len(av) * np.sum((av / na - bv / nb) ** 2, axis=-1)
    return out


def part_residuals(result: MatchResult, reference: Fit, target: Fit, compare: str = DEFAULT_COMPARE) -> dict:
    """``{"regions": {name: {"value", "pixels", "share"}}, "most_different": name | None, "map": r}``
    (``map``: the per-pixel residual; see module docstring)."""
    r = residual_map(result, target, compare)
    codes = _pixel_regions(reference, target)
    ok = np.isfinite(r)
    total = float(r[ok].sum()) if ok.any() else 0.0
    regions = {}
    for name in REGIONS:
        sel = ok & (
            (codes >= 0) & (codes != _LEAF_CODE["glass_wheels_lights"]) if name == "body" else codes == _LEAF_CODE[name]
        )
        n = int(sel.sum())
        val = float(np.sqrt(r[sel].mean())) if n >= MIN_REGION_PIXELS else None
        regions[name] = {
            "value": None if val is None else round(val, 4),
            "pixels": n,
            "share": round(float(r[sel].sum()) / total, 4) if total > 0 and n else 0.0,
        }
    scored = [(regions[k]["value"], k) for k in LEAF_REGIONS if regions[k]["value"] is not None]
    return {"regions": regions, "most_different": max(scored)[1] if scored else None, "map": r, "codes": codes}


def _heat_colour(x: np.ndarray) -> np.ndarray:
    """Blue (0) - yellow (0.5) - red (1) for x in [0, 1]; (N, 3)."""
    x = np.clip(x, 0, 1)
    stops = np.array([[0.15, 0.35, 0.9], [0.95, 0.85, 0.15], [0.9, 0.1, 0.1]])
    return np.stack([np.interp(x, [0, 0.5, 1], stops[:, k]) for k in range(3)], axis=-1)


def preview_residual(result: MatchResult, target: Fit, residuals: dict) -> np.ndarray:
    """The relit reference (``preview_relit``) with each region of the common pixels coloured
    by its value (blue 0 to red ``HEAT_MAX`` and above, opaque: the legend's colours), the region
    where the two differ most outlined in white; RGB at the target's crop resolution."""
    base = preview_relit(result, target).astype(np.float32)
    r, codes = residuals["map"], residuals["codes"]
    ok = np.isfinite(r)
    heat = np.zeros(r.shape + (3,), np.float32)
    shown = np.zeros(r.shape, bool)
    for name in LEAF_REGIONS:
        val = residuals["regions"][name]["value"]
        sel = ok & (codes == _LEAF_CODE[name])
        if val is None or not sel.any():
            continue
        heat[sel] = _heat_colour(np.array([val / HEAT_MAX]))[0]
        shown |= sel
    # Each part in its heat colour exactly (no blend with the grey relit image, which turned the
    # scale into greys and olives): the viewer's legend and part chips draw these same colours.
    out = base.copy()
    out[shown] = heat[shown]
    worst = residuals.get("most_different")
    if worst is not None:
        import cv2

        sel = (ok & (codes == _LEAF_CODE[worst])).astype(np.uint8)
        edge = cv2.morphologyEx(sel, cv2.MORPH_GRADIENT, np.ones((3, 3), np.uint8)) > 0
        out[edge] = 1.0
    return np.clip(out, 0, 1)
