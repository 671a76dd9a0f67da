"""The "one distant light plus ambient" body model of ``engine.photometry.reflectance``:
``I_c(n) = rho_c (a + g(n . s))`` with the order-2 harmonic kernel ``g``, its closed-form
rank-one fit for a fixed direction and the robust search over the light direction ``s``.
Worked number: ``kernel(1.0)`` = 0.09375 + 0.5 + 0.46875 = 1.0625, ``kernel(-1.0)`` = 0.0625.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.sh import LAMBERT_BAND, fibonacci_sphere, sh_basis

# The first-order block of ``sh_from_light(d, 1, a)`` is (2 pi / 3) sqrt(3 / 4 pi) (d_y, d_z, d_x):
# rho d = FIRST_ORDER_TO_RHO_S * (c_x, c_y, c_z) for 9-term coefficients c = rho l.
FIRST_ORDER_TO_RHO_S = 2.0 * math.sqrt(3.0 / (4.0 * math.pi))  # 0.977205
KERNEL = (0.09375, 0.5, 0.46875)  # g(x) = k0 + k1 x + k2 x^2, see the module docstring
MIN_BODY_PIXELS = 30  # fewer body samples than this say nothing reliable about albedo or light


def kernel(x: np.ndarray) -> np.ndarray:
    """g(x): shading of a unit distant light at cosine x (order-2 harmonic clamped cosine)."""
    return KERNEL[0] + x * (KERNEL[1] + KERNEL[2] * x)


def rho_s_from_coeffs(coeffs: np.ndarray) -> np.ndarray:
    """(C, 9) harmonic coefficients ``rho l`` -> (C, 3) vectors rho*s in camera (x, y, z)."""
    c = np.asarray(coeffs, dtype=np.float64).reshape(-1, 9)
    return FIRST_ORDER_TO_RHO_S * np.stack([c[:, 3], c[:, 1], c[:, 2]], axis=1)


def robust_sigma(r: np.ndarray, I: np.ndarray) -> np.ndarray:
    """1.4826 * MAD per channel, floored at 1 % of the median intensity (+ 8-bit noise) so a
    near-perfect fit does not trim good pixels away and leave a one-sided normal set."""
    med = np.median(r, axis=0)
    mad = 1.4826 * np.median(np.abs(r - med), axis=0)
    return np.maximum(mad, 0.01 * np.median(I, axis=0) + 2.0 / 255.0)


def light_weights(s: np.ndarray) -> np.ndarray:
    """Harmonic coefficients of a unit distant light towards s: g(n . s) = Y(n) @ w."""
    return LAMBERT_BAND * sh_basis(s)


def rank1_from_sums(S1, Sg, Sgg, q0, q1):
    """Shared-profile fit from weighted sums, vectorised over leading axes.

    Minimises ``sum_p w_p sum_c (I_pc - rho_c (a + g_p))^2`` over a >= 0 and rho (C,): one
    shading profile ``a + g`` for every channel, a magnitude per channel. Inputs: ``S1 = sum
    w``, ``Sg = sum w g``, ``Sgg = sum w g^2`` (...), ``q0 = sum w I`` and ``q1 = sum w g I``
    (..., C). The best (a, 1) is the top generalised eigenvector of (Q Q^T, [[S1, Sg], [Sg,
    Sgg]]) with Q = [q0; q1]. Returns (u, v) = (rho a, rho), each (..., C).
    """
    A00 = (q0 * q0).sum(-1)
    A01 = (q0 * q1).sum(-1)
    A11 = (q1 * q1).sum(-1)
    det = np.maximum(S1 * Sgg - Sg * Sg, 1e-18)
    # M = B^-1 A for B = [[S1, Sg], [Sg, Sgg]].
    m00 = (Sgg * A00 - Sg * A01) / det
    m01 = (Sgg * A01 - Sg * A11) / det
    m10 = (S1 * A01 - Sg * A00) / det
    m11 = (S1 * A11 - Sg * A01) / det
    tr, dt = m00 + m11, m00 * m11 - m01 * m10
    lam = 0.5 * (tr + np.sqrt(np.maximum(tr * tr - 4 * dt, 0.0)))
    # Eigenvector (w0, w1) with h = w0 + w1 g; pick the better-conditioned formula.
    first = np.abs(m01) + np.abs(lam - m00) >= np.abs(lam - m11) + np.abs(m10)
    e0, e1 = np.where(first, m01, lam - m11), np.where(first, lam - m00, m10)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = e0 / e1
    a = np.where(np.isfinite(a) & (a > 0), a, 0.0)
    hh = S1 * a * a + 2 * a * Sg + Sgg  # sum w h^2
    rho = (a[..., None] * q0 + q1) / np.maximum(hh, 1e-18)[..., None]
    return rho * a[..., None], rho


def linear_fit(g: np.ndarray, I: np.ndarray, w: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Shared-profile fit ``I_c = rho_c (a + g)`` for kernel values g (M,); returns
    (u, v) = (rho a, rho), (C,) each (``rank1_from_sums``)."""
    if w is None:
        w = np.ones_like(g)
    return rank1_from_sums(w.sum(), w @ g, w @ (g * g), w @ I, (w * g) @ I)


