"""Actions labelled at once in overlapping regions (§3.1): each action's own offset, separated from the others'.

Used by ``action_modes.action_directions``; docs/method.md, "Overlapping labels".
"""

from __future__ import annotations

import numpy as np

from ..io.labels import frames_mask

#: Fewest frames that one of two meeting actions must have without the other for their offsets to be told
#: apart (``separate_effects``); with fewer, the pair is measured as one would without separation.
MIN_APART_FRAMES = 5


def _meeting(action: str, labels: dict[str, list[tuple[int, int]]], frames: np.ndarray,
             action_region: dict[str, str], p_masks: dict[str, np.ndarray]) -> list[tuple[str, np.ndarray]]:
    mine = p_masks.get(action_region[action])
    sel = frames_mask(labels, action, frames)
    out = []
    for b, region in action_region.items():
        other = p_masks.get(region)
        if b == action or b not in labels or mine is None or other is None:
            continue
        if not np.any((mine > 0) & (other > 0)):
            continue
        mask = frames_mask(labels, b, frames)
        apart = max(int((sel & ~mask).sum()), int((mask & ~sel).sum()))
        if (mask & sel).any() and apart >= MIN_APART_FRAMES:
            out.append((b, mask))
    return out


def overlapping_labels(action: str, labels: dict[str, list[tuple[int, int]]], frames: np.ndarray,
                       action_region: dict[str, str], p_masks: dict[str, np.ndarray]) -> list[np.ndarray]:
    """Frame masks of the other labelled actions whose regions share points with ``action``'s and whose
    frames meet its own (a jaw opening during a smile: the mouth lies inside R2), where either has
    ``MIN_APART_FRAMES`` without the other (else one frame alone would set the difference)."""
    return [mask for _, mask in _meeting(action, labels, frames, action_region, p_masks)]


def shared_frames(labels: dict[str, list[tuple[int, int]]], frames: np.ndarray, action_region: dict[str, str],
                  p_masks: dict[str, np.ndarray]) -> dict[str, dict[str, int]]:
    """Per labelled action, the overlapping actions it was separated from and their frames in common."""
    out: dict[str, dict[str, int]] = {}
    for a in action_region:
        if a in labels:
            sel = frames_mask(labels, a, frames)
            met = {b: int((sel & m).sum()) for b, m in _meeting(a, labels, frames, action_region, p_masks)}
            if met:
                out[a] = met
    return out


def separate_effects(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """The first action's own offset: least squares of y (n, k) on the label indicators x (n, m), column 0 the action's.

    Each labelled frame's offset from neutral (its region sample's c) is taken as the sum of the offsets of
    the actions it is labelled with; frames of the action alone, of the others alone and of both then
    separate the action's own offset from the others' (a smile seen only while talking is its frames'
    offset less the jaw's, measured on the jaw's other frames).
    """
    x = np.asarray(x, dtype=np.float64)
    coef, *_ = np.linalg.lstsq(x, np.asarray(y, dtype=np.float64), rcond=None)
    return coef[0]


__all__ = ["MIN_APART_FRAMES", "overlapping_labels", "separate_effects", "shared_frames"]
