"""Real spherical harmonics up to order 2 in the contract's order and normalisation.

Order (9 coefficients per channel):
  b00, b1-1 (y), b10 (z), b11 (x), b2-2 (xy), b2-1 (yz), b20, b21 (xz), b22 (x^2 - y^2)
Basis (plain real harmonics, Hou et al. Eq. 1.7 without the albedo):
  Y00 = 1/sqrt(4 pi)                     = 0.282095
  Y1m = sqrt(3/(4 pi)) * {y, z, x}       = 0.488603 * {y, z, x}
  Y2-2 = sqrt(15/(4 pi)) * x y           = 1.092548 * x y
  Y2-1 = sqrt(15/(4 pi)) * y z
  Y20 = sqrt(5/(16 pi)) * (3 z^2 - 1)    = 0.315392 * (3 z^2 - 1)
  Y21 = sqrt(15/(4 pi)) * x z
  Y22 = sqrt(15/(16 pi)) * (x^2 - y^2)   = 0.546274 * (x^2 - y^2)
with (x, y, z) the unit surface normal in the camera frame (OpenCV axes: x right, y down,
z forward, so a surface facing the camera has n = (0, 0, -1)).

A pixel is ``albedo * sum_k sh[k] * Y_k(n)``: the Lambertian kernel lives inside ``sh``.
Worked number: ``sh = [sqrt(4 pi) * 0.5, 0, ...]`` lights every normal with 0.5, so a
surface of albedo 0.8 shows 0.4.
"""

from __future__ import annotations

import math

import numpy as np

N_SH = 9
_C0 = 1.0 / math.sqrt(4 * math.pi)
_C1 = math.sqrt(3.0 / (4 * math.pi))
_C2 = math.sqrt(15.0 / (4 * math.pi))
_C20 = math.sqrt(5.0 / (16 * math.pi))
_C22 = math.sqrt(15.0 / (16 * math.pi))
# Lambertian (clamped cosine) kernel per band: A0 = pi, A1 = 2 pi / 3, A2 = pi / 4.
LAMBERT_BAND = np.array(
    [
        math.pi,
        2 * math.pi / 3,
        2 * math.pi / 3,
        2 * math.pi / 3,
        math.pi / 4,
        math.pi / 4,
        math.pi / 4,
        math.pi / 4,
        math.pi / 4,
    ]
)


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """Basis values (..., 9) of unit normals (..., 3), in the contract's order.

    >>> sh_basis(np.array([0.0, 0.0, -1.0])).round(4).tolist()
    [0.2821, 0.0, -0.4886, 0.0, 0.0, -0.0, 0.6308, -0.0, 0.0]
    """
    n = np.asarray(normals, dtype=np.float64)
    if n.shape == (3,):  # one direction (the light searches call this thousands of times)
        a, b, c = (float(v) for v in n)  # x, y, z
        return np.array(
            [
                _C0,
                _C1 * b,
                _C1 * c,
                _C1 * a,
                _C2 * a * b,
                _C2 * b * c,
                _C20 * (3 * c * c - 1),
                _C2 * a * c,
                _C22 * (a * a - b * b),
            ]
        )
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    return np.stack(
        [
            np.full_like(x, _C0),
            _C1 * y,
            _C1 * z,
            _C1 * x,
            _C2 * x * y,
            _C2 * y * z,
            _C20 * (3 * z * z - 1),
            _C2 * x * z,
            _C22 * (x * x - y * y),
        ],
        axis=-1,
    )


def shading(normals: np.ndarray, sh: np.ndarray) -> np.ndarray:
    """Irradiance ``sum_k sh[c, k] Y_k(n)`` per channel: normals (..., 3), sh (C, 9) -> (..., C)."""
    sh = np.asarray(sh, dtype=np.float64).reshape(-1, N_SH)
    return sh_basis(normals) @ sh.T


def sh_from_light(direction, intensity=1.0, ambient=0.0) -> np.ndarray:
    """SH coefficients (C, 9) of a distant light plus a uniform ambient term, Lambert kernel
    included, so that ``shading(n) ~= ambient + intensity * max(0, n . d)`` (the order-2
    approximation of the clamped cosine, accurate to a few percent of ``intensity``).

    ``direction`` is the unit vector towards the light in the camera frame; ``intensity``
    and ``ambient`` are scalars or per-channel sequences. The coefficients are
    ``sh[k] = A_l(k) * intensity * Y_k(d)`` plus ``ambient / Y00`` on k = 0; for d = (0, 0, -1)
    (light from the camera), intensity 1, ambient 0: sh[0] = pi * 0.282095 = 0.886227.
    """
    d = np.asarray(direction, dtype=np.float64).reshape(3)
    d = d / np.linalg.norm(d)
    inten = np.atleast_1d(np.asarray(intensity, dtype=np.float64))
    amb = np.atleast_1d(np.asarray(ambient, dtype=np.float64))
    C = max(len(inten), len(amb))
    inten = np.broadcast_to(inten, (C,))
    amb = np.broadcast_to(amb, (C,))
    base = LAMBERT_BAND * sh_basis(d)
    sh = inten[:, None] * base[None, :]
    sh[:, 0] += amb / _C0
    return sh


def fibonacci_sphere(n: int) -> np.ndarray:
    """n roughly uniform unit vectors (n, 3) on the sphere (Fibonacci lattice); the first has
    z = 1 - 1/n, e.g. ``fibonacci_sphere(4)[0, 2]`` is 0.75."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    r = np.sqrt(1 - z * z)
    ph = np.pi * (1 + 5**0.5) * k
    return np.stack([r * np.cos(ph), r * np.sin(ph), z], axis=1)


def direction_from_angles(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit camera-frame vector towards a light given in image terms.

    azimuth 0 = light from image right, 90 = from image top, elevation 90 = from the camera
    (towards -z). ``direction_from_angles(0, 90)`` is (0, 0, -1).
    """
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.cos(e) * math.cos(a), -math.cos(e) * math.sin(a), -math.sin(e)])
