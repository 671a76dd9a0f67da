"""What a fit takes in, checked: the template named by ``model`` (``resolve_template``, the
``TemplateById`` mixin of Fit and CompactFit), the image array, the intrinsics (default:
``Intrinsics.default``, f = 1.2 x the long side: 768 px for 640 x 480), a pose (Pose, dict or
JSON text), a stored fit's adapted height, and the edge distance of a given pose.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.errors import InputError
from engine.core.imageio import channels_of
from engine.core.mesh import Template
from engine.templates.shape import stretched


def resolve_template(model) -> Template:
    """A Template object, or a template id looked up in engine.templates.registry (NotFoundError)."""
    if isinstance(model, Template):
        return model
    if not isinstance(model, str) or not model:
        raise InputError("model must be a template id such as 'sedan'")
    from engine.templates.registry import get_template

    return get_template(model)


class TemplateById:
    """``template``: the Template named by ``model``, stretched to ``height_scale``
    (engine.templates.shape), looked up once (or the one given as ``_template``)."""

    model: str
    _template: Template | None
    height_scale: float = 1.0

    @property
    def template(self) -> Template:
        """The Template, stretched to ``height_scale``; looked up on first use."""
        if self._template is None:
            self._template = stretched(resolve_template(self.model), self.height_scale)
        return self._template


def stored_height(meta: dict) -> float:
    """The adapted height of a stored fit's meta (1.0 for fits stored before it existed)."""
    shape = meta.get("shape") or {}
    try:
        h = float((shape.get("params") or {}).get("height_scale", 1.0))
    except (AttributeError, TypeError, ValueError):
        raise InputError("stored fit has a malformed shape") from None
    if not math.isfinite(h) or h <= 0:
        raise InputError(f"stored fit has a height scale of {h}, not a positive number")
    return h


def check_image(image, spectrum: str) -> np.ndarray:
    C = channels_of(spectrum)
    if not isinstance(image, np.ndarray) or image.size == 0:
        raise InputError("image is empty or not an image array")
    img = image[..., None] if image.ndim == 2 else image
    if img.ndim != 3 or img.shape[2] != C:
        raise InputError(f"a {spectrum} image needs {C} channel(s), got an array of shape {image.shape}")
    if min(img.shape[:2]) < 8:
        raise InputError(f"image is {img.shape[1]}x{img.shape[0]} pixels, too small to fit")
    return np.ascontiguousarray(img, dtype=np.float32)


def intrinsics_for(intrinsics, W: int, H: int) -> Intrinsics:
    if intrinsics is None:
        return Intrinsics.default(W, H)
    if isinstance(intrinsics, str):
        return Intrinsics.parse(intrinsics, W, H)
    if isinstance(intrinsics, Intrinsics):
        return Intrinsics(intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, W, H)
    raise InputError("intrinsics must be 'fx,fy,cx,cy' or an Intrinsics")


def pose_of(pose) -> Pose:
    if isinstance(pose, Pose):
        return pose
    if isinstance(pose, str):
        return Pose.parse(pose)
    return Pose.from_dict(pose)


# A fit whose front/rear probability (engine.pose.front_rear) is below TWIN_P keeps its
# turned-round twin's pose, and the matcher compares it both ways (engine.matching.twin).
TWIN_P = 0.8


def kept_twin(details: dict) -> dict | None:
    """The pose search's twin ``{"model", "pose"}`` when its front/rear p is below TWIN_P, else
    None. Worked number: p 0.62 keeps the twin, p 0.93 does not."""
    fr, twin = details.get("front_rear") or {}, details.get("twin")
    if twin is None or float(fr.get("p", 1.0)) >= TWIN_P:
        return None
    return {"model": str(twin["model"]), "pose": twin["pose"]}


def twin_json(twin: dict | None) -> dict | None:
    """A kept twin as stored JSON (``twin_of`` reverses it)."""
    return None if twin is None else {"model": twin["model"], "pose": twin["pose"].to_dict()}


def twin_of(meta: dict) -> dict | None:
    """The twin of a stored fit's meta (None for fits stored before it existed, or without one)."""
    t = meta.get("twin")
    return None if not t else {"model": str(t["model"]), "pose": Pose.from_dict(t["pose"])}


def chamfer_at(img: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> float:
    """Eq. 1.1 of a given pose (engine.pose.scoring.score_pose)."""
    from engine.pose.scoring import score_pose

    return float(score_pose(img, template, pose, K).plain)
