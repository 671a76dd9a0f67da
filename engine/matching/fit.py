"""The fit pipeline: template + pose -> uniform albedo, SH lighting and per-texel albedo.

``fit_image(image, spectrum, bbox, intrinsics, model, pose, adapted_shape)``:
  1. Model and pose: given (``model`` id and ``pose``) or found by ``engine.pose.search``
     (with ``adapted_shape``, the template's adapted height too: engine.templates.shape).
     With both given the search is skipped; ``model_scores`` is then empty and
     ``chamfer_px`` is Eq. 1.1 of the given pose (``engine.pose.scoring.score_pose``).
     ``engine.matching.recipe.FitRecipe`` says which options a caller's fit uses.
  2. Work view (``engine.matching.work_view``): the projected template's box plus an 8 % margin, at native
     resolution up to ``FIT_MAX_SIDE`` (400 px; larger crops are area-downsampled together with the harmonic
     basis images, see WorkView, so the image model stays exact).
  3. Uniform albedo (engine.photometry.reflectance, Eqs. 1.3-1.5), SH lighting (engine.photometry.lighting,
     Eqs. 1.6-1.7), per-texel albedo map and raw texel colours (engine.photometry.albedo_map) on it.
  4. The match crop: the same box resized so its long side is ``WORK_LONG_SIDE`` (192 px),
     kept in the Fit with its intrinsics; relighting and NMD compare at that resolution.

Albedo normalisation: |s| = 1 (see engine.photometry.reflectance): rendered with ``sh_from_light(d, 1,
ambient)`` a body of albedo 0.6 fits 0.6 and its lighting fits ``sh_from_light(d, 1, ambient)``.

``Fit.to_json()`` is exactly the contract's "Fit result"; ``Fit.dumps()``/``Fit.loads()`` keep
everything a later match needs (maps, crop) in one compressed npz for a database.
"""

from __future__ import annotations

import io
import json
import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from engine.core.blas import single_thread_blas
from engine.core.camera import Intrinsics, Pose
from engine.core.errors import InputError
from engine.core.mesh import Template
from engine.photometry.albedo_map import TexelMap, estimate_albedo_map, raw_texel_colours, regularised_albedo
from engine.photometry.lighting import estimate_lighting
from engine.photometry.paint import paint_json
from engine.photometry.reflectance import estimate_albedo_from_render
from engine.pose.front_rear import front_rear_json, front_rear_view
from engine.pose.view_prior import check_view
from engine.render.renderer import RenderOutput, get_renderer
from engine.templates.shape import height_scale_of, shape_params, stretched

from .fit_inputs import (  # resolve_template and TemplateById are also imported from here
    TemplateById,
    chamfer_at,
    check_image,
    intrinsics_for,
    kept_twin,
    pose_of,
    resolve_template,
    stored_height,
    twin_json,
    twin_of,
)
from .work_view import parse_bbox, projected_box, work_crop, work_view


