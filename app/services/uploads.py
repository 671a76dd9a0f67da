"""Checking uploaded image bytes before anything decodes them.

The type comes from the bytes (magic numbers), never from the filename or Content-Type;
width and height come from the file header, so a decompression bomb (a tiny file that
claims 100,000 x 100,000 pixels) is refused before a single pixel is decoded. Truncated
files are refused too (a PNG must hold its IEND chunk, a JPEG its end-of-image marker,
a RIFF/BMP file the length its header states).

Example: the 8-byte PNG signature then an IHDR chunk of width 0x140, height 0xF0 reads as
``ImageInfo(format="png", width=320, height=240)``.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.errors import InputError
from engine.core.imageio import MIN_SIDE, decode_image
from engine.matching.frame import reduced_size

MEDIA_TYPES = {"png": "image/png", "jpeg": "image/jpeg", "webp": "image/webp", "bmp": "image/bmp"}
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
# The renderer draws at most 8192 pixels a side (it renders templates at the image's size).
MAX_SIDE = 8192
# JPEG start-of-frame markers that carry the image size (not DHT C4, JPG C8, DAC CC).
_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


@dataclass(frozen=True)
class ImageInfo:
    format: str  # png | jpeg | webp | bmp
    width: int
    height: int

    @property
    def media_type(self) -> str:
        return MEDIA_TYPES[self.format]

    @property
    def pixels(self) -> int:
        return self.width * self.height


@dataclass(frozen=True)
class Upload:
    """An uploaded image that passed the header checks (not yet decoded)."""

    data: bytes
    filename: str
    info: ImageInfo
    name: str = ""  # how errors name it: "target 'b.png'" (the part's label and file name)

    @property
    def label(self) -> str:
        return self.name or self.filename

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.data).hexdigest()

    def decode(self, spectrum: str) -> np.ndarray:
        return decode_image(self.data, spectrum, name=self.label)

    def decode_for_fit(self, spectrum: str, max_side: int) -> tuple[np.ndarray, float]:
        """(image, s): the image with its long side at most ``max_side`` px, s = its size over
        the file's (1.0 when not reduced). A large JPEG is decoded reduced (1/2, 1/4 or 1/8 from
        its DCT, never whole), other formats decoded at 8 bit and reduced at once; then
        area-resized to exactly the size ``engine.matching.frame.reduced_size`` gives, so memory
        follows ``max_side``, not the upload's pixel count."""
        W, H = self.info.width, self.info.height
        s, w, h = reduced_size(W, H, max_side, MIN_SIDE)
        if s == 1.0:
            return self.decode(spectrum), 1.0
        factor = next((f for f in (8, 4, 2) if -(-max(W, H) // f) >= max(w, h) and -(-min(W, H) // f) >= min(w, h)), 1)
        img = decode_image(self.data, spectrum, name=self.label, min_side=1, reduce=factor)
        if img.shape[:2] != (h, w):
            img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
            if img.ndim == 2:
                img = img[:, :, None]
        return np.ascontiguousarray(img, dtype=np.float32), w / W


def sniff_image(data: bytes, name: str = "image") -> ImageInfo:
    """Format and size from the header; InputError (one sentence) for anything else."""
    if not data:
        raise InputError(f"{name} is empty (0 bytes)")
    if data.startswith(_PNG_SIG):
        return _png(data, name)
    if data.startswith(b"\xff\xd8\xff"):
        return _jpeg(data, name)
    if data[:4] == b"RIFF" and data[8:12] == b"WEBP":
        return _webp(data, name)
    if data[:2] == b"BM":
        return _bmp(data, name)
    raise InputError(f"{name} is not a PNG, JPEG, WebP or BMP image")


def _truncated(name: str) -> InputError:
    return InputError(f"{name} is truncated or damaged")


def _png(data: bytes, name: str) -> ImageInfo:
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise _truncated(name)
    w, h = struct.unpack(">II", data[16:24])
    if data.rfind(b"IEND") < 33:
        raise _truncated(name)
    return ImageInfo("png", w, h)


def _jpeg(data: bytes, name: str) -> ImageInfo:
    i, n = 2, len(data)
    size = None
    while i + 4 <= n:
        if data[i] != 0xFF:
            raise _truncated(name)
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in (0x01, 0xD8) or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image / start of scan: no size seen
            break
        (length,) = struct.unpack(">H", data[i + 2 : i + 4])
        if length < 2:
            raise _truncated(name)
        if marker in _SOF:
            if i + 9 > n:
                raise _truncated(name)
            h, w = struct.unpack(">HH", data[i + 5 : i + 9])
            size = (w, h)
            break
        i += 2 + length
    if size is None:
        raise InputError(f"{name} is a JPEG without a readable frame header")
    if data.rfind(b"\xff\xd9") < i:
        raise _truncated(name)
    return ImageInfo("jpeg", *size)


def _webp(data: bytes, name: str) -> ImageInfo:
    (riff_size,) = struct.unpack("<I", data[4:8])
    if len(data) < 30 or riff_size + 8 > len(data):
        raise _truncated(name)
    chunk = data[12:16]
    if chunk == b"VP8 ":
        if data[23:26] != b"\x9d\x01\x2a":
            raise _truncated(name)
        w, h = struct.unpack("<HH", data[26:30])
        return ImageInfo("webp", w & 0x3FFF, h & 0x3FFF)
    if chunk == b"VP8L":
        if data[20] != 0x2F:
            raise _truncated(name)
        (bits,) = struct.unpack("<I", data[21:25])
        return ImageInfo("webp", (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1)
    if chunk == b"VP8X":
        w = int.from_bytes(data[24:27], "little") + 1
        h = int.from_bytes(data[27:30], "little") + 1
        return ImageInfo("webp", w, h)
    raise InputError(f"{name} is a WebP file of an unknown kind")


def _bmp(data: bytes, name: str) -> ImageInfo:
    if len(data) < 26:
        raise _truncated(name)
    file_size, _, offset, dib = struct.unpack("<IIII", data[2:18])
    if dib == 12:
        w, h = struct.unpack("<hh", data[18:22])
    elif dib >= 40:
        w, h = struct.unpack("<ii", data[18:26])
    else:
        raise InputError(f"{name} is a BMP file of an unknown kind")
    # Some writers leave the file size at 0; the pixel offset must lie inside the file.
    if (file_size and file_size > len(data)) or offset >= len(data):
        raise _truncated(name)
    return ImageInfo("bmp", abs(w), abs(h))


def check_upload(data: bytes, filename: str | None, max_pixels: int, label: str = "image") -> Upload:
    """Header checks: known type, complete file, MIN_SIDE to MAX_SIDE pixels a side, at most
    ``max_pixels`` pixels. Returns the Upload, or raises InputError naming the part."""
    if filename and len(filename) > 80:  # never echo an unbounded name
        filename = filename[:60] + "..." + filename[-17:]
    name = f"{label} {filename!r}" if filename else label
    info = sniff_image(data, name)
    if info.width < MIN_SIDE or info.height < MIN_SIDE:
        raise InputError(
            f"{name} is {info.width}x{info.height} pixels; vmatch needs at least {MIN_SIDE} pixels on each side"
        )
    if info.pixels > max_pixels:
        raise InputError(
            f"{name} is {info.width}x{info.height} pixels "
            f"({info.pixels / 1e6:.1f} MP); the limit is {max_pixels / 1e6:.1f} MP"
        )
    if max(info.width, info.height) > MAX_SIDE:
        raise InputError(
            f"{name} is {info.width}x{info.height} pixels; vmatch takes at most {MAX_SIDE} pixels on a side"
        )
    return Upload(data=data, filename=filename or label, info=info, name=name)


def read_upload(file, max_pixels: int, label: str = "image") -> Upload:
    """Bytes of a FastAPI/Starlette UploadFile, checked (the body size is capped upstream)."""
    data = file.file.read()
    return check_upload(data, getattr(file, "filename", None), max_pixels, label)


def read_some_uploads(
    files, settings, label: str = "image", max_count: int = 64
) -> tuple[list[Upload], list[int], list[dict]]:
    """A mixed batch: (the readable uploads, their indices, the refused as ``{"index", "filename",
    "detail"}``). When none is readable the first problem is raised (InputError), as
    ``read_uploads`` does."""
    files = list(files or [])
    if not files:
        raise InputError(f"send at least one '{label}' part")
    if len(files) > max_count:
        raise InputError(f"at most {max_count} images per request, got {len(files)}")
    good: list[Upload] = []
    kept: list[int] = []
    refused: list[dict] = []
    first: InputError | None = None
    for i, f in enumerate(files):
        try:
            good.append(read_upload(f, settings.max_pixels, label))
            kept.append(i)
        except InputError as exc:
            first = first or exc
            refused.append(
                {"index": i, "filename": str(getattr(f, "filename", None) or label)[:80], "detail": str(exc)}
            )
    if not good and first is not None:
        raise first
    return good, kept, refused


def read_uploads(files, settings, label: str = "image", max_count: int = 64) -> list[Upload]:
    """All image parts of a request, each checked; InputError names the first bad one."""
    files = list(files or [])
    if not files:
        raise InputError(f"send at least one '{label}' part")
    if len(files) > max_count:
        raise InputError(f"at most {max_count} images per request, got {len(files)}")
    return [read_upload(f, settings.max_pixels, label) for f in files]
