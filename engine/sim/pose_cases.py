"""Random synthetic pose-recovery cases (for the tests and ``bench/bench_fit.py``).

A case is a template drawn by our renderer (``engine.sim.synth.render_image``) over a cluttered
background with noise and a random SH light, from a random viewpoint: azimuth over the full
circle, elevation 5-35 deg, distance chosen so the vehicle spans ``width_frac`` (35-80 %) of
the image width, and the camera turned so the vehicle sits off-centre, still fully inside
the frame. Worked number: a 4.7 m sedan side view spanning 50 % of a 320 px image with the
default f = 384 px stands about 384 * 4.7 / 160 = 11.3 m away (plus half its width).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template
from engine.core.sh import sh_from_light
from engine.pose.library import aimed_pose
from engine.pose.model_edges import project_points

from .synth import SynthImage, render_image


@dataclass
class PoseCase:
    template: Template
    pose: Pose
    K: Intrinsics
    synth: SynthImage

    @property
    def image(self) -> np.ndarray:
        return self.synth.image

    @property
    def bbox(self):
        return self.synth.gbuf.bbox


def _box_of(tpl: Template, pose: Pose, K: Intrinsics) -> np.ndarray:
    lo, hi = np.asarray(tpl.render.vertices.min(0)), np.asarray(tpl.render.vertices.max(0))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    uv, _ = project_points(corners, pose.R, pose.t, K)
    return np.r_[uv.min(0), uv.max(0)]


def random_case(
    rng: np.random.Generator,
    templates: list[Template],
    width: int = 320,
    height: int = 240,
    width_frac=(0.35, 0.8),
    elevation=(5.0, 35.0),
    noise_std: float = 0.02,
    background: str = "clutter",
    spectrum: str = "visible",
) -> PoseCase:
    """One random case (see module docstring)."""
    tpl = templates[int(rng.integers(len(templates)))]
    K = Intrinsics.default(width, height)
    az = float(rng.uniform(0.0, 360.0))
    el = float(rng.uniform(*elevation))
    frac = float(rng.uniform(*width_frac))
    L, Wd, Hh = tpl.dimensions_m
    target = np.array([0.0, 0.0, Hh / 2.0])
    centre = np.array([K.cx, K.cy])
    # Distance for the wanted width: bisection on the projected box width (perspective:
    # the near end of a front view looms larger than its far end).
    lo_d, hi_d = 0.6 * L + 1.0, 200.0
    for _ in range(40):
        d = 0.5 * (lo_d + hi_d)
        b = _box_of(tpl, aimed_pose(az, el, d, target, K, centre), K)
        if b[2] - b[0] > frac * width:
            lo_d = d
        else:
            hi_d = d
    # Off-centre: shift the vehicle while its box stays inside the frame.
    for _ in range(20):
        uv = centre + rng.uniform(-1, 1, 2) * np.array([0.18 * width, 0.15 * height])
        pose = aimed_pose(az, el, d, target, K, uv)
        b = _box_of(tpl, pose, K)
        if b[0] >= 1 and b[1] >= 1 and b[2] <= width - 2 and b[3] <= height - 2:
            break
    else:
        pose = aimed_pose(az, el, d, target, K, centre)
    ldir = np.array([rng.uniform(-1, 1), rng.uniform(-1, 0.2), -rng.uniform(0.3, 1.0)])
    C = 3 if spectrum == "visible" else 1
    sh = np.repeat(sh_from_light(ldir, rng.uniform(0.5, 0.9), rng.uniform(0.15, 0.35)), C, axis=0)
    albedo = rng.uniform(0.1, 0.9, C)
    s = render_image(
        tpl, pose, K, albedo, sh, background=background, noise_std=noise_std, seed=int(rng.integers(1 << 30))
    )
    return PoseCase(tpl, pose, K, s)


def angle_error_deg(a: float, b: float) -> float:
    """Smallest absolute difference of two angles in degrees (0..180)."""
    return abs((a - b + 180.0) % 360.0 - 180.0)
