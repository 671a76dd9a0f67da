"""Hou et al.'s recognition protocol: exact rates, distance matrices, fitting a gallery."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.evaluation import recognition_eval as rec
from engine.matching.recipe import FitRecipe

NAN, INF = np.nan, np.inf

# Two vehicles, A = images 0-2, B = images 3-5. Rates worked out by hand in
# test_hand_computed_rates (row by row).
HAND_D = np.array(
    [
        # 0    1    2    3    4    5
        [NAN, 1.0, 5.0, 2.0, 6.0, 7.0],  # probe 0: k=1 (1 + 2/3)/2 = 5/6, k=2 1
        [4.0, NAN, 4.0, 3.0, 9.0, 9.0],  # probe 1: k=1 2/3, k=2 1/3
        [8.0, 8.0, NAN, 1.0, 1.0, 1.0],  # probe 2: 0, 0
        [2.0, 2.0, 2.0, NAN, INF, 1.0],  # probe 3: inf (nothing shared) never wins: k=1 1/2, k=2 1
        [2.5, 1.0, 4.0, 2.0, NAN, 3.0],  # probe 4: k=1 (2/3 + 1/3)/2 = 1/2, k=2 1/3
        [1.0, 1.0, 0.5, NAN, 0.5, NAN],  # probe 5: NaN never wins, ties miss: k=1 1/3, k=2 1/3
    ]
)
HAND_LABELS = np.array([0, 0, 0, 1, 1, 1])


def brute_force(D, labels, k, ranks=5):
    """Rank-1 at gallery size k (and CMC when k = 1) by enumerating every gallery choice."""
    D = np.where(np.isnan(D), np.inf, D)
    vehicles = sorted(set(labels.tolist()))
    rank1, cmc = [], []
    for i in range(len(labels)):
        pools = [[j for j in np.flatnonzero(labels == v) if j != i] for v in vehicles]
        wins, hits, total = 0.0, np.zeros(ranks), 0
        for choice in itertools.product(*[itertools.combinations(p, k) for p in pools]):
            scores = {v: min(D[i, j] for j in c) for v, c in zip(vehicles, choice)}
            own = scores[labels[i]]
            ahead = sum(1 for v, s in scores.items() if v != labels[i] and s <= own)
            wins += ahead == 0 and np.isfinite(own)
            hits += np.arange(1, ranks + 1) > ahead
            total += 1
        rank1.append(wins / total)
        cmc.append(hits / total)
    return float(np.mean(rank1)), np.mean(cmc, axis=0)


# --------------------------------------------------------------------------- smoke / feature


def test_hand_computed_rates():
    r = rec.recognition_rates(HAND_D, HAND_LABELS)
    assert sorted(r.rank1_by_gallery_size) == [1, 2]
    assert r.rank1_by_gallery_size[1] == pytest.approx(17 / 36)
    assert r.rank1_by_gallery_size[2] == pytest.approx(1 / 2)
    assert r.cmc_k1 == pytest.approx([17 / 36, 1, 1, 1, 1])
    assert r.probe_rank1_k1 == pytest.approx([5 / 6, 2 / 3, 0, 1 / 2, 1 / 2, 1 / 3])
    assert r.vehicle_rank1_k1 == pytest.approx([1 / 2, 4 / 9])
    j = r.to_json()
    assert list(j) == ["rank1_by_gallery_size", "cmc_k1"] and list(j["rank1_by_gallery_size"]) == ["1", "2"]


def test_docstring_worked_number():
    assert rec.expected_rank1(np.array([1.0, 3.0]), [np.array([2.0, 4.0])], 1) == pytest.approx(3 / 4)
    assert rec.expected_rank1(np.array([1.0, 3.0]), [np.array([2.0, 4.0])], 2) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_rates_equal_enumeration_of_every_gallery(seed):
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(4), 4)
    # Rounded so that ties occur; a few NaNs (failed fits) and infs (nothing shared).
    D = np.round(rng.uniform(0, 1, (16, 16)) - 0.3 * (labels[:, None] == labels[None, :]), 1)
    D[rng.uniform(size=D.shape) < 0.03] = np.nan
    D[rng.uniform(size=D.shape) < 0.03] = np.inf
    r = rec.recognition_rates(D, labels)
    for k in (1, 2, 3):
        expected, cmc = brute_force(D, labels, k)
        assert r.rank1_by_gallery_size[k] == pytest.approx(expected, abs=1e-12)
        if k == 1:
            assert r.cmc_k1 == pytest.approx(cmc.tolist(), abs=1e-12)
    assert all(a <= b + 1e-12 for a, b in zip(r.cmc_k1, r.cmc_k1[1:]))


def test_perfect_and_hopeless_matrices():
    labels = np.repeat(np.arange(3), 3)
    same = labels[:, None] == labels[None, :]
    r = rec.recognition_rates(np.where(same, 0.1, 0.9), labels)
    assert r.rank1_by_gallery_size == {1: 1.0, 2: 1.0} and r.cmc_k1 == [1.0] * 5
    r = rec.recognition_rates(np.where(same, 0.9, 0.1), labels)
    assert r.rank1_by_gallery_size == {1: 0.0, 2: 0.0}
    assert r.cmc_k1 == pytest.approx([0, 0, 1, 1, 1])  # 3 vehicles: always third


def test_unequal_vehicle_sizes_use_the_smallest():
    labels = np.array([0, 0, 0, 0, 1, 1, 1, 2, 2, 2, 2, 2])
    rng = np.random.default_rng(3)
    D = rng.uniform(size=(12, 12))
    r = rec.recognition_rates(D, labels)
    assert sorted(r.rank1_by_gallery_size) == [1, 2]
    assert r.rank1_by_gallery_size[2] == pytest.approx(brute_force(D, labels, 2)[0])


def test_distance_matrix_calls_the_similarity_per_probe():
    calls = []

    def distances_to(i, js):
        calls.append((i, tuple(js)))
        return np.abs(i - js) * 0.5

    D = rec.distance_matrix(4, distances_to)
    assert [c[0] for c in calls] == [0, 1, 2, 3] and calls[1][1] == (0, 2, 3)
    assert np.isnan(np.diag(D)).all()
    assert D[0, 3] == 1.5 and D[3, 1] == 1.0


def test_gallery_size_beyond_images_is_rejected():
    with pytest.raises(ValueError):
        rec.expected_rank1(np.array([1.0]), [np.array([2.0])], 2)
    with pytest.raises(ValueError):
        rec.recognition_rates(np.zeros((3, 4)), np.array([0, 0, 1]))


# --------------------------------------------------------------------------- fits and cache


def _known_pose_fit_fn(root):
    """fit_image through the manifest's model and pose (no pose search), counting calls."""
    from engine.matching.fit import fit_image

    calls = []

    def fit_fn(image, spectrum, **kwargs):
        calls.append(kwargs["model"])
        return fit_image(image, spectrum, **kwargs)

    return fit_fn, calls, rec.load_known_views(rec.load_galleries(root))


