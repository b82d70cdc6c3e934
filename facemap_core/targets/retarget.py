"""Driving another person's appearance model with a performance (§3.2, Fig. 9).

A performance is a set of action trajectories (values in [-1, 1], positive =
the action is present), read out of the source person's model and normalised
by the *source's* training limits. Retargeting applies them to the *target*
model's action modes within the *target's* own limits, synthesises shape and
texture from the resulting appearance parameters c, and renders each frame.

The trajectories become the target's parameters c in ``params`` (the inverse
read-out, within the target's limits); the face's placement, backdrop and
photometry come from ``backgrounds``; the outputs are checked and staged by
``outputs``, so a failure leaves nothing partial behind.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.files import check_writable
from ..io.trajectories import Trajectories, read_trajectories
from ..model.appearance import AppearanceModel
from ..model.shapes import Similarity
from ..progress import Progress
from .backgrounds import (
    DEFAULT_GAIN,
    DEFAULT_OFFSET,
    DEFAULT_SIZE,
    default_background,
    default_pose,
    photometry_from_image,
    pose_from_landmarks,
    read_background,
    read_background_landmarks,
    render_defaults,
)
from .outputs import PngStage, check_png_dir, check_video_output, distinct_outputs
from .params import (
    check_actions,
    check_schemes,
    check_target_model,
    param_limits,
    resolve_readout,
    trajectories_to_params,
)
from .render import render_frame

#: Soft edge, in pixels, outside the face outline.
DEFAULT_FEATHER = 2.0
#: Closed-loop texture corrections per frame (``render.face_image``): 0 is a plain warp.
DEFAULT_REFINE = 2

_CHUNK = 64


@dataclass
class RetargetSummary:
    """What ``retarget_video`` did."""

    output: Path
    n_frames: int
    fps: float
    size: tuple[int, int]
    readout: str
    actions: list[str]  # actions driven from the trajectories
    absent: list[str]  # target actions the trajectories do not have (held at 0)
    nan_values: int = 0  # NaN values filled by holding
    clipped_values: int = 0  # values outside the read-out's range, clipped
    clipped_params: int = 0  # c entries clipped to the target's limits
    offset: float = DEFAULT_OFFSET
    gain: float = DEFAULT_GAIN
    placement: str = "default"
    png_dir: Path | None = None
    png_files: list[Path] = field(default_factory=list)
    landmarks_out: Path | None = None
    seconds: float = 0.0

    def lines(self) -> list[str]:
        w, h = self.size
        out = [f"retargeted {self.n_frames} frames ({w}x{h}, {self.fps:g} fps, {self.readout} read-out, "
               f"{self.placement} placement) in {self.seconds:.1f} s -> {self.output}"]
        if self.png_dir is not None:
            out.append(f"  PNG frames: {len(self.png_files)} in {self.png_dir}/")
        if self.landmarks_out is not None:
            out.append(f"  landmarks:  {self.landmarks_out}")
        if self.absent:
            out.append(f"  note: the trajectories have no {', '.join(self.absent)}: held at neutral")
        if self.nan_values:
            out.append(f"  note: {self.nan_values} NaN value(s) (lost frames) held at the last tracked value")
        if self.clipped_values:
            out.append(f"  note: {self.clipped_values} value(s) outside the read-out's range were clipped")
        if self.clipped_params:
            out.append(f"  note: {self.clipped_params} parameter value(s) clipped to the target's limits")
        return out


# ----------------------------------------------------------------------------- inputs
def _load_traj(traj: Trajectories | str | Path) -> tuple[Trajectories, str]:
    if isinstance(traj, Trajectories):
        return traj, "trajectories"
    return read_trajectories(traj), str(traj)


def _load_model(model: AppearanceModel | str | Path) -> tuple[AppearanceModel, str]:
    if isinstance(model, AppearanceModel):
        return model, "target model"
    from ..model.storage import load_model

    return load_model(model), str(model)


# ----------------------------------------------------------------------------- the video
def retarget_video(traj: Trajectories | str | Path, target_model: AppearanceModel | str | Path, out_path: str | Path,
                   background: np.ndarray | str | Path | None = None, size: tuple[int, int] | None = None,
                   pose: Similarity | Sequence[Similarity] | None = None, png_dir: str | Path | None = None,
                   landmarks_out: str | Path | None = None, readout: str | None = None, *,
                   background_landmarks: np.ndarray | str | Path | None = None, background_frame: int = 0,
                   offset: float | None = None, gain: float | None = None,
                   source_model: AppearanceModel | str | Path | None = None, fps: float | None = None,
                   feather: float = DEFAULT_FEATHER, refine: int = DEFAULT_REFINE,
                   progress: bool = True) -> RetargetSummary:
    """Render ``traj`` (trajectories or their file) on ``target_model`` (a model or its file) into ``out_path``.

    ``background``: an image (BGR array, image file, or a video file whose frame ``background_frame`` is used)
    to composite onto (default: a plain backdrop); ``background_landmarks``: the landmarks of the face in it
    (an array, or a landmarks file whose row for ``background_frame`` is used): the face is then placed over
    it and takes its brightness and contrast; ``size``:
    output (w, h) (default: the background's size, else 256x256; a background of another size is resized);
    ``pose``: one similarity (model frame -> image) or one per frame (default: from ``background_landmarks``,
    else the mean face centred upright); ``png_dir``: also write ``frame_0000.png``.. there; ``landmarks_out``:
    write the synthesised landmarks (stored scheme points, image pixels, one row per video frame) as a
    landmarks CSV; ``readout``: "directions" or "mode" (default: the target's own); ``offset``/``gain``:
    texture brightness and contrast (default: from the background's face, else the model's info, else
    DEFAULT_OFFSET/DEFAULT_GAIN); ``source_model``: if given, its landmark scheme must match the target's.

    Every input and output is checked before any rendering; on failure nothing partial is left behind.
    """
    t0 = time.perf_counter()
    traj, traj_name = _load_traj(traj)
    model, model_name = _load_model(target_model)
    check_target_model(model, model_name)
    if source_model is not None:
        src, src_name = (source_model, "source model") if isinstance(source_model, AppearanceModel) else \
            _load_model(source_model)
        check_schemes(src, model, src_name, model_name)
    r = resolve_readout(model, readout)
    check_actions(traj, model, r, traj_name, model_name)

    out = check_video_output(out_path)
    png = check_png_dir(png_dir) if png_dir is not None else None
    lm_out = check_writable(landmarks_out) if landmarks_out is not None else None
    distinct_outputs([out, lm_out, Path(traj_name) if traj_name != "trajectories" else None,
                       Path(model_name) if model_name != "target model" else None])

    bg_img: np.ndarray | None = None
    if background is not None:
        bg_img = read_background(background, background_frame) if isinstance(background, (str, Path)) else \
            np.asarray(background)
        if bg_img.ndim == 2:
            bg_img = cv2.cvtColor(bg_img, cv2.COLOR_GRAY2BGR)
        if bg_img.dtype != np.uint8:
            raise FaceMapError("the background image must be 8-bit")
    bg_points = None
    if background_landmarks is not None:
        if bg_img is None:
            raise FaceMapError("background landmarks need a background image")
        bg_points = read_background_landmarks(background_landmarks, model, background_frame) if isinstance(
            background_landmarks, (str, Path)) else np.asarray(background_landmarks, dtype=np.float64)
        if bg_points.shape != (model.scheme.n_points, 2):
            raise FaceMapError(f"background landmarks must be {model.scheme.n_points} points of scheme "
                               f"{model.scheme.name}, got shape {bg_points.shape}")
    if size is None:
        size = (bg_img.shape[1], bg_img.shape[0]) if bg_img is not None else DEFAULT_SIZE
    size = (int(size[0]), int(size[1]))
    if size[0] < 16 or size[1] < 16:
        raise FaceMapError(f"output size {size[0]}x{size[1]} is too small")
    placement = "default"
    if bg_img is not None and (bg_img.shape[1], bg_img.shape[0]) != size:
        sx, sy = size[0] / bg_img.shape[1], size[1] / bg_img.shape[0]
        bg_img = cv2.resize(bg_img, size, interpolation=cv2.INTER_AREA if sx < 1 else cv2.INTER_LINEAR)
        if bg_points is not None:
            bg_points = bg_points * np.array([sx, sy])
    if offset is None or gain is None:
        if bg_points is not None and bg_img is not None:  # landmarks come with their image
            d_off, d_gain = photometry_from_image(model, bg_img, bg_points)
        else:
            d_off, d_gain = render_defaults(model)
        offset = d_off if offset is None else offset
        gain = d_gain if gain is None else gain
    if gain <= 0:
        raise FaceMapError(f"texture gain must be positive, got {gain}")
    n = len(traj)
    if n == 0:
        raise FaceMapError("the trajectories have no frames", traj_name)
    if pose is None:
        if bg_points is not None:
            poses = [pose_from_landmarks(model, bg_points)] * n
            placement = "background-landmarks"
        else:
            poses = [default_pose(model, size)] * n
    elif isinstance(pose, Similarity):
        poses = [pose] * n
        placement = "given"
    else:
        poses = list(pose)
        placement = "given per frame"
        if len(poses) != n:
            raise FaceMapError(f"{len(poses)} poses for {n} frames")
    background_img = bg_img if bg_img is not None else default_background(size)
    rate = float(fps or traj.fps or 25.0)
    if not np.isfinite(rate) or rate <= 0:
        rate = 25.0

    stats: dict = {}
    c = trajectories_to_params(traj, model, r, stats)

    from ..io.video import VideoWriter

    writer = VideoWriter(out, rate, size)
    stage = PngStage(png) if png is not None else None
    n_pts = model.scheme.n_points
    landmarks = np.empty((n, n_pts, 2))
    bar = Progress(n, "retargeting") if progress else None
    moved = lm_written = False
    try:
        for i in range(n):
            if i % _CHUNK == 0:  # synthesise shapes and textures a chunk of frames at a time
                shapes = model.shape_from_params(c[i:i + _CHUNK])
                textures = model.texture_from_params(c[i:i + _CHUNK])
            frame, pts = render_frame(model, None, poses[i], background_img, offset, gain, feather, refine,
                                      shape=shapes[i % _CHUNK], texture=textures[i % _CHUNK])
            writer.write(frame)
            if stage is not None:
                stage.write(i, frame)
            landmarks[i] = pts[:n_pts]
            if bar is not None:
                bar.update()
        if lm_out is not None:
            from ..io.landmarks import write_landmarks_csv

            write_landmarks_csv(lm_out, np.arange(n), landmarks, decimals=3)
            lm_written = True
        writer.close()
        moved = True
        files = stage.commit() if stage is not None else []
    except BaseException:
        if not moved:
            writer.abort()
            if lm_written and lm_out is not None:
                lm_out.unlink(missing_ok=True)
        if stage is not None:
            stage.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    return RetargetSummary(output=out, n_frames=n, fps=rate, size=size, readout=r, actions=stats["actions"],
                           absent=stats["absent"], nan_values=stats["nan_values"],
                           clipped_values=stats["clipped_values"], clipped_params=stats["clipped_params"],
                           offset=float(offset), gain=float(gain), placement=placement, png_dir=png,
                           png_files=files, landmarks_out=lm_out, seconds=time.perf_counter() - t0)


__all__ = ["RetargetSummary", "trajectories_to_params", "retarget_video", "default_pose", "pose_from_landmarks",
           "check_schemes", "check_actions", "check_target_model", "param_limits", "DEFAULT_SIZE"]
