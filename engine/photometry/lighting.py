"""Nine-term spherical-harmonic lighting given the albedo (Hou et al. Eqs. 1.6-1.7).

Eq. 1.7: the nine harmonic images of a surface of albedo ``rho`` are
``b_k(p) = rho * Y_k(n_p)`` (engine.core.sh order and normalisation; normals in the camera frame).
Eq. 1.6: the lighting ``l`` (per channel, 9 coefficients) minimises ``|B l - I|^2`` over the
body pixels. We reuse the inlier set of the albedo fit (engine.photometry.reflectance), so attached and
cast shadows and highlights that were trimmed there stay out here too.

Because the albedo carries the |s| = 1 normalisation, ``l`` carries the light's shape and the
ambient: for an image rendered with ``sh_from_light(d, 1.0, a)`` and any albedo, the recovered
``l`` is that same ``sh_from_light(d, 1.0, a)``; e.g. for d = (0, 0, -1), a = 0 the first
coefficient is 0.886227 (= pi * Y00).

Physical guard: a fit that is negative somewhere on the sphere of normals or has a
coefficient beyond 5 (a near-black channel: noise divided by a tiny albedo; one-sided
normals) is pulled by a growing ridge towards the albedo fit's ambient + distant light
(``prior``), so the recovered light is always one that could exist.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.sh import LAMBERT_BAND, N_SH, fibonacci_sphere, sh_basis, sh_from_light, shading

from .reflectance import as_basis

__all__ = ["harmonic_images", "estimate_lighting", "shading"]


def harmonic_images(normals: np.ndarray, albedo) -> np.ndarray:
    """Eq. 1.7 basis images: normals (..., 3), albedo (C,) or (..., C) -> (..., C, 9)."""
    Y = sh_basis(normals)
    rho = np.asarray(albedo, dtype=np.float64)
    if rho.ndim == 1:
        rho = np.broadcast_to(rho, Y.shape[:-1] + rho.shape)
    return rho[..., :, None] * Y[..., None, :]


def plausible(sh: np.ndarray, max_coeff: float = 5.0) -> bool:
    """Physically plausible light: shading >= -5 % of its peak over a sphere of normals
    (light cannot be negative; the order-2 clamped cosine of one distant light itself dips to
    -0.04 / 1.0625 = -3.7 %) and every coefficient within ``max_coeff`` (|s| = 1 units: a
    unit light plus ambient 1 has sh0 = 4.43)."""
    sh = np.atleast_2d(sh)
    shd = shading(_SPHERE, sh)  # (D, C)
    return bool(np.all(np.abs(sh) <= max_coeff) and np.all(shd.min(0) >= -0.05 * np.maximum(shd.max(0), 1e-6)))


def light_part(sh: np.ndarray) -> np.ndarray:
    """(C, 9) -> the nearest ambient + distant light ``sh_from_light(d, k, a)`` per channel,
    k >= 0 and a >= 0, read off the order-0 and order-1 coefficients (always plausible).
    Worked number: ``light_part(sh_from_light(d, 0.7, 0.2))`` is that same light."""
    sh = np.atleast_2d(np.asarray(sh, dtype=np.float64))
    out = np.zeros_like(sh)
    c1 = LAMBERT_BAND[1] * math.sqrt(3.0 / (4.0 * math.pi))  # first-order coefficient per unit light
    c0 = 1.0 / math.sqrt(4.0 * math.pi)
    for c, row in enumerate(sh):
        v = np.array([row[3], row[1], row[2]])  # camera (x, y, z)
        k = float(np.linalg.norm(v)) / c1
        d = v / np.linalg.norm(v) if k > 1e-12 else np.array([0.0, 0.0, -1.0])
        amb = max(0.0, (row[0] - k * LAMBERT_BAND[0] * c0) * c0)
        out[c] = sh_from_light(d, k, amb)[0]
    return out


_SPHERE = fibonacci_sphere(200)


def estimate_lighting(
    values: np.ndarray,
    normals: np.ndarray,
    albedo,
    inliers: np.ndarray | None = None,
    ridge: float = 1e-6,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 1.6 per channel: values (M, C), normals (M, 3) or their basis (M, 9), albedo (C,)
    -> sh (C, 9).

    ``inliers`` (M,) bool selects the samples (default all). A tiny ridge (relative to the
    design's energy) keeps second-order terms that the visible normals barely constrain from
    running away; it changes well-posed fits by < 1e-5 relative.

    Guard: a channel whose fit is not ``plausible`` (negative light somewhere on the sphere,
    runaway coefficients: a near-black channel, one-sided normals) is refitted with a ridge
    towards ``prior`` (C, 9) - the albedo fit's ambient + distant light, ``AlbedoEstimate.
    prior_sh()``; default ``light_part`` of the fit itself - raised tenfold until it is
    plausible, else it is the prior.
    """
    I = np.asarray(values, dtype=np.float64)
    if I.ndim == 1:
        I = I[:, None]
    Y = as_basis(normals)
    if inliers is not None:
        I, Y = I[inliers], Y[inliers]
    rho = np.broadcast_to(np.maximum(np.asarray(albedo, dtype=np.float64), 1e-4), (I.shape[1],))
    A = Y.T @ Y
    lam = ridge * np.trace(A) / N_SH
    A_inv_Yt = np.linalg.solve(A + lam * np.eye(N_SH), Y.T)  # (9, M)
    # B_c = rho_c * Y, so l_c = (Y^T Y)^-1 Y^T I_c / rho_c.
    sh = (A_inv_Yt @ I).T / rho[:, None]
    l0 = light_part(sh) if prior is None else np.broadcast_to(np.asarray(prior, np.float64), sh.shape)
    YtI = Y.T @ I
    for c in range(sh.shape[0]):
        if plausible(sh[c]):
            continue
        fixed = l0[c]
        for k in range(1, 7):  # ridge 1e-5 .. 10 of the design's energy per coefficient
            mu = 10.0 ** (k - 6) * np.trace(A) / N_SH
            cand = np.linalg.solve(
                rho[c] ** 2 * A + mu * rho[c] ** 2 * np.eye(N_SH), rho[c] * YtI[:, c] + mu * rho[c] ** 2 * l0[c]
            )
            if plausible(cand):
                fixed = cand
                break
        sh[c] = fixed
    return sh