@dataclass(eq=False)
class Fit(TemplateById):
    """Everything known about one vehicle image after fitting (see module docstring).

    Texel arrays are per triangle of ``template.render``: ``albedo_map`` (F, C) NaN where
    unseen, ``albedo_count`` (F,) pixels behind each value, ``raw_texels``/``raw_count`` the
    image colours without shading removal. ``crop`` is the match crop (long side
    ``WORK_LONG_SIDE``) and ``crop_intrinsics`` its camera; ``mean_colour`` the body's average
    texture (raw image mean over the body samples). ``match_albedo`` (F, C) is the albedo map
    made comparable across views (engine.photometry.albedo_map.regularised_albedo: mirror fill, part
    colour, smoothed and shrunk pattern), what the "full" match compares; built by
    ``fit_image`` and stored by ``dumps`` (None: ``comparable_albedo`` builds it on demand).
    """

    model: str
    model_scores: dict
    pose: Pose
    intrinsics: Intrinsics
    chamfer_px: float | None
    albedo: np.ndarray
    sh: np.ndarray
    spectrum: str
    bbox: tuple[int, ...]  # (x, y, w, h)
    timings_ms: dict
    albedo_map: np.ndarray
    albedo_count: np.ndarray
    raw_texels: np.ndarray
    raw_count: np.ndarray
    mean_colour: np.ndarray
    crop: np.ndarray
    crop_intrinsics: Intrinsics
    crop_box: tuple[int, int, int, int]
    light_dir: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inlier_fraction: float = 0.0
    match_albedo: np.ndarray | None = None
    confidence: float | None = None  # engine.pose.confidence; 1.0 for a pose the caller gave
    evidence: dict = field(default_factory=dict)  # the pose search's choice_cost and rival_cost (work px)
    # Without a box: the vehicles the search saw, the winner first (engine.pose.no_box).
    candidates: list = field(default_factory=list)
    # The same image fitted under each shared car template (engine.matching.template_views),
    # {template id: Fit}; empty when not made. Comparisons use them when both fits have them.
    template_views: dict = field(default_factory=dict)
    height_scale: float = 1.0  # the adapted shape: the template stretched in height (engine.templates.shape)
    view_prior: str | None = None  # the caller's prior on the end seen (engine.pose.view_prior)
    # The end seen and the probability that the fit is not turned round (engine.pose.front_rear).
    front_rear: dict | None = None
    twin: dict | None = None  # {"model", "pose"} of the turned-round answer when front_rear p < TWIN_P
    # The box the winning pose search ran in: the caller's, or without one the rough box
    # engine.pose.no_box handed to the box search (None: no search). Template views search in it.
    search_box: tuple | None = None
    _template: Template | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def channels(self) -> int:
        """Channels of the image fitted: 3 visible, 1 nir."""
        return int(len(self.albedo))

    @property
    def texel_map(self) -> TexelMap:
        """The per-texel albedo map with its pixel counts."""
        return TexelMap(self.albedo_map, self.albedo_count)

    def comparable_albedo(self) -> np.ndarray:
        """``match_albedo``, built from the albedo map the first time it is needed."""
        if self.match_albedo is None:
            self.match_albedo = regularised_albedo(self.texel_map, self.template.render, self.albedo)
        return self.match_albedo

    def without_views(self) -> Fit:
        """This fit without its template views (its own template's comparison only), sharing
        its arrays; a render cache of its own."""
        return replace(self, template_views={}, _cache={})

    def crop_gbuf(self) -> RenderOutput:
        """The fit's own template rendered at the crop (cached: matches reuse it)."""
        g = self._cache.get("gbuf")
        if g is None:
            g = get_renderer().render(self.template.render, self.pose, self.crop_intrinsics)
            self._cache["gbuf"] = g
        return g

    def to_json(self) -> dict:
        """The contract's fit result."""
        return {
            "model": self.model,
            "category": self.template.category,
            "shape": shape_params(self.template),
            "confidence": None if self.confidence is None else float(self.confidence),
            "candidates": [dict(c) for c in self.candidates],
            "model_scores": {str(k): float(v) for k, v in self.model_scores.items()},
            "pose": self.pose.to_dict(),
            "intrinsics": self.intrinsics.to_dict(),
            "chamfer_px": None if self.chamfer_px is None else float(self.chamfer_px),
            "albedo": [float(a) for a in self.albedo],
            # The swatch a person sees, CIELAB + name: the body as photographed (engine.photometry.paint).
            "paint": paint_json(self.raw_texels, self.raw_count, self.template.render.face_parts),
            "sh": [[float(v) for v in row] for row in np.asarray(self.sh).reshape(-1, 9)],
            "spectrum": self.spectrum,
            "bbox": [int(v) for v in self.bbox],
            # "views": the template views' time, present when they were made (part of "total").
            "timings_ms": {
                k: float(self.timings_ms.get(k, 0.0))
                for k in ("model_selection", "pose", "albedo", "lighting", "views", "total")
                if k != "views" or k in self.timings_ms
            },
            "template_views": {
                t: {
                    "pose": v.pose.to_dict(),
                    "chamfer_px": v.chamfer_px,
                    "confidence": None if v.confidence is None else float(v.confidence),
                }
                for t, v in self.template_views.items()
            },
            **({"view_prior": self.view_prior} if self.view_prior else {}),
            "front_rear": front_rear_json(self.front_rear, self.pose),
        }

    def dumps(self) -> bytes:
        """Compressed npz bytes holding the whole fit (``Fit.loads`` reverses it)."""
        meta = self.to_json()
        meta.update(
            {
                "width": self.intrinsics.width,
                "height": self.intrinsics.height,
                "crop_intrinsics": {
                    **self.crop_intrinsics.to_dict(),
                    "width": self.crop_intrinsics.width,
                    "height": self.crop_intrinsics.height,
                },
                "crop_box": [int(v) for v in self.crop_box],
                "light_dir": [float(v) for v in self.light_dir],
                "inlier_fraction": float(self.inlier_fraction),
                "evidence": {k: (float(v) if math.isfinite(v) else None) for k, v in self.evidence.items()},
                "timings_ms_all": {k: float(v) for k, v in self.timings_ms.items()},
                "search_box": None if self.search_box is None else [float(v) for v in self.search_box],
                "twin": twin_json(self.twin),
                "format": 1,
            }
        )
        # Each template view is a whole fit of its own, stored as its dumps() bytes.
        views = {f"view:{t}": np.frombuffer(v.dumps(), dtype=np.uint8) for t, v in self.template_views.items()}
        buf = io.BytesIO()
        np.savez_compressed(
            buf,
            **views,  # type: ignore[arg-type]
            meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8),
            albedo_map=self.albedo_map.astype(np.float32),
            albedo_count=self.albedo_count.astype(np.int32),
            raw_texels=self.raw_texels.astype(np.float32),
            raw_count=self.raw_count.astype(np.int32),
            match_albedo=self.comparable_albedo().astype(np.float32),
            mean_colour=np.asarray(self.mean_colour, np.float64),
            # 16-bit keeps [0, 1] to 1.5e-5, well under 8-bit input quantisation.
            crop=np.rint(np.clip(self.crop, 0, 1) * 65535).astype(np.uint16),
        )
        return buf.getvalue()

    @classmethod
    def loads(cls, data: bytes, template: Template | None = None) -> Fit:
        """Rebuild a fit stored with ``dumps``; ``template`` overrides the lookup by id."""
        try:
            z = np.load(io.BytesIO(data), allow_pickle=False)
            meta = json.loads(bytes(z["meta"]).decode())
        except Exception:
            raise InputError("stored fit is not a vmatch fit (bad npz)") from None
        W, H = int(meta["width"]), int(meta["height"])
        ki, ci = meta["intrinsics"], meta["crop_intrinsics"]
        h = stored_height(meta)
        if template is not None:
            if height_scale_of(template) == 1.0:
                template = stretched(template, h)
            elif height_scale_of(template) != h:
                raise InputError(f"the template given is stretched {height_scale_of(template)}x, the stored fit {h}x")
        return cls(
            model=meta["model"],
            model_scores=dict(meta["model_scores"]),
            pose=Pose(np.array(meta["pose"]["R"]), np.array(meta["pose"]["t"])),
            intrinsics=Intrinsics(ki["fx"], ki["fy"], ki["cx"], ki["cy"], W, H),
            chamfer_px=meta["chamfer_px"],
            albedo=np.array(meta["albedo"], np.float64),
            sh=np.array(meta["sh"], np.float64),
            spectrum=meta["spectrum"],
            bbox=tuple(meta["bbox"]),
            timings_ms=dict(meta.get("timings_ms_all", meta["timings_ms"])),
            albedo_map=z["albedo_map"],
            albedo_count=z["albedo_count"],
            raw_texels=z["raw_texels"],
            raw_count=z["raw_count"],
            mean_colour=z["mean_colour"],
            crop=z["crop"].astype(np.float32) / 65535.0,
            crop_intrinsics=Intrinsics(ci["fx"], ci["fy"], ci["cx"], ci["cy"], int(ci["width"]), int(ci["height"])),
            crop_box=tuple(meta["crop_box"]),
            light_dir=np.array(meta["light_dir"]),
            inlier_fraction=float(meta["inlier_fraction"]),
            confidence=meta.get("confidence"),
            candidates=list(meta.get("candidates", [])),
            evidence={k: (math.inf if v is None else v) for k, v in meta.get("evidence", {}).items()},
            # Fits stored before the regularised map existed rebuild it on first use.
            match_albedo=z["match_albedo"] if "match_albedo" in z.files else None,
            _template=template,
            search_box=None if meta.get("search_box") is None else tuple(meta["search_box"]),
            template_views={f[5:]: cls.loads(bytes(z[f])) for f in z.files if f.startswith("view:")},
            height_scale=h,
            view_prior=check_view(meta.get("view_prior")),
            front_rear=meta.get("front_rear"),
            twin=twin_of(meta),
        )


