"""The fit recipe's flags: one spelling each, the old ones still accepted (app.cli.fit_cmd)."""

from __future__ import annotations

from app.cli import build_parser
from app.cli.fit_cmd import recipe_of
from engine.matching.recipe import FitRecipe


def _recipe(*argv):
    return recipe_of(build_parser().parse_args(list(argv)))


def test_match_and_evaluate_default_to_the_service_recipe():
    assert _recipe("match", "a.png", "b.png") == FitRecipe()
    assert _recipe("evaluate", "recognition", "DIR") == FitRecipe()
    assert _recipe("evaluate", "verification", "DIR") == FitRecipe()


def test_new_and_deprecated_spellings_agree():
    for cmd in (("match", "a.png", "b.png"), ("evaluate", "recognition", "DIR")):
        off = FitRecipe(template_views=False)
        assert _recipe(*cmd, "--no-template-views") == off == _recipe(*cmd, "--own-template")
        shaped = FitRecipe(adapted_shape=True)
        assert _recipe(*cmd, "--adapted-shape") == shaped == _recipe(*cmd, "--adapt-shape")


def test_fit_makes_no_template_views():
    assert _recipe("fit", "a.png") == FitRecipe(template_views=False)
    assert _recipe("fit", "a.png", "--adapted-shape") == FitRecipe(adapted_shape=True, template_views=False)
