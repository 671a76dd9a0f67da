"""The six vehicle-rear frames (one white VW Gol seen from behind by two traffic cameras) as
fit cases: the truth is a rear view, azimuth 180 deg (``REAR_AZIMUTH_DEG``).

The frames are the cameras' crops: the roof is cut off at the top border and, in camera 2,
the sides too. ``REAR_BOXES`` holds the visible car as a user draws it in the viewer, read off
the frames by eye: from the cut at the top border down to the bumper's lower edge, lamp to
lamp, [x, y, w, h] in pixels. Worked number: car1_1.png is 530 x 433 px and its car spans
x 10-500, y 0-275, so its box is (10, 0, 490, 275), open at the top only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

REAR_AZIMUTH_DEG = 180.0
REAR_CATEGORY = "compact"  # a VW Gol: a small hatchback
REAR_BOXES = {
    "car1_1.png": (10, 0, 490, 275),
    "car1_2.png": (15, 0, 483, 275),
    "car1_3.png": (18, 0, 478, 280),
    "car2_1.png": (0, 0, 548, 255),
    "car2_2.png": (0, 0, 548, 255),
    "car2_3.png": (5, 0, 540, 260),
}


@dataclass(frozen=True)
class RearFrame:
    """One vehicle-rear frame and the box drawn around the car."""

    name: str
    image: Path
    bbox: tuple[int, int, int, int]


def rear_frames(root: str | Path) -> list[RearFrame]:
    """The frames of the vehicle-rear folder ``root`` with their drawn boxes; FileNotFoundError
    names a missing frame."""
    root = Path(root)
    out = []
    for name, box in REAR_BOXES.items():
        p = root / name
        if not p.is_file():
            raise FileNotFoundError(f"vehicle-rear frame {p} is missing")
        out.append(RearFrame(name, p, box))
    return out
