"""The extended actions' rules in ``labelling.propose_labels`` (§2's labels beyond Table 1: the jaw, the blinks).

A blink is brief and nearly closes the lids (``BRIEF``, ``BLINK_CLOSED``); a jaw opening is the inner lips
parted by more than a nose wrinkle's drawn-up upper lip parts them (``jaw_beyond_wrinkle``). docs/method.md,
"Label proposals".
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .baseline import hysteresis_segments, smooth_series
from .measures import eye_openings

#: A blink is proposed where an eye's lids close by this fraction of its neutral opening (``low``: where the
#: segment ends), not less: a smile's or a frown's squint narrows the eye by a third at most.
BLINK_CLOSED = (0.45, 0.3)

#: Actions that last a few frames (a blink: 4-8 frames at 25 fps): (smoothing width, shortest segment), at
#: most the caller's.
BRIEF: dict[str, tuple[int, int]] = {"left_eye_blink": (3, 2), "right_eye_blink": (3, 2)}


def brief(action: str, smooth: int, min_length: int) -> tuple[int, int]:
    """(smoothing width, shortest segment) for ``action``: ``BRIEF``'s for a brief one, at most the caller's."""
    w, n = BRIEF.get(action, (smooth, min_length))
    return min(w, smooth), min(n, min_length)


def blink_thresholds(p: np.ndarray, refs: Sequence[int], thresholds: dict[str, tuple[float, float]]) -> None:
    """Raise the blinks' thresholds to ``BLINK_CLOSED`` of the eye's opening at the pieces' neutral frames."""
    for action, eye in zip(("left_eye_blink", "right_eye_blink"), eye_openings(p[list(refs)])):
        if action in thresholds and np.isfinite(eye).any():
            rest = float(np.nanmedian(eye))
            hi, lo = thresholds[action]
            thresholds[action] = (max(hi, BLINK_CLOSED[0] * rest), max(lo, BLINK_CLOSED[1] * rest))


def jaw_beyond_wrinkle(labels: dict[str, list[tuple[int, int]]], scores: dict[str, np.ndarray],
                       lip_gap: np.ndarray, lip_raise: np.ndarray, thresholds: dict[str, tuple[float, float]],
                       smooth: int, min_length: int, max_gap: int) -> None:
    """Within the proposed nose wrinkles, ``jaw_open`` counts only the inner lips' gap beyond the upper lip's
    raise (``lip_raise``, the wrinkle's own term, from the rest level): a sneer bares the teeth with the jaw
    shut, and its parted lips belong to the nose wrinkle's mode (both modes taking those frames made the
    nose wrinkle read in a frown). ``lip_gap``: the inner-lip gap from the rest level. Elsewhere (speech, a
    jaw drop) the score is unchanged. ``labels["jaw_open"]`` and ``scores["jaw_open"]`` are changed in place
    (compatible actions, so no flag: the score shows what was taken)."""
    if "jaw_open" not in scores or not labels.get("nose_wrinkle"):
        return
    n = len(lip_gap)
    wrinkle = np.zeros(n, dtype=bool)
    for a, b in labels["nose_wrinkle"]:
        wrinkle[a:b + 1] = True
    with np.errstate(invalid="ignore"):
        raw = lip_gap - np.where(wrinkle, np.maximum(lip_raise, 0.0), 0.0)
    scores["jaw_open"] = smooth_series(raw, brief("jaw_open", smooth, 0)[0])
    labels["jaw_open"] = hysteresis_segments(scores["jaw_open"], *thresholds["jaw_open"],
                                             brief("jaw_open", smooth, min_length)[1], max_gap)


__all__ = ["BLINK_CLOSED", "BRIEF", "blink_thresholds", "brief", "jaw_beyond_wrinkle"]
