"""FitRecipe: one value for how an image is fitted (engine.matching.recipe)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from engine.matching.recipe import FitRecipe


def test_cache_tags_are_the_strings_fit_gallery_always_used():
    assert FitRecipe().cache_tag == "|views"
    assert FitRecipe(template_views=False).cache_tag == ""
    assert FitRecipe(adapted_shape=True).cache_tag == "|views|shape"
    assert FitRecipe(adapted_shape=True, template_views=False).cache_tag == "|shape"


def test_a_fit_given_model_and_pose_uses_the_plain_recipe():
    r = FitRecipe(adapted_shape=True)
    assert r.searched() is r and r.searched(True) is r
    assert r.searched(False) == FitRecipe(adapted_shape=False, template_views=False)
    assert r.searched(False).describe() == {"templates": "own", "shape": "template"}
    assert r.describe() == {"templates": "shared", "shape": "adapted"}
    assert r.without_views() == FitRecipe(adapted_shape=True, template_views=False)


def test_recipes_are_frozen_values():
    with pytest.raises(dataclasses.FrozenInstanceError):
        FitRecipe().adapted_shape = True  # type: ignore[misc]
    assert {FitRecipe(), FitRecipe()} == {FitRecipe()}


def test_fit_passes_the_adapted_shape_and_adds_views_only_when_asked(monkeypatch):
    import engine.matching.recipe as recipe_mod

    asked, viewed = [], []

    class F:
        model_scores = {"a": 1.0, "b": 2.0}

    def fake_fit(image, spectrum, **kw):
        asked.append((spectrum, kw))
        return F()

    monkeypatch.setattr(recipe_mod, "with_template_views", lambda image, fit: viewed.append(fit) or fit)
    img = np.zeros((8, 8, 3), np.float32)
    f = FitRecipe(adapted_shape=True).fit(img, "visible", bbox="1,2,3,4", fit_fn=fake_fit)
    assert asked[-1] == (
        "visible",
        {"bbox": "1,2,3,4", "intrinsics": None, "model": None, "pose": None, "adapted_shape": True},
    )
    assert viewed == [f]
    FitRecipe(template_views=False).fit(img, "nir", fit_fn=fake_fit)
    assert asked[-1][1]["adapted_shape"] is False and len(viewed) == 1
