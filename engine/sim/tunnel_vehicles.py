"""The simulated tunnel's vehicles: template and size drawn per vehicle (each of length, width
and height scaled by up to +-5 %), a paint from a realistic colour mix and the per-pixel
details (plate, bumper, stripes, two-tone roof, stickers) painted in vehicle coordinates.
"""

from __future__ import annotations

import numpy as np

from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WINDOW, Template

CATEGORY_WEIGHTS = {"compact": 0.25, "sedan": 0.3, "suv": 0.2, "pickup": 0.1, "truck": 0.15}
# Linear-RGB paint albedos and how common they are (roughly the world's car-colour mix).
PAINTS = {
    "white": ((0.78, 0.78, 0.76), 0.24),
    "black": ((0.03, 0.03, 0.03), 0.19),
    "silver": ((0.52, 0.53, 0.55), 0.15),
    "grey": ((0.20, 0.20, 0.21), 0.15),
    "blue": ((0.03, 0.07, 0.22), 0.08),
    "red": ((0.42, 0.03, 0.03), 0.08),
    "green": ((0.05, 0.16, 0.06), 0.03),
    "beige": ((0.50, 0.42, 0.28), 0.03),
    "brown": ((0.15, 0.07, 0.03), 0.03),
    "yellow": ((0.65, 0.50, 0.04), 0.02),
}


def scaled_template(base: Template, scale: np.ndarray, key: str) -> Template:
    """The base render mesh stretched per axis; normals follow the inverse scaling."""
    sm = base.render.scaled(scale, key)
    return Template(f"{base.id}-scaled", base.category, sm, sm)


def _pick(rng, weights: dict):
    keys = list(weights)
    w = np.array([weights[k] if not isinstance(weights[k], tuple) else weights[k][1] for k in keys], float)
    return keys[int(rng.choice(len(keys), p=w / w.sum()))]


def draw_vehicle(rng, templates: dict) -> dict:
    """Everything that makes one vehicle itself (shared by both sightings)."""
    cat = _pick(rng, {k: v for k, v in CATEGORY_WEIGHTS.items() if k in templates})
    scale = rng.uniform(0.95, 1.05, 3)
    paint = _pick(rng, PAINTS)
    body = np.clip(np.array(PAINTS[paint][0]) * rng.uniform(0.85, 1.15, 3), 0.01, 0.95)
    L, W, H = (np.array(templates[cat].dimensions_m) * scale).tolist()
    decals = []
    plate_z = {"compact": 0.55, "sedan": 0.75, "suv": 0.7, "pickup": 0.62, "truck": 0.62}[cat]
    decals.append(
        {
            "kind": "plate",
            "z0": plate_z * scale[2] + rng.uniform(-0.08, 0.08),
            "glyphs": rng.integers(0, 2, size=(2, 14)).tolist(),
            "y0": rng.uniform(-0.05, 0.05),
        }
    )
    if rng.random() < 0.6:
        decals.append({"kind": "bumper", "z1": rng.uniform(0.42, 0.62), "albedo": rng.uniform(0.03, 0.12)})
    if rng.random() < 0.2:
        z0 = rng.uniform(0.45, 0.85) * H
        decals.append(
            {"kind": "stripe", "z0": z0, "z1": z0 + rng.uniform(0.05, 0.2), "rgb": rng.uniform(0.02, 0.8, 3).tolist()}
        )
    if rng.random() < 0.15 and cat != "truck":
        decals.append({"kind": "roof", "z0": 0.9 * H, "rgb": rng.uniform(0.02, 0.8, 3).tolist()})
    for _ in range(int(rng.random() < 0.35) + int(rng.random() < 0.1)):
        w, h = rng.uniform(0.1, 0.35), rng.uniform(0.06, 0.2)
        decals.append(
            {
                "kind": "sticker",
                "y0": rng.uniform(-W / 2 + 0.2, W / 2 - 0.2 - w),
                "w": w,
                "z0": rng.uniform(0.5, 0.85) * H,
                "h": h,
                "rgb": rng.uniform(0.02, 0.9, 3).tolist(),
            }
        )
    if cat == "truck":
        box_paint = _pick(rng, PAINTS)
        decals.append(
            {
                "kind": "box",
                "rgb": np.clip(np.array(PAINTS[box_paint][0]) * rng.uniform(0.85, 1.15, 3), 0.01, 0.95).tolist(),
                "seams": bool(rng.random() < 0.7),
                "bars": int(rng.integers(0, 3)),
            }
        )
    return {
        "category": cat,
        "scale_lwh": scale.tolist(),
        "dims_lwh_m": [L, W, H],
        "paint": paint,
        "body_rgb": body.tolist(),
        "window_albedo": float(rng.uniform(0.03, 0.14)),
        "light_albedo": float(rng.uniform(0.6, 0.95)),
        "highlight": float(rng.uniform(0.0, 0.25)),
        "decals": decals,
    }


