"""Fit descriptors (engine.retrieval.descriptor) and the two-stage ranking they feed."""

from __future__ import annotations

import numpy as np
import pytest

from engine.retrieval.compact import CompactFit
from engine.retrieval.descriptor import (
    N_CELLS,
    TEMPLATE_WEIGHT,
    _groups,
    describe,
    describe_many,
    dimension,
    index_vectors,
    query_vector,
    visibility,
)
from engine.retrieval.gallery_sim import Perturbation, noisy
from engine.retrieval.index import VectorIndex
from engine.retrieval.rerank import score_stack

from .fits import gallery_fits, probe_fits

# ----------------------------------------------------------------------------- smoke


def test_shape_and_unit_blocks():
    _, _, f = gallery_fits()[0]
    d = describe(f)
    assert d.shape == (dimension(3),) == (77,) and d.dtype == np.float32
    assert np.isclose(np.linalg.norm(d[:66]), 1.0) and np.isclose(np.linalg.norm(d[66:69]), 1.0)
    assert np.isclose(d[69:].max(), TEMPLATE_WEIGHT) and np.count_nonzero(d[69:]) == 1


# ----------------------------------------------------------------------------- exception


def test_unknown_cells_count_as_zero_not_nan():
    c = CompactFit.from_fit(gallery_fits()[0][2])
    tex = c.search_albedo.astype(np.float32).copy()
    tex[:] = np.nan
    d = describe_many(c.template, tex[None], c.mean_colour[None])
    assert np.isfinite(d).all() and np.all(d[0, :66] == 0)


# ----------------------------------------------------------------------------- feature


@pytest.mark.slow
def test_brightness_does_not_move_a_descriptor_but_paint_does():
    c = CompactFit.from_fit(gallery_fits()[0][2])
    tex = c.search_albedo.astype(np.float32)[None]
    a, b = describe_many(c.template, np.concatenate([tex, 1.7 * tex]), np.stack([c.mean_colour, 1.7 * c.mean_colour]))
    assert np.allclose(a, b, atol=1e-5)
    red, blue = describe(gallery_fits()[0][2]), describe(gallery_fits()[1][2])
    assert np.linalg.norm(red - blue) > 0.3


@pytest.mark.slow
def test_the_inner_product_of_query_and_index_vectors_is_the_weighted_distance():
    _, _, probe = probe_fits()[0]
    y = np.stack([describe(f) for _, _, f in gallery_fits()])
    q = visibility(probe)
    assert 0.1 < q.mean() < 0.9 and q.min() == 0 and q.max() <= 1  # one view shows part of the car
    x = describe(probe)
    w = np.append(q, 1.0)[_groups(3)]
    ip = index_vectors(y) @ query_vector(probe)
    assert np.allclose(ip, (w * x * x).sum() - (w * (y - x) ** 2).sum(1), atol=1e-5)
    assert np.all(visibility(CompactFit.from_fit(probe)) == 1)


def test_the_same_vehicle_seen_from_elsewhere_is_nearest():
    gal = np.stack([describe(f) for _, _, f in gallery_fits()])
    for i, (_, _, probe) in enumerate(probe_fits()):
        assert np.argmin(np.linalg.norm(gal - describe(probe), axis=1)) == i


@pytest.mark.slow
def test_two_stage_top1_agrees_with_exhaustive_on_a_perturbed_gallery():
    """1,800 compact fits (6 fitted renders x 300 vehicle changes); 24 probes (held-out view,
    other light) of random enrolled vehicles: the 100 nearest descriptors re-ranked by NMD give
    the exhaustive NMD top-1 for at least 23."""
    rng = np.random.default_rng(3)
    bases = [CompactFit.from_fit(f) for _, _, f in gallery_fits()]
    stacks, vecs, owner = {}, [], []
    for b, base in enumerate(bases):
        p = Perturbation.random(np.random.default_rng([9, b]), 300, 3)
        tex = noisy(base.search_albedo.astype(np.float32)[None] * p.factors(base.template.search), rng)
        mean = base.mean_colour[None] * p.mean_colour_factor(base.template.search)
        stacks[base.model + str(b)] = (base.model, tex.astype(np.float16), mean, p)
        vecs.append(describe_many(base.template, tex, mean))
        owner += [(base.model + str(b), k) for k in range(300)]
    ix = VectorIndex(vecs[0].shape[1] + N_CELLS + 1, metric="ip")
    ix.add(np.arange(len(owner)), index_vectors(np.concatenate(vecs)))
    agree = 0
    for _trial in range(24):
        b = int(rng.integers(len(bases)))
        key = bases[b].model + str(b)
        model, tex, mean, p = stacks[key]
        v = int(rng.integers(300))
        probe = _perturbed_probe(
            probe_fits()[b][2], Perturbation(p.colour[v : v + 1], p.waves[v : v + 1], p.phase[v : v + 1]), rng
        )
        exhaustive = np.concatenate([score_stack(probe, m, t, mc) for m, t, mc, _ in stacks.values()])
        ids, _ = ix.search(query_vector(probe), 100)
        two_stage = ids[np.argmin(exhaustive[ids])]
        agree += exhaustive[two_stage] == exhaustive.min()
    assert agree >= 23


def _perturbed_probe(fit, p: Perturbation, rng):
    import copy

    out = copy.copy(fit)
    out._cache = {}
    mesh = fit.template.render
    out.match_albedo = noisy(fit.comparable_albedo() * p.factors(mesh)[0].astype(np.float32), rng)
    out.mean_colour = fit.mean_colour * p.mean_colour_factor(mesh)[0]
    return out
