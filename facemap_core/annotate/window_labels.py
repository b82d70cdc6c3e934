"""A recording's labels from its protocol: each prompt window's apex frames and the neutral windows' rest (§2).

The recording is aligned to its protocol first (``alignment.align_recording``). Each prompt's window then labels
the actions it prompts at the frames where each action's region moves most from the neutral, by its appearance
(``apex``); the neutral windows give the neutral frames, where every region is at rest and no window's movement
shows. A window is never refused: one whose region barely moves is built from its most moved frames, and said
so. docs/recording.md ("The apex and the neutral frames") says why.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..actions import ActionSet
from ..io.labels import mask_ranges
from ..model.regions import resolve_action_regions
from .alignment import Alignment, Window, neutral_frames
from .apex import MIN_REFERENCE, REST_MOVE, Apex, ClipLabels, RegionMotion, apex_in, clip_spaces, smooth_rows

if TYPE_CHECKING:
    from ..model.build import TrainingData


@dataclass(frozen=True)
class WindowApex:
    """A prompt window's apex frames, per action it prompts."""

    window: Window
    apex: dict[str, Apex]

    @property
    def name(self) -> str:
        s = self.window.segment
        return f"{s.prompt}" + (f" {s.take}" if s.take is not None else "")

    def describe(self) -> str:
        """``happiness 1, frames 133-207: surprised_forehead 28 frames (moved 12.4x its neutral noise), ...``."""
        w = self.window
        parts = ", ".join(f"{a} {ap.count} frames (moved {ap.peak:.1f}x)" for a, ap in self.apex.items())
        return f"{self.name}, frames {w.first}-{w.last}: {parts}"


@dataclass
class ProtocolLabels(ClipLabels):
    """A protocol clip's labels, with each prompt window's apex frames."""

    windows: list[WindowApex] = field(default_factory=list)


def window_rows(local: np.ndarray, window: Window) -> np.ndarray:
    """Mask over a clip's rows (their frame numbers ``local``) of those inside ``window``."""
    if window.outside:
        return np.zeros(len(local), dtype=bool)
    return (local >= window.first) & (local <= window.last)


def _rest(motions: dict[str, RegionMotion]) -> np.ndarray:
    return np.all([m.at_rest() for m in motions.values()], axis=0)


def protocol_labels(data: TrainingData, rows: np.ndarray, offset: int, alignment: Alignment,
                    action_set: ActionSet, name: str = "") -> ProtocolLabels:
    """The labels of one clip (data rows ``rows``, its frame ``f`` being training frame ``offset + f``) from its
    ``alignment`` to its protocol, in the clip's frame numbers, with what was found.

    The neutral reference starts as the frames the alignment puts inside the neutral windows (away from their
    edges), and becomes, twice, those of the neutral windows where every region of ``action_set`` is at rest.
    """
    local = data.frames[rows] - offset
    regions = resolve_action_regions(action_set, data.scheme)
    spaces = clip_spaces(data, rows, regions)
    windows = alignment.windows()
    in_neutral = np.any([window_rows(local, w) for w in windows if w.segment.is_neutral]
                        or [np.zeros(len(local), bool)], axis=0)
    trimmed = neutral_frames(alignment.protocol, alignment.n_frames, alignment.fps, alignment.offset_s,
                             alignment.rate)
    inside = (local >= 0) & (local < len(trimmed))
    ref = np.zeros(len(local), dtype=bool)
    ref[inside] = trimmed[local[inside]]
    if ref.sum() < MIN_REFERENCE:
        ref = in_neutral
    for _ in range(2):
        rest = in_neutral & _rest({k: sp.measure(ref) for k, sp in spaces.items()})
        if rest.sum() >= MIN_REFERENCE:
            ref = rest
    motions = {k: sp.measure(ref) for k, sp in spaces.items()}
    size = smooth_rows(local, data.fps)
    found: list[WindowApex] = []
    for w in windows:
        if w.segment.is_neutral or w.outside:
            continue
        win = window_rows(local, w)
        if not win.any():
            continue
        found.append(WindowApex(w, {a: apex_in(motions[action_set.get(a).region_key], win, smooth=size)
                                    for a in w.segment.actions}))
    neutral = in_neutral & _rest(motions)
    for wa in found:
        for a, ap in wa.apex.items():
            neutral &= motions[action_set.get(a).region_key].along(ap.frames) < REST_MOVE
    out = ProtocolLabels({}, windows=found)
    if neutral.sum() < MIN_REFERENCE:
        out.warnings.append(f"{name}only {int(neutral.sum())} frame(s) of the neutral windows are at rest in "
                            f"every region: the neutral is the {int(ref.sum())} frames nearest rest")
        neutral = ref
    labels: dict[str, np.ndarray] = {}
    for wa in found:
        for a, ap in wa.apex.items():
            labels[a] = labels.get(a, np.zeros(len(local), bool)) | ap.frames
            if ap.weak:
                reg = action_set.get(a).region_key
                out.warnings.append(f"{name}window {wa.name} (frames {wa.window.first}-{wa.window.last}): {a}'s "
                                    f"region ({reg}) barely moves, at most {ap.peak:.1f} times its neutral noise: "
                                    f"built from its {ap.count} most moved frames")
    out.labels = {a: mask_ranges(m, local) for a, m in labels.items()}
    out.labels["neutral"] = mask_ranges(neutral, local)
    prompts = [w for w in windows if not w.segment.is_neutral]
    outside = [w for w in prompts if w.outside]
    out.notes.append(f"{name}{len(found)} of {len(prompts)} prompt windows labelled, {int(neutral.sum())} neutral "
                     f"frames in {sum(1 for w in windows if w.segment.is_neutral and not w.outside)} neutral "
                     "windows")
    out.notes += [f"  {wa.describe()}" for wa in found]
    if outside:
        out.warnings.append(f"{name}{len(outside)} prompt window(s) lie outside the recording: "
                            + ", ".join(f"{w.segment.prompt}" + (f" {w.segment.take}" if w.segment.take else "")
                                        for w in outside))
    return out


__all__ = ["ProtocolLabels", "WindowApex", "protocol_labels", "window_rows"]
