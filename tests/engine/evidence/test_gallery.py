"""Gallery models (engine.evidence.gallery): each cue from its best view (the shape from the
median), the exact rank-1 over every gallery choice, a constructed set where a gallery of
four beats one image, and ranking galleries for one probe."""

from __future__ import annotations

import numpy as np
import pytest

from engine.evidence.cues import FitEvidence, evidence_matrices
from engine.evidence.fusion import CueModel, EvidenceModel
from engine.evidence.gallery import gallery_cues, gallery_log_odds, rank1_by_gallery_size, rank_galleries


def _ev(lab, rel=1.0, conf=1.0) -> FitEvidence:
    return FitEvidence(conf, np.asarray(lab, np.float64), rel, None, 0.0)


def _model(**cues) -> EvidenceModel:
    return EvidenceModel("visible", cues)


COLOUR = CueModel(6.0, -2.0, transform="log1p")
NMD = CueModel(-6.0, -3.0)


def test_smoke_docstring_worked_number():
    probe = [_ev([60, 0, 0])]
    gal = [_ev([60, 0, 0]), _ev([60, 0, 0]), _ev([60, 0, 0])]
    cues = evidence_matrices(probe, gal, None)
    cues.values["colour"][:] = [[4.0, 12.0, 6.0]]
    m = _model(colour=COLOUR)
    g = gallery_cues(m, cues, [0, 1])
    assert g.values["colour"][0, 0] == pytest.approx(4.0)
    assert gallery_log_odds(m, cues, [[0, 1], [2]])[0].argmax() == 0


def test_exception_gallery_of_unknown_members_says_nothing():
    probe = [_ev([60, 0, 0])]
    gal = [_ev([np.nan] * 3, rel=0.0), _ev([np.nan] * 3, rel=0.0)]
    g = gallery_cues(_model(colour=COLOUR), evidence_matrices(probe, gal, None), [0, 1])
    assert np.isnan(g.values["colour"][0, 0]) and g.reliability["colour"][0, 0] == 0.0
    assert gallery_log_odds(_model(colour=COLOUR), evidence_matrices(probe, gal, None), [[0, 1]])[0, 0] == 0.0


def test_feature_best_view_nmd_and_median_shape():
    ev = [_ev([50, 0, 0]) for _ in range(4)]
    cues = evidence_matrices(ev[:1], ev, np.array([[0.2, 0.01, 0.3, 0.05]]))
    cues.values["shape"] = np.array([[1.0, 9.0, 2.0, 3.0]])
    cues.reliability["shape"] = np.ones((1, 4))
    g = gallery_cues(_model(nmd=NMD, colour=COLOUR, shape=CueModel(1.0, -1.0, transform="log1p")), cues, [0, 1, 2])
    assert g.values["nmd"][0, 0] == pytest.approx(0.01)  # the best view
    assert g.values["shape"][0, 0] == pytest.approx(2.0)  # the median: one wrong view outvoted


def test_cardinality_gallery_cues_are_one_column():
    ev = [_ev([50 + i, 0, 0]) for i in range(5)]
    cues = evidence_matrices(ev, ev, np.full((5, 5), 0.1))
    g = gallery_cues(_model(nmd=NMD, colour=COLOUR), cues, [1, 2, 3])
    assert all(v.shape == (5, 1) for v in g.values.values())


def _noisy_set(seed: int, vehicles: int = 6, images: int = 5):
    """Vehicles of distinct hues (chroma 30 on a circle, L* 60) photographed under four
    conditions (image k under condition k mod 4) that each shift the apparent a*, b* by a
    large offset shared by every vehicle, plus noise of sd 3: a probe looks like its own
    vehicle under its own condition, and often like a neighbour under another one."""
    rng = np.random.default_rng(seed)
    labels = np.repeat(np.arange(vehicles), images)
    ang = 2 * np.pi * np.arange(vehicles) / vehicles
    truth = np.stack([np.full(vehicles, 60.0), 30 * np.cos(ang), 30 * np.sin(ang)], axis=1)
    offset = rng.normal(0, 20, (4, 3)) * [0, 1, 1]
    cond = np.tile(np.arange(images) % 4, vehicles)
    labs = truth[labels] + offset[cond] + rng.normal(0, 3, (len(labels), 3)) * [0, 1, 1]
    return labels, [_ev(lab) for lab in labs]


