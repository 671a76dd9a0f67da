"""Texel albedo maps for tests: two-tone bodies over the synthetic materials of the other parts."""

from __future__ import annotations

import numpy as np

from engine.core.mesh import PART_BODY
from engine.sim.synth import PART_ALBEDO


def two_tone_texels(template, lower=(0.6, 0.15, 0.1), upper=(0.85, 0.85, 0.85)) -> np.ndarray:
    """Body triangles above 60 % of the height get ``upper``, the rest ``lower``; other parts
    the synth materials."""
    m = template.render
    cz = m.vertices[m.faces][:, :, 2].mean(1)
    tx = np.empty((m.n_triangles, 3), np.float32)
    tx[:] = lower
    tx[(m.face_parts == PART_BODY) & (cz > 0.6 * m.vertices[:, 2].max())] = upper
    for pid, a in PART_ALBEDO.items():
        tx[m.face_parts == pid] = a
    return tx
