"""LabeledMesh.scaled: the per-axis stretch shared by adapted shapes, simulated vehicles and benches."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.mesh import LabeledMesh


def _tilted_triangle() -> LabeledMesh:
    # Its face normal is (0, 0.6, 0.8): the docstring's worked number.
    v = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.8, -0.6]])
    return LabeledMesh("tri", v, np.array([[0, 1, 2]]), np.zeros(1, np.int8))


def test_scaled_worked_number():
    m = _tilted_triangle()
    assert m.face_normals[0] == pytest.approx([0.0, 0.6, 0.8])
    s = m.scaled((1.0, 1.0, 1.2), "tri@h1.2")
    assert s.key == "tri@h1.2" and np.array_equal(s.faces, m.faces) and np.array_equal(s.face_parts, m.face_parts)
    assert s.vertices[:, 2] == pytest.approx(1.2 * m.vertices[:, 2])
    want = np.array([0.0, 0.6, 0.8 / 1.2]) / np.linalg.norm([0.0, 0.6, 0.8 / 1.2])
    assert want[1:] == pytest.approx([0.669, 0.743], abs=1e-3)
    # The turned corner normals are the stretched face's own normal (a flat face: exact).
    assert s.corner_normals[0] == pytest.approx(np.repeat(want[None], 3, 0))
    assert s.face_normals[0] == pytest.approx(want)


def test_scaled_leaves_the_original_alone():
    m = _tilted_triangle()
    before = m.vertices.copy(), m.corner_normals.copy()
    m.scaled((2.0, 1.0, 0.5), "other")
    assert np.array_equal(m.vertices, before[0]) and np.array_equal(m.corner_normals, before[1])
