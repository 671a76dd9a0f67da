"""Synthetic gallery sets in Hou et al.'s recognition protocol, drawn by our renderer.

``simulate_gallery_set(out_dir)`` writes the contract's galleries layout
(``OUT/<vehicle_id>/<vehicle_id>_<k>.png``, ``OUT/spectrum.txt``, ``OUT/manifest.json`` with
the ground truth, ``OUT/boxes.json`` with each vehicle's box as a detector would give it) for 9 vehicles × 6
images: views all round the vehicle (azimuth
``offset + 60°·k`` ± 15°, so the set covers the full circle), elevation 5–35°, the vehicle
spanning 40–75 % of the image width (less head-on: the camera stays 1.6 lengths away), a sun in a random
direction with random strength,
ambient and tint, cluttered or gradient backgrounds, a ground shadow, glossy highlights,
blur and noise. ``spectrum="nir"`` writes the same vehicles as one-channel near-infrared
images (paint reflectances in NIR) with ``spectrum.txt`` = nir.

Confusers (``paper_vehicles``): the same template in different colours (sedan red / blue,
suv white / green), the same colour on different templates (compact and pickup silver,
suv and truck white), and two-tone vehicles whose roof and pillars (body triangles above
the window line) have another albedo — a red sedan with a white roof beside the plain red
sedan, a yellow compact with a black roof — which only a per-texel albedo tells apart.

Image formation is the contract's (engine.sim.synth): pixel = albedo[triangle] · Σ sh_k Y_k(n)
with n the camera-frame normal, but the albedo is per render-mesh triangle (read through the
G-buffer's ``tri`` map) since engine.sim.synth paints one body albedo. Worked number: a white
roof triangle (albedo 0.85) facing a sun of intensity 0.7 head-on with ambient 0.2 shows
about 0.85 · 0.9 = 0.77.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose, look_at
from engine.core.imageio import write_png
from engine.core.mesh import PART_BODY, PART_WINDOW, Template
from engine.core.sh import sh_from_light, shading
from engine.render.renderer import get_renderer
from engine.templates.registry import get_template

from .synth import PART_ALBEDO, make_background

GENERATOR = "vmatch.gallery_sim-1"
WIDTH_FRACTION = (0.40, 0.75)
ELEVATION_DEG = (5.0, 35.0)
MAX_HEIGHT_FRACTION = 0.85
MIN_DISTANCE_LENGTHS = 1.6


@dataclass(frozen=True)
class SimVehicle:
    """One physical vehicle: a template and its paint (linear RGB and NIR reflectance)."""

    vehicle_id: str
    template: str
    body_rgb: tuple[float, float, float]
    body_nir: float
    roof_rgb: tuple[float, float, float] | None = None  # two-tone: roof and pillars
    roof_nir: float | None = None
    note: str = ""

    def albedo(self, spectrum: str, roof: bool = False) -> np.ndarray:
        if roof and self.roof_rgb is not None:
            return np.array(self.roof_rgb if spectrum == "visible" else [self.roof_nir], float)
        return np.array(self.body_rgb if spectrum == "visible" else [self.body_nir], float)


SILVER, WHITE = (0.52, 0.53, 0.55), (0.78, 0.78, 0.76)


def paper_vehicles() -> list[SimVehicle]:
    """The 9 vehicles of the default set (confuser groups in ``note``)."""
    return [
        SimVehicle(
            "v0_sedan_red", "sedan", (0.62, 0.07, 0.06), 0.62, note="colour confuser of v1; roof confuser of v2"
        ),
        SimVehicle("v1_sedan_blue", "sedan", (0.07, 0.14, 0.55), 0.40, note="same template as v0, other colour"),
        SimVehicle(
            "v2_sedan_red_white_roof",
            "sedan",
            (0.62, 0.07, 0.06),
            0.62,
            WHITE,
            0.85,
            note="two-tone: v0's body colour with a white roof",
        ),
        SimVehicle("v3_compact_silver", "compact", SILVER, 0.50, note="same colour as v4, other template"),
        SimVehicle("v4_pickup_silver", "pickup", SILVER, 0.50, note="same colour as v3, other template"),
        SimVehicle("v5_suv_white", "suv", WHITE, 0.80, note="same colour as v6; same template as v8"),
        SimVehicle("v6_truck_white", "truck", WHITE, 0.80, note="same colour as v5, other template"),
        SimVehicle(
            "v7_compact_yellow_black_roof",
            "compact",
            (0.72, 0.55, 0.05),
            0.70,
            (0.05, 0.05, 0.05),
            0.08,
            note="two-tone: black roof",
        ),
        SimVehicle("v8_suv_green", "suv", (0.08, 0.30, 0.12), 0.35, note="same template as v5, other colour"),
    ]


def face_albedo(template: Template, vehicle: SimVehicle, spectrum: str) -> np.ndarray:
    """Albedo per render-mesh triangle (F, C): body paint, roof paint on body triangles whose
    centroid lies above the lowest window triangle (the window line), fixed part materials."""
    mesh = template.render
    C = 3 if spectrum == "visible" else 1
    parts = mesh.face_parts
    out = np.empty((mesh.n_triangles, C))
    out[:] = vehicle.albedo(spectrum)
    for pid, a in PART_ALBEDO.items():
        out[parts == pid] = a
    if vehicle.roof_rgb is not None:
        z = mesh.vertices[mesh.faces][:, :, 2].mean(axis=1)
        window_line = z[parts == PART_WINDOW].min()
        out[(parts == PART_BODY) & (z > window_line)] = vehicle.albedo(spectrum, roof=True)
    return out


@dataclass
class Light:
    direction_vehicle: np.ndarray  # unit vector towards the sun, vehicle frame
    intensity: np.ndarray  # (C,)
    ambient: np.ndarray  # (C,)

    def sh(self, pose: Pose) -> np.ndarray:
        return sh_from_light(pose.R @ self.direction_vehicle, self.intensity, self.ambient)


def random_light(rng: np.random.Generator, spectrum: str) -> Light:
    """Sun anywhere round the vehicle, 15–70° high; strength and ambient vary 2:1, colour ±8 %."""
    az, el = rng.uniform(0, 2 * math.pi), math.radians(rng.uniform(15, 70))
    d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    C = 3 if spectrum == "visible" else 1
    tint = rng.uniform(0.92, 1.08, C) if C == 3 else np.ones(1)
    intensity = rng.uniform(0.5, 0.85)
    ambient = rng.uniform(0.15, 0.35)
    return Light(d, intensity * tint, ambient * tint)


def frame_vehicle(
    template: Template,
    azimuth: float,
    elevation: float,
    K: Intrinsics,
    width_fraction: float,
    target_jitter: np.ndarray,
) -> Pose:
    """A look-at pose whose render spans ``width_fraction`` of the image width (at most 85 % of
    its height), never nearer than ``MIN_DISTANCE_LENGTHS`` vehicle lengths so perspective stays
    moderate (head-on views then come out narrower). Size ~ 1/distance: two refinements."""
    L, _, H_ = template.dimensions_m
    target = np.array([0.0, 0.0, H_ / 2]) + target_jitter
    d = 3.0 * max(L, H_) * K.fx / K.width
    for _ in range(2):
        g = get_renderer().render(template.search, look_at(azimuth, elevation, d, target), K)
        if g.bbox is None:
            raise RuntimeError("the vehicle left the image while framing it")
        _, _, w0, h0 = g.bbox
        d = max(d / min(width_fraction * K.width / w0, MAX_HEIGHT_FRACTION * K.height / h0), MIN_DISTANCE_LENGTHS * L)
    return look_at(azimuth, elevation, d, target)


def render_vehicle(
    template: Template,
    albedo_per_face: np.ndarray,
    pose: Pose,
    K: Intrinsics,
    sh: np.ndarray,
    rng: np.random.Generator,
    *,
    background: str = "clutter",
    noise_std: float = 0.01,
    highlight: float = 0.0,
    shadow: bool = True,
    blur_px: float = 0.0,
) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """One image (H, W, C) in [0, 1] and the vehicle's bbox, with per-triangle albedo."""
    g = get_renderer().render(template.render, pose, K)
    C = albedo_per_face.shape[1]
    img = make_background(background, K.height, K.width, C, rng)
    mask = g.mask
    if shadow and g.bbox is not None:
        x, y, w, h = g.bbox
        m = np.zeros(mask.shape, np.uint8)
        cv2.ellipse(
            m,
            (int(x + w / 2 + rng.uniform(-0.1, 0.1) * w), int(y + 0.93 * h)),
            (int(0.6 * w), int(max(0.12 * h, 3))),
            0,
            0,
            360,
            1,
            -1,
        )
        img[m.astype(bool)] *= 0.5
    n = g.normals[mask]
    tri = g.tri[mask]
    vals = albedo_per_face[tri] * shading(n, sh)
    if highlight > 0:
        # Phong-like lobe on the paint towards the strongest light of the first SH band.
        l1 = sh[:, 1:4].mean(0)
        ldir = np.array([l1[2], l1[0], l1[1]])
        if np.linalg.norm(ldir) > 1e-9:
            half = ldir / np.linalg.norm(ldir) + np.array([0.0, 0.0, -1.0])
            half /= np.linalg.norm(half)
            spec = np.clip(n @ half, 0, 1) ** 50 * highlight
            spec[g.part[mask] != PART_BODY] = 0
            vals = vals + spec[:, None]
    img[mask] = vals
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px).reshape(img.shape)
    img = img + rng.normal(0, noise_std, img.shape)
    return np.clip(img, 0, 1).astype(np.float32), g.bbox


