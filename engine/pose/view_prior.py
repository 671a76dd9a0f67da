"""A caller's prior on which end of the vehicle the camera sees (``view``: front, rear, side).

A tunnel or a gate camera knows it: the pose search then keeps only poses whose azimuth lies
in the view's sector, so a rear view can never be answered as a front view (the edges of a
near-symmetric box cannot tell the two apart). Azimuth convention of the contract: 0 = the
camera in front of the vehicle, 90 = its left side, 180 = behind it. Sectors (degrees,
azimuth wrapped to (-180, 180]): front |a| <= 90, rear |a| >= 90, side 30 <= |a| <= 150.
Worked numbers: a = 170 is rear (and not front), a = -100 is rear and side, a = 20 is front only.
"""

from __future__ import annotations

from engine.core.camera import Pose
from engine.core.errors import InputError

VIEWS = ("front", "rear", "side")


def check_view(view: str | None) -> str | None:
    """``view`` lower-cased if one of VIEWS (None stays None); InputError otherwise."""
    if view is None:
        return None
    v = str(view).strip().lower()
    if v not in VIEWS:
        raise InputError(f"view must be one of {', '.join(VIEWS)}, got {str(view)[:40]!r}")
    return v


def in_view(azimuth_deg: float, view: str | None) -> bool:
    """Whether a pose at ``azimuth_deg`` agrees with ``view`` (always, when None)."""
    if view is None:
        return True
    a = abs((float(azimuth_deg) + 180.0) % 360.0 - 180.0)
    if view == "front":
        return a <= 90.0
    if view == "rear":
        return a >= 90.0
    return 30.0 <= a <= 150.0


def pose_in_view(pose: Pose, view: str | None) -> bool:
    """``in_view`` of the pose's azimuth."""
    return in_view(pose.azimuth_deg, view)
