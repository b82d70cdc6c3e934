"""Building a person's model from a training video, its landmarks and labels (§2, §3.1)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import DEFAULT_SET, PAPER_ACTIONS, REGIONS, ActionSet
from ..errors import FaceMapError
from ..io.labels import frames_mask
from ..io.video import VideoReader, iter_selected
from ..progress import Progress, note
from .action_modes import (
    action_directions,
    identify_action_modes,
    neutral_frames,
    readout_metric,
    with_training_limits,
)
from .action_table import ActionTable, ModelAction
from .appearance import (
    DEFAULT_TEXTURE_WIDTH,
    AppearanceModel,
    build_appearance_model,
    normalise_texture,
    sample_texture,
)
from .label_overlap import shared_frames
from .lids import LID_ACTIONS, lid_readout
from .pca import DEFAULT_VARIANCE, EXTENDED_VARIANCE
from .regions import artificial_training_set, paper_regions, point_masks, resolve_action_regions, texture_masks
from .schemes import Scheme, load_scheme, scheme_for_points
from .shapes import generalised_procrustes
from .warp import ReferenceFrame


@dataclass
class TrainingData:
    scheme: Scheme
    frames: np.ndarray  # (N,) frame numbers used
    image_points: np.ndarray  # (N, n, 2) extended landmarks in pixels
    shapes: np.ndarray  # (N, n, 2) Procrustes-aligned
    mean_shape: np.ndarray  # (n, 2) GPA mean (unit norm, upright)
    frame: ReferenceFrame
    textures: np.ndarray  # (N, D) normalised shape-free textures, float32
    photometric: np.ndarray  # (N, 2) per-frame texture offset and gain removed by normalisation
    channels: int
    fps: float
    video: str
    takes: list[tuple[str, int]] = field(default_factory=list)  # (video, frame offset) per clip; empty: one video


def read_any_landmarks(path: str | Path, skip_missing: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """(frames, points) from any supported landmark file.

    NaN landmarks are an error naming the file and line. With ``skip_missing``,
    frames marked as having no face (every coordinate empty or NaN, as
    ``facemap fit`` and ``facemap annotate`` write lost frames) are left out,
    with a note; a frame with only some coordinates missing is still an error.
    """
    from ..io.landmark_formats import read_landmarks

    ls = read_landmarks(path)
    finite = np.isfinite(ls.points)
    empty = ~finite.any(axis=(1, 2))
    partial = ~finite.all(axis=(1, 2)) & ~empty
    bad = np.nonzero(partial | (empty & (not skip_missing)))[0]
    if len(bad):
        i = int(bad[0])
        file, line = ls.location(i)
        hint = "" if partial[i] else " (pass --skip-missing to leave out frames without a face)"
        raise FaceMapError(f"NaN or missing landmarks in frame {int(ls.frames[i])} "
                           f"({len(bad)} frame(s) affected){hint}", file or path, line)
    if empty.any():
        note(f"{path}: left out {int(empty.sum())} frame(s) without landmarks")
    return ls.frames[~empty], ls.points[~empty]


def resolve_scheme(scheme: str | Scheme | None, n_points: int, landmarks_path: str | Path) -> Scheme:
    if isinstance(scheme, Scheme):
        s = scheme
    elif scheme is None:
        try:
            s = scheme_for_points(n_points)
        except FaceMapError:
            raise FaceMapError(f"{n_points} landmarks per frame match no built-in scheme (facemap77 has 77, "
                               f"ibug68 has 68); pass --scheme", landmarks_path) from None
    else:
        s = load_scheme(scheme)
    if s.n_points != n_points:
        raise FaceMapError(f"landmark count {n_points} does not match scheme {s.name} ({s.n_points} points)",
                           landmarks_path)
    return s


def load_training_data(video: str | Path, landmarks: str | Path, scheme: str | Scheme | None = None,
                       every: int = 1, texture_width: int = DEFAULT_TEXTURE_WIDTH, channels: int = 3,
                       max_frames: int | None = None, skip_missing: bool = False) -> TrainingData:
    """Align the shapes and sample the shape-free textures of a training take (§2)."""
    if every < 1:
        raise FaceMapError(f"--every must be at least 1, got {every}")
    frames, pts = read_any_landmarks(landmarks, skip_missing)
    sch = resolve_scheme(scheme, pts.shape[1], landmarks)
    keep = np.arange(0, len(frames), every)
    if max_frames:
        keep = keep[:max_frames]
    frames, pts = frames[keep], sch.extend(pts[keep])
    aligned, mean = generalised_procrustes(pts, sch.inter_ocular)
    frame = ReferenceFrame.from_shape(mean, texture_width)
    photometric = np.zeros((len(frames), 2))
    textures, fps = sample_textures(video, frames, pts, frame, channels, landmarks, photometric)
    return TrainingData(sch, frames, pts, aligned, mean, frame, textures, photometric, channels, fps, str(video))


def load_training_takes(takes: Sequence[tuple[str | Path, str | Path]], scheme: str | Scheme | None = None,
                        every: int = 1, texture_width: int = DEFAULT_TEXTURE_WIDTH, channels: int = 3,
                        skip_missing: bool = False) -> TrainingData:
    """Several clips of one person (video, landmarks) as one training set (§2): one alignment, one frame.

    Clip k's frame f becomes frame ``offset_k + f``, the offsets being the earlier clips' lengths in
    landmark frames; shift each clip's labels by its offset (``io.labels.shift_labels``).
    """
    if len(takes) == 1:
        return load_training_data(takes[0][0], takes[0][1], scheme, every, texture_width, channels,
                                  skip_missing=skip_missing)
    if every < 1:
        raise FaceMapError(f"--every must be at least 1, got {every}")
    read = [read_any_landmarks(lm, skip_missing) for _, lm in takes]
    sch = resolve_scheme(scheme, read[0][1].shape[1], takes[0][1])
    for (_, lm), (_, pts) in zip(takes, read, strict=True):
        if pts.shape[1] != read[0][1].shape[1]:
            raise FaceMapError(f"{pts.shape[1]} landmarks per frame, but {Path(takes[0][1]).name} has "
                               f"{read[0][1].shape[1]}: every clip needs the same scheme", lm)
    offsets, frames_all, pts_all, off = [], [], [], 0
    for frames, pts in read:
        keep = np.arange(0, len(frames), every)
        offsets.append(off)
        frames_all.append(frames[keep] + off)
        pts_all.append(sch.extend(pts[keep]))
        off += int(frames.max()) + 1 if len(frames) else 0
    pts = np.concatenate(pts_all)
    aligned, mean = generalised_procrustes(pts, sch.inter_ocular)
    frame = ReferenceFrame.from_shape(mean, texture_width)
    photometric = np.zeros((len(pts), 2))
    textures = np.empty((len(pts), frame.n_pixels * channels), dtype=np.float32)
    start, fps = 0, 25.0
    for k, ((video, lm), fr) in enumerate(zip(takes, frames_all, strict=True)):
        n = len(fr)
        ph = np.zeros((n, 2))
        tex, rate = sample_textures(video, fr - offsets[k], pts[start:start + n], frame, channels, lm, ph)
        textures[start:start + n], photometric[start:start + n] = tex, ph
        fps = rate if k == 0 else fps
        start += n
    return TrainingData(sch, np.concatenate(frames_all), pts, aligned, mean, frame, textures, photometric, channels,
                        fps, str(takes[0][0]), takes=[(str(v), o) for (v, _), o in zip(takes, offsets, strict=True)])


def sample_textures(video: str | Path, frames: np.ndarray, image_points: np.ndarray, frame: ReferenceFrame,
                    channels: int, landmarks_name: str | Path = "landmarks",
                    photometric: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Normalised shape-free textures (N, D) of the given frames, streaming the video once.

    ``photometric``, if given (N, 2), receives each frame's removed offset and gain.
    """
    reader = VideoReader(video)
    textures = np.empty((len(frames), frame.n_pixels * channels), dtype=np.float32)
    got = np.zeros(len(frames), dtype=bool)
    bar = Progress(len(frames), "sampling textures")
    last = int(np.max(frames))
    for i, image in iter_selected(reader, frames):
        textures[i], offset, gain = normalise_texture(sample_texture(frame, image, image_points[i], channels))
        if photometric is not None:
            photometric[i] = (offset, gain)
        got[i] = True
        bar.update()
    bar.close()
    reader.close()
    if not got.all():
        raise FaceMapError(f"video has {reader.frames_read} decodable frames but {Path(landmarks_name).name} "
                           f"has landmarks up to frame {last}", video)
    return textures, reader.fps