@pytest.mark.slow
def test_fit_gallery_caches_by_content(tiny_set, tmp_path):
    g = rec.load_galleries(tiny_set)
    fit_fn, calls, known = _known_pose_fit_fn(tiny_set)
    cache = rec.FitCache(tmp_path / "cache", version="test-1")
    first = rec.fit_gallery(g, cache, fit_fn=fit_fn, known=known)
    assert len(calls) == 4 and first.cached == 0 and not first.errors
    assert len(set(first.keys)) == 4 and len(list((tmp_path / "cache").rglob("*.fit"))) == 4
    again = rec.fit_gallery(g, cache, fit_fn=fit_fn, known=known)
    assert len(calls) == 4 and again.cached == 4
    assert [f.to_json() for f in again.fits] == [f.to_json() for f in first.fits]
    # Another engine version (or spectrum) is another key: fitted again.
    other = rec.fit_gallery(g, rec.FitCache(tmp_path / "cache", version="test-2"), fit_fn=fit_fn, known=known)
    assert other.cached == 0 and len(calls) == 8
    # Known-pose fits and searched fits of the same bytes are different entries.
    assert cache.key(g.paths[0].read_bytes(), "visible") not in first.keys
    assert cache.key(b"abc", "visible") != cache.key(b"abc", "nir")


