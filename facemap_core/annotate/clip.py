"""One clip's landmarks and its proposed labels, as ``facemap label`` reads and writes them (§2's labelled
training frames, §3.1's actions).

Shared by ``facemap label`` (facemap_core/cli/landmarks.py) and the Blender add-on's Build Model; it prints
nothing and parses no arguments.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import FaceMapError
from ..io.labels import FORMAT, VERSION, validate_labels, write_labels
from ..io.landmark_formats import read_landmarks
from ..io.landmark_set import LandmarkSet, check_in_image
from ..model.schemes import Scheme

if TYPE_CHECKING:
    from .labelling import LabelProposal

#: the note every proposed labels file carries
PROPOSAL_NOTE = "automatic proposals: review before building a model"


def clip_landmarks(landmarks: str | Path, video: str | Path,
                   scheme: Scheme | None = None) -> tuple[LandmarkSet, tuple[int, int]]:
    """The clip's landmarks on every frame of its video (frames without landmarks NaN) and the video's
    (width, height); a FaceMapError naming the file for fewer points than the scheme's landmark roles use
    (``scheme`` None: 68 or 77 in iBUG 68 order, §2), a point outside the image or a frame beyond the video."""
    from ..io.video import VideoReader, count_frames
    from .face_roles import face_roles

    ls = read_landmarks(landmarks)
    need = 68 if scheme is None else face_roles(scheme, ls.n_points).n_points
    if ls.n_points < need:
        path, _ = ls.location(0)
        what = "68 (or 77) landmarks in iBUG 68 order" if scheme is None else f"{need} landmarks ({scheme.name})"
        raise FaceMapError(f"labelling needs {what}; the file has {ls.n_points}", path)
    reader = VideoReader(video)
    size, count = reader.size, reader.frame_count
    reader.close()
    check_in_image(ls, size[0], size[1])
    if count <= 0 or int(ls.frames[-1]) >= count:
        count = count_frames(video)  # the container's count is missing or short: decode to be sure
    return ls.reindex(count), size


def write_proposal(path: str | Path, prop: LabelProposal, video: str, landmarks: str,
                   clips: list[dict] | None = None) -> dict[str, list[tuple[int, int]]]:
    """Write ``propose_labels``' proposal as a labels file (atomic), with what it was proposed from
    (``video``, ``landmarks``, several ``clips``), its neutral frames, flags and warnings; the labels written."""
    labels = {k: [(int(a), int(b)) for a, b in v] for k, v in prop.labels.items()}
    meta: dict[str, object] = {"proposed_by": "facemap label", "video": video, "landmarks": landmarks,
                               "neutral_frame": prop.neutral_frame, "note": PROPOSAL_NOTE}
    if clips:
        meta["clips"] = clips
    if len(prop.neutral_frames) > 1:
        meta["neutral_frames"] = [{"frames": [a, b], "neutral_frame": n}
                                  for n, (a, b) in zip(prop.neutral_frames, prop.pieces, strict=True)]
    if prop.flags:
        meta["flags"] = prop.flags
    if prop.warnings:
        meta["warnings"] = prop.warnings
    if prop.no_neutral:
        meta["no_neutral"] = prop.no_neutral
    validate_labels({"format": FORMAT, "version": VERSION,
                     "actions": {k: [list(r) for r in v] for k, v in labels.items()}}, path)
    write_labels(path, labels, **meta)
    return labels
