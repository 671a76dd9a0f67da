"""Template views: one image fitted under every car template, pairs compared shape for shape.

Smoke (views made and stored), cardinality (one per shared template, none for a caller's pose),
feature (the distance blends the own-template NMD with the mean over the templates by the
template margins; mixed pairs fall back to the own template; same vehicle closer than another),
round trip through ``Fit.dumps``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import Fit, fit_image
from engine.matching.match import drop_rendered_views, match_fits, nmd_against_many
from engine.matching.template_views import (
    DECIDED_AT,
    SHARED_TEMPLATES,
    blend,
    mean_finite,
    pair_weight,
    shares_templates,
    template_margin,
    with_template_views,
)
from engine.sim.synth import render_image
from engine.templates.registry import get_template

pytestmark = pytest.mark.slow

K = Intrinsics.default(320, 240)
RED, BLUE = (0.6, 0.15, 0.1), (0.12, 0.2, 0.55)


def _image(model, albedo, az, seed):
    pose = look_at(az, 15, 9.0)
    sh = np.repeat(sh_from_light(direction_from_angles(40, 50), 1.0, 0.2), 3, axis=0)
    s = render_image(get_template(model), pose, K, albedo, sh, background="clutter", noise_std=0.004, seed=seed)
    return s.image, s.gbuf.bbox, pose


def _searched(model, albedo, az, seed):
    img, box, _ = _image(model, albedo, az, seed)
    return with_template_views(img, fit_image(img, "visible", bbox=box))


@pytest.fixture(scope="module")
def trio():
    """A red sedan seen twice (azimuths 30 and 60 deg) and a blue sedan, all searched in their box."""
    return (_searched("sedan", RED, 30, 1), _searched("sedan", RED, 60, 2), _searched("sedan", BLUE, 40, 3))


# --------------------------------------------------------------------------- smoke / cardinality


@pytest.mark.slow
def test_one_view_per_shared_template(trio):
    f = trio[0]
    assert tuple(f.template_views) == SHARED_TEMPLATES
    for t, v in f.template_views.items():
        assert v.model == t and v.template_views == {} and v.model_scores  # searched, for t alone
        assert _iou(v.bbox, f.bbox) > 0.5, (t, v.bbox, f.bbox)  # the same vehicle
    assert f.timings_ms["views"] > 0 and f.timings_ms["total"] >= f.timings_ms["views"]
    # The fit's own template, searched alone in its own box, finds the fit's pose again.
    assert abs((f.template_views["sedan"].pose.azimuth_deg - f.pose.azimuth_deg + 180) % 360 - 180) < 10
    assert set(f.to_json()["template_views"]) == set(SHARED_TEMPLATES)


def test_a_callers_pose_gets_no_views():
    img, _, pose = _image("suv", RED, 20, 4)
    f = with_template_views(img, fit_image(img, "visible", model="suv", pose=pose))
    assert f.template_views == {} and "views" not in f.timings_ms
    assert f.to_json()["template_views"] == {}


def test_views_survive_dumps_and_loads(trio):
    a, b, _ = trio
    a2 = Fit.loads(a.dumps())
    assert tuple(a2.template_views) == SHARED_TEMPLATES
    assert a2.search_box == pytest.approx(a.search_box)
    for t in SHARED_TEMPLATES:
        np.testing.assert_allclose(a2.template_views[t].pose.t, a.template_views[t].pose.t)
    assert nmd_against_many(b, [a2])[0] == pytest.approx(nmd_against_many(b, [a])[0], rel=1e-4)


# --------------------------------------------------------------------------- feature


def _with_margin(f: Fit, margin: float) -> Fit:
    """``f`` (views and all) whose own search's runner-up scored exp(margin) x the winner."""
    import dataclasses

    best = min(f.model_scores.values())
    others = [t for t in f.model_scores if t != f.model]
    scores = {f.model: best, **{t: best * math.exp(margin) * (1 + 0.1 * k) for k, t in enumerate(others)}}
    return dataclasses.replace(f, model_scores=scores, _cache={})


