"""Projection-profile vehicle signatures and their matching (Jelača et al., Eqs. 1-6).

Signatures of a grey crop I (H rows, W columns), each a 1-D profile of mean intensities:

* ``vertical``     v[i] = mean of row i (one value per row, top to bottom; length H);
* ``horizontal``   h[j] = mean of column j (left to right; length W);
* ``diagonal``     mean along lines parallel to the main diagonal (top-left -> bottom-right);
* ``antidiagonal`` mean along lines parallel to the anti-diagonal (bottom-left -> top-right).

Diagonals of a non-square crop are defined in normalised coordinates so that they join the
crop's corners whatever its aspect: pixel (x, y) has u = (x + 0.5) / W, v = (y + 0.5) / H in
(0, 1); lines parallel to the main diagonal are u - v = const, those parallel to the
anti-diagonal u + v = const. The range these take over the pixel centres is cut into
M = H + W - 1 equal bins (as many as a square crop has diagonals); bin k of ``diagonal`` runs
from the top-right corner (k = 0, largest u - v) to the bottom-left corner, bin k of
``antidiagonal`` from the top-left corner (smallest u + v) to the bottom-right corner; a bin no
pixel centre falls in (very elongated crops) is interpolated from its neighbours. Worked
number: in a 2x2 crop [[1, 2], [3, 4]], M = 3, diagonal = [2, 2.5, 3] and antidiagonal =
[1, 2.5, 4].

Every profile is then resampled to one length N (default 150): nearest neighbour as in the
paper (sample n takes bin floor((n + 0.5) * M / N)), or linear.

Matching (Eq. 5-6): the first, middle and last P points of a template signature (P = 120 by
default) slide along the candidate signature over every shift s in [0, N - P]; the score of a
direction is the maximum correlation coefficient over parts and shifts. Two vehicles are
compared by the Euclidean norm of their per-direction scores; a pair with any negative
direction score is "different". ``correlation_matrix`` does all template x candidate pairs at
once with one matrix product per direction on z-normalised windows; ``correlations_reference``
is the plain per-pair loop of the same maths, kept for tests and the benchmark.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from engine.core.blas import single_thread_blas
from engine.core.errors import InputError

DIRECTIONS = ("vertical", "horizontal", "diagonal", "antidiagonal")
DEFAULT_LENGTH = 150
DEFAULT_PART = 120
MIN_CROP_SIDE = 8
MAX_WINDOW_VALUES = 250_000_000  # float32 candidate windows held at once (1 GB)
PRODUCT_VALUES = 30_000_000  # float32 values of one block's matrix product (120 MB)
INTERPOLATIONS = ("nearest", "linear")


def directions_for(n: int) -> tuple[str, ...]:
    """The directions used by a matcher with ``n`` of them: 2 = vertical + horizontal, 4 = all."""
    if n == 2:
        return DIRECTIONS[:2]
    if n == 4:
        return DIRECTIONS
    raise InputError(f"directions must be 2 or 4, got {n}")


def to_grey(image: np.ndarray) -> np.ndarray:
    """Any crop (H, W), (H, W, 1) or RGB (H, W, 3), uint8 or float in [0, 1] -> float32 (H, W).

    Colour is turned to grey with OpenCV's weights (0.299 R + 0.587 G + 0.114 B); uint8 is
    divided by 255 so every signature is in intensity units in [0, 1].
    """
    a = np.asarray(image)
    if a.dtype == np.uint8:
        a = a.astype(np.float32) / 255.0
    elif a.dtype == np.uint16:
        a = a.astype(np.float32) / 65535.0
    else:
        a = a.astype(np.float32, copy=False)
    if a.ndim == 3:
        if a.shape[2] == 1:
            a = a[:, :, 0]
        elif a.shape[2] == 3:
            a = cv2.cvtColor(np.ascontiguousarray(a), cv2.COLOR_RGB2GRAY)
        else:
            raise InputError("a crop must have 1 or 3 channels")
    if a.ndim != 2:
        raise InputError("a crop must be a 2-D grey or 3-channel image")
    h, w = a.shape
    if min(h, w) < MIN_CROP_SIDE:
        raise InputError(f"the crop is {w}x{h} pixels; signatures need at least {MIN_CROP_SIDE} pixels on each side")
    if not np.isfinite(a).all():
        raise InputError("the crop holds non-finite pixel values")
    return np.ascontiguousarray(a)


@lru_cache(maxsize=256)
def _diagonal_bins(h: int, w: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """Bin index per pixel (flattened, row-major) for both diagonals, and the bin counts.

    The range of u - v (and u + v) over the pixel centres is cut into M = h + w - 1 equal bins.
    """
    m = h + w - 1
    u = (np.arange(w) + 0.5) / w
    v = (np.arange(h) + 0.5) / h
    e = (u[None, :] - v[:, None]).ravel()  # main-diagonal lines: bin 0 at the top-right corner
    s = (u[None, :] + v[:, None]).ravel()  # anti-diagonal lines: bin 0 at the top-left corner

    def bins(t):
        return np.minimum((t * m).astype(np.int64), m - 1)

    diag = bins((e.max() - e) / max(e.max() - e.min(), 1e-12))
    anti = bins((s - s.min()) / max(s.max() - s.min(), 1e-12))
    cd = np.bincount(diag, minlength=m).astype(np.float64)
    ca = np.bincount(anti, minlength=m).astype(np.float64)
    for a in (diag, anti, cd, ca):
        a.setflags(write=False)
    return diag, anti, cd, ca, m


def _bin_means(idx: np.ndarray, counts: np.ndarray, values: np.ndarray, m: int) -> np.ndarray:
    """Mean per bin; a bin no pixel centre falls in (very elongated crops) is interpolated."""
    sums = np.bincount(idx, weights=values, minlength=m)
    full = counts > 0
    means = sums / np.maximum(counts, 1)
    if not full.all():
        k = np.arange(m)
        means = np.interp(k, k[full], means[full])
    return means


@lru_cache(maxsize=256)
def _nearest_index(m: int, n: int) -> np.ndarray:
    idx = np.minimum(((np.arange(n) + 0.5) * m / n).astype(np.int64), m - 1)
    idx.setflags(write=False)
    return idx


def resample(profile: np.ndarray, n: int, interpolation: str = "nearest") -> np.ndarray:
    """Resample a 1-D profile of length M to length n (sample centres aligned).

    Nearest: sample k takes bin floor((k + 0.5) * M / n); linear: np.interp at the same
    positions. ``resample([1, 2], 4)`` is [1, 1, 2, 2].
    """
    p = np.asarray(profile, dtype=np.float64)
    m = len(p)
    if interpolation == "nearest":
        return p[_nearest_index(m, n)]
    if interpolation == "linear":
        x = (np.arange(n) + 0.5) * m / n - 0.5
        return np.interp(x, np.arange(m), p)
    raise InputError(f"interpolation must be one of {', '.join(INTERPOLATIONS)}, got {interpolation!r}")


def raw_profiles(grey: np.ndarray) -> dict[str, np.ndarray]:
    """The four profiles at their natural lengths (H, W, H + W - 1, H + W - 1)."""
    g = to_grey(grey)
    h, w = g.shape
    vertical = cv2.reduce(g, 1, cv2.REDUCE_AVG).ravel()
    horizontal = cv2.reduce(g, 0, cv2.REDUCE_AVG).ravel()
    diag, anti, cd, ca, m = _diagonal_bins(h, w)
    flat = g.ravel()
    diagonal = _bin_means(diag, cd, flat, m)
    antidiagonal = _bin_means(anti, ca, flat, m)
    return {
        "vertical": vertical.astype(np.float64),
        "horizontal": horizontal.astype(np.float64),
        "diagonal": diagonal,
        "antidiagonal": antidiagonal,
    }


def compute_signatures(image: np.ndarray, length: int = DEFAULT_LENGTH, interpolation: str = "nearest") -> np.ndarray:
    """Signatures of one crop as an array (4, length) in DIRECTIONS order (float32)."""
    length = check_length(length)
    prof = raw_profiles(image)
    return np.stack([resample(prof[d], length, interpolation) for d in DIRECTIONS]).astype(np.float32)


def signatures_dict(sig: np.ndarray) -> dict[str, list[float]]:
    """(4, N) array -> the contract's ``{"vertical": [...], ...}``."""
    return {d: [round(float(x), 6) for x in sig[i]] for i, d in enumerate(DIRECTIONS)}