def fit_image(
    image: np.ndarray,
    spectrum: str = "visible",
    bbox=None,
    intrinsics=None,
    model=None,
    pose=None,
    adapted_shape: bool = False,
    view: str | None = None,
) -> Fit:
    """Fit one vehicle image (engine.core.imageio float (H, W, C)); see the module docstring.

    ``model``: template id (or a Template); ``pose``: Pose, dict or JSON text. Both given:
    no search. ``model`` alone: pose search restricted to that template. Unknown model id:
    NotFoundError; a pose that leaves the vehicle behind the camera or outside the image:
    InputError. ``adapted_shape`` True: the search also tries the leading templates stretched in
    height (the adapted shape, engine.templates.shape; off by default, see that module's
    figures). With ``model`` and ``pose`` given there is no search and the template keeps its
    own height (a stretched fit's pose with its model id is not that fit). ``view`` (front,
    rear, side; engine.pose.view_prior): the caller's prior on the end seen, the search keeps
    only poses of that sector (a given pose is kept as given). BLAS runs on one thread
    meanwhile (engine.core.blas: thousands of small products).
    """
    view = check_view(view)
    with single_thread_blas():
        return _fit_image(image, spectrum, bbox, intrinsics, model, pose, adapted_shape, view)


def _fit_image(image, spectrum, bbox, intrinsics, model, pose, adapted_shape, view=None) -> Fit:
    t0 = time.perf_counter()
    img = check_image(image, spectrum)
    H, W = img.shape[:2]
    K = intrinsics_for(intrinsics, W, H)
    user_box = parse_bbox(bbox, W, H)
    timings = {"model_selection": 0.0, "pose": 0.0}
    chamfer_px = None
    scores: dict = {}
    if pose is not None and model is None:
        raise InputError("a pose needs a model: give the template id the pose belongs to")
    if pose is None:
        template_list = None if model is None else [resolve_template(model)]
        from engine.pose.search import PoseSearchSettings, recover_pose

        est = recover_pose(
            img,
            K,
            bbox=user_box,
            templates=template_list,
            settings=PoseSearchSettings(adapted_shape=adapted_shape, view=view),
        )
        # The winner's template: stretched when its adapted shape won (engine.templates.shape).
        template = est.template or resolve_template(model if model is not None else est.model)
        the_pose, chamfer_px, scores = est.pose, est.chamfer_px, dict(est.model_scores)
        timings.update({k: float(v) for k, v in est.timings_ms.items()})
        # The pose search's stages (edges, coarse, quick, shape, refine, choice, polish) for benchmarks.
        timings.update({f"pose.{k}": float(v) for k, v in est.details.get("stage_ms", {}).items()})
        confidence = float(est.details.get("confidence", 0.0))
        front_rear, twin = est.details.get("front_rear"), kept_twin(est.details)
        evidence = {k: est.details[k] for k in ("choice_cost", "rival_cost") if k in est.details}
        found_box = tuple(int(v) for v in est.bbox) if est.bbox is not None else None
        candidates = list(est.details.get("candidates", []))
        search_box = user_box or (
            tuple(float(v) for v in est.details["rough_box"]) if "rough_box" in est.details else found_box
        )
    else:
        template = resolve_template(model)
        the_pose = pose_of(pose)
        found_box = None
        confidence, evidence = 1.0, {}  # the caller's pose is taken as the truth
        front_rear, twin = {"view": front_rear_view(the_pose.azimuth_deg), "p": 1.0}, None
        candidates, search_box = [], None
    box = projected_box(template, the_pose, K)
    if pose is not None:
        chamfer_px = chamfer_at(img, template, the_pose, K)
    wv = work_view(img, K, template, the_pose, box)

    t1 = time.perf_counter()
    est_a, vals, basis, _ = estimate_albedo_from_render(wv.image, wv.gbuf, wv.basis, wv.pure, up=the_pose.R[:, 2])
    t2 = time.perf_counter()
    sh = estimate_lighting(vals, basis, est_a.albedo, est_a.inliers, prior=est_a.prior_sh())
    t3 = time.perf_counter()
    F = template.render.n_triangles
    off_edges = ~wv.gbuf.edges if wv.pure is None else (~wv.gbuf.edges & wv.pure)
    amap = estimate_albedo_map(wv.image, wv.gbuf, sh, F, basis=wv.basis, valid=off_edges)
    raw = raw_texel_colours(wv.image, wv.gbuf, F)
    t4 = time.perf_counter()
    crop, Kc, crop_box = work_crop(img, K, box)
    timings["albedo"] = 1e3 * ((t2 - t1) + (t4 - t3))
    timings["lighting"] = 1e3 * (t3 - t2)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    fit = Fit(
        model=template.id,
        model_scores=scores,
        pose=the_pose,
        intrinsics=K,
        chamfer_px=chamfer_px,
        albedo=est_a.albedo,
        sh=sh,
        spectrum=spectrum,
        bbox=user_box or found_box or box,
        timings_ms=timings,
        albedo_map=amap.values,
        albedo_count=amap.count,
        raw_texels=raw.values,
        raw_count=raw.count,
        mean_colour=vals.mean(axis=0),
        crop=crop,
        crop_intrinsics=Kc,
        crop_box=crop_box,
        light_dir=est_a.light_dir,
        inlier_fraction=est_a.inlier_fraction,
        confidence=confidence,
        evidence=evidence,
        candidates=candidates,
        search_box=search_box,
        _template=template,
        height_scale=height_scale_of(template),
        view_prior=view if pose is None else None,
        front_rear=front_rear,
        twin=twin,
    )
    t5 = time.perf_counter()
    fit.comparable_albedo()
    timings["albedo"] += 1e3 * (time.perf_counter() - t5)
    timings["total"] = 1e3 * (time.perf_counter() - t0)
    return fit
