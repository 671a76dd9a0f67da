"""One template stretched, part by part, onto one crop's edges with the pose held (``shape``'s worker).

The deformation (vehicle frame of engine.core.camera: metres, +x forward, +y left, +z up,
origin on the ground under the centre) is piecewise linear and keeps the triangles:

* along x, three pieces split at the template's windscreen base ``x_f`` and rear-window base
  ``x_r`` (the window part's x extent): the front end (bonnet) by ``s_f``, the cabin by
  ``s_c`` about its middle, the rear end (boot) by ``s_r``;
* across, y by ``s_y``;
* up, split at the beltline ``z_b`` (the window part's lowest z): the body below by ``s_lo``,
  the greenhouse above by ``s_hi``; the ground (z = 0) stays on the ground.

With the pose held but for a small correction, the eleven unknowns ``theta = (ln s_f, ln s_c,
ln s_r, ln s_y, ln s_lo, ln s_hi, w_x, w_y, w_z, du, dv)`` (``w`` a rotation in radians about
the vehicle's centre, camera frame; ``du, dv`` an image shift in crop pixels) are fitted by
Levenberg-Marquardt to the robust chamfer of engine.pose.chamfer: model -> image distances read
from the crop's oriented distance transforms (bilinear, with their gradients), and image ->
model distances of the crop's edge pixels inside the projected box (grown by ``GROW``) to the
nearest projected model point, weighted 0.7 / 0.3 as there, both truncated at ``tau`` (6 % of
the box). Three passes: truncated at ``WIDE`` x tau (a 20 % stretch moves an end past tau),
then twice at tau, each time with the points the *stretched* template shows (its silhouette
and depth test, engine.evidence.shape_parts.visible_stretched). The crop's edges of the road
around the vehicle (its cast shadow, lane markings: ``off_the_ground``) are left out, and a
model point off the crop (the crop is the template's box plus 8 %) costs ``OUTSIDE_COST`` x tau
without a gradient. The prior (``_prior``): each ln s sd ``PRIOR_SIGMA``, bonnet and boot
within ``SPLIT_SIGMA`` of the cabin's stretch, the rotation ``ROTATION_SIGMA``, the shift
``SHIFT_SIGMA`` of the box. A uniform scale of every piece is the unknown distance (one pinhole
image has no absolute size): only ratios of the stretched lengths are read
(``engine.evidence.shape``), and their variances come from the inverse of the normal matrix (a
view that cannot see a length says so).

Measured (tests/engine/evidence/test_shape.py): a sedan rendered 1.12 x 1.0 x 0.92 times the
template at the true pose reads ln(L/H) and ln(W/H) within 0.06 of the truth (0.197, 0.083);
a 20 % stretch is under-read by 1-5 % (the prior and the template's own edges).

Worked number: the sedan template (4.708 x 1.80 x 1.45 m, beltline at z_b = 0.906 m, cabin
x_r = -1.68 .. x_f = 1.35 m) stretched by s_c = 1.1 and s_hi = 0.9, the rest 1: its cabin is
3.03 x 1.1 = 3.33 m long, its length 5.01 m, its height 0.906 + 0.9 x 0.544 = 1.396 m, so
length / height 3.59 (the template's 3.25).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template
from engine.pose.chamfer import M2I_WEIGHT
from engine.pose.edges import EdgeMap, edge_map
from engine.pose.model_edges import model_edges, project_points

from .shape_parts import Landmarks, deform, landmarks, off_the_ground, rodrigues, turned, visible_stretched

N_PARAMS = 11  # ln s_f, ln s_c, ln s_r, ln s_y, ln s_lo, ln s_hi, three small rotations (rad), du, dv
PRIOR_SIGMA = 0.25  # prior sd of each ln stretch about their mean (a proportion 1.28x the template's is one sd)
SCALE_SIGMA = 1.0  # prior sd of the mean ln stretch (the distance: all but free)
ROTATION_SIGMA = 0.06  # prior sd (rad, ~3.4 deg) of the rotation correction about the vehicle's centre
TAU_FRAC = 0.06  # truncation as a fraction of the projected box's long side (engine.pose.work_frame)
ITERATIONS = 6  # per pass (two passes)
MAX_IMAGE_POINTS = 400  # image edge pixels kept for the image -> model term
CORRELATED = 3.0  # neighbouring edge points are not independent: each counts as 1/3
SPLIT_SIGMA = 0.05  # prior sd of ln(front or rear stretch / cabin stretch)
SHIFT_SIGMA = 0.01  # prior sd of the image shift, a share of the projected box's long side (2 px at 200 px)
OUTSIDE_COST = 0.5  # a model point off the crop costs half the truncation
WIDE = 3.0  # the first pass truncates at WIDE x tau
PASSES = (WIDE, 1.0, 1.0)  # truncation of each pass, in units of tau
GROW = 0.15  # the image -> model term reads image edges in the projected box grown by this share a side


def _project_jac(Xd: np.ndarray, Jd: np.ndarray, pose: Pose, K: Intrinsics, rot: np.ndarray, shift: np.ndarray, c):
    """uv (N, 2) of the deformed points, turned by ``rot`` (camera frame, about the camera
    point ``c``), and duv/dtheta (N, 2, N_PARAMS)."""
    Rd = rodrigues(rot)
    Y = Xd @ pose.R.T + pose.t - c  # about the vehicle's centre
    Xc = Y @ Rd.T + c
    Z = np.maximum(Xc[:, 2], 1e-6)
    uv = np.stack([K.fx * Xc[:, 0] / Z + K.cx + shift[0], K.fy * Xc[:, 1] / Z + K.cy + shift[1]], axis=1)
    P = np.zeros((len(Xd), 2, 3))
    P[:, 0, 0], P[:, 0, 2] = K.fx / Z, -K.fx * Xc[:, 0] / Z**2
    P[:, 1, 1], P[:, 1, 2] = K.fy / Z, -K.fy * Xc[:, 1] / Z**2
    J = np.zeros((len(Xd), 2, N_PARAMS))
    J[:, :, :6] = np.einsum("nij,jk,nkl->nil", P, Rd @ pose.R, Jd)
    Z3 = Y @ Rd.T  # d(Xc)/d(omega) = -[Z3]x (a small extra turn on top of Rd)
    S = np.zeros((len(Xd), 3, 3))
    S[:, 0, 1], S[:, 0, 2], S[:, 1, 2] = Z3[:, 2], -Z3[:, 1], Z3[:, 0]
    S[:, 1, 0], S[:, 2, 0], S[:, 2, 1] = -Z3[:, 2], Z3[:, 1], -Z3[:, 0]
    J[:, :, 6:9] = np.einsum("nij,njk->nik", P, S)
    J[:, 0, 9] = 1.0
    J[:, 1, 10] = 1.0
    return uv, J


class _Field:
    """The oriented distance maps of an edge map with their gradients, read bilinearly."""

    def __init__(self, em: EdgeMap, tau: float) -> None:
        self.tau = tau
        self.d = np.minimum(em.odt, tau).astype(np.float64)
        self.gy, self.gx = np.gradient(self.d, axis=(1, 2))
        self.B, self.H, self.W = self.d.shape

    def read(self, uv: np.ndarray, bins: np.ndarray):
        """(distance, d/du, d/dv) at uv (N, 2) in the maps of ``bins``; OUTSIDE_COST x tau and
        no gradient off the crop (the crop is the template's box plus 8 %: a longer vehicle's
        ends may lie past it)."""
        u, v = uv[:, 0], uv[:, 1]
        inside = (u >= 0) & (u <= self.W - 1) & (v >= 0) & (v <= self.H - 1)
        uc, vc = np.clip(u, 0, self.W - 1.001), np.clip(v, 0, self.H - 1.001)
        u0, v0 = uc.astype(np.int64), vc.astype(np.int64)
        a, b = uc - u0, vc - v0
        out = []
        for f in (self.d, self.gx, self.gy):
            q = (
                f[bins, v0, u0] * (1 - a) * (1 - b)
                + f[bins, v0, u0 + 1] * a * (1 - b)
                + f[bins, v0 + 1, u0] * (1 - a) * b
                + f[bins, v0 + 1, u0 + 1] * a * b
            )
            out.append(q)
        d, gx, gy = out
        # Off the crop nothing is observed: such a point costs OUTSIDE_COST (a share of tau)
        # whatever its place, neither the truncation (which would pull the ends in) nor 0.
        d = np.where(inside, d, OUTSIDE_COST * self.tau)
        gx, gy = np.where(inside, gx, 0.0), np.where(inside, gy, 0.0)
        return d, gx, gy


@dataclass
class StretchFit:
    """One template's stretch fitted on one crop: the ln stretches ``theta[:6]`` and their
    covariance (6, 6), the robust chamfer (crop px) before and after, points used."""

    template_id: str
    landmarks: Landmarks
    theta: np.ndarray
    cov: np.ndarray
    cost_before: float
    cost_after: float
    n_model: int
    n_image: int
    azimuth_deg: float
    elevation_deg: float

    def measure(self) -> dict[str, float]:
        """The stretched lengths (``Landmarks.measure``)."""
        return self.landmarks.measure(np.exp(self.theta[:6]))


class _Problem:
    """The chamfer of the stretched model points against one crop, with its Gauss-Newton
    normal matrix (module docstring): ``evaluate(theta, field, jac)``."""

    def __init__(self, X, lm, pose, K, bins, img_pts, centre) -> None:
        self.X, self.lm, self.pose, self.K, self.bins = X, lm, pose, K, bins
        self.img_pts, self.centre = img_pts, centre

    def evaluate(self, th: np.ndarray, field_: _Field, jac: bool):
        """(cost in mean squared px, robust chamfer px, normal matrix, gradient, (model, image) points)."""
        tau = field_.tau
        Xd, Jd = deform(self.X, self.lm, th)
        uv, J = _project_jac(Xd, Jd, self.pose, self.K, th[6:9], th[9:], self.centre)
        d, gx, gy = field_.read(uv, self.bins)
        lo, hi = uv.min(0) - GROW * np.ptp(uv, 0), uv.max(0) + GROW * np.ptp(uv, 0)
        P = self.img_pts[np.all((self.img_pts >= lo) & (self.img_pts <= hi), axis=1)]
        if len(P) > MAX_IMAGE_POINTS:
            P = P[np.linspace(0, len(P) - 1, MAX_IMAGE_POINTS).round().astype(np.int64)]
        dist, near = cKDTree(uv).query(P) if len(P) else (np.zeros(0), np.zeros(0, np.int64))
        wm, wi = M2I_WEIGHT / max(len(d), 1), (1.0 - M2I_WEIGHT) / max(len(P), 1)
        dm, di = np.minimum(d, tau), np.minimum(dist, tau)
        cost = wm * np.sum(dm**2) + wi * np.sum(di**2)
        robust = M2I_WEIGHT * dm.mean() + (1 - M2I_WEIGHT) * (di.mean() if len(P) else tau)
        if not jac:
            return cost, robust, None, None, (len(d), len(P))
        m_ok, i_ok = (d < tau) & ((gx != 0) | (gy != 0) | (d < OUTSIDE_COST * tau)), dist < tau
        Jm = (gx[:, None] * J[:, 0, :] + gy[:, None] * J[:, 1, :])[m_ok]
        e = (P - uv[near])[i_ok]
        Ji = -J[near[i_ok]]  # (n, 2, N_PARAMS)
        A = wm * Jm.T @ Jm + wi * np.einsum("nij,nik->jk", Ji, Ji)
        g = wm * Jm.T @ d[m_ok] + wi * np.einsum("nij,ni->j", Ji, e)
        return cost, robust, A, g, (len(d), len(P))


def _prior(span_px: float) -> np.ndarray:
    """The prior's precision matrix (N_PARAMS, N_PARAMS) on theta: the six ln stretches'
    deviations from their mean sd PRIOR_SIGMA (their common part is the unknown distance, held
    only by SCALE_SIGMA), the front and rear pieces' ln stretch within SPLIT_SIGMA of the
    cabin's (one crop rarely says where the bonnet ends), the rotations ROTATION_SIGMA, the
    shift SHIFT_SIGMA of the box's long side ``span_px``."""
    P = np.zeros((N_PARAMS, N_PARAMS))
    centre = np.eye(6) - np.full((6, 6), 1.0 / 6.0)
    P[:6, :6] = centre / PRIOR_SIGMA**2 + np.full((6, 6), 1.0 / 36.0) / SCALE_SIGMA**2
    P[6:9, 6:9] = np.eye(3) / ROTATION_SIGMA**2
    P[9:, 9:] = np.eye(2) / (SHIFT_SIGMA * span_px) ** 2
    for k in (0, 2):
        d = np.zeros(N_PARAMS)
        d[k], d[1] = 1.0, -1.0
        P += np.outer(d, d) / SPLIT_SIGMA**2
    return P