def _dir_from_angles(p: np.ndarray) -> np.ndarray:
    th, ph = p
    return np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])


_GRID = fibonacci_sphere(64)


def grid_start(
    B: np.ndarray,
    I: np.ndarray,
    keep_frac: float = 0.5,
    c_steps: int = 2,
    up: np.ndarray | None = None,
    min_up: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-trimmed-squares start over a sphere of directions: for each grid direction fit
    (u, v) on the ``keep_frac`` best-fitting pixels (a few concentration steps), score the
    mean squared residual of those pixels, and return the best direction with its (u, v).
    A coherent cast shadow, highlight or second paint colour over up to ~half the body cannot pull it, unlike
    a plain least-squares start. Unphysical directions are skipped (see below).
    """
    W = LAMBERT_BAND[:, None] * sh_basis(_GRID).T  # (9, D)
    G = B @ W  # (M, D)
    M, D = G.shape
    h = max(MIN_BODY_PIXELS, int(keep_frac * M))
    w = np.ones((M, D))
    for _ in range(c_steps + 1):
        wG = w * G
        u, v = rank1_from_sums(w.sum(0), wG.sum(0), (wG * G).sum(0), w.T @ I, wG.T @ I)  # (D, C)
        r2 = ((I[:, None, :] - u[None] - G[:, :, None] * v[None]) ** 2).sum(-1)  # (M, D)
        thr = np.partition(r2, h - 1, axis=0)[h - 1]
        w = (r2 <= thr).astype(np.float64)
    score = (r2 * w).sum(0) / w.sum(0)
    # Physical starts only: positive albedo, non-negative ambient, and a light that reaches a
    # fair share of the body (a light from behind makes g nearly flat and its quadratic part
    # can then mimic anything).
    lit_frac = ((B[:, [3, 1, 2]] / (FIRST_ORDER_TO_RHO_S / 2.0)) @ _GRID.T > 0.1).mean(0)
    bad = (v <= 0).any(axis=1) | (u < -0.02 * I.mean(0)[None]).any(axis=1) | (lit_frac < 0.25)
    if up is not None:
        bad |= _GRID @ up < min_up
    score[bad] = np.inf
    if not np.isfinite(score).any():
        d = np.array([0.0, -0.5, -0.85]) if up is None else np.asarray(up, dtype=np.float64) - [0.0, 0.0, 0.5]
        return d / np.linalg.norm(d), np.zeros(I.shape[1]), np.full(I.shape[1], 1e-4)
    j = int(np.argmin(score))
    return _GRID[j], u[j], v[j]


def _penalty_of(u, v, n: int, mean_c: np.ndarray, s=None, up=None, min_up: float = 0.0) -> np.ndarray:
    """Extra residuals that keep the direction searches physical: a positive albedo slope,
    a non-negative ambient (a light from behind makes g nearly flat, and its quadratic
    part with a negative slope can then mimic a second paint colour) and, given the
    vehicle's ``up``, a light no lower than ``min_up`` (see ``estimate_albedo``); from the
    sample count ``n`` and the per-channel mean intensity ``mean_c`` (C,)."""
    m = math.sqrt(n) * 10.0
    floor = 0.02 * np.maximum(mean_c, 1e-3)
    extra = [np.maximum(0.0, floor - v), np.maximum(0.0, -u - floor)]
    if up is not None and s is not None:
        extra.append([max(0.0, min_up - float(s @ up)) * max(float(mean_c.mean()), 1e-3)])
    return m * np.concatenate(extra)


class _Compressed:
    """A weighted body sample set reduced to its sufficient statistics for the direction search.

    Every model ``I_pc ~ u_c + v_c g_p`` with ``g = B @ light_weights(s)`` lies in the span of
    ``A = [1, B]`` (M, 10). With ``sqrt(w) A = Q R`` (reduced QR), the weighted residual norm is
    ``||(1 - Q Q^T) sqrt(w) I||^2 + ||z - R beta||^2`` with ``z = Q^T sqrt(w) I`` (10, C) and
    ``beta = (u; v light_weights(s))``: the first part does not depend on the parameters, so
    least squares on the (10 C) residual ``z - R beta`` takes the same steps as on all M C
    residuals, at a cost independent of M (2,000 body samples: about 6x faster here).
    """

    def __init__(self, B: np.ndarray, I: np.ndarray, w: np.ndarray | None = None) -> None:
        M = len(B)
        w = np.ones(M) if w is None else np.asarray(w, dtype=np.float64)
        sw = np.sqrt(w)[:, None]
        Q, self.R = np.linalg.qr(sw * np.concatenate([np.ones((M, 1)), B], axis=1))
        self.z = Q.T @ (sw * I)
        self.S1, self.bw, self.q0 = float(w.sum()), B.T @ w, w @ I
        self.BB, self.BI = (B * w[:, None]).T @ B, (B * w[:, None]).T @ I
        self.n, self.mean_c = M, I.mean(0)

    def residual(self, p: np.ndarray, up: np.ndarray | None, min_up: float) -> np.ndarray:
        d = _dir_from_angles(p)
        lw = light_weights(d)
        u, v = rank1_from_sums(self.S1, float(self.bw @ lw), float(lw @ self.BB @ lw), self.q0, lw @ self.BI)
        beta = np.concatenate([u[None], lw[:, None] * v[None]], axis=0)  # (10, C)
        return np.concatenate([(self.z - self.R @ beta).ravel(), _penalty_of(u, v, self.n, self.mean_c, d, up, min_up)])


def _angles(s: np.ndarray) -> np.ndarray:
    return np.array([np.arccos(np.clip(s[2], -1, 1)), np.arctan2(s[1], s[0])])


def robust_refine(
    B: np.ndarray,
    I: np.ndarray,
    s: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    scale: np.ndarray,
    n_iter: int = 5,
    up: np.ndarray | None = None,
    min_up: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cauchy M-estimate of (s, u, v) by iteratively reweighted least squares from a start:
    gross outliers get almost no weight, so the direction settles on the majority of the
    body before the trimming rounds."""
    from scipy.optimize import least_squares

    sc = np.asarray(scale, dtype=np.float64)
    for _ in range(n_iter):
        r = (I - u[None] - (B @ light_weights(s))[:, None] * v[None]) / (2.0 * sc[None])
        w = 1.0 / (1.0 + (r * r).sum(1))
        comp = _Compressed(B, I, w)
        p = least_squares(
            comp.residual, _angles(s), args=(up, min_up), method="lm", xtol=1e-8, ftol=1e-8, max_nfev=60
        ).x
        s = _dir_from_angles(p)
        u, v = linear_fit(B @ light_weights(s), I, w)
    return s, u, v


def fit_direction(
    B: np.ndarray, I: np.ndarray, starts: list[np.ndarray], up: np.ndarray | None = None, min_up: float = 0.0
) -> np.ndarray:
    """Direction s minimising the variable-projection residual of ``linear_fit``."""
    from scipy.optimize import least_squares

    comp = _Compressed(B, I)
    best = None
    for s in starts:
        s = s / max(np.linalg.norm(s), 1e-12)
        r = least_squares(comp.residual, _angles(s), args=(up, min_up), method="lm", xtol=1e-9, ftol=1e-9, max_nfev=100)
        if best is None or r.cost < best.cost:
            best = r
    return _dir_from_angles(best.x)
