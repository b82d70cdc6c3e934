"""Local rest levels of the geometric measures (§2): where a take is neutral, and each stretch's own neutral, so a
shift of the rest level between clips or stretches does not hide or invent an action (docs/notes/annotation.md);
and the series helpers the labelling shares (smoothing, jitter, hysteresis segments).

The neutral frame is the shape the face keeps returning to (``recurrence``); the baseline of each measure is the
median of the stretches at rest, interpolated over time between them; pieces (separate clips, or parts of a
take split where the face jumps: ``find_cuts``) never share a baseline.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from scipy.ndimage import median_filter

#: Frames a visit must last to count (a face passing through a shape on its way to an apex does not revisit it).
MIN_VISIT = 4


def _runs(mask: np.ndarray, min_length: int = 1, max_gap: int = 0) -> list[tuple[int, int]]:
    """Inclusive (start, end) runs of True, joined across gaps of at most ``max_gap`` frames."""
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    breaks = np.flatnonzero(np.diff(idx) > max_gap + 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    return [(int(a), int(b)) for a, b in zip(starts, ends) if b - a + 1 >= min_length]


def smooth_series(x: np.ndarray, width: int) -> np.ndarray:
    """Median filter that leaves NaN frames NaN (and does not spread them)."""
    if width <= 1:
        return x.copy()
    ok = np.isfinite(x)
    filled = np.where(ok, x, np.nanmedian(x) if ok.any() else 0.0)
    out = median_filter(filled, size=width, mode="nearest")
    out[~ok] = np.nan
    return out


def jitter(x: np.ndarray) -> float:
    """Robust frame-to-frame noise level of a measure (MAD of its differences / sqrt 2)."""
    d = np.diff(x)
    d = d[np.isfinite(d)]
    if len(d) < 2:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(2.0))


def hysteresis_segments(score: np.ndarray, high: float, low: float, min_length: int = 6,
                        max_gap: int = 2) -> list[tuple[int, int]]:
    """Inclusive (start, end) index ranges where ``score`` stays above ``low`` and reaches ``high``.

    Runs above ``low`` separated by at most ``max_gap`` frames (none of them NaN) are
    joined first; then runs that never reach ``high`` or are shorter than
    ``min_length`` frames are dropped. NaN is below every threshold.
    """
    s = np.asarray(score, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        above = s > low
    runs: list[list[int]] = []
    i, n = 0, len(s)
    while i < n:
        if above[i]:
            j = i
            while j + 1 < n and above[j + 1]:
                j += 1
            if runs and i - runs[-1][1] - 1 <= max_gap and np.isfinite(s[runs[-1][1] + 1:i]).all():
                runs[-1][1] = j
            else:
                runs.append([i, j])
            i = j + 1
        else:
            i += 1
    out = []
    for a, b in runs:
        if b - a + 1 >= min_length and np.nanmax(s[a:b + 1]) >= high:
            out.append((a, b))
    return out


def measure_matrix(measures: Mapping[str, np.ndarray], smooth: int = 5) -> np.ndarray:
    """(F, K) of the measures, each median-smoothed over ``smooth`` frames (``smooth_series``)."""
    return np.stack([smooth_series(np.asarray(v, dtype=np.float64), smooth) for v in measures.values()], axis=1)


def tolerances(matrix: np.ndarray, tol: float, noise_factor: float = 3.0) -> np.ndarray:
    """Per measure: how far two frames of one rest shape may differ (``tol``, or more where landmarks are noisy)."""
    d = np.diff(matrix, axis=0)
    out = np.full(matrix.shape[1], tol)
    for k in range(matrix.shape[1]):
        dk = d[:, k][np.isfinite(d[:, k])]
        if len(dk) > 2:
            out[k] = max(tol, noise_factor * 1.4826 * float(np.median(np.abs(dk - np.median(dk)))))
    return out


def recurrence(matrix: np.ndarray, tol: np.ndarray, frames: np.ndarray, candidates: np.ndarray,
               leave: float = 2.5) -> tuple[int, int, np.ndarray]:
    """The candidate frame the face revisits most within ``frames`` (sorted indices into ``matrix``).

    A visit is a run of frames within ``leave`` times ``tol`` (every measure) of the candidate holding at
    least ``MIN_VISIT`` frames within ``tol``: the face must really leave between two visits, not just
    jitter. Returns (frame, visits, mask over ``frames`` of the frames within ``tol`` of it); ties go to
    the most frames within ``tol``, then to the earlier frame. (-1, 0, all False) without candidates.
    """
    sub = matrix[frames] / tol
    best: tuple[int, int, int] = (-1, -1, 0)
    best_f, best_mask = -1, np.zeros(len(frames), dtype=bool)
    for f in candidates:
        with np.errstate(invalid="ignore"):
            d = np.max(np.abs(sub - matrix[f] / tol), axis=1)
            near, loose = d <= 1.0, d <= leave
        visits = sum(1 for a, b in _runs(loose) if near[a:b + 1].sum() >= MIN_VISIT)
        key = (visits, int(near.sum()), -int(f))
        if key > best:
            best, best_f, best_mask = key, int(f), near
    return best_f, max(best[0], 0), best_mask


def candidate_frames(frames: np.ndarray, ok: np.ndarray, limit: int = 400) -> np.ndarray:
    """Up to ``limit`` of ``frames`` where ``ok`` holds, evenly spread."""
    good = frames[ok[frames]]
    if len(good) > limit:
        good = good[np.linspace(0, len(good) - 1, limit).round().astype(int)]
    return good


def local_baseline(matrix: np.ndarray, stretches: Sequence[tuple[int, int]], pieces: Sequence[tuple[int, int]],
                   width: int = 30) -> np.ndarray:
    """(F, K) rest level of each measure: the median of each neutral stretch (of each ``width`` frames of a
    longer one, so a slow drift is followed), placed at its middle and linear in time between them within
    a piece, held before the first and after the last; zero in a piece without stretches."""
    out = np.zeros_like(matrix)
    for a, b in pieces:
        t, v = [], []
        for s, e in stretches:
            if a <= s and e <= b:
                bounds = np.linspace(s, e + 1, max(1, (e - s + 1) // width) + 1).round().astype(int)
                for lo, hi in zip(bounds[:-1], bounds[1:]):
                    t.append(0.5 * (lo + hi - 1))
                    v.append(np.nanmedian(matrix[lo:hi], axis=0))
        if not t:
            continue
        x = np.arange(a, b + 1, dtype=np.float64)
        vv = np.asarray(v)
        for k in range(matrix.shape[1]):
            out[a:b + 1, k] = np.interp(x, t, vv[:, k])
    return out


def find_cuts(points: np.ndarray, rigid: Sequence[int], inter_ocular: tuple[int, int], jump: float = 0.3,
              scale_jump: float = 0.15) -> list[int]:
    """Frames where a new clip starts within a take: from one frame with landmarks to the next (across any
    frames without), the face (its ``rigid`` points: the eye corners and nose bridge) moves by more than
    ``jump`` inter-ocular distances (the take's median) or changes size by more than ``scale_jump``."""
    p = np.asarray(points, dtype=np.float64)
    ok = np.flatnonzero(np.isfinite(p).all(axis=(1, 2)))
    if len(ok) < 2:
        return []
    q = p[ok]
    centre = q[:, list(rigid)].mean(axis=1)
    size = np.linalg.norm(q[:, inter_ocular[1]] - q[:, inter_ocular[0]], axis=1)
    iod = float(np.median(size))
    with np.errstate(invalid="ignore", divide="ignore"):
        moved = np.linalg.norm(np.diff(centre, axis=0), axis=1) / iod
        resized = np.abs(np.diff(np.log(size)))
    return [int(ok[i + 1]) for i in np.flatnonzero((moved > jump) | (resized > scale_jump))]


def split_pieces(n_frames: int, starts: Sequence[int]) -> list[tuple[int, int]]:
    """Inclusive (start, end) pieces of ``n_frames`` frames, a new piece at each of ``starts``."""
    bounds = sorted({0, *[int(s) for s in starts if 0 < s < n_frames]})
    return [(s, e - 1) for s, e in zip(bounds, bounds[1:] + [n_frames])]


__all__ = ["MIN_VISIT", "candidate_frames", "find_cuts", "hysteresis_segments", "jitter", "local_baseline",
           "measure_matrix", "recurrence", "smooth_series", "split_pieces", "tolerances"]
