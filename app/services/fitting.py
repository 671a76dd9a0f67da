"""Fitting uploads with the engine, and the fit's preview PNGs.

One place turns API form fields into ``engine.matching.recipe.FitRecipe`` fits, so the routers, the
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

from app.services import progress
from app.services.previews import PreviewStore
from app.services.uploads import Upload
from engine.core.camera import Intrinsics, Pose
from engine.core.errors import InputError, VmatchError
from engine.core.mesh import Template
from engine.matching.fit import Fit, resolve_template
from engine.matching.frame import box_into, fit_out_of, intrinsics_into, rescaled
from engine.matching.previews import preview_overlay, preview_rerendered
from engine.matching.recipe import FitRecipe
from engine.matching.work_view import bbox_numbers, parse_bbox
from engine.pose.view_prior import check_view

PREVIEW_LONG_SIDE = 1280


@dataclass(frozen=True)
class FitOptions:
    """What a caller may say about one image (all optional; text as sent in the form)."""

    spectrum: str = "visible"
    bbox: str | None = None
    intrinsics: str | None = None
    model: str | None = None
    pose: str | None = None
    view: str | None = None  # front, rear or side: the caller's prior on the end seen

    def __post_init__(self) -> None:
        if self.pose and not self.model:
            raise InputError("a pose needs a model: send 'model' (the template id) with 'pose'")
        check_view(_blank(self.view))


def _blank(text: str | None) -> str | None:
    return text if text is not None and text.strip() else None


def fit_recipe(settings) -> FitRecipe:
    """The service's fit (engine.matching.recipe): ``VMATCH_ADAPTED_SHAPE`` (the search tries
    stretched heights, engine.templates.shape) and ``VMATCH_TEMPLATE_VIEWS`` (every searched
    image fitted under each shared car template too, engine.matching.template_views)."""
    return FitRecipe(adapted_shape=settings.adapted_shape, template_views=settings.template_views)


@dataclass(frozen=True)
class PreparedImage:
    """An upload decoded for fitting with its options parsed and checked: nothing is left to
    refuse it but the fit itself. ``scale`` is the decoded image's size over the file's (1.0
    unless larger than ``fit_max_side``, engine.matching.frame); ``bbox`` and ``intrinsics`` are
    in the file's pixels; ``template`` and ``pose`` what ``model`` and ``pose`` named."""

    upload: Upload
    opts: FitOptions
    image: np.ndarray
    scale: float
    bbox: list[float] | None = None
    intrinsics: Intrinsics | None = None
    template: Template | None = None
    pose: Pose | None = None


def prepare_upload(upload: Upload, opts: FitOptions, settings) -> PreparedImage:
    """Decode the upload (reduced when large) and parse its box, intrinsics, model and pose, so
    a request with several images refuses a bad one before fitting any. InputError naming the
    part ("target 'b.png': bbox must be ...")."""
    with progress.stage("decode"):  # the stages of a request followed by its client (app.services.progress)
        image, s = upload.decode_for_fit(opts.spectrum, settings.fit_max_side)
    W, H = upload.info.width, upload.info.height
    try:
        box = _blank(opts.bbox)
        parse_bbox(box, W, H)  # refuses a box outside the image
        text_k, model, pose = _blank(opts.intrinsics), _blank(opts.model), _blank(opts.pose)
        return PreparedImage(
            upload,
            opts,
            image,
            s,
            bbox=None if box is None else bbox_numbers(box),
            intrinsics=None if text_k is None else Intrinsics.parse(text_k, W, H),
            template=None if model is None else resolve_template(model),
            pose=None if pose is None else Pose.parse(pose),
        )
    except VmatchError as exc:
        raise type(exc)(f"{upload.label}: {exc}") from None


def fit_prepared(p: PreparedImage, settings, template_views: bool = False) -> tuple[Fit, np.ndarray]:
    """Fit a prepared upload with the service's recipe (``fit_recipe(settings)``); returns (fit,
    decoded image). ``template_views`` False leaves the template views out even when the settings
    ask for them (a probe gets them later, only when the enrolled fits have them: ``add_views``).
    A reduced image is fitted in its own frame and the fit told in the file's pixels."""
    s = p.scale
    W, H = p.upload.info.width, p.upload.info.height
    recipe = fit_recipe(settings) if template_views else fit_recipe(settings).without_views()
    with progress.stage("fit"):  # recipe.fit in its two stages: the search, then the views
        fit = recipe.without_views().fit(
            p.image,
            p.opts.spectrum,
            bbox=box_into(p.bbox, s),
            intrinsics=intrinsics_into(p.intrinsics, s, W, H),
            model=p.template,
            pose=p.pose,
            view=_blank(p.opts.view),
        )
    if template_views:
        with progress.stage("views"):
            fit = recipe.add_views(p.image, fit)
    return fit_out_of(fit, s, W, H), p.image


def fit_upload(upload: Upload, opts: FitOptions, settings, template_views: bool = False) -> tuple[Fit, np.ndarray]:
    """``prepare_upload`` then ``fit_prepared``: decode, check and fit one upload."""
    return fit_prepared(prepare_upload(upload, opts, settings), settings, template_views)


def add_views(recipe, image: np.ndarray, fit: Fit) -> Fit:
    """``recipe.add_views`` for a fit from ``fit_upload`` and its (maybe reduced) image: the views
    are searched in the image's frame and told in the fit's. In place, returned."""
    k = image.shape[1] / fit.intrinsics.width
    if k == 1.0:
        return recipe.add_views(image, fit)
    inner = recipe.add_views(image, rescaled(fit, k, image.shape[1], image.shape[0]))
    fit.template_views = {
        t: rescaled(v, 1.0 / k, fit.intrinsics.width, fit.intrinsics.height) for t, v in inner.template_views.items()
    }
    return fit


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
    s = min(1.0, PREVIEW_LONG_SIDE / max(fit.intrinsics.width, fit.intrinsics.height))
    if s == 1.0 and image.shape[:2] == (fit.intrinsics.height, fit.intrinsics.width):
        return fit, image
    K = fit.intrinsics.scaled(s)  # the image may be a reduced decode of the fit's (fit_upload)
    small = cv2.resize(image, (K.width, K.height), interpolation=cv2.INTER_AREA)
    if small.ndim == 2:
        small = small[..., None]
    return dataclasses.replace(fit, intrinsics=K, _cache={}), small


def fit_previews(fit: Fit, image: np.ndarray, store: PreviewStore) -> dict:
    """Write the overlay and re-rendered previews; returns their URLs."""
    with progress.stage("previews"):
        f, img = preview_scale(fit, image)
        return {
            "overlay": store.save("overlay", preview_overlay(f, img)),
            "rerendered": store.save("rerendered", preview_rerendered(f, img)),
        }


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
