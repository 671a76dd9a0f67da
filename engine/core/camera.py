"""Camera and pose maths in the contract's conventions.

Frames
------
* Vehicle (world) frame: metres, origin on the ground plane under the vehicle's centre,
  +x forward (front bumper), +y to the vehicle's left, +z up.
* Camera frame: OpenCV pinhole. ``X_cam = R @ X + t``; the camera looks along +z, +x is
  image right, +y is image down.
* Pixels: ``(u, v)`` with ``(0, 0)`` at the centre of the top-left pixel, so an image of
  width W spans u in [-0.5, W - 0.5].
* Azimuth / elevation / distance: the direction from the vehicle origin to the camera
  centre ``C = -R.T @ t``. Azimuth 0 deg = in front (sees the front), 90 deg = on the
  vehicle's left, 180 deg = behind; elevation 0 = ground level, positive above.

Worked number: ``look_at(azimuth_deg=0, elevation_deg=0, distance_m=10)`` puts the camera at
C = (10, 0, 0) looking back along -x with
``R = [[0, 1, 0], [0, 0, -1], [-1, 0, 0]]`` and ``t = (0, 0, 10)``: the vehicle's left
(+y) is image right, up (+z) is image up, and the origin is 10 m ahead of the camera.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

# Bounds on the numbers a caller may give: no vehicle is photographed from 10 km, and no real
# camera has a focal length or principal point a million pixels out.
MAX_DISTANCE_M = 1e4
MAX_PIXELS_COORD = 1e6
MAX_POSE_TEXT = 10_000

__all__ = [
    "Intrinsics",
    "Pose",
    "look_at",
    "project",
    "rodrigues",
    "gl_projection",
]


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels plus the image size they belong to.

    ``Intrinsics.default(640, 480)`` gives fx = fy = 1.2 * 640 = 768, cx = 319.5, cy = 239.5
    (the contract's default when a user gives none).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def default(cls, width: int, height: int) -> Intrinsics:
        f = 1.2 * max(width, height)
        return cls(f, f, (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))

    @classmethod
    def parse(cls, text: str, width: int, height: int) -> Intrinsics:
        """Parse ``"fx,fy,cx,cy"``; raises InputError with a sentence on bad text."""
        try:
            vals = [float(x) for x in str(text).split(",")]
        except ValueError:
            raise InputError(f"intrinsics must be four numbers 'fx,fy,cx,cy', got {text!r}") from None
        if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
            raise InputError(f"intrinsics must be four finite numbers 'fx,fy,cx,cy', got {text!r}")
        if vals[0] <= 0 or vals[1] <= 0:
            raise InputError("intrinsics fx and fy must be positive")
        if max(abs(v) for v in vals) > MAX_PIXELS_COORD:
            raise InputError(f"intrinsics must lie within {MAX_PIXELS_COORD:g} pixels")
        return cls(vals[0], vals[1], vals[2], vals[3], int(width), int(height))

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def scaled(self, s: float) -> Intrinsics:
        """Intrinsics of the same camera for an image resized by ``s`` (pixel centres kept).

        A pixel centre u maps to (u + 0.5) * s - 0.5, so cx' = (cx + 0.5) * s - 0.5.
        """
        return Intrinsics(
            self.fx * s,
            self.fy * s,
            (self.cx + 0.5) * s - 0.5,
            (self.cy + 0.5) * s - 0.5,
            max(1, int(round(self.width * s))),
            max(1, int(round(self.height * s))),
        )

    def cropped(self, x0: int, y0: int, width: int, height: int) -> Intrinsics:
        """Intrinsics of the crop whose top-left pixel is (x0, y0) in this image."""
        return Intrinsics(self.fx, self.fy, self.cx - x0, self.cy - y0, int(width), int(height))

    def to_dict(self) -> dict:
        return {"fx": float(self.fx), "fy": float(self.fy), "cx": float(self.cx), "cy": float(self.cy)}


@dataclass
class Pose:
    """Rigid vehicle->camera transform ``X_cam = R @ X + t`` (R 3x3 rotation, t metres)."""

    R: np.ndarray
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3)

    @property
    def camera_center(self) -> np.ndarray:
        """Camera centre in the vehicle frame, ``C = -R.T @ t``."""
        return -self.R.T @ self.t

    @property
    def azimuth_deg(self) -> float:
        c = self.camera_center
        return float(math.degrees(math.atan2(c[1], c[0])) % 360.0)

    @property
    def elevation_deg(self) -> float:
        c = self.camera_center
        return float(math.degrees(math.atan2(c[2], math.hypot(c[0], c[1]))))

    @property
    def distance_m(self) -> float:
        return float(np.linalg.norm(self.camera_center))

    def transform(self, X: np.ndarray) -> np.ndarray:
        """Vehicle-frame points (N, 3) -> camera-frame points (N, 3)."""
        return np.asarray(X, dtype=np.float64) @ self.R.T + self.t

    def to_dict(self) -> dict:
        return {
            "R": self.R.tolist(),
            "t": self.t.tolist(),
            "azimuth_deg": self.azimuth_deg,
            "elevation_deg": self.elevation_deg,
            "distance_m": self.distance_m,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Pose:
        """Build from ``{"R", "t"}`` or from ``{"azimuth_deg", "elevation_deg", "distance_m"}``.

        Raises InputError with a sentence for anything else (wrong shapes, non-finite numbers,
        a matrix that is not a rotation).
        """
        if not isinstance(d, dict):
            raise InputError("pose must be a JSON object with 'R' and 't' (or azimuth_deg, elevation_deg, distance_m)")
        if "R" in d and "t" in d:
            try:
                R = np.asarray(d["R"], dtype=np.float64)
                t = np.asarray(d["t"], dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError("pose 'R' must be a 3x3 list of numbers and 't' a list of 3 numbers") from None
            if R.shape != (3, 3) or t.shape != (3,):
                raise InputError("pose 'R' must be 3x3 and 't' must hold 3 numbers")
            if not (np.isfinite(R).all() and np.isfinite(t).all()):
                raise InputError("pose holds a non-finite number")
            if np.abs(t).max() > MAX_DISTANCE_M:
                raise InputError(f"pose 't' must lie within {MAX_DISTANCE_M:g} m of the camera")
            if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
                raise InputError("pose 'R' is not a rotation matrix (R @ R.T must be the identity, det +1)")
            # Re-orthonormalise so that rounding in JSON does not accumulate.
            u, _, vt = np.linalg.svd(R)
            return cls(u @ vt, t)
        keys = ("azimuth_deg", "elevation_deg", "distance_m")
        if all(k in d for k in keys):
            try:
                a, e, r = (float(d[k]) for k in keys)
            except (TypeError, ValueError):
                raise InputError("pose azimuth_deg, elevation_deg and distance_m must be numbers") from None
            return look_at(a, e, r, target=_target(d.get("target", (0.0, 0.0, 0.0))))
        raise InputError("pose must hold 'R' and 't', or azimuth_deg, elevation_deg and distance_m")

    @classmethod
    def parse(cls, text: str) -> Pose:
        """Parse pose JSON text (see ``from_dict``); malformed JSON raises InputError."""
        if isinstance(text, str) and len(text) > MAX_POSE_TEXT:
            raise InputError(f"pose is longer than {MAX_POSE_TEXT} characters")
        try:
            d = json.loads(text)
        except (json.JSONDecodeError, TypeError):
            raise InputError("pose is not valid JSON") from None
        except RecursionError:  # e.g. 100,000 nested '['
            raise InputError("pose is nested too deeply to be a pose") from None
        return cls.from_dict(d)


def _target(value) -> tuple[float, float, float]:
    """A pose's ``target`` (3 finite numbers within MAX_DISTANCE_M metres); InputError otherwise."""
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        v = None
    if v is None or v.shape != (3,) or not np.isfinite(v).all() or np.abs(v).max() > MAX_DISTANCE_M:
        raise InputError(f"pose 'target' must be a list of 3 numbers (metres, within {MAX_DISTANCE_M:g})")
    return (float(v[0]), float(v[1]), float(v[2]))


