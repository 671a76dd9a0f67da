"""Model determination and 6-DOF pose recovery by aligning template edges to image edges.

Public API: ``recover_pose`` (the entry point) returning a ``PoseEstimate``; ``score_pose``
(Eq. 1.1 and the robust distance of a given pose); ``draw_overlay``; ``make_work_frame``;
``locate_vehicle`` (candidate boxes without a bbox). The pipeline, module by module:
``edges`` (image) and ``model_edges`` (template) -> ``library`` (viewpoint library) ->
``work_frame`` -> ``coarse`` -> ``local_search`` -> ``choice`` (with ``appearance``) ->
``in_box`` / ``no_box`` (with ``locate``) -> ``search``; ``confidence`` turns the choice's
evidence into a calibrated trust in the answer.
"""

from .chamfer import ChamferScore, draw_overlay
from .locate import LocatedBox, locate_vehicle
from .scoring import score_pose
from .search import PoseEstimate, PoseSearchSettings, recover_pose
from .work_frame import WorkFrame, make_work_frame

__all__ = [
    "ChamferScore",
    "LocatedBox",
    "PoseEstimate",
    "PoseSearchSettings",
    "WorkFrame",
    "draw_overlay",
    "locate_vehicle",
    "make_work_frame",
    "recover_pose",
    "score_pose",
]