@pytest.mark.parametrize(
    "m_ref, m_tgt, lam", [(0.3, 0.2, 0.0), (0.05, 0.08, 1.0), (0.3, 0.05, 0.5), (0.125, 0.125, 0.5)]
)
def test_the_distance_blends_own_and_shared_by_the_template_margins(trio, m_ref, m_tgt, lam):
    a, b = _with_margin(trio[0], m_ref), _with_margin(trio[1], m_tgt)
    assert template_margin(a) == pytest.approx(m_ref)
    assert pair_weight(a, b) == pytest.approx(lam)
    per_t = [nmd_against_many(b.template_views[t], [a.template_views[t]])[0] for t in SHARED_TEMPLATES]
    shared = float(np.mean([d for d in per_t if np.isfinite(d)]))
    own = match_fits(a.without_views(), b.without_views()).nmd
    expected = lam * shared + (1 - lam) * own
    assert nmd_against_many(b, [a])[0] == pytest.approx(expected, rel=1e-6)
    res = match_fits(a, b)
    assert res.nmd == pytest.approx(expected, rel=1e-6)
    assert res.own_nmd == pytest.approx(own) and res.shared_weight == pytest.approx(lam)


def test_blend_worked_number_and_infinities():
    assert blend(0.20, 0.12, 0.75) == pytest.approx(0.14)  # the module docstring's pair
    assert blend(np.inf, 0.12, 0.5) == pytest.approx(0.12)  # only the shared templates compare
    assert blend(0.2, np.inf, 0.5) == pytest.approx(0.2)
    assert math.isinf(blend(np.inf, np.inf, 0.5))


def test_the_margin_of_our_own_renders_keeps_their_own_template(trio):
    """Our templates are these renders' true shapes: the search's margin is wide and the
    comparison stays the paper's (shape differences count)."""
    a, b, c = trio
    assert min(template_margin(f) for f in trio) > DECIDED_AT
    bare = nmd_against_many(b.without_views(), [a.without_views(), c.without_views()])
    assert nmd_against_many(b, [a, c]) == pytest.approx(bare)


def test_a_pair_without_views_on_one_side_compares_under_the_own_template(trio):
    a, b, _ = trio
    bare = a.without_views()
    assert not shares_templates(bare, b)
    res = match_fits(bare, b)
    assert res.own_nmd is None
    assert res.nmd == pytest.approx(nmd_against_many(b, [bare])[0])
    assert res.nmd == pytest.approx(match_fits(bare, b.without_views()).nmd)


def test_mixed_references_are_each_scored_by_their_own_rule(trio):
    a, b, c = trio
    a, b = _with_margin(a, 0.05), _with_margin(b, 0.05)
    both = nmd_against_many(b, [a, c.without_views()])
    assert both[0] == pytest.approx(nmd_against_many(b, [a])[0])
    assert both[1] == pytest.approx(nmd_against_many(b, [c.without_views()])[0])


def test_same_vehicle_closer_than_another_under_shared_templates(trio):
    a, b, c = (_with_margin(f, 0.0) for f in trio)  # as if every template were a guess: lam = 1
    d = nmd_against_many(b, [a, c])
    assert d[0] < d[1], d


def test_mean_finite_worked_number():
    d = np.array([[0.10, np.inf], [0.12, np.inf], [np.inf, np.inf], [0.14, np.inf]])
    out = mean_finite(d)
    assert out[0] == pytest.approx(0.12) and math.isinf(out[1])


def _iou(a, b) -> float:
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    return ix * iy / (a[2] * a[3] + b[2] * b[3] - ix * iy)


def test_a_callers_model_gets_no_views():
    img, box, _ = _image("suv", RED, 20, 5)
    f = with_template_views(img, fit_image(img, "visible", bbox=box, model="suv"))
    assert list(f.model_scores) == ["suv"] and f.template_views == {}


def test_the_answer_fields_and_dropping_a_targets_renders(trio):
    a, b = _with_margin(trio[0], 0.05), _with_margin(trio[1], 0.05)
    res = match_fits(a, b)
    assert res.template_fields() == {
        "own_template_nmd": pytest.approx(res.own_nmd),
        "template_views": True,
        "shared_weight": 1.0,
    }
    assert match_fits(a.without_views(), b).template_fields()["template_views"] is False
    img, _, pose = _image("suv", BLUE, 50, 6)
    suv = fit_image(img, "visible", model="suv", pose=pose)
    target = b.without_views()
    nmd_against_many(target, [suv])  # the suv mesh drawn in the target's pose, cached on it
    assert "views" in target._cache
    drop_rendered_views(target)
    assert "views" not in target._cache and "gbuf" in target._cache  # its own render stays
    drop_rendered_views(None)  # a failed fit: nothing to drop
