"""The simulated tunnel's scene and cameras: road frame (X right of the traffic, Y along it, Z
up, metres), the two ceiling-mounted rigs, lamp lighting as SH, the wall/road background and
the sensor (grey weights, exposure, gamma, blur, noise, JPEG); ``render_sighting`` draws one
vehicle crop. Worked number: cam1 hangs 5.2 m high at X = -0.2 m, pitched 15.5 deg down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import PART_LIGHT, Template
from engine.core.sh import sh_from_light

from .synth import render_image
from .tunnel_vehicles import albedo_factor

FRAME_W, FRAME_H = 1280, 720
LANES_X = (-1.75, 1.75)
WALL_X = 5.0
LAMP_SPACING = 9.0
LAMP_HEIGHT = 5.6


@dataclass(frozen=True)
class Rig:
    """One ceiling camera and its sensor (ranges are drawn per vehicle)."""

    name: str
    height_m: float
    lateral_m: float
    pitch_deg: float
    pan_deg: float
    fx: float
    lamp_rgb: tuple  # relative lamp colour (3000 K is reddish, 4800 K nearly white)
    lamp_power: float
    grey_weights: tuple  # the camera's own RGB -> grey weights
    gamma: float
    noise_sigma_8bit: tuple
    jpeg_quality: tuple
    blur_px: tuple
    crop_width_px: tuple  # width the vehicle box is aimed at (sets the distance)
    min_distance_m: float  # nearest a vehicle is cropped (bounds the viewing angle)


RIGS = (
    Rig(
        "cam1",
        5.2,
        -0.2,
        15.5,
        0.0,
        1150.0,
        (1.0, 0.60, 0.33),
        1.0,
        (0.299, 0.587, 0.114),
        1.0,
        (1.0, 2.5),
        (80, 92),
        (0.5, 1.4),
        (62, 140),
        15.0,
    ),
    Rig(
        "cam2",
        4.8,
        0.9,
        17.5,
        -1.5,
        950.0,
        (1.0, 0.86, 0.74),
        0.75,
        (0.42, 0.46, 0.12),
        1.12,
        (2.0, 4.2),
        (62, 80),
        (0.8, 2.2),
        (88, 180),
        14.0,
    ),
)


def camera_rotation(rig: Rig) -> np.ndarray:
    """Road -> camera rotation (rows: image right, image down, optical axis)."""
    p, a = math.radians(rig.pitch_deg), math.radians(rig.pan_deg)
    f = np.array([math.sin(a) * math.cos(p), math.cos(a) * math.cos(p), -math.sin(p)])
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    return np.stack([r, d, f])


def vehicle_axes(yaw_deg: float) -> np.ndarray:
    """Columns: the vehicle's +x (forward), +y (left), +z (up) in road coordinates.

    yaw 0 heads along +Y; positive yaw turns to the left (towards -X).
    """
    s = math.radians(yaw_deg)
    return np.array([[-math.sin(s), -math.cos(s), 0.0], [math.cos(s), -math.sin(s), 0.0], [0.0, 0.0, 1.0]])


def vehicle_pose(rig: Rig, position: np.ndarray, yaw_deg: float) -> Pose:
    """Vehicle -> camera pose: X_cam = Rc (M X_v + P - C)."""
    Rc = camera_rotation(rig)
    C = np.array([rig.lateral_m, 0.0, rig.height_m])
    M = vehicle_axes(yaw_deg)
    return Pose(Rc @ M, Rc @ (np.asarray(position, float) - C))


def _lamp_sh(rig: Rig, pose: Pose, pos: np.ndarray, yaw: float, phase: float, power: float) -> np.ndarray:
    """SH (3, 9) of the two nearest ceiling lamps plus the tunnel's ambient light, camera frame."""
    M = vehicle_axes(yaw)
    y0 = math.floor((pos[1] - phase) / LAMP_SPACING) * LAMP_SPACING + phase
    rgb = np.array(rig.lamp_rgb) * power
    sh = np.zeros((3, 9))
    for ly in (y0, y0 + LAMP_SPACING):
        d_road = np.array([0.0, ly, LAMP_HEIGHT]) - (pos + np.array([0.0, 0.0, 1.0]))
        dist = np.linalg.norm(d_road)
        d_cam = pose.R @ (M.T @ (d_road / dist))
        sh += sh_from_light(d_cam, rgb * 1.1 / (1.0 + (dist / 5.0) ** 2))
    sh += sh_from_light([0.0, -1.0, 0.0], 0.0, rgb * 0.28)
    return sh


def _background(
    rig: Rig, K: Intrinsics, pos: np.ndarray, dims, yaw: float, phase: float, power: float, rng
) -> np.ndarray:
    """Tunnel road, markings, walls and the vehicle's shadow seen through the crop (H, W, 3)."""
    H, W = K.height, K.width
    Rc = camera_rotation(rig)
    C = np.array([rig.lateral_m, 0.0, rig.height_m])
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], -1) @ Rc  # road directions
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(d[..., 2] < -1e-6, -C[2] / d[..., 2], np.inf)
    P = C + s[..., None] * np.where(np.isfinite(s)[..., None], d, 0.0)
    X, Y = P[..., 0], P[..., 1]
    alb = np.full((H, W), 0.14) + rng.normal(0, 0.015, (H, W))
    alb[np.abs(np.abs(X) - 3.5) < 0.08] = 0.55  # edge lines
    alb[(np.abs(X) < 0.07) & (np.mod(Y, 12.0) < 3.0)] = 0.55  # dashed centre line
    light = 0.65 + 0.35 * np.cos(2 * np.pi * (Y - phase) / LAMP_SPACING)
    # Shadow: the ground under the vehicle's footprint (vehicle frame), soft at the edges.
    M = vehicle_axes(yaw)
    loc = (P - pos) @ M
    L, Wd, _ = dims
    ex = np.clip(np.maximum(np.abs(loc[..., 0]) - L / 2, np.abs(loc[..., 1]) - Wd / 2) / 0.35, 0, 1)
    light = light * (0.35 + 0.65 * ex)
    img = alb * light
    wall = ~np.isfinite(s) | (np.abs(X) > WALL_X)
    img[wall] = 0.22 + 0.03 * np.sin(v[wall] * 0.3)
    out = img[..., None] * np.array(rig.lamp_rgb)[None, None, :] * power
    return np.clip(out, 0, 1)