def look_at(
    azimuth_deg: float, elevation_deg: float, distance_m: float, target=(0.0, 0.0, 0.0), roll_deg: float = 0.0
) -> Pose:
    """Pose of a camera at (azimuth, elevation, distance) from the origin looking at ``target``.

    The camera centre is ``C = d * (cos e cos a, cos e sin a, sin e)`` (measured from the
    vehicle origin, as the contract defines azimuth/elevation); the optical axis points at
    ``target`` with no roll (image "up" is world +z). ``roll_deg`` turns the camera about its
    optical axis (positive = clockwise in the image).

    >>> p = look_at(0, 0, 10); p.t.round(6).tolist()
    [0.0, 0.0, 10.0]
    """
    vals = (azimuth_deg, elevation_deg, distance_m)
    if not all(math.isfinite(float(v)) for v in vals):
        raise InputError("azimuth, elevation and distance must be finite numbers")
    if not 0 < distance_m <= MAX_DISTANCE_M:
        raise InputError(f"distance must lie in (0, {MAX_DISTANCE_M:g}] metres")
    if abs(azimuth_deg) > 3600:
        raise InputError("azimuth must lie between -3600 and 3600 degrees")
    if not -89.9 <= elevation_deg <= 89.9:
        raise InputError("elevation must lie between -89.9 and 89.9 degrees")
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    C = distance_m * np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    target = np.asarray(target, dtype=np.float64).reshape(3)
    z = target - C
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise InputError("the camera cannot sit on its target")
    z /= nz
    up = np.array([0.0, 0.0, 1.0])
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight down/up: pick +y as image right
        x = np.array([0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    if roll_deg:
        R = rodrigues(np.array([0.0, 0.0, math.radians(roll_deg)])) @ R
    return Pose(R, -R @ C)


def rodrigues(rvec: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) -> rotation matrix (3, 3); the angle is the vector's norm in radians.

    ``rodrigues([0, 0, pi/2])`` turns +x onto +y.
    """
    rvec = np.asarray(rvec, dtype=np.float64).reshape(3)
    th = float(np.linalg.norm(rvec))
    if th < 1e-12:
        return np.eye(3)
    k = rvec / th
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * Kx + (1 - math.cos(th)) * (Kx @ Kx)


def project(X: np.ndarray, pose: Pose, K: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project vehicle-frame points (N, 3) to pixels.

    Returns ``(uv, z)``: uv (N, 2) in the contract's pixel convention and the camera depth
    z (N,) in metres (points with z <= 0 are behind the camera; their uv is meaningless).
    With ``look_at(0, 0, 10)`` and default 640x480 intrinsics the origin projects to
    (319.5, 239.5), the image centre.
    """
    Xc = pose.transform(np.asarray(X, dtype=np.float64).reshape(-1, 3))
    z = Xc[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.stack([K.fx * Xc[:, 0] / zs + K.cx, K.fy * Xc[:, 1] / zs + K.cy], axis=1)
    return uv, z


def gl_projection(K: Intrinsics, near: float = 0.1, far: float = 500.0) -> np.ndarray:
    """OpenGL clip matrix (4x4, row-major) acting on OpenCV camera coordinates.

    Maps the camera point (X, Y, Z) to clip space with w = Z so that, after the renderer
    flips the read-back rows, pixel (u, v) holds exactly the point with
    ``u = fx X / Z + cx`` and ``v = fy Y / Z + cy``. NDC x = (2u + 1) / W - 1 and
    NDC y = 1 - (2v + 1) / H at pixel centres; depth maps [near, far] to [-1, 1].
    """
    W, H = K.width, K.height
    P = np.zeros((4, 4))
    P[0, 0] = 2.0 * K.fx / W
    P[0, 2] = (2.0 * K.cx + 1.0) / W - 1.0
    P[1, 1] = -2.0 * K.fy / H
    P[1, 2] = 1.0 - (2.0 * K.cy + 1.0) / H
    P[2, 2] = (far + near) / (far - near)
    P[2, 3] = -2.0 * far * near / (far - near)
    P[3, 2] = 1.0
    return P
