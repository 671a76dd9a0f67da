"""Compact reference fits: the search-mesh albedo map, float16, compressed (engine.retrieval.compact)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.matching.match import match_fits, nmd_against_many
from engine.retrieval.compact import CompactFit, render_to_search, to_search_mesh
from engine.retrieval.rerank import compact_nmd_many, score_stack
from engine.templates.registry import get_template

from .fits import gallery_fits, probe_fits

# ----------------------------------------------------------------------------- smoke


def test_round_trip_is_exact_and_small():
    for _, _, f in gallery_fits():
        c = CompactFit.from_fit(f)
        blob = c.dumps()
        assert len(blob) <= 16 * 1024 < len(f.dumps()) / 10
        back = CompactFit.loads(blob)
        assert back.model == f.model and back.spectrum == "visible" and back.confidence == f.confidence
        assert back.search_albedo.dtype == np.float16
        assert np.array_equal(back.search_albedo, c.search_albedo, equal_nan=True)
        assert np.allclose(back.mean_colour, f.mean_colour) and np.allclose(back.albedo, f.albedo)


def test_every_render_triangle_maps_to_a_search_triangle_of_its_part():
    t = get_template("sedan")
    m = render_to_search(t)
    assert m.shape == (t.render.n_triangles,) and 0 <= m.min() and m.max() < t.search.n_triangles
    assert np.mean(t.search.face_parts[m] == t.render.face_parts) > 0.99
    assert render_to_search(t) is m  # cached


# ----------------------------------------------------------------------------- exception


def test_a_foreign_blob_is_refused():
    with pytest.raises(InputError):
        CompactFit.loads(b"PK\x03\x04 not a compact fit")
    with pytest.raises(InputError):
        CompactFit.loads(None)


@pytest.mark.slow
def test_no_illumination_needs_the_full_fit():
    _, _, ref = gallery_fits()[0]
    with pytest.raises(InputError, match="no_illumination"):
        nmd_against_many(probe_fits()[0][2], [CompactFit.from_fit(ref)], method="no_illumination")


def test_score_stack_checks_its_shapes():
    probe = probe_fits()[0][2]
    with pytest.raises(InputError):
        score_stack(probe, "sedan", np.zeros((2, 10)), np.ones((2, 3)))


# ----------------------------------------------------------------------------- feature


def test_averaging_onto_the_search_mesh_keeps_a_uniform_map_and_leaves_unknowns_out():
    t = get_template("suv")
    v = np.full((t.render.n_triangles, 3), 0.4, np.float32)
    v[::3] = np.nan
    s = to_search_mesh(v, t)
    assert s.shape == (t.search.n_triangles, 3)
    known = np.isfinite(s).all(-1)
    assert known.mean() > 0.9 and np.allclose(s[known], 0.4, atol=1e-6)


def test_compact_reference_ranks_like_the_full_one():
    """Every probe: the compact gallery's NMD within 0.02 of the full gallery's, same top-1."""
    refs = [f for _, _, f in gallery_fits()]
    compact = [CompactFit.from_fit(f) for f in refs]
    for _, _, probe in probe_fits():
        full = nmd_against_many(probe, refs)
        comp = nmd_against_many(probe, compact)
        assert np.all(np.abs(full - comp) < 0.02), (full, comp)
        assert np.argmin(full) == np.argmin(comp)


def test_folded_sums_give_the_same_nmd_as_the_render_mesh():
    compact = [CompactFit.from_fit(f) for _, _, f in gallery_fits()]
    for _, _, probe in probe_fits()[:3]:
        assert np.allclose(compact_nmd_many(probe, compact), nmd_against_many(probe, compact), atol=1e-9)


def test_a_compact_reference_draws_a_relit_preview():
    _, _, ref = gallery_fits()[0]
    probe = probe_fits()[0][2]
    res = match_fits(CompactFit.from_fit(ref), probe)
    assert res.common_pixels > 500 and res.nmd < 0.1
