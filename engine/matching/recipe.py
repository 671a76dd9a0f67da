"""``FitRecipe``: how an image is fitted, one value from the setting to the CLI flag to the cache.

Every caller that fits an image (the service's ``app.services.fitting``, ``vmatch fit`` and
``vmatch match``, ``vmatch evaluate``'s ``fit_gallery``, ``bench/bench_real_fit.py``) builds one
``FitRecipe`` and calls ``recipe.fit(...)`` instead of calling ``fit_image`` and then
``with_template_views`` itself. One name per option everywhere:

- ``adapted_shape`` (setting ``VMATCH_ADAPTED_SHAPE``, flag ``--adapted-shape``; off by default):
  the pose search also tries the leading templates stretched in height (engine.templates.shape);
- ``template_views`` (setting ``VMATCH_TEMPLATE_VIEWS``, flags ``--template-views`` /
  ``--no-template-views``; on by default in the service and the evaluation): a searched fit is
  also made under every shared car template (engine.matching.template_views).

``cache_tag`` is what the recipe adds to a fit cache key ("" for the plain fit, ``"|views"``,
``"|shape"``, ``"|views|shape"``: the strings ``fit_gallery`` always used, so caches stay
valid). A fit made with the caller's model and pose is no search: neither option changes it
(``searched(False)`` is the recipe that then applies; its tag is "").
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .fit import Fit, fit_image
from .template_views import with_template_views


@dataclass(frozen=True)
class FitRecipe:
    """How an image is fitted (module docstring). ``FitRecipe()`` is the service's default
    fit: template views on, adapted shape off."""

    adapted_shape: bool = False
    template_views: bool = True

    def fit(
        self,
        image: np.ndarray,
        spectrum: str = "visible",
        bbox=None,
        intrinsics=None,
        model=None,
        pose=None,
        fit_fn=None,
        view=None,
    ) -> Fit:
        """``fit_image`` with this recipe's options, then the template views when asked for
        (``with_template_views``: only a fit whose template was chosen among several gets
        them). ``view``: the caller's prior on the end seen (engine.pose.view_prior), a fact of
        the image like its box, not of the recipe. ``fit_fn`` replaces ``fit_image`` (same
        signature; tests count calls with it)."""
        extra = {"view": view} if view is not None else {}
        fit = (fit_fn or fit_image)(
            image,
            spectrum,
            bbox=bbox,
            intrinsics=intrinsics,
            model=model,
            pose=pose,
            adapted_shape=self.adapted_shape,
            **extra,
        )
        return self.add_views(image, fit)

    def add_views(self, image: np.ndarray, fit: Fit) -> Fit:
        """``fit`` with its template views when this recipe asks for them (in place, returned)."""
        return with_template_views(image, fit) if self.template_views else fit

    def without_views(self) -> FitRecipe:
        """This recipe with the template views off (a probe fitted before its views are known
        to be needed: ``add_views`` of the full recipe adds them later)."""
        return replace(self, template_views=False)

    def searched(self, searched: bool = True) -> FitRecipe:
        """The recipe that applies to a fit that searches its pose (``searched``) or is given
        model and pose (neither option does anything then: the plain recipe)."""
        return self if searched else FitRecipe(adapted_shape=False, template_views=False)

    @property
    def cache_tag(self) -> str:
        """What this recipe adds to a fit cache key (module docstring).

        >>> FitRecipe().cache_tag, FitRecipe(adapted_shape=True, template_views=False).cache_tag
        ('|views', '|shape')
        """
        return ("|views" if self.template_views else "") + ("|shape" if self.adapted_shape else "")

    def describe(self) -> dict[str, str]:
        """The report's words for the recipe: ``templates`` "shared" / "own", ``shape``
        "adapted" / "template"."""
        return {
            "templates": "shared" if self.template_views else "own",
            "shape": "adapted" if self.adapted_shape else "template",
        }


DEFAULT_RECIPE = FitRecipe()  # the service's default fit (a shared frozen value, for defaults)
