"""Projecting an annotated video (frames + landmarks) into a model: c per frame and the action trajectories (§3.2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from ..io.trajectories import Trajectories
from ..io.video import VideoReader, iter_selected
from ..model.action_modes import action_values
from ..model.appearance import AppearanceModel
from ..progress import Progress
from .headpose import HeadPose


def check_model_has_actions(model: AppearanceModel, path: str | Path = "model") -> None:
    if not model.has_action_modes:
        raise FaceMapError("model has no action modes (it was built without labels); rebuild it with --labels",
                           path)


def project_video(model: AppearanceModel, video: str | Path, frames: np.ndarray, points: np.ndarray,
                  limits: str = "training") -> tuple[Trajectories, np.ndarray]:
    """Trajectories and c (F, k) for a video whose landmarks (stored scheme points) are known."""
    sch = model.scheme
    if points.shape[1] != sch.n_points:
        raise FaceMapError(f"landmark count {points.shape[1]} does not match the model's scheme {sch.name} "
                           f"({sch.n_points} points)")
    ext = sch.extend(points)
    c = np.full((len(frames), model.n_modes), np.nan)
    reader = VideoReader(video)
    bar = Progress(len(frames), "projecting")
    last = int(frames.max())
    for i, image in iter_selected(reader, frames):
        c[i], _ = model.project(image, ext[i])
        bar.update()
    bar.close()
    reader.close()
    if np.isnan(c).any():
        raise FaceMapError(f"video has {reader.frames_read} decodable frames but the landmarks go up to frame {last}",
                           video)
    values = action_values(model, c, limits, points=ext)
    stamps = np.asarray(reader.timestamps)
    # container timestamps (variable frame rate safe); frame / fps where the container gives none
    times = stamps[frames] if len(stamps) > last else np.asarray(frames, dtype=np.float64) / reader.fps
    head = HeadPose.from_model(model, reader.size).columns(np.asarray(points, dtype=np.float64))
    return Trajectories(np.asarray(frames), times, values, model.action_names, fps=reader.fps,
                        extra=head), c
