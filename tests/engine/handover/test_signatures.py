"""engine.handover.signatures: profiles, resampling, Eq. 5-6 matching (batched == reference loop)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.signatures import (
    DIRECTIONS,
    _diagonal_bins,
    compute_signatures,
    correlation_matrix,
    correlations_reference,
    directions_for,
    match_vehicles,
    part_offsets,
    raw_profiles,
    resample,
    signatures_dict,
    to_grey,
    vehicle_scores,
)


def _crop(h=90, w=120, seed=0, window=(0.2, 0.45), lights=(0.15, 0.75)):
    """A vehicle-like grey crop: dark background, a body box with a window band and lights."""
    rng = np.random.default_rng(seed)
    img = np.full((h, w), 0.12, np.float32)
    img[int(0.15 * h) : int(0.95 * h), int(0.1 * w) : int(0.9 * w)] = rng.uniform(0.3, 0.7)
    img[int(window[0] * h) : int(window[1] * h), int(0.2 * w) : int(0.8 * w)] = 0.05
    for x in lights:
        img[int(0.55 * h) : int(0.65 * h), int(x * w) : int(x * w) + int(0.1 * w)] = 0.9
    return np.clip(img + rng.normal(0, 0.01, img.shape), 0, 1).astype(np.float32)


# --- smoke ---------------------------------------------------------------------------------


def test_shapes_and_range_for_a_non_square_crop():
    sig = compute_signatures(_crop(70, 130), length=150)
    assert sig.shape == (4, 150) and sig.dtype == np.float32
    assert 0 <= sig.min() and sig.max() <= 1
    d = signatures_dict(sig)
    assert list(d) == list(DIRECTIONS) and all(len(v) == 150 for v in d.values())


# --- feature -------------------------------------------------------------------------------


def test_row_and_column_means():
    img = _crop(60, 100)
    prof = raw_profiles(img)
    np.testing.assert_allclose(prof["vertical"], img.mean(axis=1), atol=1e-6)
    np.testing.assert_allclose(prof["horizontal"], img.mean(axis=0), atol=1e-6)


def test_worked_diagonal_number_of_the_docstring():
    diag, anti, cd, ca, m = _diagonal_bins(2, 2)
    flat = np.array([1.0, 2.0, 3.0, 4.0])
    assert m == 3
    np.testing.assert_allclose(np.bincount(diag, flat, m) / cd, [2.0, 2.5, 3.0])
    np.testing.assert_allclose(np.bincount(anti, flat, m) / ca, [1.0, 2.5, 4.0])


def test_diagonals_follow_normalised_coordinates_of_a_non_square_crop():
    h, w = 40, 100
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    img = ((u[None, :] - v[:, None] + 1) / 2).astype(np.float32)  # constant along u - v lines
    prof = raw_profiles(img)
    d, a = prof["diagonal"], prof["antidiagonal"]
    assert len(d) == h + w - 1
    assert np.all(np.diff(d) < 0)  # top-right corner (u - v ~ 1) first
    assert d[0] > 0.95 and d[-1] < 0.05
    assert np.ptp(a[5:-5]) < 0.05  # crosses every u - v line: flat


def test_resampling_nearest_and_linear():
    np.testing.assert_array_equal(resample([1.0, 2.0], 4), [1, 1, 2, 2])
    np.testing.assert_allclose(resample(np.arange(10.0), 10, "linear"), np.arange(10.0))
    lin = resample([0.0, 1.0], 4, "linear")
    assert lin[0] == 0 and lin[-1] == 1 and np.all(np.diff(lin) >= 0)


def test_self_match_scores_two_and_is_invariant_to_gain_and_offset():
    img = _crop()
    a = compute_signatures(img)[None]
    b = compute_signatures(np.clip(0.6 * img + 0.2, 0, 1))[None]
    ps = match_vehicles(a, b)
    np.testing.assert_allclose(ps.per_direction, 1.0, atol=1e-4)
    assert ps.score[0, 0] == pytest.approx(2.0, abs=1e-3)
    assert not ps.different[0, 0]


def test_shifted_crop_box_still_matches_better_than_another_vehicle():
    scene = np.pad(_crop(120, 160, seed=3), 12, constant_values=0.12)
    box_a = scene[8:128, 10:170]
    box_b = scene[16:136, 3:163]  # the other camera's tracker box, shifted by ~6 %
    other = np.pad(_crop(120, 160, seed=3, window=(0.3, 0.6), lights=(0.25, 0.6)), 12, constant_values=0.12)[
        12:132, 12:172
    ]
    T = compute_signatures(box_a)[None]
    C = np.stack([compute_signatures(box_b), compute_signatures(other)])
    ps = match_vehicles(T, C)
    assert ps.per_direction[0, 0].min() > 0.9
    assert ps.score[0, 0] > ps.score[0, 1] + 0.2


def test_batched_matrix_equals_the_reference_loop():
    rng = np.random.default_rng(1)
    T = rng.random((3, 4, 60)).astype(np.float32)
    C = rng.random((4, 4, 60)).astype(np.float32)
    C[1] = T[0] * 0.5 + 0.1 * rng.random((4, 60))
    R = correlation_matrix(T, C, part=48)
    for i in range(3):
        for j in range(4):
            np.testing.assert_allclose(R[i, j], correlations_reference(T[i], C[j], part=48), atol=2e-5)
    # Chunking over templates gives the same numbers.
    np.testing.assert_allclose(correlation_matrix(T, C, part=48, chunk=1), R, atol=1e-6)


def test_only_wanted_pairs_are_scored_with_the_same_numbers():
    rng = np.random.default_rng(2)
    T = rng.random((40, 4, 150)).astype(np.float32)
    C = rng.random((35, 4, 150)).astype(np.float32)
    want = rng.random((40, 35)) < 0.15
    want[3] = False
    full = correlation_matrix(T, C)
    part = correlation_matrix(T, C, pairs=want)
    np.testing.assert_allclose(part[want], full[want], atol=1e-6)
    assert np.isnan(part[~want]).all()
    ps = match_vehicles(T, C, pairs=want)
    assert not np.isfinite(ps.score[3]).any() and not ps.different[3].any()


def test_flat_window_scores_zero_not_nan():
    T = np.ones((1, 4, 50), np.float32)
    C = np.random.default_rng(0).random((1, 4, 50)).astype(np.float32)
    R = correlation_matrix(T, C, part=40)
    assert np.isfinite(R).all() and np.all(R == 0)


def test_vehicle_score_worked_numbers():
    ps = vehicle_scores(np.array([[[0.9, 0.8], [0.9, -0.1]]]))
    assert ps.score[0, 0] == pytest.approx(np.sqrt(0.81 + 0.64))
    assert list(ps.different[0]) == [False, True]


def test_parts_are_first_middle_last():
    assert part_offsets(150, 120) == (0, 15, 30)


def test_two_directions_are_vertical_and_horizontal():
    assert directions_for(2) == ("vertical", "horizontal")
    assert directions_for(4) == DIRECTIONS


def test_colour_crop_becomes_grey():
    rgb = np.zeros((20, 20, 3), np.float32)
    rgb[..., 1] = 1.0
    assert to_grey(rgb).mean() == pytest.approx(0.587, abs=1e-3)
    assert to_grey((rgb * 255).astype(np.uint8)).mean() == pytest.approx(0.587, abs=3e-3)


# --- exceptions ----------------------------------------------------------------------------


@pytest.mark.parametrize("bad", [np.zeros((7, 40)), np.zeros((40, 5, 3)), np.zeros((20, 20, 2)), np.zeros(30)])
def test_bad_crops_are_input_errors(bad):
    with pytest.raises(InputError):
        compute_signatures(bad)


def test_nan_pixels_and_bad_lengths_are_input_errors():
    img = _crop()
    img[3, 3] = np.nan
    with pytest.raises(InputError):
        compute_signatures(img)
    for length in (3, 10_000, "x", 12.5, True):
        with pytest.raises(InputError):
            compute_signatures(_crop(), length=length)
    with pytest.raises(InputError):
        compute_signatures(_crop(), interpolation="cubic")
    with pytest.raises(InputError):
        directions_for(3)


def test_mismatched_signature_lengths_are_input_errors():
    with pytest.raises(InputError):
        correlation_matrix(np.zeros((1, 4, 150)), np.zeros((1, 4, 100)))


# --- cardinality ---------------------------------------------------------------------------


def test_empty_sides_give_empty_matrices():
    assert correlation_matrix(np.zeros((0, 4, 150)), np.zeros((5, 4, 150))).shape == (0, 5, 4)
    assert correlation_matrix(np.zeros((2, 4, 150)), np.zeros((0, 4, 150))).shape == (2, 0, 4)