def _solve(problem: _Problem, field_: _Field, theta: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Levenberg-Marquardt on the cost plus the prior, from ``theta``; returns the last accepted theta.
    The cost is a mean of squared px, so the prior joins it in the same units: one residual
    sd ~ tau / 3 over the effective number of model points."""
    cost, _, A, g, counts = problem.evaluate(theta, field_, True)
    k = (field_.tau / 3.0) ** 2 / max(counts[0] / CORRELATED, 1.0)
    lam = 1e-3
    for _ in range(ITERATIONS):
        Ap, gp = A + prior * k, g + k * prior @ theta
        step = -np.linalg.solve(Ap + lam * np.diag(np.diag(Ap) + 1e-9), gp)
        trial = theta + step
        if problem.evaluate(trial, field_, False)[0] + k * trial @ prior @ trial < cost + k * theta @ prior @ theta:
            theta, lam = trial, max(lam / 3.0, 1e-6)
            cost, _, A, g, counts = problem.evaluate(theta, field_, True)
            if np.max(np.abs(step[:6])) < 1e-3:
                break
        else:
            lam *= 5.0
            if lam > 1e4:
                break
    return theta


def fit_stretch(
    crop: np.ndarray, K: Intrinsics, template: Template, pose: Pose, em: EdgeMap | None = None, theta0=None
) -> StretchFit:
    """Fit the part stretches of ``template`` at ``pose`` to ``crop`` (float (H, W, C), its
    camera ``K``); see the module docstring. ``em``: the crop's edge map when already made
    (it must be truncated at this crop's tau or more). Raises ValueError when no model edge
    of the template is seen inside the crop."""
    H, W = crop.shape[:2]
    Kc = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    lm = landmarks(template)
    theta = np.zeros(N_PARAMS) if theta0 is None else np.array(theta0, dtype=np.float64)
    me = model_edges(template.search)
    centre = pose.R @ np.array([0.5 * (lm.x_min + lm.x_max), 0.0, 0.5 * lm.z_max]) + pose.t
    idx, bins = visible_stretched(template, lm, theta, turned(pose, theta, centre), Kc)
    if len(idx) < 10:
        raise ValueError(f"template {template.id} shows {len(idx)} edge points in the crop")
    uv0, _ = project_points(deform(me.points[idx], lm, theta)[0], pose.R, pose.t, Kc)
    span = float(np.ptp(uv0, axis=0).max())
    tau = max(TAU_FRAC * span, 2.0)
    if em is None:
        em = edge_map(crop, truncate=WIDE * tau)
    em = off_the_ground(em, lm, pose, Kc)
    ys, xs = np.nonzero(em.edges)
    img_pts = np.stack([xs, ys], axis=1).astype(np.float64)
    prior = _prior(span)
    fine = _Field(em, tau)
    problem = _Problem(me.points[idx], lm, pose, Kc, bins, img_pts, centre)
    robust0 = problem.evaluate(theta, fine, False)[1]
    # Coarse to fine: a wide truncation first (a stretch of 20 % moves an end past tau), then
    # tau twice, the points seen and their orientations taken afresh from the stretched mesh.
    for i, t in enumerate(PASSES):
        if i:
            idx, bins = visible_stretched(template, lm, theta, turned(pose, theta, centre), Kc)
            if len(idx) < 10:
                break
            problem = _Problem(me.points[idx], lm, pose, Kc, bins, img_pts, centre)
        theta = _solve(problem, fine if t == 1.0 else _Field(em, t * tau), theta, prior)
    _, robust1, A, _, counts = problem.evaluate(theta, fine, True)
    sig2 = (tau / 3.0) ** 2
    n_eff = max(counts[0] / CORRELATED, 1.0)
    info = A * n_eff / sig2 + prior
    cov = np.linalg.inv(info + 1e-9 * np.eye(N_PARAMS))[:6, :6]
    C = pose.camera_center
    az = float(np.degrees(np.arctan2(C[1], C[0])) % 360.0)
    el = float(np.degrees(np.arctan2(C[2], np.hypot(C[0], C[1]))))
    return StretchFit(template.id, lm, theta, cov, float(robust0), float(robust1), counts[0], counts[1], az, el)
