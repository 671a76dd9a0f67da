"""Coarse placement in a box cut by the image border: views placed by the box's closed sides."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.pose.coarse import _anchor, anchored_layout
from engine.pose.library import view_library
from engine.templates.registry import get_template


def _extents(lib, layout, box):
    """Each view's placed extent (x0, y0, x1, y1) in px: uv = box centre + size * layout."""
    x, y, w, h = box
    S = np.sqrt(w * h)
    c = np.array([x + w / 2 - 0.5, y + h / 2 - 0.5])
    pts = np.where(lib.weight[..., None] > 0, c + S * layout, np.nan)
    return np.concatenate([np.nanmin(pts, axis=1), np.nanmax(pts, axis=1)], axis=1)


@pytest.fixture(scope="module")
def lib():
    return view_library(get_template("sedan").search)


K = Intrinsics.default(320, 240)


# ----------------------------------------------------------------------------- smoke


def test_anchor_worked_number():
    # A span [-0.5, 59.5] open on the left: an 80 px extent ends at 59.5, its centre at 19.5.
    assert _anchor(-0.5, 60.0, np.array([80.0]), True, False)[0] == pytest.approx(19.5)
    assert _anchor(-0.5, 60.0, np.array([80.0]), False, True)[0] == pytest.approx(39.5)
    assert _anchor(-0.5, 60.0, np.array([80.0]), True, True)[0] == pytest.approx(29.5)


# ----------------------------------------------------------------------------- feature


def test_a_box_open_on_the_left_keeps_its_right_side_and_height(lib):
    box = (0.0, 80.0, 120.0, 70.0)
    _, (layout, off, ratio, S) = anchored_layout(lib, K, box, (True, False, False, False))
    ext = _extents(lib, layout, box)
    assert layout.shape == lib.norm_uv.shape and off.shape == (lib.n_views, 2) and ratio.shape == (lib.n_views,)
    assert np.allclose(ext[:, 2], box[0] + box[2] - 0.5, atol=0.5)  # the closed right side
    assert np.allclose(ext[:, 3] - ext[:, 1], box[3], rtol=0.02)  # the height fills the box
    wide = ext[:, 2] - ext[:, 0] > box[2]
    assert wide.any()  # side views go on past the border, the template is not squeezed in
    assert (ext[wide, 0] < box[0]).all()


def test_a_box_open_at_the_top_keeps_its_bottom_and_width(lib):
    box = (60.0, 0.0, 160.0, 50.0)
    _, (layout, *_rest) = anchored_layout(lib, K, box, (False, True, False, False))
    ext = _extents(lib, layout, box)
    assert np.allclose(ext[:, 3], box[1] + box[3] - 0.5, atol=0.5)
    assert np.allclose(ext[:, 2] - ext[:, 0], box[2], rtol=0.02)
    assert np.allclose((ext[:, 0] + ext[:, 2]) / 2, box[0] + box[2] / 2 - 0.5, atol=0.5)


def test_a_box_open_on_both_axes_is_covered(lib):
    box = (0.0, 0.0, 100.0, 60.0)
    _, (layout, *_rest) = anchored_layout(lib, K, box, (True, True, False, False))
    ext = _extents(lib, layout, box)
    assert np.allclose(ext[:, 2], 99.5, atol=0.5) and np.allclose(ext[:, 3], 59.5, atol=0.5)
    assert (ext[:, 2] - ext[:, 0] >= box[2] - 0.5).all() and (ext[:, 3] - ext[:, 1] >= box[3] - 0.5).all()
