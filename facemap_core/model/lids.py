"""The blinks' second read-out: how far the fitted lids have closed (beyond the paper, §3.2).

A blink is read from the action-specific model's eye region (§3.1) and from the gap between the
fitted lids, each in units of the labelled blink's own closing; its trajectory is their mean. The
model's read-out sees the lashes darken at a full closing; the lids' gap also follows the partial
closings (a squint, lowered lids) that the eye's opening shows. Design notes: docs/method.md,
"Blinks".
"""

from __future__ import annotations

from collections.abc import Collection, Mapping

import numpy as np

from .action_table import LidReadout
from .schemes import Scheme

#: The lid-read actions and the eye whose six points (corner, two upper, corner, two lower) they read.
LID_ACTIONS: dict[str, str] = {"left_eye_blink": "left_eye", "right_eye_blink": "right_eye"}
#: A labelled blink must close the lids by at least this fraction of their open gap to be read by them.
MIN_CLOSING = 0.1


def eye_points(scheme: Scheme, eye: str) -> list[int] | None:
    """Indices of the eye's six points (``left_eye_0`` .. ``left_eye_5``), or None if the scheme lacks them."""
    names = [f"{eye}_{k}" for k in range(6)]
    if not all(n in scheme.point_names for n in names):
        return None
    return [scheme.point_names.index(n) for n in names]


def aspect_ratio(points: np.ndarray, eye: list[int]) -> np.ndarray:
    """The eye aspect ratio (F,): the lids' mean gap over the eye's corner-to-corner width."""
    p = np.asarray(points, dtype=np.float64)[:, eye]
    gap = np.linalg.norm(p[:, 1] - p[:, 5], axis=1) + np.linalg.norm(p[:, 2] - p[:, 4], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return gap / (2.0 * np.linalg.norm(p[:, 3] - p[:, 0], axis=1))


def lid_readout(scheme: Scheme, points: np.ndarray, neutral: np.ndarray, labelled: dict[str, np.ndarray],
                modes: Collection[str]) -> dict[str, LidReadout]:
    """Each blink's open and closed eye aspect ratio (medians over ``points``' neutral and labelled frames).

    ``labelled``: {action: (F,) bool}; ``modes``: the actions the model has a mode for. A blink whose
    labelled frames close the lids by less than ``MIN_CLOSING`` of their open gap is left to the
    model's read-out alone.
    """
    lids = {}
    for action, eye in LID_ACTIONS.items():
        idx = eye_points(scheme, eye)
        sel = labelled.get(action)
        if idx is None or sel is None or not sel.any() or not neutral.any() or action not in modes:
            continue
        ear = aspect_ratio(points, idx)
        open_, closed = float(np.nanmedian(ear[neutral])), float(np.nanmedian(ear[sel]))
        if np.isfinite(open_) and np.isfinite(closed) and open_ - closed >= MIN_CLOSING * open_:
            lids[action] = LidReadout(tuple(idx), open_, closed)
    return lids


def with_lids(values: np.ndarray, points: np.ndarray, lids: Mapping[str, LidReadout],
              columns: tuple[str, ...]) -> np.ndarray:
    """``values`` (F, A) with each lid-read blink replaced by the mean of its value and its lids' closing.

    The closing is 0 at the open ratio and 1 at the labelled blink's. A blink's value is signed in
    every model: below 0 the eye is open wider than at neutral (a bake keys its positive part).
    """
    if not lids:
        return values
    out = np.array(values, dtype=np.float64, copy=True)
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[None] if pts.ndim == 2 else pts
    for action, e in lids.items():
        if action not in columns:
            continue
        j = columns.index(action)
        closing = (e.open - aspect_ratio(pts, list(e.points))) / (e.open - e.closed)
        out[:, j] = np.clip(0.5 * (out[:, j] + closing), -1.0, 1.0)
    return out


__all__ = ["LID_ACTIONS", "MIN_CLOSING", "lid_readout", "aspect_ratio", "eye_points", "with_lids"]