def test_feature_k4_gallery_beats_k1():
    labels, ev = _noisy_set(0)
    cues = evidence_matrices(ev, ev, None)
    rates, per_probe = rank1_by_gallery_size(_model(colour=COLOUR), cues, labels)
    assert list(rates) == [1, 2, 3, 4] and per_probe.shape == (len(labels),)
    assert rates[4] > rates[1] + 0.1 and rates[2] > rates[1], rates


def test_feature_k1_equals_the_pairwise_rank1():
    # At k = 1 a gallery is one image: the rate is the image-pair protocol's (ties are misses).
    from engine.evaluation.rates import recognition_rates

    labels, ev = _noisy_set(1, vehicles=4)
    m = _model(colour=COLOUR)
    cues = evidence_matrices(ev, ev, None)
    rates, _ = rank1_by_gallery_size(m, cues, labels, gallery_sizes=[1])
    D = -m.log_odds(cues)
    np.fill_diagonal(D, np.nan)
    assert rates[1] == pytest.approx(recognition_rates(D, labels, gallery_sizes=[1]).rank1_by_gallery_size[1])


def test_cardinality_sampled_galleries_never_hold_the_probe():
    # 3 vehicles x 10 images, k = 9: C(10, 9) = 10 choices, enumerated; k = 5: C(10, 5) = 252,
    # more than MAX_SUBSETS, sampled (the probe's own gallery from its 9 other images).
    # Vehicle 0's paints are L* 0, 10, ... 90, the rivals' 5, 15, ... 95 (one rival shifted by
    # 0.5): every own image is 10 from the probe and some rival one at most 5.5, so a probe
    # wins only if its own gallery held itself.
    labels = np.repeat(np.arange(3), 10)
    L = np.r_[np.arange(10) * 10.0, np.arange(10) * 10.0 + 5, np.arange(10) * 10.0 + 5.5]
    ev = [_ev([x, 0, 0]) for x in L]
    cues = evidence_matrices(ev, ev, None)
    for k in (9, 5):
        rates, per_probe = rank1_by_gallery_size(_model(colour=COLOUR), cues, labels, gallery_sizes=[k])
        assert per_probe[:10].max() < 0.5, (k, per_probe[:10])
        assert 0.0 <= rates[k] <= 1.0


def test_feature_rank_galleries_best_first_with_its_cues():
    class _Fit:  # what fit_evidence reads of a fit: a cached evidence
        def __init__(self, ev):
            self._cache = {"evidence": ev}
            self.spectrum = "visible"

    probe = _Fit(_ev([70, 0, 0]))
    enrolled = [
        ("i0", "red", _Fit(_ev([40, 50, 30]))),
        ("i1", "grey", _Fit(_ev([69, 0, 0]))),
        ("i2", "grey", _Fit(_ev([72, 0, 0]))),
    ]
    nmd = np.array([0.02, 0.05, 0.04])
    ranked = rank_galleries(probe, enrolled, _model(nmd=NMD, colour=COLOUR), nmd=nmd)
    assert [r["gallery_id"] for r in ranked] == ["grey", "red"]
    assert ranked[0]["image_id"] == "i2" and ranked[0]["nmd"] == pytest.approx(0.04)
    assert set(ranked[0]["cues"]) == {"nmd", "colour"} and ranked[0]["p_same"] > ranked[1]["p_same"]
    assert rank_galleries(probe, [], _model(nmd=NMD)) == []
