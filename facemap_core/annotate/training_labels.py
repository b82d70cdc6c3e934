"""The labels a build uses, clip by clip, from what the user said each clip is (§2, §3.1).

A clip's labels come from a labels file (its own, or one file for several clips numbered one after another), a
recording protocol (``window_labels``), a name (an action, an expression or ``neutral``: ``named_labels``), or
nothing: a clip without labels in a model whose other clips have them joins the model as appearance and shape
variation (a later session's few annotated frames) and counts for no action (``model.build.build_model``'s
``sessions``). Shared by ``facemap build`` and the Blender add-on's Build Model; it prints nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..actions import ActionSet, expressions
from ..errors import FaceMapError
from ..io.labels import frames_mask, mask_ranges, merge_labels, shift_labels
from .apex import ClipLabels

if TYPE_CHECKING:
    from ..io.protocol import Protocol
    from ..model.build import TrainingData
    from .alignment import Alignment

Labels = dict[str, list[tuple[int, int]]]


@dataclass
class LabelSource:
    """What one clip's labels come from: ``kind`` is ``file`` (``labels`` in the clip's numbering), ``name`` (the
    ``name`` a user gave the clip and the ``actions`` it shows; none for ``neutral``), ``protocol`` (its
    ``protocol`` and the clip's landmarks ``points``, row i being frame i, at ``fps``) or ``none``."""

    kind: str
    labels: Labels | None = None
    name: str = ""
    actions: tuple[str, ...] = ()
    protocol: Protocol | None = None
    points: np.ndarray | None = None
    fps: float = 25.0
    where: str = ""  # how messages name the clip ("smile.mp4: ")


@dataclass
class BuildLabels:
    """A build's labels in the joined numbering (None: no clip has any), the masks over the training frames of the
    clips without labels (``sessions``), each clip's ``ClipLabels`` (what was found), and alignments by clip."""

    labels: Labels | None
    sessions: list[np.ndarray]
    clips: list[ClipLabels]
    alignments: dict[int, Alignment] = field(default_factory=dict)

    @property
    def derived(self) -> bool:
        """Whether FaceMap found any clip's frames itself (from a protocol or a name)."""
        return any(c.notes for c in self.clips)


def named_actions(label: str, action_set: ActionSet) -> tuple[str, ...] | None:
    """The actions a whole-clip name shows: an action itself, an expression's actions (Table 1's and the actions
    file's), both blinks for ``eyes_closed``; ``()`` for ``neutral``; None for a name that is none of these."""
    from .protocol import COMBINATIONS

    if label == "neutral":
        return ()
    if label in action_set:
        return (label,)
    exprs = expressions(action_set)
    if label in exprs:
        return exprs[label]
    return COMBINATIONS.get(label)


def clip_rows(data: TrainingData, k: int) -> tuple[np.ndarray, int, int]:
    """(rows of ``data`` of clip ``k``, its frame offset, its length in frames: up to its last frame + 1)."""
    takes = data.takes or [(data.video, 0)]
    offset = takes[k][1]
    end = takes[k + 1][1] if k + 1 < len(takes) else int(data.frames.max()) + 1
    rows = np.flatnonzero((data.frames >= offset) & (data.frames < end))
    return rows, offset, end - offset


def _with_neutral(labels: Labels, local: np.ndarray) -> Labels:
    """A clip's labels with their neutral frames explicit: without a neutral key, the frames no action labels."""
    if "neutral" in labels:
        return labels
    busy = np.any([frames_mask(labels, a, local) for a in labels] or [np.zeros(len(local), bool)], axis=0)
    return {**labels, "neutral": mask_ranges(~busy, local)}


def _align(src: LabelSource, data: TrainingData, action_set: ActionSet) -> Alignment:
    from .alignment import align_recording

    assert src.protocol is not None and src.points is not None
    return align_recording(src.points, src.fps, data.scheme, src.protocol, action_set=action_set)


def build_labels(data: TrainingData, sources: list[LabelSource], action_set: ActionSet) -> BuildLabels:
    """Every clip's labels from its ``LabelSource``, joined (clip k's frame f is training frame offset_k + f).

    A clip named ``neutral`` is neutral throughout. Where any clip has no labels, every labelled clip's neutral
    frames are made explicit (a labels file without a neutral key: the frames it labels with no action), so that
    the unlabelled clip's frames are never taken for neutral.
    """
    from .named_labels import landmark_rest_row, named_labels
    from .window_labels import protocol_labels

    if len(sources) != len(data.takes or [None]):
        raise ValueError(f"{len(sources)} label sources for {len(data.takes or [None])} clips")
    parts: list[Labels | None] = []
    found: list[ClipLabels] = []
    alignments: dict[int, Alignment] = {}
    for k, src in enumerate(sources):
        rows, offset, n = clip_rows(data, k)
        local = data.frames[rows] - offset
        got = ClipLabels({})
        if src.kind == "file":
            got.labels = dict(src.labels or {})
            last = max((e for rs in got.labels.values() for _, e in rs), default=-1)
            if last >= n:
                got.warnings.append(f"{src.where}its labels reach frame {last}, but the clip has {n} frames: "
                                    "labels of several clips need a clips block (facemap label writes one)")
        elif src.kind == "name" and not src.actions:
            got.labels = {"neutral": mask_ranges(np.ones(len(local), bool), local)}
            got.notes.append(f"{src.where}whole-clip label neutral: all {len(local)} training frames are neutral")
        elif src.kind == "name":
            hint = landmark_rest_row(src.points, local, data.scheme) if src.points is not None else None
            got = named_labels(data, rows, offset, src.name, src.actions, action_set, hint=hint, name=src.where)
        elif src.kind == "protocol":
            al = _align(src, data, action_set)
            alignments[k] = al
            got = protocol_labels(data, rows, offset, al, action_set, name=src.where)
            got.notes.insert(0, f"{src.where}protocol {al.protocol.name!r}: {al.summary()}")
            if al.quality.verdict != "good":
                q = al.quality
                margin = f", margin {q.margin:.2f}" if np.isfinite(q.margin) else ""
                got.warnings.append(f"{src.where}the recording fits its protocol only {q.verdict}ly (r {q.r:.2f}"
                                    f"{margin}): check the windows' frames below")
        elif src.kind != "none":
            raise ValueError(f"unknown label source {src.kind!r}")
        parts.append(None if src.kind == "none" else got.labels)
        found.append(got)
    sessions = []
    for k, part in enumerate(parts):
        if part is None:
            rows, _, _ = clip_rows(data, k)
            m = np.zeros(len(data.frames), dtype=bool)
            m[rows] = True
            sessions.append(m)
    shifted = []
    for k, part in enumerate(parts):
        if part is None:
            continue
        rows, offset, _ = clip_rows(data, k)
        if len(parts) > 1:
            part = _with_neutral(part, data.frames[rows] - offset)
        shifted.append(shift_labels(part, offset))
    labels = merge_labels(shifted) if shifted else None
    return BuildLabels(labels, sessions, found, alignments)


def check_clips_block(clips: list[dict], lengths: list[int], labels_path: str, landmarks: list[str]) -> None:
    """A labels file's clips block matches the build's clips (their number, and each one's frames), else a
    FaceMapError naming both files."""
    if len(clips) != len(lengths):
        raise FaceMapError(f"its clips block lists {len(clips)} clip(s), but the build has {len(lengths)} "
                           f"--video groups ({', '.join(landmarks)}): give it with the clips it was made for",
                           labels_path)
    for k, (c, n, lm) in enumerate(zip(clips, lengths, landmarks, strict=True), start=1):
        if int(c["frames"]) != n:
            raise FaceMapError(f"clip {k} has {c['frames']} frames in its clips block, but {lm} has {n} (up to "
                               "its last frame with landmarks): the labels were made for other clips",
                               labels_path)


__all__ = ["BuildLabels", "LabelSource", "build_labels", "check_clips_block", "clip_rows", "named_actions"]
