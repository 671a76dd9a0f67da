"""Reading and writing images in the engine's one in-memory convention.

In memory an image is float32 (H, W, C) with values in [0, 1], channels in RGB order
(C = 3, spectrum "visible") or one channel (C = 1, spectrum "nir"). Values are used as
linear intensities (no gamma is undone): the Lambertian model is applied to what the camera
stored, as in Hou et al. Example: an 8-bit pixel (255, 128, 0) is (1.0, 0.502, 0.0).
Grey, alpha and 16-bit files are accepted: alpha is dropped, 16-bit is divided by 65535,
grey is repeated into RGB for "visible"; colour is turned to grey (OpenCV weights) for "nir".
"""

from __future__ import annotations

# OpenCV's decode cap (decompression bombs) is set by the app before cv2 is imported
# (app.core.config.cap_decoder_pixels, VMATCH_MAX_IMAGE_MEGAPIXELS): the engine reads no environment.
import os
from pathlib import Path

import cv2
import numpy as np

from .errors import InputError

SPECTRA = ("visible", "nir")
MIN_SIDE = 32


def channels_of(spectrum: str) -> int:
    """3 for "visible", 1 for "nir"; InputError otherwise."""
    if spectrum == "visible":
        return 3
    if spectrum == "nir":
        return 1
    raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")


_REDUCED = {
    ("visible", 2): cv2.IMREAD_REDUCED_COLOR_2,
    ("visible", 4): cv2.IMREAD_REDUCED_COLOR_4,
    ("visible", 8): cv2.IMREAD_REDUCED_COLOR_8,
    ("nir", 2): cv2.IMREAD_REDUCED_GRAYSCALE_2,
    ("nir", 4): cv2.IMREAD_REDUCED_GRAYSCALE_4,
    ("nir", 8): cv2.IMREAD_REDUCED_GRAYSCALE_8,
}


def decode_image(
    data: bytes, spectrum: str = "visible", name: str = "image", min_side: int = MIN_SIDE, reduce: int = 1
) -> np.ndarray:
    """Decode encoded bytes (PNG, JPEG, WebP, BMP, ...) into the in-memory convention.

    ``reduce`` 2, 4 or 8 decodes at 1/reduce of the size (each side rounded up), 8-bit: a JPEG
    is then decoded from its DCT at that scale without ever holding the full image (a
    7300 x 5475 JPEG at 4 is 1825 x 1369, 7.5 MB of pixels instead of 120 MB).
    """
    channels = channels_of(spectrum)
    if not data:
        raise InputError(f"{name} is empty")
    if reduce != 1 and (spectrum, reduce) not in _REDUCED:
        raise InputError(f"reduce must be 1, 2, 4 or 8, got {reduce!r}")
    buf = np.frombuffer(data, dtype=np.uint8)
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED if reduce == 1 else _REDUCED[(spectrum, reduce)])
    except cv2.error:
        img = None
    if img is None or img.size == 0:
        raise InputError(f"{name} is not a readable image (PNG, JPEG, WebP or BMP)")
    return to_float(img, channels, name=name, min_side=min_side)


def read_image(path: str | os.PathLike, spectrum: str = "visible", min_side: int = MIN_SIDE) -> np.ndarray:
    """Read an image file into the in-memory convention; InputError with a sentence if not."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"image file not found: {p}")
    return decode_image(p.read_bytes(), spectrum, name=str(p), min_side=min_side)


def to_float(img: np.ndarray, channels: int, name: str = "image", min_side: int = MIN_SIDE) -> np.ndarray:
    """OpenCV-decoded array (BGR/BGRA/grey, 8 or 16 bit) -> float32 (H, W, channels) in [0, 1]."""
    if img.ndim == 2:
        img = img[:, :, None]
    if img.ndim != 3:
        raise InputError(f"{name} has an unsupported layout")
    h, w = img.shape[:2]
    if min(h, w) < min_side:
        raise InputError(f"{name} is {w}x{h} pixels; vmatch needs at least {min_side} pixels on each side")
    if img.dtype == np.uint8:
        f: np.ndarray = img.astype(np.float32) / 255.0
    elif img.dtype == np.uint16:
        f = img.astype(np.float32) / 65535.0
    elif img.dtype in (np.float32, np.float64):
        f = np.clip(img.astype(np.float32), 0.0, 1.0)
    else:
        raise InputError(f"{name} has an unsupported pixel type {img.dtype}")
    c = f.shape[2]
    if c == 4:
        f = f[:, :, :3]
        c = 3
    if c == 2:  # grey + alpha
        f = f[:, :, :1]
        c = 1
    if channels == 3:
        if c == 1:
            f = np.repeat(f, 3, axis=2)
        else:
            f = f[:, :, ::-1]  # BGR -> RGB
    else:
        if c == 3:
            f = cv2.cvtColor(f, cv2.COLOR_BGR2GRAY)[:, :, None]
    return np.ascontiguousarray(f, dtype=np.float32)


def to_uint8(img: np.ndarray) -> np.ndarray:
    """In-memory float image (H, W, C) -> uint8 array in OpenCV order (BGR or grey)."""
    a = np.asarray(img, dtype=np.float32)
    if a.ndim == 2:
        a = a[:, :, None]
    u = np.clip(np.rint(np.nan_to_num(a) * 255.0), 0, 255).astype(np.uint8)
    if u.shape[2] == 3:
        u = u[:, :, ::-1]
    return np.ascontiguousarray(u if u.shape[2] != 1 else u[:, :, 0])


def encode_png(img: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", to_uint8(img))
    if not ok:
        raise InputError("could not encode the image as PNG")
    return buf.tobytes()


def write_png(path: str | os.PathLike, img: np.ndarray) -> None:
    """Write an in-memory float image as an 8-bit PNG."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_bytes(encode_png(img))