def _params_hash(params: dict) -> str:
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:16]


def simulate_gallery_set(
    out_dir: str | Path,
    spectrum: str = "visible",
    vehicles: list[SimVehicle] | None = None,
    images_per_vehicle: int = 6,
    size: tuple[int, int] = (320, 240),
    seed: int = 0,
    azimuth_span_deg: float = 360.0,
) -> Path:
    """Write a synthetic galleries folder (see module docstring) and return its path.

    ``azimuth_span_deg`` < 360 keeps each vehicle's views within an arc of that width (every
    pair of views then shares part of the vehicle); 360 is the paper's full circle.

    A folder already written with the same parameters is kept as it is (``manifest.json``
    records their hash), so tests and benchmarks generate once.
    """
    if spectrum not in ("visible", "nir"):
        raise ValueError("spectrum must be 'visible' or 'nir'")
    out = Path(out_dir)
    vehicles = list(vehicles or paper_vehicles())
    params = {
        "generator": GENERATOR,
        "spectrum": spectrum,
        "vehicles": [asdict(v) for v in vehicles],
        "images_per_vehicle": images_per_vehicle,
        "size": list(size),
        "seed": seed,
        "azimuth_span_deg": azimuth_span_deg,
    }
    phash = _params_hash(params)
    if _already_written(out, phash):
        return out
    K = Intrinsics.default(*size)
    records = []
    for vi, veh in enumerate(vehicles):
        template = get_template(veh.template)
        albedo = face_albedo(template, veh, spectrum)
        rng_v = np.random.default_rng([seed, vi])
        offset = rng_v.uniform(0, 360)
        (out / veh.vehicle_id).mkdir(parents=True, exist_ok=True)
        for k in range(images_per_vehicle):
            rng = np.random.default_rng([seed, vi, k])
            if azimuth_span_deg >= 360:
                az = (offset + 360.0 * k / images_per_vehicle + rng.uniform(-15, 15)) % 360
            else:  # evenly over the arc, jittered by a tenth of the step
                step = azimuth_span_deg / max(images_per_vehicle - 1, 1)
                az = (offset + step * k + rng.uniform(-0.1, 0.1) * step) % 360
            records.append(_render_view(out, veh, k, template, albedo, az, K, spectrum, rng))
    _write_manifest(out, spectrum, vehicles, phash, seed, records)
    return out