def check_length(length) -> int:
    """A signature length as an int in [16, 4096]; InputError otherwise."""
    if isinstance(length, bool):
        raise InputError(f"signature length must be an integer, got {length!r}")
    try:
        n = int(str(length).strip()) if isinstance(length, str) else int(length)
    except (TypeError, ValueError, OverflowError):
        raise InputError(f"signature length must be an integer, got {length!r}") from None
    if isinstance(length, float) and n != length:
        raise InputError(f"signature length must be an integer, got {length!r}")
    if not 16 <= n <= 4096:
        raise InputError(f"signature length must lie between 16 and 4096, got {n}")
    return n


def part_length_for(n: int, part: int | None = None) -> int:
    """The template part length P for signatures of length n: P = 120 at N = 150 (4/5 of N)."""
    if part is None:
        part = DEFAULT_PART if n == DEFAULT_LENGTH else max(2, int(round(n * DEFAULT_PART / DEFAULT_LENGTH)))
    if not 2 <= part <= n:
        raise InputError(f"part length must lie between 2 and the signature length {n}, got {part}")
    return int(part)


def part_offsets(n: int, p: int) -> tuple[int, int, int]:
    """Start of the first, middle and last P points of a length-n signature: (0, (n-P)//2, n-P)."""
    return 0, (n - p) // 2, n - p