def samples_for_model(model: AppearanceModel, video: str | Path, frames: np.ndarray, points: np.ndarray,
                      landmarks_name: str | Path = "landmarks") -> tuple[np.ndarray, np.ndarray]:
    """Aligned shapes and textures of annotated frames, in an existing model's frames of reference."""
    from .shapes import align_to_mean

    ext = model.scheme.extend(points)
    shapes = np.stack([align_to_mean(p, model.mean_shape)[0] for p in ext])
    textures, _ = sample_textures(video, frames, ext, model.frame, model.channels, landmarks_name)
    return shapes, textures


def model_actions_for(action_set: ActionSet, scheme: Scheme, labels: dict | None, frames: np.ndarray,
                      ) -> tuple[list[str], dict[str, list[int]], list[str]]:
    """The actions a build gives columns, its regions {key: points}, and the actions it leaves out.

    Table 1's ten always have columns (an unlabelled one reads NaN, as before); any other action of
    the set is built only if it has labelled frames. Regions: R1-R4 (§3.1), then those of the other
    built actions. Every action's region is checked against ``scheme`` (errors name the actions file).
    """
    resolved = resolve_action_regions(action_set, scheme)
    labelled = {a for a in action_set.names if labels and frames_mask(labels, a, frames).any()}
    columns = [a for a in PAPER_ACTIONS if a in action_set] + [
        a for a in action_set.names if a not in PAPER_ACTIONS and a in labelled]
    left_out = [a for a in action_set.names if a not in PAPER_ACTIONS and a not in labelled]
    regions = paper_regions(scheme)
    for a in columns:
        key = action_set.get(a).region_key
        regions.setdefault(key, resolved[key])
    return columns, regions, left_out