def _already_written(out: Path, phash: str) -> bool:
    """A folder written before with the same parameters (hash) and all its files present."""
    manifest_path = out / "manifest.json"
    if manifest_path.is_file():
        try:
            old = json.loads(manifest_path.read_text())
            if (
                old.get("params_hash") == phash
                and (out / "boxes.json").is_file()
                and all((out / r["file"]).is_file() for r in old["images"])
            ):
                return True
        except (ValueError, KeyError):
            pass
    return False


def _render_view(
    out: Path,
    veh: SimVehicle,
    k: int,
    template,
    albedo,
    az: float,
    K: Intrinsics,
    spectrum: str,
    rng: np.random.Generator,
) -> dict:
    """Render and write view ``k`` of ``veh`` at azimuth ``az`` (elevation, size, light,
    background, highlight and noise drawn from ``rng`` in this order); its manifest record."""
    W, H = K.width, K.height
    el = rng.uniform(*ELEVATION_DEG)
    frac = rng.uniform(*WIDTH_FRACTION)
    jitter = np.r_[rng.uniform(-0.3, 0.3, 2), rng.uniform(-0.15, 0.15)]
    pose = frame_vehicle(template, az, el, K, frac, jitter)
    light = random_light(rng, spectrum)
    sh = light.sh(pose)
    background = "clutter" if rng.uniform() < 0.75 else "gradient"
    highlight = float(rng.choice([0.0, 0.1, 0.25]))
    noise = float(rng.uniform(0.008, 0.02))
    img, bbox = render_vehicle(
        template,
        albedo,
        pose,
        K,
        sh,
        rng,
        background=background,
        noise_std=noise,
        highlight=highlight,
        shadow=True,
        blur_px=float(rng.uniform(0.0, 0.7)),
    )
    name = f"{veh.vehicle_id}/{veh.vehicle_id}_{k}.png"
    write_png(out / name, img)
    return {
        "file": name,
        "vehicle_id": veh.vehicle_id,
        "template": veh.template,
        "pose": pose.to_dict(),
        "intrinsics": {**K.to_dict(), "width": W, "height": H},
        "bbox": list(bbox),
        "light": {
            "direction_vehicle": light.direction_vehicle.tolist(),
            "direction_camera": (pose.R @ light.direction_vehicle).tolist(),
            "intensity": light.intensity.tolist(),
            "ambient": light.ambient.tolist(),
        },
        "sh": sh.tolist(),
        "background": background,
        "highlight": highlight,
        "noise_std": noise,
    }