# --- matching ---------------------------------------------------------------------------


def _znorm(x: np.ndarray) -> np.ndarray:
    """Subtract the mean and divide by the norm along the last axis (flat vectors -> 0)."""
    x = x - x.mean(axis=-1, keepdims=True)
    nrm = np.sqrt((x * x).sum(axis=-1, keepdims=True))
    return np.where(nrm > 1e-9, x / np.maximum(nrm, 1e-12), 0.0)


def _candidate_windows(C: np.ndarray, P: int) -> np.ndarray:
    """Every window c[s:s + P] of every candidate, divided by its centred norm: (D, S, C, P).

    The window mean need not be removed: the template parts are zero-mean, so a part's dot
    product with a raw window equals the one with the centred window. Norms come from
    cumulative sums (float64); a flat window gets 0 and so correlates 0 with everything.
    Layout (direction, shift, candidate, sample): one direction's windows are one contiguous
    (S * C, P) matrix, and a product's columns come out shift-major, so the maximum over
    shifts reduces over a middle axis (fast) rather than a short last one.
    """
    nC, D, N = C.shape
    S = N - P + 1
    c = C.astype(np.float64) - C.mean(axis=2, keepdims=True)  # smaller numbers, less cancellation
    zero = np.zeros((nC, D, 1))
    s1 = np.concatenate([zero, np.cumsum(c, axis=2)], axis=2)
    s2 = np.concatenate([zero, np.cumsum(c * c, axis=2)], axis=2)
    w1 = s1[:, :, P:] - s1[:, :, :S]
    w2 = s2[:, :, P:] - s2[:, :, :S]
    var = w2 - w1 * w1 / P
    scale = np.where(var > 1e-12, 1.0 / np.sqrt(np.maximum(var, 1e-30)), 0.0).astype(np.float32)  # (C, D, S)
    win = np.lib.stride_tricks.sliding_window_view(c.astype(np.float32), P, axis=2)  # (C, D, S, P) view
    out = np.empty((D, S, nC, P), np.float32)
    np.multiply(win.transpose(1, 2, 0, 3), scale.transpose(1, 2, 0)[..., None], out=out)
    return out


