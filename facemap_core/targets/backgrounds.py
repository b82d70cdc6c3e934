"""Where and how the retargeted face is drawn (§3.2, Fig. 9): its pose, backdrop and texture photometry.

Placement and look. By default the target's mean face is centred upright in
a 256x256 frame, its width ``DEFAULT_FACE_WIDTH`` of the frame (the synthetic
actors' training framing), on a plain backdrop. ``background`` composites onto
an image instead; with ``background_landmarks`` (the landmarks of a face in
that image, e.g. a neutral frame of the target's own training video) the face
is placed exactly over that face and its brightness and contrast are taken
from it, so the result is the target person in their own setting. The
texture's brightness and contrast (it is stored photometrically normalised)
otherwise come from ``model.info["texture_offset"/"texture_gain"]`` when the
model has them, else ``DEFAULT_OFFSET`` / ``DEFAULT_GAIN``.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..model.appearance import AppearanceModel, normalise_texture, sample_texture
from ..model.shapes import Similarity, fit_similarity
from .outputs import VIDEO_SUFFIXES

#: Default output frame size (w, h): the synthetic actors' video size.
DEFAULT_SIZE = (256, 256)
#: Default face width (the mean shape's landmark extent) as a fraction of the frame width.
DEFAULT_FACE_WIDTH = 0.46
#: ... and at most this fraction of the frame height.
DEFAULT_FACE_HEIGHT = 0.62
#: Default texture brightness (mean) and contrast (standard deviation), in [0, 1] units.
DEFAULT_OFFSET = 0.45
DEFAULT_GAIN = 0.13
#: Backdrop colour (BGR) of the default background.
DEFAULT_BACKDROP = (92, 88, 84)


# ----------------------------------------------------------------------------- placement
def default_pose(model: AppearanceModel, size: tuple[int, int] = DEFAULT_SIZE) -> Similarity:
    """The mean face upright, centred, ``DEFAULT_FACE_WIDTH`` of the frame wide (and fitting its height)."""
    w, h = size
    ms = np.asarray(model.mean_shape, dtype=np.float64)
    lo, hi = ms.min(axis=0), ms.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    scale = min(DEFAULT_FACE_WIDTH * w / ext[0], DEFAULT_FACE_HEIGHT * h / ext[1])
    centre = 0.5 * (lo + hi)
    return Similarity(float(scale), 0.0, np.array([0.5 * w, 0.52 * h]) - scale * centre)


def pose_from_landmarks(model: AppearanceModel, points: np.ndarray) -> Similarity:
    """The similarity placing the model's mean shape onto a face's (stored-scheme) landmarks."""
    ext = model.scheme.extend(np.asarray(points, dtype=np.float64))
    return fit_similarity(model.mean_shape, ext)


def default_background(size: tuple[int, int]) -> np.ndarray:
    """A plain backdrop, slightly lighter at the top (BGR uint8)."""
    w, h = size
    ramp = np.linspace(1.08, 0.88, h, dtype=np.float32)[:, None, None]
    img = np.broadcast_to(np.asarray(DEFAULT_BACKDROP, np.float32), (h, w, 3)) * ramp
    return np.clip(img, 0, 255).astype(np.uint8)


def render_defaults(model: AppearanceModel) -> tuple[float, float]:
    """(offset, gain) to denormalise the target's texture with: from the model's info, else the defaults."""
    info = model.info or {}
    off, gain = info.get("texture_offset"), info.get("texture_gain")
    if isinstance(off, (int, float)) and isinstance(gain, (int, float)) and gain > 0:
        return float(off), float(gain)
    return DEFAULT_OFFSET, DEFAULT_GAIN


def photometry_from_image(model: AppearanceModel, image: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """(offset, gain) of the face with landmarks ``points`` in ``image``."""
    ext = model.scheme.extend(np.asarray(points, dtype=np.float64))
    _, off, gain = normalise_texture(sample_texture(model.frame, image, ext, model.channels))
    return off, gain


# ----------------------------------------------------------------------------- background images
def read_background(path: str | Path, frame: int = 0) -> np.ndarray:
    """A background image (BGR uint8) from an image file, or frame ``frame`` of a video file."""
    p = Path(path)
    if not p.is_file():
        raise FaceMapError("no such background image", p)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        from ..io.video import VideoReader

        reader = VideoReader(p)
        for i, img in enumerate(reader):
            if i == frame:
                reader.close()
                return img
        raise FaceMapError(f"the video has {reader.frames_read} frames, no frame {frame}", p)
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise FaceMapError("cannot read the background image (not an image OpenCV can decode)", p)
    return img


def read_background_landmarks(path: str | Path, model: AppearanceModel, frame: int | None = None) -> np.ndarray:
    """The landmarks (stored scheme points) of frame ``frame`` (default: the first row) of a landmarks file."""
    from ..model.build import read_any_landmarks

    frames, pts = read_any_landmarks(path)
    if pts.shape[1] != model.scheme.n_points:
        raise FaceMapError(f"{pts.shape[1]} landmarks per frame, but the target model's scheme {model.scheme.name} "
                           f"has {model.scheme.n_points}", path)
    if frame is None:
        return pts[0]
    hit = np.nonzero(frames == int(frame))[0]
    if not len(hit) and len(frames) == 1:
        return pts[0]
    if not len(hit):
        raise FaceMapError(f"no landmarks for frame {frame}", path)
    return pts[hit[0]]

