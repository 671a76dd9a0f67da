"""The 3D model-driven matcher end to end: ``fit_image`` (template and pose, albedo,
lighting, per-texel albedo), ``FitRecipe`` (which options a caller's fit uses) and comparing
two fits (``match_fits``, ``nmd_against_many``)."""

from .fit import Fit, fit_image
from .match import METHODS, MatchResult, match_fits, nmd_against_many
from .recipe import FitRecipe

__all__ = ["Fit", "FitRecipe", "fit_image", "METHODS", "MatchResult", "match_fits", "nmd_against_many"]
