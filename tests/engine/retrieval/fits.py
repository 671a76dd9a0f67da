"""Fitted synthetic renders for the retrieval tests: three templates, two paints, two views."""

from __future__ import annotations

import functools

import numpy as np

from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import fit_image
from engine.sim.synth import render_image
from engine.templates.registry import get_template

K = Intrinsics.default(256, 192)
PAINTS = {"red": (0.6, 0.1, 0.08), "blue": (0.1, 0.2, 0.6)}
MODELS = ("sedan", "suv", "compact")


def fit_render(model: str, paint: str, azimuth: float, light=(40.0, 50.0), seed: int = 0):
    pose = look_at(azimuth, 15, 9.0, target=(0.0, 0.0, get_template(model).dimensions_m[2] / 2))
    sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, 0.25), 3, axis=0)
    s = render_image(
        get_template(model), pose, K, np.array(PAINTS[paint]), sh, background="clutter", noise_std=0.004, seed=seed
    )
    return fit_image(s.image, "visible", model=model, pose=pose)


@functools.lru_cache(maxsize=1)
def gallery_fits() -> list:
    """(model, paint, fit) for 3 models x 2 paints at azimuth 30 deg (the gallery views)."""
    return [(m, p, fit_render(m, p, 30.0, seed=i)) for i, (m, p) in enumerate((m, p) for m in MODELS for p in PAINTS)]


@functools.lru_cache(maxsize=1)
def probe_fits() -> list:
    """The same six vehicles seen from azimuth 140 deg under another light (the probes)."""
    return [
        (m, p, fit_render(m, p, 140.0, light=(-60.0, 35.0), seed=10 + i))
        for i, (m, p) in enumerate((m, p) for m in MODELS for p in PAINTS)
    ]
