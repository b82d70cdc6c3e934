"""The tracked read-out: a model tracks its own training video once (§3.2, beyond the paper).

The tracker's errors on its training take, against the annotated landmarks, widen the read-out's
metric for tracked takes (``model.action_modes.tracked_readout``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from ..errors import FaceMapError
from ..io.labels import frames_mask
from ..model.action_modes import neutral_frames, tracked_readout
from ..model.appearance import AppearanceModel
from ..model.build import TrainingData, build_model
from ..model.lids import LID_ACTIONS, lid_readout
from .quality import training_fit_quality
from .tracking import fit_video


def add_tracked_readout(model: AppearanceModel, data: TrainingData, labels: dict,
                        note: Callable[[str], None] | None = None, sessions: Sequence[np.ndarray] = ()) -> bool:
    """Track the training video with ``model``; give it an action table with the tracker's errors.

    The blinks' open and closed lids are measured on the tracked landmarks too, so that the lids'
    read-out shares the tracker's own bias (``model.lids``). The videos of clips without labels
    (``sessions``: masks over the training frames) are not tracked: their frames read no action.
    """
    true_c = model.params_from_sample(data.shapes, data.textures)
    params: dict[int, np.ndarray] = {}
    points: dict[int, np.ndarray] = {}
    tracks = []
    clips = data.takes or [(data.video, 0)]
    ends = [o for _, o in clips[1:]] + [np.inf]
    in_session = np.any([*sessions, np.zeros(len(data.frames), bool)], axis=0)
    for (video, offset), end in zip(clips, ends, strict=True):
        rows = (data.frames >= offset) & (data.frames < end)
        if rows.any() and in_session[rows].all():
            continue
        try:
            track = fit_video(model, video, require_face=False, progress=True)
        except FaceMapError as e:  # the metric for tracked takes then stays the neutral one
            if note:
                note(f"tracking the training video failed ({e}); tracked takes use the neutral metric")
            return False
        tracks.append((track, offset))
        params.update({offset + int(f): track.params[i] for i, f in enumerate(track.frames)})
        points.update({offset + int(f): track.landmarks[i] for i, f in enumerate(track.frames)})
    fitted = np.full_like(true_c, np.nan)
    fitted_points = np.full((len(data.frames), model.scheme.n_points, 2), np.nan)
    for j, f in enumerate(data.frames):
        if int(f) in params:
            fitted[j] = params[int(f)]
            fitted_points[j] = points[int(f)]
    neutral = neutral_frames(labels, data.frames) & ~in_session
    table = model.actions
    assert table is not None  # a model built with labels
    lids = table.lids
    if lids:
        ok = np.isfinite(fitted_points).all(axis=(1, 2))
        lids = lid_readout(model.scheme, fitted_points, neutral & ok,
                           {a: frames_mask(labels, a, data.frames) & ok for a in LID_ACTIONS}, table.modes)
    model.actions = replace(table, tracking=tracked_readout(table, fitted, true_c, neutral=neutral), lids=lids,
                            fit_quality=training_fit_quality(model, tracks, data.frames, data.image_points))
    return True


def build_tracked_model(data: TrainingData, labels: dict | None = None, *, tracking_noise: bool = True,
                        tracker: bool = True, note: Callable[[str], None] | None = None,
                        **kwargs: Any) -> AppearanceModel:
    """``model.build.build_model``, then the tracker and, for a labelled model, the tracked read-out.

    ``tracker``: an action-specific model carries a standard model of the same frames (§2), which
    tracks the whole face, head turns included; the actions are then read through the action
    model at the tracked landmarks (§3.2). The tracker keeps at least the action model's number of
    shape modes, so that it can follow every shape the action model reads. The tracked read-out is measured along the same path.
    """
    model = build_model(data, labels=labels, **kwargs)
    sessions: Sequence[np.ndarray] = kwargs.get("sessions", ())
    if tracker and model.kind != "standard":
        opts = {k: v for k, v in kwargs.items() if k in ("variance", "max_texture_modes", "sessions")}
        # as many shape modes as the action model: at the same share of the variance a standard model
        # keeps fewer (its expressions move together), and a shape it cannot take (a nose wrinkle without
        # the annoyed forehead it was trained with) it cannot track
        model.tracker = build_model(data, standard=True, min_shape_modes=model.shape_pca.n_modes,
                                    **opts)
    if labels and tracking_noise and model.actions is not None:
        add_tracked_readout(model, data, labels, note, sessions)
    return model


__all__ = ["add_tracked_readout", "build_tracked_model"]