def test_pose_agreement_with_the_manifest(tiny_set):
    g = rec.load_galleries(tiny_set)
    fit_fn, _, known = _known_pose_fit_fn(tiny_set)
    fits = rec.fit_gallery(g, rec.FitCache(None), fit_fn=fit_fn, known=known).fits
    pc = rec.pose_agreement(fits, g.image_names(), known)
    assert pc["images"] == pc["fitted"] == pc["model_right"] == 4
    assert pc["azimuth_error_median_deg"] < 0.01 and pc["azimuth_within_20_deg"] == 1.0
    fits[0] = None
    wrong = {n: rec.KnownView("pickup", v.pose, v.intrinsics) for n, v in known.items()}
    pc = rec.pose_agreement(fits, g.image_names(), wrong)
    assert (pc["images"], pc["fitted"], pc["model_right"]) == (4, 3, 0) and pc["azimuth_error_median_deg"] < 0.01


def test_failed_fit_is_recorded_and_never_matches(tiny_set, tmp_path):
    from engine.core.errors import NoVehicleFound

    g = rec.load_galleries(tiny_set)
    fit_fn, _, known = _known_pose_fit_fn(tiny_set)
    n = {"i": 0}

    def flaky(image, spectrum, **kwargs):
        n["i"] += 1
        if n["i"] == 2:
            raise NoVehicleFound("no vehicle found in the image")
        return fit_fn(image, spectrum, **kwargs)

    cache = rec.FitCache(tmp_path / "c", version="t")
    out = rec.fit_gallery(g, cache, fit_fn=flaky, known=known)
    assert list(out.errors) == [1] and out.fits[1] is None
    # The failure is remembered: a rerun does not try that image again.
    again = rec.fit_gallery(g, cache, fit_fn=flaky, known=known)
    assert n["i"] == 4 and again.cached == 4 and again.errors == {1: "no vehicle found in the image"}
    D = rec.distance_matrix(4, lambda i, js: np.array([0.1 if out.fits[i] and out.fits[j] else np.nan for j in js]))
    assert np.isnan(D[1]).all() and np.isnan(D[:, 1]).all()


def test_bad_file_fails_before_any_fit(tiny_set, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_set, bad)
    last = sorted(bad.glob("*/*.png"))[-1]
    last.write_bytes(b"broken")
    calls = []
    with pytest.raises(InputError, match="not a readable"):
        rec.fit_gallery(rec.load_galleries(bad), rec.FitCache(None), fit_fn=lambda *a: calls.append(a))
    assert calls == []


def test_distance_matrices_go_probe_by_probe():
    order = []

    def fn(name):
        def distances_to(i, js):
            order.append((i, name))
            return js + (10 if name == "b" else 0)

        return distances_to

    released = []
    mats, secs = rec.distance_matrices(3, {"a": fn("a"), "b": fn("b")}, after_row=released.append)
    assert order == [(0, "a"), (0, "b"), (1, "a"), (1, "b"), (2, "a"), (2, "b")] and released == [0, 1, 2]
    assert mats["a"][2, 1] == 1 and mats["b"][0, 2] == 12 and set(secs) == {"a", "b"}


def test_boxes_reach_the_fit_and_the_cache_key(tiny_set, tmp_path):
    """Images listed in boxes.json are fitted inside their box; a box is part of the cache
    key (the same bytes with and without a box are different fits); a box outside its image
    fails before any fit."""
    g = rec.load_galleries(tiny_set)
    boxes = rec.load_boxes(g)
    assert sorted(boxes) == g.image_names()  # engine.sim.galleries writes one per image
    seen = []

    def fit_fn(image, spectrum, **kwargs):
        seen.append(kwargs.get("bbox"))
        raise InputError("not fitted in this test")

    cache = rec.FitCache(None)
    name = g.image_names()[0]
    with_box = rec.fit_gallery(g, cache, fit_fn=fit_fn, boxes={name: boxes[name]})
    assert seen == [boxes[name], None, None, None] and len(with_box.errors) == 4
    without = rec.fit_gallery(g, cache, fit_fn=fit_fn)
    assert with_box.keys[0] != without.keys[0] and with_box.keys[1:] == without.keys[1:]
    seen.clear()
    with pytest.raises(InputError, match="lies outside"):
        rec.fit_gallery(g, cache, fit_fn=fit_fn, boxes={name: (100.0, 0.0, 100.0, 50.0)})
    assert seen == []