def build_model(data: TrainingData, labels: dict | None = None, standard: bool = False,
                variance: float | None = None, max_texture_modes: int | None = None,
                signed: bool = False, actions: ActionSet | None = None, min_shape_modes: int = 0) -> AppearanceModel:
    """The standard model (§2) or the action-specific model (§3.1), with its action table (§3.2).

    ``variance``: the share of variance kept (default ``DEFAULT_VARIANCE``; ``EXTENDED_VARIANCE`` for an
    action-specific model with regions beyond R1-R4). ``signed``: trajectories may go below 0 on an action's
    opposite side. ``min_shape_modes``: keep at least this many shape modes (a tracker keeps as many as the
    action model it tracks for). ``actions``: the action set
    (default ``actions.DEFAULT_SET``; a user's file adds to it: ``DEFAULT_SET.plus(read_actions_file(f))``);
    each labelled action beyond R1-R4's gets its region's samples, as §3.1 builds R1-R4's. The tracked
    read-out (a tracking pass over the training video) is added by ``fit.calibrate.build_tracked_model``.
    """
    action_set = actions or DEFAULT_SET
    columns, regions, left_out = model_actions_for(action_set, data.scheme, labels, data.frames)
    beyond = any(k not in REGIONS for k in regions)
    if variance is None:
        variance = EXTENDED_VARIANCE if beyond and not standard else DEFAULT_VARIANCE
    mean_aligned = data.shapes.mean(axis=0)
    mean_tex = data.textures.mean(axis=0)
    t_masks = texture_masks(data.frame, data.scheme, regions=regions)
    if standard:
        model = build_appearance_model("standard", data.scheme, data.frame, data.channels, data.mean_shape,
                                       data.shapes, data.textures, variance, max_texture_modes=max_texture_modes,
                                       min_shape_modes=min_shape_modes)
        train_c = model.params_from_sample(data.shapes, data.textures)
    else:
        p_masks = point_masks(data.scheme, regions)
        art_s, art_t, _ = artificial_training_set(data.shapes, data.textures, mean_aligned, mean_tex, p_masks,
                                                  t_masks, data.channels)
        model = build_appearance_model("action_specific", data.scheme, data.frame, data.channels, data.mean_shape,
                                       art_s, art_t, variance, max_texture_modes=max_texture_modes,
                                       min_shape_modes=min_shape_modes)
        train_c = model.params_from_sample(art_s, art_t)
        del art_s, art_t
    model.region_masks = t_masks
    model.info = {"training_frames": len(data.frames), "video": Path(data.video).name, "fps": data.fps,
                  "variance": variance, "texture_width": data.frame.size[0], "samples": len(train_c),
                  "texture_offset": float(np.median(data.photometric[:, 0])),
                  "texture_gain": float(np.median(data.photometric[:, 1]))}
    if labels:
        defs = [action_set.get(a) for a in columns]
        opposite = {d.name: d.opposite for d in defs if d.opposite}
        # re-aligned region samples matter once a region beyond R1-R4 (an eye, the mouth) reads what the
        # others' alignment shift moves; a model of Table 1's regions alone is built as §3.1 does (docs/method.md)
        action_region = {d.name: d.region_key for d in defs}
        dirs, counts = action_directions(model, data.shapes, data.textures, data.frames, labels,
                                         action_region=action_region, regions=regions, realign=beyond)
        modes = identify_action_modes(dirs, train_c, opposite)
        full_c = train_c if standard else model.params_from_sample(data.shapes, data.textures)
        neutral = neutral_frames(labels, data.frames)
        lids = lid_readout(model.scheme, data.image_points, neutral,
                           {a: frames_mask(labels, a, data.frames) for a in LID_ACTIONS}, modes)
        table = ActionTable(
            definitions=tuple(ModelAction(d.name, d.region_key, tuple(regions[d.region_key]), d.expression,
                                          d.opposite, d.table1) for d in defs),
            modes=modes, labelled_frames=counts,
            separated=shared_frames(labels, data.frames, action_region, point_masks(model.scheme, regions)),
            left_out=tuple(left_out), directions=dirs,
            metric=readout_metric(np.sqrt(model.combined_pca.variances), full_c[neutral]),
            signed=signed, readout="directions", lids=lids)
        model.actions = with_training_limits(table, full_c)
    return model


def label_report(model: AppearanceModel) -> list[str]:
    """Human-readable lines on the action table (which mode, 1-based as in the figures; sign; share)."""
    table = model.actions
    if table is None:
        return []
    lines = []
    for a in table.columns:
        e = table.modes.get(a)
        if e is None:
            lines.append(f"  {a:<20} not labelled: left out")
        else:
            shared = f", shared with {e.shared_with}" if e.shared_with else ""
            apart = table.separated.get(a, {})
            if apart:  # labelled at once with an action of an overlapping region (label_overlap.py)
                shared += "; separated from " + ", ".join(f"{b} ({n} frames together)" for b, n in apart.items())
            lines.append(f"  {a:<20} mode {e.mode + 1:>3}  sign {'+' if e.sign > 0 else '-'}  "
                         f"share {e.share:.2f}{shared}")
    for a in table.left_out:
        lines.append(f"  {a:<20} not labelled: left out")
    if table.signed:
        lines.append("trajectories: signed, in [-1, 1] (--signed): below 0 on an action's opposite side")
    return lines


__all__ = ["TrainingData", "load_training_data", "build_model", "model_actions_for", "label_report", "REGIONS"]
