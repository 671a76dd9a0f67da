"""Encoded test images for the upload checks: every accepted format and the bad ones."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np


def encoded(ext: str, width: int = 64, height: int = 48, channels: int = 3, dtype=np.uint8) -> bytes:
    """A gradient image encoded by OpenCV ('.png', '.jpg', '.webp', '.bmp')."""
    top = 65535 if dtype == np.uint16 else 255
    yy, xx = np.mgrid[0:height, 0:width]
    base = (xx * top // max(width - 1, 1)).astype(dtype)
    img = (
        base if channels == 1 else np.dstack([base] + [(yy * top // max(height - 1, 1)).astype(dtype)] * (channels - 1))
    )
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_bomb(side: int = 20000) -> bytes:
    """A genuine 1-bit grey PNG of side x side pixels (400 MP for 20000) in a few tens of KB."""
    ihdr = struct.pack(">IIBBBBB", side, side, 1, 0, 0, 0, 0)
    row = b"\x00" * (1 + (side + 7) // 8)  # filter byte + packed bits
    comp = zlib.compressobj(9)
    parts = [comp.compress(row) for _ in range(side)]
    parts.append(comp.flush())
    return b"\x89PNG\r\n\x1a\n" + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"".join(parts)) + _chunk(b"IEND", b"")
