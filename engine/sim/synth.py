"""Synthetic test images of a template drawn by our renderer (``vmatch render``).

Image formation is exactly the contract's model: a vehicle pixel is
``albedo[part] * sum_k sh[c, k] Y_k(n)`` with n the camera-frame normal (engine.core.sh), so the
reflectance code can be checked by round trips. Body uses the given albedo; windows, wheels
and lights use fixed dark/bright materials (PART_ALBEDO). Options add what real photos have:
a background (flat, gradient or cluttered with random shapes), specular highlights, cast
shadow on the ground, Gaussian noise, blur.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL, PART_WINDOW, Template
from engine.core.sh import shading
from engine.render.renderer import RenderOutput, get_renderer

# Non-body parts: grey-level albedos (applied to every channel).
PART_ALBEDO = {PART_WINDOW: 0.08, PART_WHEEL: 0.05, PART_LIGHT: 0.85}
BACKGROUNDS = ("black", "grey", "gradient", "clutter")


@dataclass
class SynthImage:
    image: np.ndarray  # float32 (H, W, C) in [0, 1]
    gbuf: RenderOutput
    body_mask: np.ndarray  # bool (H, W): visible body pixels (no highlight added there)
    highlight_mask: np.ndarray  # bool (H, W): pixels a specular highlight was added to


def make_background(kind: str, H: int, W: int, C: int, rng: np.random.Generator) -> np.ndarray:
    """A background image (H, W, C) in [0, 1]: 'black', 'grey', 'gradient' or 'clutter'."""
    if kind == "black":
        return np.zeros((H, W, C), np.float32)
    if kind == "grey":
        return np.full((H, W, C), 0.35, np.float32)
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    base = (0.25 + 0.35 * yy / max(H - 1, 1))[..., None] * np.ones(C, np.float32)
    if kind == "gradient":
        return base.astype(np.float32)
    if kind != "clutter":
        raise ValueError(f"background must be one of {', '.join(BACKGROUNDS)}")
    img = (base + rng.normal(0, 0.03, size=(H, W, C))).astype(np.float32)
    # Road-like horizon line, plus random boxes, poles and blobs with edges of their own.
    hy = int(rng.uniform(0.3, 0.6) * H)
    img[hy:] *= 0.7
    for _ in range(int(rng.integers(8, 20))):
        col = rng.uniform(0.05, 0.95, size=C)
        kind_i = rng.integers(0, 3)
        x0, y0 = int(rng.uniform(0, W)), int(rng.uniform(0, H))
        if kind_i == 0:
            w, h = int(rng.uniform(0.03, 0.25) * W), int(rng.uniform(0.03, 0.25) * H)
            cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), col.tolist(), -1)
        elif kind_i == 1:
            cv2.line(img, (x0, 0), (x0 + int(rng.uniform(-20, 20)), H), col.tolist(), int(rng.integers(2, 8)))
        else:
            cv2.circle(img, (x0, y0), int(rng.uniform(0.02, 0.1) * W), col.tolist(), -1)
    return np.clip(img, 0, 1).astype(np.float32)


def render_image(
    template: Template,
    pose: Pose,
    K: Intrinsics,
    albedo,
    sh,
    *,
    lod: str = "render",
    background: str = "black",
    noise_std: float = 0.0,
    highlight: float = 0.0,
    shadow: bool = False,
    blur_px: float = 0.0,
    seed: int = 0,
) -> SynthImage:
    """Draw ``template`` under ``pose`` with body ``albedo`` (C,) and lighting ``sh`` (C, 9).

    ``highlight`` > 0 adds a Phong-like specular lobe (strength in intensity units) towards
    the strongest SH light direction; ``shadow`` darkens the ground under the vehicle.
    """
    rng = np.random.default_rng(seed)
    albedo = np.atleast_1d(np.asarray(albedo, dtype=np.float64))
    sh = np.asarray(sh, dtype=np.float64).reshape(-1, 9)
    C = sh.shape[0]
    if albedo.shape[0] != C:
        if albedo.shape[0] == 1:
            albedo = np.repeat(albedo, C)
        else:
            raise ValueError(f"albedo has {albedo.shape[0]} channels but the lighting has {C}")
    g = get_renderer().render(template.mesh(lod), pose, K)
    H, W = K.height, K.width
    img = make_background(background, H, W, C, rng)
    if shadow:
        img = _ground_shadow(img, g, rng)
    mask = g.mask
    n = g.normals[mask]
    shade = shading(n, sh)  # (M, C)
    part = g.part[mask]
    rho = np.empty((len(part), C))
    rho[:] = albedo[None, :]
    for pid, a in PART_ALBEDO.items():
        rho[part == pid] = a
    vals = rho * shade
    hl = np.zeros(H * W, bool).reshape(H, W)
    if highlight > 0:
        # Light direction from the first-order SH terms (y, z, x order in the contract).
        l1 = sh[:, 1:4].mean(0)
        ldir = np.array([l1[2], l1[0], l1[1]])
        if np.linalg.norm(ldir) > 1e-9:
            ldir /= np.linalg.norm(ldir)
            view = np.array([0.0, 0.0, -1.0])  # towards the camera, approximately
            half = ldir + view
            half /= np.linalg.norm(half)
            spec = np.clip(n @ half, 0, 1) ** 60 * highlight
            body = part == PART_BODY
            spec[~body] = 0
            vals = vals + spec[:, None]
            hl[mask] = spec > 0.02
    img[mask] = vals
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
        if img.ndim == 2:
            img = img[..., None]
    if noise_std > 0:
        img = img + rng.normal(0, noise_std, size=img.shape)
    img = np.clip(img, 0.0, 1.0).astype(np.float32)
    body_mask = mask & (g.part == PART_BODY) & ~hl
    return SynthImage(img, g, body_mask, hl)


def _ground_shadow(img: np.ndarray, g: RenderOutput, rng: np.random.Generator) -> np.ndarray:
    """Darken an ellipse under the vehicle's footprint (a crude cast shadow on the road)."""
    bb = g.bbox
    if bb is None:
        return img
    x, y, w, h = bb
    H, W = img.shape[:2]
    m = np.zeros((H, W), np.uint8)
    cv2.ellipse(
        m,
        (int(x + w / 2 + rng.uniform(-0.1, 0.1) * w), int(y + h * 0.95)),
        (int(w * 0.6), int(max(h * 0.12, 3))),
        0,
        0,
        360,
        1,
        -1,
    )
    out = img.copy()
    out[m.astype(bool)] *= 0.45
    return out
