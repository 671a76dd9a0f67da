"""The caller's view prior (engine.pose.view_prior): sectors with worked numbers, bad input
refused, and a round trip: a render seen from behind, fitted with ``view="rear"``, stays a
rear view; told ``view="front"``, it can only answer a front pose (or nothing)."""

from __future__ import annotations

import pytest

from engine.core.errors import InputError, NoVehicleFound
from engine.pose.view_prior import check_view, in_view
from tests.app.conftest import render_shot


def _err(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# --- smoke ----------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "azimuth,views",
    [
        (170.0, {"rear"}),
        (-100.0, {"rear", "side"}),
        (20.0, {"front"}),
        (90.0, {"front", "rear", "side"}),
        (180.0, {"rear"}),
        (0.0, {"front"}),
    ],
)
def test_sectors_worked_numbers(azimuth, views):
    assert {v for v in ("front", "rear", "side") if in_view(azimuth, v)} == views
    assert in_view(azimuth, None)


# --- exceptions -----------------------------------------------------------------------------


@pytest.mark.parametrize("bad", ["back", "", "FRONTAL", "1e308"])
def test_unknown_views_are_refused(bad):
    with pytest.raises(InputError, match="view must be one of"):
        check_view(bad)


# --- feature --------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_rear_view_stays_a_rear_view_and_front_cannot_turn_it():
    import numpy as np

    from engine.core.imageio import decode_image
    from engine.matching.fit import fit_image

    shot = render_shot(model="sedan", azimuth=165.0, elevation=10.0, distance=9.0, size=(320, 240))
    img = decode_image(shot.png)
    rear = fit_image(img, view="rear")
    assert _err(rear.pose.azimuth_deg, 165.0) <= 15.0
    assert rear.to_json()["view_prior"] == "rear"
    try:
        front = fit_image(img, view="front")
    except NoVehicleFound:
        return
    assert in_view(front.pose.azimuth_deg, "front")
    assert np.isfinite(front.pose.azimuth_deg)
