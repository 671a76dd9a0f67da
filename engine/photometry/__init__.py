"""Hou et al.'s reflectance side: uniform body albedo (Eqs. 1.3-1.5, ``reflectance`` on
``light_model`` and ``paint_tones``), SH lighting (Eq. 1.6, ``lighting``), the per-texel
albedo map (``albedo_map``), relighting (Eq. 1.9) and the normalised matching distance
(Eq. 1.10, ``relight``)."""

from .albedo_map import TexelMap, estimate_albedo_map, regularised_albedo
from .lighting import estimate_lighting
from .reflectance import AlbedoEstimate, AlbedoSettings, estimate_albedo, estimate_albedo_from_render
from .relight import nmd, relight_texels

__all__ = [
    "TexelMap",
    "estimate_albedo_map",
    "regularised_albedo",
    "estimate_lighting",
    "AlbedoEstimate",
    "AlbedoSettings",
    "estimate_albedo",
    "estimate_albedo_from_render",
    "nmd",
    "relight_texels",
]
