"""The labelled vehicles of KITTI object frames (``image_2``, ``calib``, ``label_2``) as fit cases.

Conventions (derived): the camera frame is x right, y down, z forward, as ours;
``rotation_y`` turns the object about camera y and 0 means the car's forward axis is camera
+x, so forward = (cos ry, 0, -sin ry) and left = up x forward = (sin ry, 0, cos ry) with
up = (0, -1, 0). The label's location is in the reference camera; the colour camera (P2)
sits at ``b = K^-1 P2[:, 3]`` from it. The camera centre seen from the car is ``c = -X``,
so our azimuth is ``atan2(c . left, c . forward)``. Worked number: a car facing right
(ry = 0) straight ahead (X = (0, 1.6, 20)) has c . forward = 0, c . left = -20: azimuth
270 deg, the camera on the car's right side, which is what one sees.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

VEHICLE_TYPES = ("Car", "Van", "Truck")


@dataclass(frozen=True)
class KittiVehicle:
    """One labelled KITTI vehicle: its frame, camera, box and true azimuth."""

    name: str  # "<frame id>:<type>"
    image: Path
    K: tuple[float, float, float, float]  # fx, fy, cx, cy of the colour camera
    bbox: tuple[float, float, float, float]  # x, y, w, h in pixels
    azimuth_deg: float
    elevation_deg: float
    kind: str  # Car, Van or Truck


def kitti_azimuth(location, rotation_y: float) -> tuple[float, float]:
    """(azimuth, elevation) in degrees of the colour camera seen from a KITTI object at
    ``location`` (its bottom centre in that camera's frame) with yaw ``rotation_y``."""
    X = np.asarray(location, float)
    fwd = np.array([math.cos(rotation_y), 0.0, -math.sin(rotation_y)])
    left = np.array([math.sin(rotation_y), 0.0, math.cos(rotation_y)])
    c = -X
    az = math.degrees(math.atan2(c @ left, c @ fwd)) % 360.0
    el = math.degrees(math.atan2(-c[1], math.hypot(c @ fwd, c @ left)))
    return az, el


def kitti_vehicles(root: str | Path, frames=("000001", "000002")) -> list[KittiVehicle]:
    """The Car / Van / Truck labels of ``frames`` under ``root`` with their truth azimuth."""
    root = Path(root)
    out = []
    for fid in frames:
        P2 = next(
            np.array(line.split()[1:], float).reshape(3, 4)
            for line in (root / "calib" / f"{fid}.txt").read_text().splitlines()
            if line.startswith("P2:")
        )
        b = np.linalg.solve(P2[:, :3], P2[:, 3])
        for line in (root / "label_2" / f"{fid}.txt").read_text().splitlines():
            f = line.split()
            if f[0] not in VEHICLE_TYPES:
                continue
            x1, y1, x2, y2 = map(float, f[4:8])
            az, el = kitti_azimuth(np.array(f[11:14], float) + b, float(f[14]))
            out.append(
                KittiVehicle(
                    f"{fid}:{f[0]}",
                    root / "image_2" / f"{fid}.png",
                    (P2[0, 0], P2[1, 1], P2[0, 2], P2[1, 2]),
                    (x1, y1, x2 - x1, y2 - y1),
                    az,
                    el,
                    f[0],
                )
            )
    return out
