"""Model determination and 6-DOF pose recovery from one image (Hou et al., "Model
Determination" and "Pose Recovery", Eq. 1.1).

Pipeline of ``recover_pose``:

1. **Where**: the caller's ``bbox``. Without one (``engine.pose.no_box``): rough poses
   (coarse + quick search of all templates) in the best boxes of ``engine.pose.locate`` give
   projected boxes, and the search below runs in up to four of them as if given (located
   boxes are rough; a fitted outline bounds the vehicle well); the fit of lowest
   ``choice_cost`` wins. Each box is cut out with a margin and resized so the vehicle is
   ``WORK_SIZE`` px across
   (the *work frame*, ``engine.pose.work_frame``: ``K`` cropped and scaled, so a pose means
   the same in both frames). A box touching the image border holds a vehicle cut off there:
   its amodal hypotheses (the open sides stretched by 30 and 60 %) are placed as well, and
   every view placed by the box's closed sides alone (``engine.pose.coarse.anchored_layout``:
   its size from the closed axis, pushed against the closed side; ``details["open_sides"]``),
   in a frame that reaches past the image, where unseen model points cost half the truncation.
2. **Which model** (coarse search, ``engine.pose.coarse``): every template's viewpoint library (azimuth every 10 deg
   over the full circle x elevations 0-40 deg, ``engine.pose.library``) is placed into the
   box over a few scales and shifts and scored with the truncated oriented model->image
   distance, all at once in numpy (layouts re-projected at the distance the box implies).
   Per template the two best distinct placements, plus the front/rear and mirror
   alternatives of the best (azimuth 180 - a, a + 180 and -a), become 3D poses.
   **Adapted shape** (``PoseSearchSettings.adapted_shape``, off by default; ``engine.templates.shape``): the
   two templates best after their quick search (step 3's first part) are also placed and
   quick-searched stretched in height by 1.2 and 1.4 (a tall cabin: an MPV's, a toy's); a
   stretched variant is one template with another height, so it takes no refinement slot
   from the runner-up template and wins only on the same terms (choice cost, with a mild
   prior against stretching,
   ``engine.pose.choice.SHAPE_WEIGHT``). The fit's ``shape`` reports the height that won.
3. **Pose** (local search, the paper's; ``engine.pose.local_search``): every candidate gets a quick search on the coarse
   level first (ranking unrefined placements is unreliable); then from the best result of
   each of the three best templates (the paper refines two; one more costs little and
   catches close calls), 27 translation and 27 rotation perturbations (3 x 3 x 3 each) are scored together
   (vectorised projection + distance-transform lookup); the best is accepted when it lowers
   the distance, else the step is halved; the step starts from the current distance; when it
   stops above a threshold a large jump is tried to leave a local minimum. Coarse-to-fine
   over a 2-level pyramid; visibility (depth render) is refreshed only at accepted poses.
4. Template and flip are chosen together (``engine.pose.choice``): each refined template's three
   flips (azimuth 180 - a, a + 180, -a: the best library view near each, placed into the box
   the refined pose fills) are searched briefly; they, the refined results and the other
   templates' best quick results are ranked by ``choice_cost`` = robust distance x (1 + 0.5
   shading residual + 0.25 window ratio + 0.5 front-minus-rear lamp redness)
   (``engine.pose.appearance``: one albedo x SH on the body, dark windows, red tail lamps at
   the rear); the two best are refined on the fine level if they were not, and then the
   camera priors weigh in (the projected box must fill the caller's box, the camera must
   not be below the ground). Edges alone confuse a box-like outline with its flips and
   near-alike templates.
   **Front or rear** (``engine.pose.front_rear``): the best pose of the winner's other end
   (within 35 deg of a + 180 or 180 - a, ``engine.pose.choice.turned_twin``) is kept to the
   end and refined on the fine level as the winner was; the log ratio of its cost to the
   winner's and a lamp cue (lamp-red pixels: the pose showing more of its rear is the
   likelier) give the calibrated probability that the winner is the right end; below 0.5
   the twin wins (the fit's ``front_rear``: the end seen, front |a| <= 60, rear >= 120, else
   side, and that probability).
5. **Polish** (``engine.pose.in_box.polish``): the winner searched once more on the fine
   level with all its visible edge points; kept when its robust distance drops.

Distances are reported in pixels of the caller's image. Worked number: a work frame scaled
by 0.5 from the photo turns a 2.0 px work distance into 4.0 px.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.camera import Intrinsics
from engine.core.errors import InputError

from .in_box import DEFAULT_SEARCH, PoseEstimate, PoseSearchSettings, recover_in_box
from .no_box import recover_without_box

__all__ = ["PoseEstimate", "PoseSearchSettings", "recover_pose", "check_inputs"]


def check_inputs(image: np.ndarray, bbox):
    """The box as four floats (None without one); InputError for a bad image or box."""
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.size == 0:
        raise InputError("the image must be an (H, W) or (H, W, C) array")
    H, W = img.shape[:2]
    if min(H, W) < 32:
        raise InputError(f"the image is {W}x{H} pixels; pose recovery needs at least 32 pixels on each side")
    if bbox is None:
        return None
    try:
        x, y, w, h = (float(v) for v in bbox)
    except (TypeError, ValueError):
        raise InputError("bbox must be four numbers x,y,w,h") from None
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise InputError("bbox must have a positive width and height")
    if x < -0.5 or y < -0.5 or x + w > W + 0.5 or y + h > H + 0.5:
        raise InputError(f"bbox {x:g},{y:g},{w:g},{h:g} lies outside the {W}x{H} image")
    if w < 8 or h < 8:
        raise InputError("bbox is smaller than 8 pixels; the vehicle is too small to fit")
    return (x, y, w, h)


def recover_pose(
    image: np.ndarray, K: Intrinsics, bbox=None, templates=None, settings: PoseSearchSettings = DEFAULT_SEARCH
) -> PoseEstimate:
    """Choose the template and recover its pose from one image (see module docstring).

    ``image``: engine float image (H, W, C) in [0, 1]; ``K``: the camera (its width/height
    are taken from the image); ``bbox`` [x, y, w, h] of the vehicle when known; ``templates``
    a list of ``engine.core.mesh.Template`` (default: all of ``engine.templates.registry``);
    ``settings`` the search's options (``PoseSearchSettings``): with ``adapted_shape`` the
    leading templates' stretched heights are tried too (step 2; ``PoseEstimate.template`` is
    then the winner's, stretched or not).
    Raises InputError for a bad image/bbox and NoVehicleFound when nothing fits.
    """
    box = check_inputs(image, bbox)
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    H, W = img.shape[:2]
    K = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    if templates is None:
        from engine.templates.registry import list_templates

        templates = list_templates()
    templates = list(templates)
    if not templates:
        raise InputError("no templates to fit")
    if box is None:
        return recover_without_box(img, K, templates, settings)
    return recover_in_box(img, K, box, templates, settings)
