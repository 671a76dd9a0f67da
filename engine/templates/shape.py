"""Adapted shape: a template stretched in height, fitted with the pose (the fit JSON's ``shape``).

Real vehicles are not our five shapes, and the largest difference the edges see is height:
a tall cabin (a toy car's, an MPV's) over a car's body, or a real car against our compact.
The pose search (``engine.pose.in_box``) therefore also tries each leading car template
stretched about the ground plane (z = 0, vehicle frame, metres) by ``HEIGHT_SCALES``; the
stretched template keeps its id and category, so ``model`` stays the template's id and the
fit's ``shape.params.height_scale`` says which one won. Its mesh has the same triangles in
the same order, so per-triangle albedo maps of two fits compare whatever their heights.

Worked number: the sedan (4.70 x 1.80 x 1.45 m) at height_scale 1.2 is 4.70 x 1.80 x 1.74 m;
a vertex at z = 1.00 m moves to 1.20 m, one on the ground stays at 0.

Measured (bench/bench_real_fit.py --modes box, against the same search with unstretched
templates only): cycles-dev galleries (toy cars with tall cabins) within 20 deg 24 -> 28 of 40,
median azimuth error 14.2 -> 8.9 deg, class 11 -> 15 of 40; apollo-dev/pose (real CAD cars)
39 -> 39 of 40, median elevation error 4.1 -> 3.6 deg; vehicle-rear 4 -> 4 of 6; KITTI 1 -> 0
of 3 (000001's van: a 1.4x compact's front view beat the sedan's rear view). Recognition
(rank-1 at gallery size 1, full method, template views): located, apollo-dev 60.2 -> 62.5 %,
cycles-dev 53.3 -> 64.2 %; with boxes apollo-dev 65.4 -> 68.1 %, cycles-dev 71.3 -> 64.5 %, our
synthetic visible 95.1 -> 95.1 %, nir 78.7 -> 73.4 %. So the search stretches only when asked
(``stretch``; the service's VMATCH_ADAPTED_SHAPE). Heights below 1 (0.9) made apollo-dev worse
in a scratch run (36 of 40, elevation 4.7 deg); only 1.4, our nir 75.3 %; a stronger prior
(SHAPE_WEIGHT 0.25), nir 73.4 %.
"""

from __future__ import annotations

import threading

import numpy as np

from engine.core.mesh import Template

HEIGHT_SCALES = (1.2, 1.4)  # the stretched variants tried beside each template's own height
STRETCHABLE = ("compact", "sedan", "suv", "pickup")  # categories whose templates get variants
_cache: dict[tuple[str, float], Template] = {}
_lock = threading.Lock()


def height_scale_of(template: Template) -> float:
    """The height factor a template was stretched by (1.0 for an unstretched one)."""
    return float(template.meta.get("height_scale", 1.0))


def base_key(template: Template) -> str:
    """The unstretched template's search-mesh key (one per distinct template, any height)."""
    return str(template.meta.get("base_key", template.search.key))


def stretched(template: Template, height_scale: float) -> Template:
    """``template`` stretched by ``height_scale`` along the vehicle's z (up) axis about the
    ground; the same template for 1.0. Cached per (template, scale), so one stretched variant
    is one object: comparisons tell meshes apart by identity, and the renderer's buffers go
    by mesh key."""
    h = round(float(height_scale), 3)
    if not np.isfinite(h) or h <= 0:
        raise ValueError(f"height_scale must be positive, got {height_scale!r}")
    if abs(h - 1.0) < 1e-9:
        return template
    if height_scale_of(template) != 1.0:
        raise ValueError("stretch the unstretched template, not a stretched one")
    key = (template.search.key + "|" + template.render.key, h)
    with _lock:
        hit = _cache.get(key)
    if hit is not None:
        return hit
    s = (1.0, 1.0, h)
    out = Template(
        template.id,
        template.category,
        template.render.scaled(s, f"{template.render.key}@h{h:.3f}"),
        template.search.scaled(s, f"{template.search.key}@h{h:.3f}"),
        source=template.source,
        meta={**template.meta, "height_scale": h, "base_key": template.search.key},
    )
    with _lock:
        return _cache.setdefault(key, out)


def height_variants(template: Template) -> list[Template]:
    """The stretched variants the pose search tries for ``template`` (none for a truck, or a
    template that is already stretched)."""
    if template.category not in STRETCHABLE or height_scale_of(template) != 1.0:
        return []
    return [stretched(template, h) for h in HEIGHT_SCALES if abs(h - 1.0) > 1e-9]


def shape_params(template: Template) -> dict:
    """The fit JSON's ``shape``: the parameters and the stretched L x W x H in metres."""
    return {
        "params": {"length_scale": 1.0, "width_scale": 1.0, "height_scale": height_scale_of(template)},
        "dimensions_m": [round(float(x), 3) for x in template.dimensions_m],
    }
