"""engine.evaluation.kitti: the label convention and the reader on the shared frames."""

from __future__ import annotations

import math

import pytest

from engine.evaluation.kitti import kitti_azimuth, kitti_vehicles
from engine.sim.pose_cases import angle_error_deg


def test_convention_worked_number():
    assert kitti_azimuth((0.0, 1.6, 20.0), 0.0)[0] == pytest.approx(270.0)
    # Facing the camera (forward = -z, ry = pi/2): we see its front.
    assert angle_error_deg(kitti_azimuth((0.0, 1.6, 20.0), math.pi / 2)[0], 0.0) < 1e-9
    az, el = kitti_azimuth((0.0, 1.6, 20.0), -math.pi / 2)
    assert az == pytest.approx(180.0) and el == pytest.approx(math.degrees(math.atan2(1.6, 20.0)))


def test_reads_the_shared_frames(shared_data):
    vs = kitti_vehicles(shared_data / "kitti")
    assert [v.kind for v in vs].count("Car") >= 2 and len(vs) == 3
    for v in vs:
        assert v.image.is_file() and v.bbox[2] > 20 and v.bbox[3] > 10
        assert 0 <= v.azimuth_deg < 360 and v.K[0] > 500
