"""Edge distances of a template pose: the truncated oriented model->image term of the local
search (many poses at once) and the robust score (m2i + image->model) that ranks results.
"""

from __future__ import annotations

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template

from .chamfer import ChamferScore, fast_oriented_lookup, image_to_model, model_to_image
from .edges import N_ORIENT, EdgeMap, edge_map, orientation_bin
from .model_edges import ModelEdges, image_orientation, model_edges, project_points, visible_points
from .work_frame import TAU_FRAC, WorkFrame, grow_box

MAX_REFINE_POINTS = 300


class PoseScorer:
    """Scores poses of one template against one edge map (one pyramid level)."""

    def __init__(
        self,
        me: ModelEdges,
        mesh,
        em: EdgeMap,
        K: Intrinsics,
        tau: float,
        region=None,
        n_points: int = MAX_REFINE_POINTS,
    ) -> None:
        self.me, self.mesh, self.em, self.K, self.tau = me, mesh, em, K, tau
        self.n_points = n_points
        self.region = region  # i2m region in this level's px (None: the projected box)

    def visible(self, pose: Pose) -> np.ndarray:
        """Indices of the model edge points visible at ``pose`` (depth test at reduced size)."""
        from engine.render.renderer import get_renderer

        # Visibility at reduced size: occlusion is a coarse property.
        Kv = self.K
        while max(Kv.width, Kv.height) > 160:
            Kv = Kv.scaled(0.5)
        g = get_renderer().render(self.mesh, pose, Kv)
        return visible_points(self.me, pose, Kv, g.depth)

    def subset(self, idx: np.ndarray, pose: Pose):
        """At most ``n_points`` of the visible points (evenly spread) and their orientation bins."""
        n = self.n_points
        if len(idx) > n:
            idx = idx[np.linspace(0, len(idx) - 1, n).round().astype(np.int64)]
        bins = orientation_bin(image_orientation(self.me, idx, pose, self.K), N_ORIENT)
        return idx, bins

    def m2i_many(self, R: np.ndarray, t: np.ndarray, idx: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """Truncated oriented m2i of the points ``idx`` (bins fixed) under poses R (P,3,3), t (P,3)."""
        if len(idx) == 0:
            return np.full(len(R), self.tau)
        uv, z = project_points(self.me.points[idx], R, t, self.K)
        d = fast_oriented_lookup(self.em, uv, bins.astype(np.int32))
        d = np.where(z > 0, d, np.float32(self.tau))
        return d.mean(-1)

    def full(self, pose: Pose, idx: np.ndarray | None = None) -> ChamferScore:
        """The chamfer score of ``pose`` over the points ``idx`` (default: those visible)."""
        if idx is None:
            idx = self.visible(pose)
        if len(idx) == 0:
            H, W = self.em.shape
            return ChamferScore(float(np.hypot(H, W)), self.tau, self.tau, 0, 0)
        uv, _ = project_points(self.me.points[idx], pose.R, pose.t, self.K)
        bins = orientation_bin(image_orientation(self.me, idx, pose, self.K), N_ORIENT)
        plain = float(model_to_image(self.em, uv, None, None))
        m2i = float(model_to_image(self.em, uv, bins, self.tau))
        i2m, n = image_to_model(self.em, uv, self.tau, region=self.region)
        return ChamferScore(plain, m2i, i2m, int(len(idx)), n)


def score_pose(
    image: np.ndarray, template: Template, pose: Pose, K: Intrinsics, tau_px: float | None = None
) -> ChamferScore:
    """Plain (Eq. 1.1) and robust distances of ``template`` in ``pose`` over ``image`` at the
    image's own resolution (pixels). ``tau_px`` defaults to 6% of the projected box size."""
    H, W = image.shape[:2]
    Kimg = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    mesh = template.search
    me = model_edges(mesh)
    from engine.render.renderer import get_renderer

    g = get_renderer().render(mesh, pose, Kimg)
    idx = visible_points(me, pose, Kimg, g.depth)
    if tau_px is None:
        bb = g.bbox
        tau_px = TAU_FRAC * (max(bb[2], bb[3]) if bb else max(W, H))
    em = edge_map(image, truncate=tau_px)
    return PoseScorer(me, mesh, em, Kimg, tau_px).full(pose, idx)


def robust_score(tpl: Template, pose: Pose, wf: WorkFrame, visible: np.ndarray | None = None) -> ChamferScore:
    """Plain and robust distances of ``tpl`` in ``pose`` at the work frame's fine level (the
    image->model part over the caller's box grown by 5 %); ``visible`` reuses a visibility."""
    em, K, tau = wf.fine
    mesh = tpl.search
    return PoseScorer(model_edges(mesh), mesh, em, K, tau, region=grow_box(wf.box, 0.05)).full(pose, visible)
