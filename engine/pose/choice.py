"""The final choice of template and flip: refined results, their front/rear/mirror flips and
the other templates' best quick results ranked by edges x shading (``choice_cost``).
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template

from .appearance import shading_factor
from .coarse import Candidate, angle_diff, angle_diff_many, flip_azimuths
from .library import aimed_pose, view_library
from .local_search import QUICK_ITER, QUICK_POINTS, refine_candidate
from .model_edges import model_edges, project_points
from .work_frame import WorkFrame

# Final choice (``joint_choice``): candidates ranked by ``choice_cost`` = robust distance x
# engine.pose.appearance.shading_factor.
FLIP_KEEP = 1.5  # flips (and other templates' quick results) this far behind on edges: not judged by shading
RIVAL_DEG = 20.0  # a candidate this far from the winner's azimuth is a rival answer, not the same one


def flipped_candidates(cand: Candidate, wf: WorkFrame) -> list[Candidate]:
    """The candidate's pose turned to azimuths 180 - a, a + 180 and -a about the vehicle's
    centre: same camera distance and elevation, the centre kept on the same pixel."""
    me = model_edges(cand.template.search)
    c = me.centre
    C = cand.pose.camera_center - c
    az = math.degrees(math.atan2(C[1], C[0])) % 360.0
    el = math.degrees(math.atan2(C[2], math.hypot(C[0], C[1])))
    d = float(np.linalg.norm(C))
    uv, _ = project_points(c[None], cand.pose.R, cand.pose.t, wf.K)
    lib = view_library(cand.template.search)
    out = []
    for fa in flip_azimuths(az):
        # The nearest library view's visible points stand in for a render (a quick search).
        v = int(np.argmin(angle_diff_many(lib.azimuth, fa) + np.abs(lib.elevation - el)))
        out.append(Candidate(cand.template, aimed_pose(fa, el, d, c, wf.K, uv[0]), None, cand.coarse, v,
                             lib.point_idx[v][lib.weight[v] > 0]))
    return out


def projected_box(tpl: Template, pose: Pose, K: Intrinsics) -> list[float]:
    """[x, y, w, h] of the projected render mesh's vertices, clipped to the image."""
    uv, z = project_points(tpl.render.vertices, pose.R, pose.t, K)
    uv = uv[z > 0]
    if len(uv) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    lo = np.maximum(uv.min(0), -0.5)
    hi = np.minimum(uv.max(0), [K.width - 0.5, K.height - 0.5])
    return [float(lo[0]), float(lo[1]), float(max(hi[0] - lo[0], 0)), float(max(hi[1] - lo[1], 0))]


def joint_choice(img, K, wf: WorkFrame, refined: list[Candidate], quick: dict[str, list[Candidate]],
                 flips: bool = True) -> tuple[Candidate, dict[str, float], float, float]:
    """Template and flip chosen together (step 4 of the module docstring).

    The candidates: each refined template's result, its three flips after the quick search
    of the coarse candidates (library visibility, no render; ``flips``), and every other
    template's best quick result (within FLIP_KEEP of the best, as the flips). Each costs
    ``choice_cost`` (robust distance x shading factor, work-frame px); the lowest wins, and a
    winner that was not fully refined is refined on the fine level (kept if that lowers its
    cost). Returns (winner, model_scores: per template its lowest cost in caller px - so the
    chosen model has the lowest score; a template not judged by shading scores its robust
    distance x 2, the worst factor, above any judged cost since it is 1.5x behind -, the
    winner's cost in work-frame px, the *rival's* cost: the lowest among the candidates whose
    azimuth is more than RIVAL_DEG from the winner's - a flip or another view -, inf when
    none was judged; ``engine.pose.confidence`` reads the ratio of the two)."""
    cands = list(refined)
    done = {c.template.id for c in refined}
    cands += [q[0] for k, q in quick.items() if k not in done]
    if flips:
        tried = [refine_candidate(f, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0,
                                  rerender=False) for c in refined for f in flipped_candidates(c, wf)]
        # A flip far behind on the edges cannot win on shading (it saves a render each).
        best = min(c.score.robust for c in cands + tried)
        cands += [f for f in tried if f.score.robust <= FLIP_KEEP * best]
    # The same holds for the other templates' quick results (a render each).
    best = min(c.score.robust for c in cands)
    cands = [c for c in cands if any(c is r for r in refined) or c.score.robust <= FLIP_KEEP * best]
    costs = [choice_cost(img, K, c) for c in cands]
    i = int(np.argmin(costs))
    win, win_cost = cands[i], costs[i]
    if not any(win is r for r in refined):
        again = refine_candidate(win, wf, levels=(1,), jumps=0)
        again_cost = choice_cost(img, K, again)
        if again_cost < win_cost:
            win, win_cost = again, again_cost
            cands.append(again)
            costs.append(again_cost)
    scores: dict[str, float] = {}
    for c, v in zip(cands, costs):
        scores[c.template.id] = min(scores.get(c.template.id, math.inf), v / wf.scale)
    for k, q in quick.items():  # not judged by shading (FLIP_KEEP): the worst factor, 2
        scores.setdefault(k, 2.0 * q[0].score.robust / wf.scale)
    az = win.pose.azimuth_deg
    rival = min((v for c, v in zip(cands, costs) if angle_diff(c.pose.azimuth_deg, az) > RIVAL_DEG),
                default=math.inf)
    return win, scores, win_cost, float(rival)


def choice_cost(img: np.ndarray, K: Intrinsics, cand: Candidate) -> float:
    """The robust distance of a scored candidate (work-frame px) times its
    ``engine.pose.appearance.shading_factor`` (1 + 0.5 trimmed SH residual on the body +
    0.25 window/body grey ratio + 0.5 front-minus-rear lamp redness, in [0.85, 2.15]).
    Edges alone rank a box-like outline's flips
    and near-alike templates about equal; the shading does not. Worked number: robust
    3.0 px, residual 0.10, ratio 0.3 cost 3.0 * (1 + 0.05 + 0.075) = 3.38; its flip at
    2.9 px with residual 0.40 and ratio 1.0 costs 2.9 * (1 + 0.2 + 0.25) = 4.21 and loses
    despite the better edges."""
    return float(cand.score.robust * shading_factor(img, cand.template, cand.pose, K))
