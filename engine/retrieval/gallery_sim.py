"""Large honest galleries for benches and tests: real fits with perturbed colour and pattern.

A ``Perturbation`` batch (B vehicles) changes a fitted vehicle's albedo map in the vehicle
frame, so the same change applies on any mesh (render or search) and so to the gallery's
compact fits and to a probe's full fit alike:

  * colour: one factor per part (body, window, wheel, light) and channel, log-normal
    (sigma ``BODY_SIGMA`` 0.35 for the paint, ``PART_SIGMA`` 0.12 for the rest);
  * pattern: ``exp(PATTERN_AMP * sum_k cos(w_k . x + phi_k))`` over the triangle centroids x
    (metres), three waves of wavelength 1-6 m (two-tone paint, dirt, a different trim);
  * image noise (``noisy``): an independent log-normal factor per triangle, sigma 0.03.

E.g. a red sedan of albedo (0.5, 0.08, 0.06) with body factors (1.3, 0.8, 1.0) becomes
(0.65, 0.064, 0.06) times the pattern. ``mean_colour`` (the colour term's input) follows the
body factor times the area-weighted mean pattern over the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from engine.core.mesh import PART_BODY, LabeledMesh

BODY_SIGMA, PART_SIGMA = 0.35, 0.12
PATTERN_AMP = 0.12
NOISE_SIGMA = 0.03
N_PARTS = 4


@dataclass
class Perturbation:
    """B vehicles' changes: ``colour`` (B, 4, C), ``waves`` (B, 3, 3) 1/m, ``phase`` (B, 3)."""

    colour: np.ndarray
    waves: np.ndarray
    phase: np.ndarray

    @classmethod
    def random(cls, rng: np.random.Generator, B: int, channels: int) -> Perturbation:
        sig = np.full((N_PARTS, 1), PART_SIGMA)
        sig[PART_BODY] = BODY_SIGMA
        colour = np.exp(rng.normal(0.0, 1.0, (B, N_PARTS, channels)) * sig[None])
        length = rng.uniform(1.0, 6.0, (B, 3, 1))
        d = rng.normal(size=(B, 3, 3))
        waves = 2 * np.pi * d / np.linalg.norm(d, axis=-1, keepdims=True) / length
        return cls(colour, waves, rng.uniform(0, 2 * np.pi, (B, 3)))

    def __len__(self) -> int:
        return len(self.colour)

    def pattern(self, mesh: LabeledMesh) -> np.ndarray:
        """(B, F) the pattern factor at ``mesh``'s triangle centroids."""
        c = mesh.vertices[mesh.faces].mean(axis=1)  # (F, 3)
        arg = np.matmul(c, self.waves.transpose(0, 2, 1)) + self.phase[:, None]  # (B, F, 3)
        return np.exp(PATTERN_AMP * np.cos(arg).sum(-1))

    def factors(self, mesh: LabeledMesh) -> np.ndarray:
        """(B, F, C) multiplicative factors on ``mesh``'s triangles."""
        return self.colour[:, mesh.face_parts.astype(np.int64)] * self.pattern(mesh)[..., None]

    def mean_colour_factor(self, mesh: LabeledMesh) -> np.ndarray:
        """(B, C): what the mean body colour is multiplied by."""
        body = mesh.face_parts == PART_BODY
        w = mesh.trimesh.area_faces * body
        return self.colour[:, PART_BODY] * ((self.pattern(mesh) * w).sum(1) / w.sum())[:, None]


def noisy(values: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``values`` times an independent log-normal factor per triangle (sigma NOISE_SIGMA)."""
    v = np.asarray(values, np.float32)
    return v * np.exp(rng.normal(0.0, NOISE_SIGMA, v.shape[:-1] + (1,))).astype(np.float32)
