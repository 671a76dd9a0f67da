"""Fitting uploads with the engine, and the fit's preview PNGs.

One place turns API form fields into ``engine.matching.fit.fit_image`` calls, so the routers, the
enrollment jobs and recognition fit alike. Previews are drawn at most ``PREVIEW_LONG_SIDE``
pixels on the long side (a 6000 x 4000 photo previews at 1280 x 853) so a large upload never
makes the renderer draw a huge frame.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import cv2
import numpy as np

from app.services.previews import PreviewStore
from app.services.uploads import Upload
from engine.core.errors import InputError
from engine.matching.fit import Fit
from engine.matching.previews import preview_overlay, preview_rerendered
from engine.matching.recipe import FitRecipe

PREVIEW_LONG_SIDE = 1280


@dataclass(frozen=True)
class FitOptions:
    """What a caller may say about one image (all optional; text as sent in the form)."""

    spectrum: str = "visible"
    bbox: str | None = None
    intrinsics: str | None = None
    model: str | None = None
    pose: str | None = None

    def __post_init__(self) -> None:
        if self.pose and not self.model:
            raise InputError("a pose needs a model: send 'model' (the template id) with 'pose'")


def _blank(text: str | None) -> str | None:
    return text if text is not None and text.strip() else None


def fit_recipe(settings) -> FitRecipe:
    """The service's fit (engine.matching.recipe): ``VMATCH_ADAPTED_SHAPE`` (the search tries
    stretched heights, engine.templates.shape) and ``VMATCH_TEMPLATE_VIEWS`` (every searched
    image fitted under each shared car template too, engine.matching.template_views)."""
    return FitRecipe(adapted_shape=settings.adapted_shape, template_views=settings.template_views)


def fit_upload(upload: Upload, opts: FitOptions, settings, with_views: bool = False) -> tuple[Fit, np.ndarray]:
    """Decode and fit one upload with the service's recipe (``fit_recipe(settings)``); returns
    (fit, decoded image). Engine errors pass through. ``with_views`` False leaves the template
    views out even when the settings ask for them (a probe gets them later, only when the
    enrolled fits have them: ``fit_recipe(settings).add_views``)."""
    image = upload.decode(opts.spectrum)
    recipe = fit_recipe(settings) if with_views else fit_recipe(settings).without_views()
    fit = recipe.fit(image, opts.spectrum, bbox=_blank(opts.bbox), intrinsics=_blank(opts.intrinsics),
                     model=_blank(opts.model), pose=_blank(opts.pose))
    return fit, image


def fit_json(fit: Fit) -> dict:
    """The contract's fit result with non-finite numbers (inf, NaN) as null, so it is JSON."""
    return finite(fit.to_json())


def finite(obj):
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj


def preview_scale(fit: Fit, image: np.ndarray) -> tuple[Fit, np.ndarray]:
    """The fit and image scaled so the long side is at most PREVIEW_LONG_SIDE (same object if
    already small enough)."""
    H, W = image.shape[:2]
    s = PREVIEW_LONG_SIDE / max(H, W)
    if s >= 1:
        return fit, image
    K = fit.intrinsics.scaled(s)
    small = cv2.resize(image, (K.width, K.height), interpolation=cv2.INTER_AREA)
    if small.ndim == 2:
        small = small[..., None]
    return dataclasses.replace(fit, intrinsics=K, _cache={}), small


def fit_previews(fit: Fit, image: np.ndarray, store: PreviewStore) -> dict:
    """Write the overlay and re-rendered previews; returns their URLs."""
    f, img = preview_scale(fit, image)
    return {"overlay": store.save("overlay", preview_overlay(f, img)),
            "rerendered": store.save("rerendered", preview_rerendered(f, img))}


def overlay_preview(fit: Fit, image: np.ndarray, store: PreviewStore) -> str:
    """Write only the overlay preview (template edges over the image); returns its URL."""
    f, img = preview_scale(fit, image)
    return store.save("overlay", preview_overlay(f, img))


def thumbnail_png(image: np.ndarray, long_side: int) -> bytes:
    """A small PNG of the decoded image (long side ``long_side`` px) for the gallery viewer."""
    from engine.core.imageio import encode_png

    H, W = image.shape[:2]
    s = min(1.0, long_side / max(H, W))
    if s < 1:
        image = cv2.resize(image, (max(1, round(W * s)), max(1, round(H * s))), interpolation=cv2.INTER_AREA)
    return encode_png(image)