def _write_manifest(out: Path, spectrum: str, vehicles: list, phash: str, seed: int, records: list) -> None:
    """spectrum.txt, manifest.json (the parameters' hash, vehicles, every image's record) and boxes.json."""
    manifest_path = out / "manifest.json"
    (out / "spectrum.txt").write_text(spectrum + "\n")
    manifest = {
        "protocol": "galleries",
        "generator": GENERATOR,
        "params_hash": phash,
        "seed": seed,
        "spectrum": spectrum,
        "conventions": "contract's: vehicle frame metres (+x forward, +y left, +z up); pose X_cam = R X + t "
        "(OpenCV axes); azimuth 0 = front, 90 = left side; sh in the contract's order",
        "vehicles": [
            {
                **asdict(v),
                "albedo": v.albedo(spectrum).tolist(),
                "roof_albedo": v.albedo(spectrum, roof=True).tolist() if v.roof_rgb else None,
            }
            for v in vehicles
        ],
        "images": records,
    }
    # The vehicle boxes a detector would hand over (the projected vehicle's box), in the
    # layout's optional boxes.json; evaluate recognition --no-boxes ignores them.
    (out / "boxes.json").write_text(json.dumps({r["file"]: r["bbox"] for r in records}, indent=1))
    manifest_path.write_text(json.dumps(manifest, indent=1))


def main(argv: list[str] | None = None) -> int:
    """``python -m engine.sim.galleries OUT [--spectrum nir] [--seed 0] [--images 6]``."""
    import argparse

    p = argparse.ArgumentParser(prog="python -m engine.sim.galleries", description=__doc__.splitlines()[0])
    p.add_argument("out")
    p.add_argument("--spectrum", choices=("visible", "nir"), default="visible")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--images", type=int, default=6)
    p.add_argument("--size", default="320x240")
    a = p.parse_args(argv)
    w, h = (int(v) for v in a.size.lower().split("x"))
    print(simulate_gallery_set(a.out, a.spectrum, images_per_vehicle=a.images, size=(w, h), seed=a.seed))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
