"""engine.photometry.light_model: the compressed direction-search residual (same objective as
all pixels' residuals) and the direction search it drives, on samples with a known light."""

import numpy as np
import pytest

from engine.core.sh import sh_basis
from engine.photometry.light_model import (
    _angles,
    _Compressed,
    _dir_from_angles,
    _penalty_of,
    fit_direction,
    light_weights,
    linear_fit,
    robust_refine,
)


def _samples(n=1500, seed=0, s=(0.3, -0.6, -0.74), noise=0.01):
    rng = np.random.default_rng(seed)
    nrm = rng.normal(size=(n, 3))
    nrm /= np.linalg.norm(nrm, axis=1)[:, None]
    B = sh_basis(nrm)
    s = np.asarray(s) / np.linalg.norm(s)
    g = B @ light_weights(s)
    rho, a = np.array([0.6, 0.4, 0.2]), 0.3
    I = rho[None] * (a + g[:, None]) + noise * rng.normal(size=(n, 3))
    return B, I, s, rng


def _full_residual(B, I, w, p):
    d = _dir_from_angles(p)
    g = B @ light_weights(d)
    u, v = linear_fit(g, I, w)
    sw = np.sqrt(w)[:, None]
    return np.concatenate(
        [(sw * (I - u[None] - g[:, None] * v[None])).ravel(), _penalty_of(u, v, len(I), I.mean(0), d)]
    )


class TestCardinality:
    def test_residual_length_does_not_grow_with_the_samples(self):
        B, I, _, _ = _samples(n=3000)
        r = _Compressed(B, I).residual(np.array([1.0, 0.5]), None, 0.0)
        assert r.shape == (10 * 3 + 6,)


class TestFeature:
    @pytest.mark.parametrize("weighted", [False, True])
    def test_same_objective_up_to_a_constant(self, weighted):
        """||compressed||^2 - ||all pixels||^2 is one constant over directions: least squares
        takes the same steps on either."""
        B, I, _, rng = _samples()
        w = rng.uniform(0.1, 1.0, len(B)) if weighted else np.ones(len(B))
        comp = _Compressed(B, I, w if weighted else None)
        diffs = []
        for p in rng.uniform([0.2, -3.0], [2.9, 3.0], size=(12, 2)):
            full = _full_residual(B, I, w, p)
            diffs.append((full**2).sum() - (comp.residual(p, None, 0.0) ** 2).sum())
        assert np.ptp(diffs) < 1e-8 * max(abs(np.mean(diffs)), 1.0)
        assert min(diffs) >= -1e-9  # the dropped part is a squared norm

    def test_fit_direction_recovers_the_light(self):
        B, I, s, _ = _samples(noise=0.005)
        start = np.array([0.0, -0.2, -1.0])
        got = fit_direction(B, I, [start])
        assert np.degrees(np.arccos(np.clip(got @ s, -1, 1))) < 1.0

    def test_robust_refine_ignores_a_dark_patch(self):
        """A quarter of the samples in shadow (at 30 %) must not pull the direction."""
        B, I, s, rng = _samples(noise=0.005)
        I = I.copy()
        I[: len(I) // 4] *= 0.3
        got, _, _ = robust_refine(
            B, I, np.array([0.0, -0.2, -1.0]), np.full(3, 0.1), np.full(3, 0.5), scale=np.full(3, 0.02)
        )
        assert np.degrees(np.arccos(np.clip(got @ s, -1, 1))) < 5.0

    def test_angles_round_trip(self):
        s = np.array([0.3, -0.6, -0.74])
        s /= np.linalg.norm(s)
        np.testing.assert_allclose(_dir_from_angles(_angles(s)), s, atol=1e-12)
