"""Uniform albedo of the vehicle body (Hou et al. Eqs. 1.3-1.5), robust to shadows and highlights.

Model. Hou et al. write a body pixel as ``I = rho max(0, n . s)`` (Eq. 1.3), solve
``N (rho s) = I`` over the lit pixels by least squares (Eq. 1.4) and take ``rho = |rho s|``
(Eq. 1.5). Our images follow the contract's model ``I = rho * sum_k l_k Y_k(n)`` (engine.core.sh),
whose distant light is the order-2 harmonic approximation of the clamped cosine, so we fit the
same "one distant light plus ambient" model with that kernel, per channel c:

    I_c(n) = rho_c * (a + g(n . s)),   g(x) = 0.09375 + 0.5 x + 0.46875 x^2

(``g`` is ``shading`` of ``sh_from_light(s, 1, 0)``; ``a`` >= 0 is the paper's optional
ambient column, as a ratio to the distant light shared by all channels). For a fixed unit
direction s the best (a, rho) is a closed-form rank-one fit (one shading profile ``a + g``,
a magnitude per channel: ``rank1_from_sums``), so s is found by a small Gauss-Newton search
over the direction (variable projection) started from the best of 64 directions on a sphere
by least trimmed squares. Why not the plain ``N (rho s)`` fit: it is biased by a few percent
by the kernel mismatch; why not the 9-term fit alone: its split between bands is
ill-conditioned over the one-sided normals a camera sees (errors of 10 % from 1 % of noise);
why one profile for all channels: a channel whose shading is flat (a saturated or
gamma-compressed red, a clear-coat reflecting grey sky in green and blue) would otherwise get
its albedo from a tiny, noisy slope - the per-channel light colour still goes into Eq. 1.6.

Normalisation (the inherent albedo/intensity ambiguity). One image cannot tell a bright car
in dim light from a dark car in bright light, so we fix ``|s| = 1`` per channel, where ``s``
is the distant light of ``sh_from_light`` with intensity 1 (its colour, when the light is
coloured, lands in rho: with per-channel intensities k_c the fit gives rho_c ~ albedo_c k_c).
Worked number: a body of albedo 0.6 rendered with ``sh_from_light(d, 1.0, 0.3)`` gives
``rho = 0.6`` (ambient does not enter); with intensity 0.5 it gives ``rho = 0.3``. The light
colour is folded into ``rho`` the same way (a white car under yellow sun reads yellow).

Robustness (iterative trimming, ``n_rounds``): after each round, drop pixels whose residual
exceeds ``k_bright`` (highlights: bright) or ``k_dark`` (cast shadows, dirt: dark) robust
sigmas (1.4826 * MAD, floored at 1 % of the median intensity), and the brightest
``bright_tail`` of the well-lit pixels relative to the model (specular cores the MAD rule can
miss). Attached shadows: the paper keeps only ``n . s > 0``; that is ``min_cos=0`` here. The
default (-1) keeps them, because the order-2 kernel models them (g is ~0.06-0.09 there, an
ambient-like offset that also absorbs a real image's flat shadow) and they pin the ambient
term: without them a light from the side leaves a one-sided set whose fit moved by 2-4 % under
0.3 % noise in our round trips; the residual trimming still drops shadow pixels that do not fit.
The first inlier set comes from a least-trimmed-squares start over a sphere of directions and
a Cauchy M-estimate, so coherent cast shadows over up to ~20-25 % of the body are rejected.
Pixels within 1 px of silhouettes, creases and part boundaries (renderer ``edges``) are left
out from the start: resampling and small pose errors mix them with their neighbours.

Degenerate solutions (two-tone bodies, half-shadowed bodies). A yellow body with a black
roof is explained exactly by a light from below (g(-1) / g(1) = 1 / 17 is the roof-to-body
ratio), which read albedo 5-10x too bright and a lighting with sh0 far negative. Three guards:
the light stays above the vehicle's horizon when its ``up`` is known (``fit_image`` passes
``pose.R[:, 2]``); a body showing two hues is fitted on its dominant tone only
(``dominant_tone``: chromaticity clusters, shading-free, only when the second tone is
dark); and a fit whose image-to-model ratio is bimodal (a cast shadow over ~40-50 % of the
body) is refitted on the bright mode.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np

from engine.core.errors import InputError
from engine.core.mesh import PART_BODY
from engine.core.sh import sh_basis
from engine.render.renderer import RenderOutput

from .light_model import (
    FIRST_ORDER_TO_RHO_S,
    MIN_BODY_PIXELS,
    fit_direction,
    grid_start,
    light_weights,
    linear_fit,
    robust_refine,
    robust_sigma,
)
from .paint_tones import bright_cluster, dominant_tone

SATURATED = 0.995  # clipped pixels say nothing about albedo
MIN_LIGHT_UP = -0.1  # lowest light allowed when the vehicle's up is known (s . up, ~6 deg below horizon)


@dataclass(frozen=True)
class AlbedoSettings:
    """The robust albedo fit's tuning (``estimate_albedo``; module docstring for each rule):
    ``n_rounds`` trimming rounds, residuals above ``k_bright`` / below ``-k_dark`` robust sigmas
    dropped, ``min_cos`` the lowest n . s kept (-1: attached shadows kept), ``bright_tail`` the
    brightest share of lit pixels dropped, ``max_search_pixels`` samples for the direction
    search, ``min_up`` the lowest light when the vehicle's up is known, ``two_tone`` fit a
    two-hue body on its dominant tone, ``bimodal`` refit a half-shadowed body on its bright
    mode. The defaults are the measured ones every fit uses."""

    n_rounds: int = 4
    k_bright: float = 2.5
    k_dark: float = 3.0
    min_cos: float = -1.0
    bright_tail: float = 0.02
    max_search_pixels: int = 2000
    min_up: float = MIN_LIGHT_UP
    two_tone: bool = True
    bimodal: bool = True


DEFAULT_ALBEDO = AlbedoSettings()


@dataclass
class AlbedoEstimate:
    """Result of ``estimate_albedo`` over M body samples and C channels.

    ``albedo`` (C,) under the |s| = 1 convention; ``light_dir`` (3,) unit camera-frame vector
    towards the distant light; ``ambient`` (C,) the ambient term ``a_c`` (in units of the
    light, so the pixel is ``rho (a + g)``); ``inliers`` (M,) the samples kept after
    trimming (reused by the lighting fit); ``rho_s`` (C, 3) = albedo * light_dir (Eq. 1.4).
    """

    albedo: np.ndarray
    light_dir: np.ndarray
    ambient: np.ndarray
    inliers: np.ndarray
    rho_s: np.ndarray
    rms_residual: float = 0.0

    def prior_sh(self) -> np.ndarray:
        """(C, 9) the fitted ambient + distant light as harmonic coefficients (|s| = 1 units),
        ``sh_from_light(s, 1, a)`` whose shading is ``a + g(n . s)``: the lighting's safe
        fallback (engine.photometry.lighting)."""
        from engine.core.sh import sh_from_light

        # Ambient clipped to [0, 3] lights: a channel near the albedo floor has a runaway ratio.
        return sh_from_light(self.light_dir, 1.0, np.clip(self.ambient, 0.0, 3.0))

    @property
    def inlier_fraction(self) -> float:
        """The share of samples kept as inliers."""
        return float(self.inliers.mean()) if len(self.inliers) else 0.0


def interior_mask(gbuf: RenderOutput, part: int | None = PART_BODY, margin_px: int = 1) -> np.ndarray:
    """Pixels of ``part`` (None: any vehicle pixel) farther than ``margin_px`` from a renderer
    edge (margin 0: just off the edge pixels themselves)."""
    m = gbuf.mask if part is None else (gbuf.part == part)
    e = gbuf.edges
    if margin_px > 0:
        k = 2 * margin_px + 1
        e = cv2.dilate(e.astype(np.uint8), np.ones((k, k), np.uint8)).astype(bool)
    return m & ~e


def body_samples(
    image: np.ndarray, gbuf: RenderOutput, basis: np.ndarray | None = None, valid: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Values (M, C), harmonic basis rows (M, 9) and flat pixel indices (M,) of the visible
    body pixels off edges and not clipped (any channel >= 0.995 is dropped).

    ``basis`` (H*W, 9) replaces the basis of ``gbuf.normals`` (area-averaged basis images of a
    finer render); ``valid`` (H, W) bool further restricts the pixels."""
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[..., None]
    if img.shape[:2] != gbuf.tri.shape:
        raise ValueError(f"image {img.shape[:2]} and G-buffer {gbuf.tri.shape} differ in size")
    sel = interior_mask(gbuf)
    if valid is not None:
        sel = sel & valid
    sel = sel.reshape(-1)
    vals = img.reshape(-1, img.shape[2])
    sel &= (vals < SATURATED).all(axis=1)
    idx = np.flatnonzero(sel)
    if basis is None:
        B = sh_basis(gbuf.normals.reshape(-1, 3)[idx].astype(np.float64))
    else:
        B = np.asarray(basis, dtype=np.float64)[idx]
    return vals[idx].astype(np.float64), B, idx


