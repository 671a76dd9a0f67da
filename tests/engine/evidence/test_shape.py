"""The shape cue (engine.evidence.shape, engine.evidence.shape_fit): a template stretched by known
factors and rendered at a known pose gives back its proportions; descriptors, their distance,
their category and the errors of bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import InputError
from engine.core.mesh import Template
from engine.core.sh import sh_from_light
from engine.evidence.shape import (
    CATEGORY_TEMPLATES,
    PARAMETERS,
    ShapeDescriptor,
    shape_distance,
    shape_of,
)
from engine.evidence.shape_fit import fit_stretch
from engine.evidence.shape_parts import deform, landmarks
from engine.matching.fit import fit_image
from engine.sim.synth import render_image
from engine.templates.registry import get_template

K = Intrinsics(400.0, 400.0, 159.5, 119.5, 320, 240)
STRETCH = (1.12, 1.0, 0.92)  # length, width, height of the rendered vehicle against the template
TOL = 0.06  # ln units: the ratios come back within 6 % (a 20 % stretch is under-read by 1-5 %)


def _stretched(base: Template, s) -> Template:
    key = "|test-stretch" + ",".join(f"{v:.3f}" for v in s)
    return Template(
        base.id,
        base.category,
        base.render.scaled(s, base.render.key + key),
        base.search.scaled(s, base.search.key + key),
        source=base.source,
        meta=dict(base.meta),
    )


def _shot(azimuth: float, elevation: float = 15.0, s=STRETCH):
    base = get_template("sedan")
    pose = look_at(azimuth_deg=azimuth, elevation_deg=elevation, distance_m=11.0)
    sh = np.stack([sh_from_light(np.array([0.3, -0.4, 0.85]), 1.0, 0.4)] * 3)
    shot = render_image(_stretched(base, s), pose, K, [0.6, 0.15, 0.1], sh, background="gradient", seed=3)
    return base, pose, shot.image


def _ratios(m: dict) -> tuple[float, float]:
    return math.log(m["length"] / m["height"]), math.log(m["width"] / m["height"])


# --------------------------------------------------------------------------- smoke


def test_smoke_deform_identity_and_worked_number():
    lm = landmarks(get_template("sedan"))
    X = np.array([[2.0, 0.5, 1.2], [-2.0, -0.5, 0.3], [0.0, 0.0, 0.0]])
    same, _ = deform(X, lm, np.zeros(8))
    assert np.allclose(same, X)
    # The module docstring's worked number: cabin 1.1x, greenhouse 0.9x.
    m = lm.measure(np.array([1.0, 1.1, 1.0, 1.0, 1.0, 0.9]))
    assert m["cabin"] == pytest.approx(1.1 * (lm.x_f - lm.x_r))
    assert m["height"] == pytest.approx(lm.z_b + 0.9 * (lm.z_max - lm.z_b))


# --------------------------------------------------------------------------- feature


@pytest.mark.parametrize("azimuth", [60.0, 235.0])
def test_feature_round_trip_recovers_known_stretch(azimuth):
    base, pose, image = _shot(azimuth)
    sf = fit_stretch(image, K, base, pose)
    lh, wh = _ratios(sf.measure())
    lh0, wh0 = _ratios(landmarks(base).measure(np.ones(6)))
    assert lh - lh0 == pytest.approx(math.log(STRETCH[0] / STRETCH[2]), abs=TOL)
    assert wh - wh0 == pytest.approx(math.log(STRETCH[1] / STRETCH[2]), abs=TOL)
    assert sf.cost_after <= sf.cost_before


def test_feature_side_view_cannot_read_width():
    base, pose, image = _shot(90.0, elevation=3.0)
    sf = fit_stretch(image, K, base, pose)
    sd_width = math.sqrt(sf.cov[3, 3])
    sd_cabin = math.sqrt(sf.cov[1, 1])
    assert sd_width > 3 * sd_cabin


def test_feature_shape_of_a_fit_at_the_true_pose():
    base, pose, image = _shot(60.0)
    fit = fit_image(image, "visible", intrinsics=K, model="sedan", pose=pose)
    d = shape_of(fit)
    lh0 = _ratios(landmarks(base).measure(np.ones(6)))[0]
    assert d.values["length_height"] - lh0 == pytest.approx(math.log(STRETCH[0] / STRETCH[2]), abs=TOL)
    assert shape_of(fit) is d  # memoised in the fit's cache
    assert d.ms > 0
    js = d.to_json()
    assert js["category"] == d.category and set(js["ratios"]) == set(PARAMETERS)


def test_feature_distance_grows_with_the_difference():
    def desc(lh: float) -> ShapeDescriptor:
        vals = dict.fromkeys(PARAMETERS, 0.0) | {"length_height": lh}
        return ShapeDescriptor(vals, dict.fromkeys(PARAMETERS, 0.001), "sedan", "suv", {"sedan": 0.6, "suv": 0.4})

    a, b, c = desc(1.0), desc(1.05), desc(1.2)
    assert shape_distance(a, a) == 0.0
    assert shape_distance(a, b) == pytest.approx(shape_distance(b, a))
    assert 0 < shape_distance(a, b) < shape_distance(a, c)


# --------------------------------------------------------------------------- exception


def test_exception_shape_of_needs_a_fit():
    with pytest.raises(InputError):
        shape_of(object())


def test_exception_template_outside_the_crop():
    base, pose, image = _shot(60.0)
    away = look_at(azimuth_deg=60.0, elevation_deg=15.0, distance_m=11.0)
    away = type(away)(away.R, away.t + np.array([40.0, 0.0, 0.0]))  # 40 m to the side: off the image
    with pytest.raises(ValueError):
        fit_stretch(image, K, base, away)


def test_exception_distance_nan_when_nothing_is_comparable():
    unseen = ShapeDescriptor(
        dict.fromkeys(PARAMETERS, math.nan), dict.fromkeys(PARAMETERS, math.inf), "sedan", "suv", {}
    )
    seen = ShapeDescriptor(dict.fromkeys(PARAMETERS, 0.0), dict.fromkeys(PARAMETERS, 0.01), "suv", "sedan", {})
    assert math.isnan(shape_distance(unseen, seen))
    assert unseen.reliability("length_height") == 0.0
    assert seen.reliability("length_height") == pytest.approx(100.0)


# --------------------------------------------------------------------------- cardinality


def test_cardinality_descriptor_fields():
    base, pose, image = _shot(235.0)
    fit = fit_image(image, "visible", intrinsics=K, model="sedan", pose=pose)
    d = shape_of(fit)
    assert tuple(d.values) == PARAMETERS and tuple(d.variances) == PARAMETERS
    assert set(d.scores) == set(CATEGORY_TEMPLATES)
    assert sum(d.scores.values()) == pytest.approx(1.0)
    assert d.category != d.runner_up and d.scores[d.category] >= d.scores[d.runner_up]
    assert list(d.views) == ["sedan"]  # no template views: the fit's own template only
