"""Whole-clip labels from the name a user gives a clip: an action, an expression, or neutral (§2).

The user says what the clip shows; FaceMap finds where. For each of the named actions, its region's appearance
over the clip (``apex.RegionSpace``) varies most along the action: the clip's frames lie between a rest end and an
apex end of that axis. The rest end is where the clip starts, if it starts at either end; else where it ends;
else where the landmarks' own rest frame lies (``measures.pick_neutral_frame``). From the frames near the rest
end, the neutral reference is refined (the frames within ``REST_MOVE`` noise units of it along the action's
direction, three times), and the apex frames are those that reach ``APEX_SHARE`` of the clip's peak, as in a
protocol's window. A weak movement is a warning, never a refusal. docs/formats.md ("Whole-clip names") says why.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..actions import ActionSet
from ..io.labels import mask_ranges
from ..model.regions import resolve_action_regions
from .apex import MIN_REFERENCE, REST_MOVE, ClipLabels, RegionSpace, apex_in, clip_spaces, smooth_rows, smoothed

if TYPE_CHECKING:
    from ..model.build import TrainingData
    from ..model.schemes import Scheme
    from .face_roles import FaceRoles

#: The share of a clip's frames at each end that say where it starts and ends (at least 3 frames).
END_SHARE = 0.05
#: A clip end (or the landmarks' rest frame) lies at the rest end of the action's axis if it is within this
#: share of the axis's range of one end.
END_LEVEL = 0.3
#: The first neutral reference: the frames within this share of the axis's range of its rest end.
FIRST_REST = 0.2
#: Rounds of refining the neutral reference.
REST_ROUNDS = 3


def _axis(space: RegionSpace, size: int) -> np.ndarray:
    """Each frame's position (R,) on the region's main axis of variation over the clip, shape and texture
    weighing alike (each block of ``space.y`` scaled to unit total variance), median-smoothed."""
    y = space.y - space.y.mean(axis=0)
    n_shape = min(6, y.shape[1])
    blocks = [y[:, :n_shape], y[:, n_shape:]] if y.shape[1] > n_shape else [y]
    x = np.concatenate([b / max(float(np.sqrt((b**2).sum(axis=1).mean())), 1e-300) for b in blocks], axis=1)
    _, _, vt = np.linalg.svd(x, full_matrices=False)
    return smoothed(x @ vt[0], size)


def _position(p: np.ndarray) -> np.ndarray:
    lo, hi = np.percentile(p, [2, 98])
    return (p - lo) / max(hi - lo, 1e-300)


def rest_side(position: np.ndarray, hint: int | None) -> tuple[bool, str]:
    """(the rest end is the low end of ``position``, the cue that said so): the clip's start, else its end,
    else the landmarks' rest frame ``hint`` (a row), else the start's nearer end."""
    n = len(position)
    k = max(3, int(round(END_SHARE * n)))
    cues = [("where the clip starts", float(np.median(position[:k]))),
            ("where the clip ends", float(np.median(position[-k:])))]
    if hint is not None:
        cues.append(("at the landmarks' rest frame", float(position[hint])))
    for what, s in cues:
        if s <= END_LEVEL:
            return True, what
        if s >= 1 - END_LEVEL:
            return False, what
    return cues[0][1] <= 0.5, "nearest where the clip starts"


def named_labels(data: TrainingData, rows: np.ndarray, offset: int, label: str, actions: tuple[str, ...],
                 action_set: ActionSet, hint: int | None = None, name: str = "") -> ClipLabels:
    """Labels of one clip (data rows ``rows``, in time order; training frame ``offset + f`` is its frame ``f``)
    named ``label``, which shows ``actions``: each action's apex frames and the clip's neutral frames, in the
    clip's frame numbers. ``hint``: the clip's rest frame by its landmarks (a row), if known."""
    local = data.frames[rows] - offset
    regions = resolve_action_regions(action_set, data.scheme)
    spaces = clip_spaces(data, rows, regions)
    out = ClipLabels({})
    size = smooth_rows(local, data.fps)
    rests, cue_of = {}, {}
    for a in actions:
        key = action_set.get(a).region_key
        if key in rests:
            continue
        pos = _position(_axis(spaces[key], size))
        low, cue_of[key] = rest_side(pos, hint)
        pos = pos if low else 1 - pos
        ref = pos <= FIRST_REST
        moved = pos >= 0.5
        for _ in range(REST_ROUNDS):
            z = spaces[key].measure(ref).along(moved)
            new = smoothed(z, size) < REST_MOVE
            if new.sum() < MIN_REFERENCE:
                break
            ref, moved = new, ~new
        rests[key] = ref
    neutral = np.all(list(rests.values()), axis=0)
    if neutral.sum() < MIN_REFERENCE:  # the regions rest at different times: the most moving one decides
        neutral = max(rests.values(), key=lambda m: int((~m).sum()))
    motions = {k: sp.measure(neutral) for k, sp in spaces.items()}
    calm = neutral & np.all([m.at_rest() for m in motions.values()], axis=0)  # at rest in every region
    if calm.sum() >= MIN_REFERENCE:
        neutral = calm
        motions = {k: sp.measure(neutral) for k, sp in spaces.items()}
    out.labels["neutral"] = mask_ranges(neutral, local)
    parts = []
    for a in actions:
        key = action_set.get(a).region_key
        ap = apex_in(motions[key], ~neutral, smooth=size)
        out.labels[a] = mask_ranges(ap.frames, local)
        parts.append(f"{a} {ap.count} apex frames (moved {ap.peak:.1f}x its neutral noise)")
        if ap.weak:
            out.warnings.append(f"{name}whole-clip label {label}: {a}'s region ({key}) barely moves, at most "
                                f"{ap.peak:.1f} times its neutral noise: built from its {ap.count} most moved frames")
    cues = sorted(set(cue_of.values()))
    out.notes.append(f"{name}whole-clip label {label}: {int(neutral.sum())} neutral frames (the rest {', '.join(cues)})"
                     f", {', '.join(parts)}")
    return out


def landmark_rest_row(points: np.ndarray, frames: np.ndarray, scheme: Scheme | str | FaceRoles | None = None
                      ) -> int | None:
    """The row of ``frames`` (a clip's training frames, its own numbers) nearest the landmarks' rest frame
    (``measures.pick_neutral_frame`` of the clip's ``points``, row i being frame i), or None."""
    from ..errors import FaceMapError
    from .measures import pick_neutral_frame

    try:
        f = pick_neutral_frame(points, scheme)
    except (FaceMapError, ValueError):
        return None
    return int(np.argmin(np.abs(np.asarray(frames) - f))) if len(frames) else None


__all__ = ["END_LEVEL", "END_SHARE", "FIRST_REST", "landmark_rest_row", "named_labels", "rest_side"]