def as_basis(normals_or_basis: np.ndarray) -> np.ndarray:
    """(M, 3) unit normals -> their harmonic basis (M, 9); (M, 9) is taken as a basis already
    (e.g. basis images area-averaged to a lower resolution, which stay exact: shading is
    linear in the basis)."""
    a = np.asarray(normals_or_basis, dtype=np.float64)
    return a if a.shape[-1] == 9 else sh_basis(a.reshape(-1, 3))


def estimate_albedo(
    values: np.ndarray,
    normals: np.ndarray,
    *,
    up: np.ndarray | None = None,
    settings: AlbedoSettings = DEFAULT_ALBEDO,
    up_hard: bool = False,
) -> AlbedoEstimate:
    """Robust uniform albedo from body samples: values (M, C) and unit normals (M, 3) or
    their harmonic basis (M, 9), tuned by ``settings`` (``AlbedoSettings``). The direction
    search uses at most ``max_search_pixels`` (a fixed-seed subset; the linear fits use every
    sample).

    ``up`` (3,): the vehicle's +z axis in the camera frame (``pose.R[:, 2]``). Given, a light
    from below (``s . up < min_up``, default -0.1, 6 deg under the horizon) is replaced by
    the best light held above when that explains the data about as well (85 % of the
    inliers, 1.5x the residual): sun, sky and tunnel lamps light a vehicle from above, and
    a one-hue two-tone body (NIR) is otherwise fitted by a light from below - the kernel's
    g(-1) / g(1) = 1 / 17 mimics a black roof on a yellow body. ``up_hard``: always hold it.

    ``two_tone``: first keep only the dominant paint of a body that shows two hues
    (``dominant_tone``); the other tone is left out of ``inliers``. ``bimodal``: when the
    final image-to-model ratio splits into a bright and a dark mode (a cast shadow over
    ~half the body), refit on the bright one (``bright_cluster``).

    Raises InputError when fewer than ``MIN_BODY_PIXELS`` usable samples remain.
    """
    n_rounds, k_bright, k_dark = settings.n_rounds, settings.k_bright, settings.k_dark
    min_cos, bright_tail, min_up = settings.min_cos, settings.bright_tail, settings.min_up
    max_search_pixels = settings.max_search_pixels
    I = np.asarray(values, dtype=np.float64)
    if I.ndim == 1:
        I = I[:, None]
    B = as_basis(normals)
    M, C = I.shape
    if M < MIN_BODY_PIXELS:
        raise InputError(
            f"only {M} vehicle body pixels are visible; at least {MIN_BODY_PIXELS} are needed "
            "to estimate albedo (is the vehicle inside the image?)"
        )
    if up is not None and not up_hard:
        # Prefer a light above the horizon only where the data hardly tell: fit freely, and
        # refit with the light held above only when the free one comes from below.
        u_ = np.asarray(up, dtype=np.float64).reshape(3)
        u_ = u_ / max(np.linalg.norm(u_), 1e-12)
        free = estimate_albedo(I, B, settings=settings)
        if free.light_dir @ u_ >= min_up:
            return free
        held = estimate_albedo(I, B, up=u_, settings=settings, up_hard=True)
        as_good = (
            held.inlier_fraction >= 0.85 * free.inlier_fraction
            and held.rms_residual <= 1.5 * free.rms_residual + 1.0 / 255.0
        )
        return held if as_good else free
    if settings.two_tone:
        tone = dominant_tone(I)
        if not tone.all():
            return _refit_subset(I, B, tone, up, settings)
    # Mean normal per sample from the first-order block (exact for unit normals).
    nrm = B[:, [3, 1, 2]] / (FIRST_ORDER_TO_RHO_S / 2.0)
    rng = np.random.default_rng(0)
    sub = np.sort(rng.permutation(M)[:max_search_pixels]) if M > max_search_pixels else np.arange(M)
    # Start: least trimmed squares over a sphere of directions; its residuals give the
    # first inlier set, so the least-squares refinements never see gross outliers.
    if up is not None:
        up = np.asarray(up, dtype=np.float64).reshape(3)
        up = up / max(np.linalg.norm(up), 1e-12)
    s, u, v = grid_start(B[sub[:400]], I[sub[:400]], up=up, min_up=min_up)
    r0 = I[sub[:800]] - u[None] - (B[sub[:800]] @ light_weights(s))[:, None] * v[None]
    # Scale from the better-fitting half only: with two paint colours of similar extent the
    # MAD of all residuals would span both and let the refinement blend them.
    half = (r0**2).sum(1) <= np.median((r0**2).sum(1))
    s, u, v = robust_refine(B[sub[:800]], I[sub[:800]], s, u, v, robust_sigma(r0[half], I[sub]), up=up, min_up=min_up)
    keep = np.ones(M, bool)
    for rnd in range(n_rounds + 1):
        if rnd > 0:
            ks = sub[keep[sub]]
            s = fit_direction(B[ks], I[ks], [s], up, min_up)
        g = B @ light_weights(s)
        if rnd > 0:
            u, v = linear_fit(g[keep], I[keep])
        pred = u[None] + g[:, None] * v[None]
        r = I - pred
        # MAD over the search subset: as good a scale as over all samples, a fraction of the cost.
        ks = sub if rnd == 0 else sub[keep[sub]]
        sig = robust_sigma(r[ks], I[sub])
        x = nrm @ s
        new = ((r <= k_bright * sig) & (r >= -k_dark * sig)).all(axis=1) & (x > min_cos)
        lit = new & (x > 0.5)
        if bright_tail > 0 and lit.sum() > 50:
            ratio = I[lit].sum(1) / np.maximum(pred[lit].sum(1), 1e-6)
            drop = np.flatnonzero(lit)[ratio > np.quantile(ratio, 1.0 - bright_tail)]
            new[drop] = False
        if new.sum() < MIN_BODY_PIXELS or np.array_equal(new, keep):
            break
        keep = new
    ks = sub[keep[sub]]
    if len(ks) >= MIN_BODY_PIXELS:
        s = fit_direction(B[ks], I[ks], [s], up, min_up)
    g = B @ light_weights(s)
    u, v = linear_fit(g[keep], I[keep])
    low = v < 1e-4
    if low.any():
        # A non-positive slope in one channel (its signal drowned in noise): that channel's
        # magnitude on the shared profile, clipped non-negative, instead of the 1e-4 floor
        # that made the lighting fit divide by ~0 (sh0 in the thousands).
        h = np.maximum(u[~low].sum() / max(v[~low].sum(), 1e-12) if (~low).any() else 0.0, 0.0) + g[keep]
        h = np.maximum(h, 0.0)
        proj = (h @ I[keep]) / max(float(h @ h), 1e-12)
        v = np.where(low, np.maximum(proj, 1e-4), v)
        u = np.where(low, 0.0, u)
    rho = np.maximum(v, 1e-4)  # rho_c (intensity 1)
    res = I[keep] - u[None] - g[keep][:, None] * v[None]
    est = AlbedoEstimate(
        albedo=rho,
        light_dir=s,
        ambient=u / rho,
        inliers=keep,
        rho_s=rho[:, None] * s[None],
        rms_residual=float(np.sqrt((res**2).mean())),
    )
    if settings.bimodal:
        bright = bright_cluster(I, u[None] + g[:, None] * v[None])
        if bright is not None:
            return _refit_subset(I, B, bright, up, replace(settings, bimodal=False))
    return est