def test_retrieval_metrics_of_the_hand_matrix():
    m = rec.retrieval_metrics(HAND_D, HAND_LABELS)
    assert set(m) >= {"map", "auc", "eer", "tar_at_far"}
    assert 0 < m["map"] < 1 and 0 <= m["auc"] <= 1
    from engine.evaluation.decision_metrics import mean_average_precision

    assert m["map"] == mean_average_precision(HAND_D, HAND_LABELS)
    perfect = np.where(np.eye(6, dtype=bool), NAN, np.where(HAND_LABELS[:, None] == HAND_LABELS[None, :], 1.0, 5.0))
    p = rec.retrieval_metrics(perfect, HAND_LABELS)
    assert p["map"] == 1.0 and p["auc"] == 1.0 and p["eer"] == 0.0


@pytest.mark.slow
def test_template_views_are_made_cached_apart_and_reported(tiny_set, tmp_path):
    """Searched fits get template views unless asked not to; the two are different cache
    entries, and the report says which comparison ran."""
    g = rec.load_galleries(tiny_set)
    boxes = rec.load_boxes(g)
    cache = rec.FitCache(tmp_path / "cache", version="test-views")
    own = rec.fit_gallery(g, cache, boxes=boxes, recipe=FitRecipe(template_views=False))
    shared = rec.fit_gallery(g, cache, boxes=boxes, recipe=FitRecipe(template_views=True))
    assert not set(own.keys) & set(shared.keys)
    assert all(f.template_views == {} for f in own.fits)
    assert all(set(f.template_views) == {"compact", "sedan", "suv", "pickup"} for f in shared.fits)
    again = rec.fit_gallery(g, cache, boxes=boxes, recipe=FitRecipe(template_views=True))
    assert again.cached == 4 and all(len(f.template_views) == 4 for f in again.fits)
    r = rec.run_recognition(
        tiny_set, methods=("full",), cache_dir=tmp_path / "cache", recipe=FitRecipe(template_views=False)
    )
    assert r["templates"] == "own"


@pytest.mark.slow
def test_adapted_shape_fits_are_cached_apart_and_reported(tiny_set, tmp_path):
    """``adapted_shape`` fits are other cache entries than the default ones (a fit made either way
    is never served for the other), and the report says which shape ran."""
    from engine.matching.fit import fit_image

    g = rec.load_galleries(tiny_set)
    boxes = rec.load_boxes(g)
    cache = rec.FitCache(tmp_path / "cache", version="test-shape")
    asked = []

    def spy(image, spectrum, **kw):
        asked.append(kw.get("adapted_shape", False))
        return fit_image(image, spectrum, **kw)

    plain = rec.fit_gallery(g, cache, boxes=boxes, recipe=FitRecipe(template_views=False), fit_fn=spy)
    shaped = rec.fit_gallery(
        g, cache, boxes=boxes, recipe=FitRecipe(adapted_shape=True, template_views=False), fit_fn=spy
    )
    assert not set(plain.keys) & set(shaped.keys) and shaped.cached == 0
    assert asked == [False] * g.n_images + [True] * g.n_images  # the search was asked to stretch
    assert all(f.height_scale == 1.0 for f in plain.fits)
    r = rec.run_recognition(
        tiny_set,
        methods=("full",),
        cache_dir=tmp_path / "cache",
        recipe=FitRecipe(adapted_shape=True, template_views=False),
    )
    assert r["shape"] == "adapted"
    assert (
        rec.run_recognition(
            tiny_set, methods=("full",), cache_dir=tmp_path / "cache", recipe=FitRecipe(template_views=False)
        )["shape"]
        == "template"
    )