def albedo_factor(Xv: np.ndarray, part: np.ndarray, veh: dict) -> np.ndarray:
    """Per-pixel multiplier (M, 3) turning the uniform body albedo into the vehicle's own paint.

    ``Xv`` are the visible surface points in the vehicle frame (M, 3), ``part`` their part ids.
    """
    L, W, H = veh["dims_lwh_m"]
    body = np.array(veh["body_rgb"])
    f = np.ones((len(Xv), 3))
    x, y, z = Xv[:, 0], Xv[:, 1], Xv[:, 2]
    is_body = part == PART_BODY
    rear = x < -L / 2 + 0.12
    f[part == PART_WINDOW] = veh["window_albedo"] / 0.08
    f[part == PART_LIGHT] = veh["light_albedo"] / 0.85

    def paint(sel, rgb):
        f[sel] = np.asarray(rgb)[None, :] / body[None, :]

    for d in veh["decals"]:
        k = d["kind"]
        if k == "box":
            paint(is_body & (x < L / 2 - 1.9) & (z > 1.1), d["rgb"])
            if d["seams"]:
                paint(is_body & rear & (np.abs(y) < 0.02) & (z > 1.1), (0.02, 0.02, 0.02))
            for b in range(d["bars"]):
                yb = 0.35 + 0.45 * b
                paint(is_body & rear & (np.abs(np.abs(y) - yb) < 0.025) & (z > 1.1), (0.08, 0.08, 0.08))
        elif k == "bumper":
            paint(is_body & rear & (z < d["z1"]), (d["albedo"],) * 3)
        elif k == "stripe":
            paint(is_body & (z > d["z0"]) & (z < d["z1"]), d["rgb"])
        elif k == "roof":
            paint(is_body & (z > d["z0"]), d["rgb"])
        elif k == "sticker":
            paint(
                is_body & rear & (y > d["y0"]) & (y < d["y0"] + d["w"]) & (z > d["z0"]) & (z < d["z0"] + d["h"]),
                d["rgb"],
            )
    for d in veh["decals"]:  # the plate last: it sits on top of everything else
        if d["kind"] == "plate":
            yl = y - d["y0"]
            sel = rear & (np.abs(yl) < 0.26) & (z > d["z0"]) & (z < d["z0"] + 0.11) & (part != PART_WINDOW)
            paint(sel, (0.75, 0.75, 0.72))
            g = np.asarray(d["glyphs"])
            col = np.clip(((yl + 0.24) / 0.48 * g.shape[1]).astype(int), 0, g.shape[1] - 1)
            row = np.clip(((z - d["z0"] - 0.02) / 0.07 * g.shape[0]).astype(int), 0, g.shape[0] - 1)
            inner = sel & (np.abs(yl) < 0.24) & (z > d["z0"] + 0.02) & (z < d["z0"] + 0.09)
            paint(inner & (g[row, col] == 1), (0.05, 0.05, 0.05))
    return f
