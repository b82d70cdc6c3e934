"""Inputs of semi-automatic annotation (§2): the video's grey frames, the keyframes, and the keyframe model's
training data, augmented in shape space by generic facial movements (rationale: docs/notes/annotation.md)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.landmark_formats import read_landmarks
from ..io.landmark_set import check_in_image
from ..io.video import VideoReader
from ..model.appearance import normalise_texture, sample_texture
from ..model.build import TrainingData, resolve_scheme
from ..model.schemes import Scheme
from ..model.shapes import generalised_procrustes
from ..model.warp import ReferenceFrame
from ..progress import Progress

#: Reference-frame width of the annotation model (pixels).
TEXTURE_WIDTH = 64
#: Augmented shapes per keyframe in the first round (generic moves, docs/notes/annotation.md).
AUGMENT_PER_KEYFRAME = 12
#: Frames held in memory before spilling the grey frames to a temporary file.
MEMORY_BUDGET_BYTES = 1 << 30

# Generic facial movements in iBUG-68 point order: {point: (dx, dy)} in inter-ocular distances, in the face's
# own axes (x from the subject's right eye to the left, y up the face), and the standard deviation of the
# random amount applied in augmentation.
_Move = dict[int, tuple[float, float]]
_JAW_DROP: _Move = {8: (0, -0.16), 7: (0, -0.14), 9: (0, -0.14), 6: (0, -0.10), 10: (0, -0.10), 5: (0, -0.06),
             11: (0, -0.06), 4: (0, -0.03), 12: (0, -0.03), 57: (0, -0.14), 56: (0, -0.13), 58: (0, -0.13),
             55: (0, -0.08), 59: (0, -0.08), 66: (0, -0.14), 65: (0, -0.12), 67: (0, -0.12), 48: (0, -0.04),
             54: (0, -0.04), 60: (0, -0.03), 64: (0, -0.03)}
_MOUTH_WIDEN: _Move = {48: (-0.07, 0.02), 54: (0.07, 0.02), 60: (-0.06, 0.015), 64: (0.06, 0.015), 49: (-0.04, 0.01),
                53: (0.04, 0.01), 59: (-0.04, 0.01), 55: (0.04, 0.01), 61: (-0.02, 0), 63: (0.02, 0),
                67: (-0.02, 0), 65: (0.02, 0), 50: (-0.015, 0), 52: (0.015, 0), 58: (-0.015, 0), 56: (0.015, 0)}
_LIP_RAISE: _Move = {50: (0, 0.03), 51: (0, 0.035), 52: (0, 0.03), 61: (0, 0.025), 62: (0, 0.03), 63: (0, 0.025),
              49: (0, 0.015), 53: (0, 0.015)}
_BROW_RAISE: _Move = {17: (0, 0.05), 18: (0, 0.06), 19: (0, 0.07), 20: (0, 0.07), 21: (0, 0.06), 22: (0, 0.06),
               23: (0, 0.07), 24: (0, 0.07), 25: (0, 0.06), 26: (0, 0.05)}
#: Rough depth of each iBUG-68 point towards the camera (inter-ocular distances; nose tip forward, jaw
#: corners back): a head turn by a small angle t moves a point by t * depth across the face (yaw) or up it
#: (pitch), to first order.
IBUG_DEPTH = np.array(
    [-1.0, -0.95, -0.85, -0.7, -0.5, -0.35, -0.2, -0.1, -0.05, -0.1, -0.2, -0.35, -0.5, -0.7, -0.85, -0.95, -1.0,
     -0.35, -0.15, -0.05, 0.0, 0.0, 0.0, 0.0, -0.05, -0.15, -0.35,
     0.0, 0.12, 0.25, 0.4, 0.15, 0.25, 0.3, 0.25, 0.15,
     -0.25, -0.15, -0.15, -0.15, -0.15, -0.15, -0.15, -0.15, -0.15, -0.25, -0.15, -0.15,
     -0.1, 0.05, 0.1, 0.12, 0.1, 0.05, -0.1, 0.05, 0.1, 0.1, 0.1, 0.05,
     -0.05, 0.05, 0.05, 0.05, -0.05, 0.05, 0.05, 0.05])
_YAW = {i: (float(z), 0.0) for i, z in enumerate(IBUG_DEPTH)}
_PITCH = {i: (0.0, float(z)) for i, z in enumerate(IBUG_DEPTH)}
GENERIC_MOVES: dict[str, tuple[dict[int, tuple[float, float]], float]] = {
    "jaw_drop": (_JAW_DROP, 0.5),
    "mouth_widen": (_MOUTH_WIDEN, 0.5),
    "lip_raise": (_LIP_RAISE, 0.5),
    "brow_raise": (_BROW_RAISE, 0.5),
    "yaw": (_YAW, 0.125),  # about 7 degrees
    "pitch": (_PITCH, 0.125),
}


# ----------------------------------------------------------------------------------------------- frames


def field_doubled(gray: np.ndarray) -> np.ndarray:
    """The first field (even lines) of an interlaced frame, resized back to the frame's height."""
    h, w = gray.shape[:2]
    top = gray[0::2]
    # line k of the field sits at frame row 2k: sample it at rows y / 2
    ys = (np.arange(h, dtype=np.float32) / 2.0).reshape(-1, 1).repeat(w, axis=1)
    xs = np.arange(w, dtype=np.float32).reshape(1, -1).repeat(h, axis=0)
    return cv2.remap(top, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


class FrameStore:
    """The grey frames of a video, decoded once (in memory, or in a temporary file past a budget).

    ``deinterlace=True`` keeps each frame's first field (its even lines) and doubles it back to full
    height, so an interlaced video's combing on motion does not reach the fitter; landmarks keep their
    full-frame coordinates.
    """

    def __init__(self, video: str | Path, memory_budget: int = MEMORY_BUDGET_BYTES, progress: bool = False,
                 deinterlace: bool = False):
        reader = VideoReader(video)
        self.path = Path(video)
        self.fps = reader.fps
        self.size = reader.size
        w, h = reader.size
        self._tmp: tempfile.TemporaryDirectory | None = None
        held: list[np.ndarray] = []
        spill = None
        n = 0
        bar = Progress(reader.frame_count if reader.frame_count > 0 else None, "reading video") if progress else None
        for image in reader:
            gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else np.asarray(image, np.uint8)
            if deinterlace:
                gray = field_doubled(gray)
            if spill is None and (n + 1) * w * h > memory_budget:
                self._tmp = tempfile.TemporaryDirectory(prefix="facemap-annotate-")
                spill = open(Path(self._tmp.name) / "frames.u8", "wb")
                for g in held:
                    spill.write(g.tobytes())
                held = []
            if spill is None:
                held.append(gray)
            else:
                spill.write(np.ascontiguousarray(gray).tobytes())
            n += 1
            if bar is not None:
                bar.update()
        if bar is not None:
            bar.close()
        self.truncated = reader.truncated
        self.timestamps = np.asarray(reader.timestamps[:n], dtype=np.float64)
        if spill is not None:
            spill.close()
            assert self._tmp is not None
            self._frames: np.ndarray = np.memmap(Path(self._tmp.name) / "frames.u8", dtype=np.uint8, mode="r",
                                                 shape=(n, h, w))
        else:
            self._frames = np.stack(held) if held else np.zeros((0, h, w), np.uint8)

    def __len__(self) -> int:
        return int(self._frames.shape[0])

    def __getitem__(self, i: int) -> np.ndarray:
        return np.asarray(self._frames[int(i)])

    def close(self) -> None:
        self._frames = np.zeros((0, self.size[1], self.size[0]), np.uint8)
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None


# ----------------------------------------------------------------------------------------------- model


def _face_axes(points: np.ndarray, scheme: Scheme) -> tuple[np.ndarray, np.ndarray, float]:
    """Unit vectors across (subject's right eye -> left eye) and up the face, and the inter-ocular distance."""
    i, j = scheme.inter_ocular
    across = points[j] - points[i]
    iod = float(np.linalg.norm(across))
    ex = across / max(iod, 1e-9)
    up = np.array([ex[1], -ex[0]])  # image y grows downwards
    return ex, up, iod


def has_ibug_order(scheme: Scheme) -> bool:
    """True for schemes whose first 68 points are in iBUG-68 order (the built-in ibug68 and facemap77)."""
    return scheme.name in ("ibug68", "facemap77") and scheme.n_points >= 68


def augment_shapes(points: np.ndarray, scheme: Scheme, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` copies of one frame's stored points (n_points, 2) deformed by random generic moves.

    Returns (n, n_model_points, 2) extended shapes in the same image coordinates. Schemes without iBUG-68
    order get random noise of 1 % of the inter-ocular distance per point instead.
    """
    pts = np.asarray(points, dtype=np.float64)
    ex, up, iod = _face_axes(pts, scheme)
    out = np.repeat(pts[None], n, axis=0)
    if has_ibug_order(scheme):
        for table, sd in GENERIC_MOVES.values():
            amount = rng.normal(0.0, sd, n)
            idx = np.array(list(table))
            d = np.array([table[k] for k in idx])  # (m, 2) in (across, up) IOD units
            disp = iod * (d[:, :1] * ex + d[:, 1:] * up)  # (m, 2) image pixels
            out[:, idx] += amount[:, None, None] * disp[None]
    else:
        out += rng.normal(0.0, 0.01 * iod, out.shape)
    return scheme.extend(out)


def training_data(store: FrameStore, frames: np.ndarray, points: np.ndarray, scheme: Scheme,
                  augment: int = 0, seed: int = 0, texture_width: int = TEXTURE_WIDTH) -> TrainingData:
    """Grey-level ``TrainingData`` of the given frames (stored points, (N, n, 2)), with ``augment``
    generic-move copies of each (see ``augment_shapes``)."""
    frames = np.asarray(frames, dtype=np.int64)
    ext = scheme.extend(np.asarray(points, dtype=np.float64))
    owner = np.arange(len(frames))
    if augment > 0:
        rng = np.random.default_rng(seed)
        extra = [augment_shapes(p, scheme, augment, rng) for p in points]
        ext = np.concatenate([ext, *extra])
        owner = np.concatenate([owner, np.repeat(np.arange(len(frames)), augment)])
    aligned, mean = generalised_procrustes(ext, scheme.inter_ocular)
    ref = ReferenceFrame.from_shape(mean, texture_width)  # triangulate() drops hull slivers
    samples = [normalise_texture(sample_texture(ref, store[f], e, 1)) for f, e in zip(frames, ext[:len(frames)])]
    textures = np.stack([g for g, _, _ in samples])[owner].astype(np.float32)
    photometric = np.array([[o, gain] for _, o, gain in samples], dtype=np.float64)[owner]
    fields = {"scheme": scheme, "frames": frames[owner], "image_points": ext, "shapes": aligned,
              "mean_shape": mean, "frame": ref, "textures": textures, "photometric": photometric, "channels": 1,
              "fps": store.fps, "video": str(store.path)}
    known = TrainingData.__dataclass_fields__
    return TrainingData(**{k: v for k, v in fields.items() if k in known})


def read_keyframes(path: str | Path, scheme: str | Scheme | None, size: tuple[int, int],
                   n_frames: int) -> tuple[np.ndarray, np.ndarray, Scheme]:
    """Keyframes (K,) and their stored points (K, n, 2) from a landmarks file; its missing rows are ignored."""
    ls = read_landmarks(path)
    check_in_image(ls, size[0], size[1])
    ls = ls.present_only()
    sch = resolve_scheme(scheme, ls.n_points, path)
    if int(ls.frames[-1]) >= n_frames:
        i = int(np.argmax(ls.frames >= n_frames))
        src, line = ls.location(i)
        raise FaceMapError(f"keyframe {int(ls.frames[i])} is beyond the video's last frame ({n_frames - 1})",
                           src, line)
    return ls.frames.copy(), ls.points.copy(), sch


__all__ = ["FrameStore", "augment_shapes", "field_doubled", "has_ibug_order", "read_keyframes", "training_data",
           "AUGMENT_PER_KEYFRAME", "GENERIC_MOVES", "TEXTURE_WIDTH"]