def correlation_matrix(
    templates: np.ndarray,
    candidates: np.ndarray,
    part: int | None = None,
    pairs: np.ndarray | None = None,
    chunk: int = 512,
) -> np.ndarray:
    """Per-direction scores of all pairs: templates (T, D, N), candidates (C, D, N) -> (T, C, D).

    Score of direction d = max over the 3 template parts and every shift s in [0, N - P] of the
    correlation coefficient between the part and the candidate window c[s:s + P] (Eq. 5-6).
    Parts are z-normalised and windows divided by their norm, so every coefficient is a dot
    product and one matrix product per direction and block of templates gives all of them.
    A flat (constant) window or part scores 0. With ``pairs`` (T, C) bool only the blocks
    holding wanted pairs are computed (a gated window: each template has a few candidates);
    unwanted pairs are NaN then.
    """
    T = np.asarray(templates, dtype=np.float32)
    C = np.asarray(candidates, dtype=np.float32)
    if T.ndim == 2:
        T = T[None]
    if C.ndim == 2:
        C = C[None]
    if T.ndim != 3 or T.shape[1:] != C.shape[1:]:
        raise InputError(f"template signatures {T.shape[1:]} and candidate signatures {C.shape[1:]} differ in shape")
    nT, D, N = T.shape
    nC = C.shape[0]
    out = np.zeros((nT, nC, D), np.float32)
    if nT == 0 or nC == 0:
        return out
    P = part_length_for(N, part)
    S = N - P + 1
    if nC * D * S * P > MAX_WINDOW_VALUES:
        raise InputError(
            f"{nC} candidates with signatures of length {N} are too many for one call "
            f"(at most {MAX_WINDOW_VALUES // (D * S * P)} at this length)"
        )
    # Bound the product matrix (rows of 3 parts x every shift of every candidate) to ~120 MB.
    chunk = max(1, min(chunk, int(PRODUCT_VALUES // (3 * S * nC))))
    parts = _znorm(np.stack([T[:, :, o : o + P] for o in part_offsets(N, P)], axis=2)).astype(
        np.float32
    )  # (T, D, 3, P)
    B = _candidate_windows(C, P)  # (D, S, C, P)
    if pairs is None:
        blocks = [(np.arange(r0, min(nT, r0 + chunk)), None) for r0 in range(0, nT, chunk)]
    else:
        want = np.asarray(pairs, bool)
        if want.shape != (nT, nC):
            raise InputError(f"pairs mask must be {nT}x{nC}")
        out[:] = np.nan
        # Order templates by where their candidates lie, so a block's candidates stay few.
        centre = np.array([np.flatnonzero(r).mean() if r.any() else -1.0 for r in want])
        order = [i for i in np.argsort(centre, kind="stable") if centre[i] >= 0]
        blocks = []
        for b0 in range(0, len(order), 16):
            rows = np.array(order[b0 : b0 + 16])
            blocks.append((rows, np.flatnonzero(want[rows].any(axis=0))))
    with single_thread_blas() if (pairs is not None or nT * nC <= 20000) else contextlib.nullcontext():
        _fill_blocks(out, parts, B, blocks, nC, S, P, D)
    if pairs is not None:
        out[~want] = np.nan
    return out


def _fill_blocks(out, parts, B, blocks, nC, S, P, D) -> None:
    for rows, cols in blocks:
        k_c = nC if cols is None else len(cols)
        for d in range(D):
            A = parts[rows, d].reshape(len(rows) * 3, P)
            Bd = B[d].reshape(S * nC, P) if cols is None else B[d][:, cols].reshape(S * k_c, P)
            # (rows * 3, S * k_c): row = (template, part), column = (shift, candidate).
            best = (A @ Bd.T).reshape(len(rows), 3 * S, k_c).max(axis=1)  # best part and shift
            if cols is None:
                out[rows, :, d] = best
            else:
                out[np.ix_(rows, cols, [d])] = best[:, :, None]


def correlations_reference(template: np.ndarray, candidate: np.ndarray, part: int | None = None) -> np.ndarray:
    """The same per-direction scores for ONE pair, by the plain loop over parts and shifts.

    Eq. 5 written out: r = sum((a - mean a)(b - mean b)) / sqrt(sum (a - mean a)^2 sum (b - mean b)^2),
    a flat vector giving 0. Slow; the reference for ``correlation_matrix``.
    """
    t = np.asarray(template, dtype=np.float64)
    c = np.asarray(candidate, dtype=np.float64)
    D, N = t.shape
    P = part_length_for(N, part)
    scores = np.empty(D)
    for d in range(D):
        best = -np.inf
        for o in part_offsets(N, P):
            a = t[d, o : o + P]
            for s in range(N - P + 1):
                b = c[d, s : s + P]
                da, db = a - a.mean(), b - b.mean()
                den = np.sqrt((da * da).sum() * (db * db).sum())
                r = (da * db).sum() / den if den > 1e-12 else 0.0
                best = max(best, r)
        scores[d] = best
    return scores


@dataclass
class PairScores:
    """Vehicle-level scores of all pairs: ``score`` (T, C) = Euclidean norm of the per-direction
    correlations; ``different`` (T, C) True where any direction correlates negatively."""

    per_direction: np.ndarray  # (T, C, D)
    score: np.ndarray
    different: np.ndarray


def vehicle_scores(per_direction: np.ndarray) -> PairScores:
    """Combine per-direction correlations (..., D) into the vehicle score (Euclidean norm).

    Worked number: correlations (0.9, 0.8) score sqrt(0.81 + 0.64) = 1.204; (0.9, -0.1) is
    "different".
    """
    r = np.asarray(per_direction, dtype=np.float64)
    return PairScores(r, np.sqrt((r * r).sum(axis=-1)), (r < 0).any(axis=-1))


def match_vehicles(
    templates: np.ndarray,
    candidates: np.ndarray,
    directions: int = 4,
    part: int | None = None,
    pairs: np.ndarray | None = None,
) -> PairScores:
    """Vehicle scores using the first ``directions`` signatures (2 or 4); all pairs, or only
    those ``pairs`` marks (the others are NaN)."""
    dirs = directions_for(directions)
    T = np.asarray(templates)[:, : len(dirs)]
    C = np.asarray(candidates)[:, : len(dirs)]
    return vehicle_scores(correlation_matrix(T, C, part, pairs=pairs))