def _refit_subset(I: np.ndarray, B: np.ndarray, subset: np.ndarray, up, settings: AlbedoSettings) -> AlbedoEstimate:
    """Fit only the samples in boolean ``subset`` (one paint tone, the sunlit mode) and express
    the inliers over all samples again. The light stays held above the horizon if ``up`` is
    given, and the subset is not split a second time."""
    est = estimate_albedo(I[subset], B[subset], up=up, settings=replace(settings, two_tone=False), up_hard=True)
    inl = np.zeros(len(I), bool)
    inl[np.flatnonzero(subset)[est.inliers]] = True
    est.inliers = inl
    return est


def estimate_albedo_from_render(
    image: np.ndarray,
    gbuf: RenderOutput,
    basis: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    max_pixels: int = 10000,
    up: np.ndarray | None = None,
    settings: AlbedoSettings = DEFAULT_ALBEDO,
) -> tuple[AlbedoEstimate, np.ndarray, np.ndarray, np.ndarray]:
    """``estimate_albedo`` over the body pixels of ``image`` seen through ``gbuf``.

    Returns (estimate, values, basis rows, flat pixel indices) so the lighting fit can reuse
    them (``basis``/``valid`` as in ``body_samples``). Above ``max_pixels`` body samples a
    fixed-seed random subset is used (the fit's accuracy is flat well below that).
    """
    vals, B, idx = body_samples(image, gbuf, basis, valid)
    if len(idx) > max_pixels:
        pick = np.sort(np.random.default_rng(0).permutation(len(idx))[:max_pixels])
        vals, B, idx = vals[pick], B[pick], idx[pick]
    return estimate_albedo(vals, B, up=up, settings=settings), vals, B, idx
