"""Upload checks: type from the bytes, size from the header, truncation, bombs."""

from __future__ import annotations

import numpy as np
import pytest

from app.services.uploads import check_upload, sniff_image
from engine.core.errors import InputError
from tests.app.images import encoded, png_bomb

MAX = 40_000_000


# --- feature: every accepted format reads its size from the header --------------------------


@pytest.mark.parametrize("ext,fmt", [(".png", "png"), (".jpg", "jpeg"), (".webp", "webp"), (".bmp", "bmp")])
def test_sniff_reads_format_and_size(ext, fmt):
    info = sniff_image(encoded(ext, 70, 45))
    assert (info.format, info.width, info.height) == (fmt, 70, 45)


def test_sniff_lossless_webp_and_grey_alpha_16bit():
    import cv2

    ok, buf = cv2.imencode(".webp", np.full((40, 50, 3), 90, np.uint8), [cv2.IMWRITE_WEBP_QUALITY, 101])
    assert ok and buf[12:16].tobytes() == b"VP8L"
    assert sniff_image(buf.tobytes()).width == 50
    for data in (encoded(".png", channels=1), encoded(".png", channels=4), encoded(".png", dtype=np.uint16)):
        up = check_upload(data, "x.png", MAX)
        img = up.decode("visible")
        assert img.shape == (48, 64, 3) and img.dtype == np.float32 and 0.99 <= img.max() <= 1.0


def test_type_comes_from_bytes_not_name():
    up = check_upload(encoded(".jpg"), "photo.png", MAX)
    assert up.info.format == "jpeg" and up.info.media_type == "image/jpeg"


# --- exceptions: one sentence each ----------------------------------------------------------


@pytest.mark.parametrize(
    "data,words",
    [
        (b"", "empty"),
        (b"\x89PNG\r\n\x1a\nthis is only text pretending", "truncated"),
        (b"hello, I am a text file", "not a PNG, JPEG, WebP or BMP"),
        (b"GIF89a" + b"\x00" * 40, "not a PNG, JPEG, WebP or BMP"),
    ],
)
def test_bad_bytes_are_refused(data, words):
    with pytest.raises(InputError, match=words):
        check_upload(data, "bad.png", MAX)


@pytest.mark.parametrize("ext", [".png", ".jpg", ".webp", ".bmp"])
def test_truncated_files_are_refused(ext):
    data = encoded(ext, 120, 90)
    with pytest.raises(InputError, match="truncated|damaged|frame header"):
        check_upload(data[: len(data) * 2 // 3], "cut" + ext, MAX)


def test_tiny_image_is_refused():
    with pytest.raises(InputError, match="1x1 pixels"):
        check_upload(encoded(".png", 1, 1), "dot.png", MAX)


def test_decompression_bomb_is_refused_before_decoding():
    bomb = png_bomb(20000)
    assert len(bomb) < 200_000
    with pytest.raises(InputError, match=r"20000x20000 pixels \(400.0 MP\); the limit is 40.0 MP"):
        check_upload(bomb, "bomb.png", MAX)


def test_sides_longer_than_the_renderer_draws_are_refused():
    with pytest.raises(InputError, match="9000x64 pixels; vmatch takes at most 8192 pixels on a side"):
        check_upload(encoded(".png", 9000, 64), "strip.png", MAX)
    assert check_upload(encoded(".png", 8192, 40), "ok.png", MAX).info.width == 8192


def test_pixel_limit_is_a_setting():
    data = encoded(".png", 200, 100)
    assert check_upload(data, None, 20_000).info.pixels == 20_000
    with pytest.raises(InputError, match="limit"):
        check_upload(data, None, 19_999)


def test_decode_of_a_damaged_body_is_an_input_error():
    data = bytearray(encoded(".png", 64, 48))
    data[40:60] = b"\x00" * 20  # corrupt the IDAT stream, keep header and IEND
    up = check_upload(bytes(data), "broken.png", MAX)
    with pytest.raises(InputError):
        up.decode("visible")
