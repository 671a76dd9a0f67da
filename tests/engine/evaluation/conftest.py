"""Fixtures shared by the evaluation tests."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def tiny_set(tmp_path_factory):
    """A 2-vehicle x 2-image synthetic galleries folder (160 x 120, with manifest and boxes)."""
    from engine.sim.galleries import paper_vehicles, simulate_gallery_set

    vs = [v for v in paper_vehicles() if v.vehicle_id.startswith(("v0", "v1"))]
    return simulate_gallery_set(
        tmp_path_factory.mktemp("rec") / "set", vehicles=vs, images_per_vehicle=2, size=(160, 120), seed=4
    )
