"""Lost frames in a bake: what a shape-key curve does where the tracker lost the face (§3.3).

Trajectories mark a lost frame with NaN values (``facemap fit``); an action the model lacks is an
all-NaN column. Policies, one per ``Timing.lost``:

* ``auto`` (default): no key on lost frames. A gap of at most ``LONG_GAP_S`` is bridged by the
  curve's own interpolation; across a longer one the last tracked value holds until the frame
  before tracking resumes. Lost frames before the first or after the last tracked frame get no key
  (the curve's constant extrapolation holds the nearest tracked value).
* ``gap``: no key on any lost frame; the curve interpolates across every gap.
* ``hold``: every lost frame is keyed with the last tracked value (the first one before it).
* ``neutral``: every lost frame is keyed at 0, the neutral face.

numpy + stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import FaceMapError

LONG_GAP_S = 0.5
POLICIES: tuple[str, ...] = ("auto", "gap", "hold", "neutral")


def empty_actions(values: np.ndarray, actions: Sequence[str]) -> list[str]:
    """Actions whose column has no finite value (the model has no such action)."""
    return [a for j, a in enumerate(actions) if not np.isfinite(values[:, j]).any()]


def lost_rows(values: np.ndarray) -> np.ndarray:
    """Rows with any non-finite value (the frames the tracker lost)."""
    return ~np.isfinite(values).all(axis=1)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) index runs where ``mask`` is true."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0].tolist(), (np.nonzero(d == -1)[0] - 1).tolist(), strict=True))


def apply_lost_policy(times: np.ndarray, values: np.ndarray, policy: str = "auto",
                      long_gap_s: float = LONG_GAP_S) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """Apply a lost-frame policy to samples ``values`` (N, A) at ``times`` (s).

    Returns the mask of rows to key, the values (finite on those rows: holds and zeros filled in)
    and the open time intervals in which the bake writes no key (each between two keyed rows).
    """
    if policy not in POLICIES:
        raise FaceMapError(f"unknown lost-frame policy {policy!r}; use one of {list(POLICIES)}")
    times = np.asarray(times, dtype=np.float64)
    values = np.array(values, dtype=np.float64)
    lost = lost_rows(values)
    if lost.all():
        raise FaceMapError("every frame of the take is lost (no tracked frame): there is nothing to bake")
    keep = np.ones(len(lost), dtype=bool)
    if not lost.any():
        return keep, values, []
    if policy == "neutral":
        values[lost] = 0.0
        return keep, values, []
    if policy == "hold":
        last = np.maximum.accumulate(np.where(~lost, np.arange(len(lost)), -1))
        return keep, values[np.where(last >= 0, last, np.nonzero(~lost)[0][0])], []
    keep = ~lost
    for a, b in _runs(lost):
        if policy == "auto" and 0 < a and b < len(lost) - 1 and times[b + 1] - times[a - 1] > long_gap_s:
            keep[b] = True  # hold: the last tracked value, keyed at the gap's last frame
            values[b] = values[a - 1]
    idx = np.nonzero(keep)[0]
    gaps = [(float(times[i]), float(times[j])) for i, j in zip(idx[:-1], idx[1:], strict=True) if j - i > 1]
    return keep, values, gaps


def drop_in_gaps(times: np.ndarray, gaps: list[tuple[float, float]], eps: float = 1e-9) -> np.ndarray:
    """Mask of ``times`` that fall strictly inside none of ``gaps``."""
    t = np.asarray(times, dtype=np.float64)
    keep = np.ones(len(t), dtype=bool)
    for a, b in gaps:
        keep &= ~((t > a + eps) & (t < b - eps))
    return keep


__all__ = ["LONG_GAP_S", "POLICIES", "apply_lost_policy", "drop_in_gaps", "empty_actions", "lost_rows"]