def _sensor(rgb: np.ndarray, rig: Rig, rng, meta: dict) -> np.ndarray:
    """Camera pipeline: own grey weights, exposure, gamma, motion blur, noise, JPEG -> uint8 grey."""
    w = np.array(rig.grey_weights)
    grey = rgb @ (w / w.sum())
    exposure = rng.uniform(0.85, 1.2)
    grey = np.clip(grey * exposure * 1.6, 0, 1) ** (1.0 / rig.gamma)
    blur = rng.uniform(*rig.blur_px)
    k = max(1, int(round(blur * 2)) | 1)
    kern = np.zeros((k, k), np.float32)
    kern[:, k // 2] = 1.0 / k  # motion along the image's vertical (the traffic direction)
    grey = cv2.filter2D(grey.astype(np.float32), -1, kern)
    grey = cv2.GaussianBlur(grey, (0, 0), 0.5 + 0.3 * blur)
    sigma = rng.uniform(*rig.noise_sigma_8bit)
    u8 = np.clip(grey * 255.0 + rng.normal(0, sigma, grey.shape), 0, 255).astype(np.uint8)
    q = int(rng.integers(rig.jpeg_quality[0], rig.jpeg_quality[1] + 1))
    ok, buf = cv2.imencode(".jpg", u8, [cv2.IMWRITE_JPEG_QUALITY, q])
    meta.update(
        {
            "exposure": round(exposure, 3),
            "motion_blur_px": round(blur, 2),
            "noise_sigma_8bit": round(sigma, 2),
            "jpeg_quality": q,
        }
    )
    return cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)


def render_sighting(
    rig: Rig, template: Template, veh: dict, lane_x: float, yaw: float, rng, seed: int
) -> tuple[np.ndarray, dict]:
    """One grey crop of ``veh`` seen by ``rig`` (and what was drawn)."""
    L, W, H = veh["dims_lwh_m"]
    target_w = rng.uniform(*rig.crop_width_px)
    dist = rig.fx * W / target_w
    pos = np.array([lane_x, max(dist, rig.min_distance_m) + L / 2, 0.0])
    pose = vehicle_pose(rig, pos, yaw)
    K = Intrinsics(rig.fx, rig.fx, (FRAME_W - 1) / 2, (FRAME_H - 1) / 2, FRAME_W, FRAME_H)
    V = template.render.vertices
    Xc = pose.transform(V)
    uv = Xc[:, :2] / Xc[:, 2:3] * rig.fx + np.array([K.cx, K.cy])
    x0, y0 = uv.min(0)
    x1, y1 = uv.max(0)
    bw, bh = x1 - x0, y1 - y0
    sx, sy = rng.uniform(0.93, 1.08, 2)
    cx, cy = (x0 + x1) / 2 + rng.uniform(-0.06, 0.06) * bw, (y0 + y1) / 2 + rng.uniform(-0.06, 0.06) * bh
    cw, ch = max(16, int(round(bw * sx))), max(16, int(round(bh * sy)))
    ox, oy = int(round(cx - cw / 2)), int(round(cy - ch / 2))
    Kc = K.cropped(ox, oy, cw, ch)
    phase = rng.uniform(0, LAMP_SPACING)
    power = rig.lamp_power * rng.uniform(0.85, 1.15)
    sh = _lamp_sh(rig, pose, pos, yaw, phase, power)
    syn = render_image(
        template, pose, Kc, veh["body_rgb"], sh, background="black", highlight=veh["highlight"], seed=seed
    )
    g = syn.gbuf
    mask = g.mask
    img = _background(rig, Kc, pos, veh["dims_lwh_m"], yaw, phase, power, rng)
    vv, uu = np.nonzero(mask)
    z = g.depth[mask]
    Xcam = np.stack([(uu - Kc.cx) / Kc.fx * z, (vv - Kc.cy) / Kc.fy * z, z], 1)
    Xv = (Xcam - pose.t) @ pose.R
    fac = albedo_factor(Xv, g.part[mask], veh)
    lit = syn.image[mask] * fac
    brake = bool(rng.random() < 0.12)
    if brake:
        lit[g.part[mask] == PART_LIGHT] *= 1.6
    img[mask] = lit
    meta = {
        "crop_size": [cw, ch],
        "crop_origin_in_frame": [ox, oy],
        "pose": pose.to_dict(),
        "intrinsics_crop": Kc.to_dict(),
        "lane_x_m": round(lane_x, 3),
        "yaw_deg": round(yaw, 3),
        "distance_m": round(float(pos[1]), 2),
        "lamp_phase_m": round(phase, 2),
        "lamp_power": round(power, 3),
        "brake_lights": brake,
        "view_angle_deg": round(abs(180.0 - pose.azimuth_deg), 2),
    }
    return _sensor(img, rig, rng, meta), meta
