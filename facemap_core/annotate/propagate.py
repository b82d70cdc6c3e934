"""Semi-automatic annotation (§2): landmarks on a few keyframes -> landmarks on every frame.

The paper annotated its training video semi-automatically. ``annotate_video``
does it from landmarks on one or more keyframes:

1. **Keyframe model.** A standard appearance model (§2) of the keyframes alone,
   grey-level (the fitter uses luminance only). ``K`` keyframes give at most
   ``K - 1`` shape modes, so the first model is augmented in *shape space*
   (``augment_shapes``): each keyframe adds ``AUGMENT_PER_KEYFRAME`` copies of
   its shape deformed by random amounts of generic movements (jaw drop, mouth
   widening, upper-lip raise, brow raise, and small head turns left-right and
   up-down, each in the face's own axes and inter-ocular units; see
   ``GENERIC_MOVES`` and ``IBUG_DEPTH``), each with the keyframe's own
   shape-free texture. That is exactly the sample a piecewise-affine warp of
   the keyframe image onto the deformed shape would give, so no image is
   resampled. Why not similarity jitter of the keyframe images: Procrustes
   alignment removes a similarity from the shapes and the shape-free warp
   removes it from the textures, so jittered copies add only interpolation
   noise and no mode. The generic moves need iBUG-68 point order (the built-in
   ``ibug68`` and ``facemap77`` schemes); any other scheme gets 1 % random
   point noise instead (with one keyframe its model then follows head pose
   only). Round 1 keeps 99 % of the variance, later rounds 98 %, and at most
   ``MAX_TEXTURE_MODES`` texture modes. The reference frame's triangulation
   has no slivers (``warp.triangulate`` drops them).
2. **Propagation** (``propagate``). From every keyframe, the model is tracked
   forwards up to the next keyframe and backwards down to the previous one
   (before the first and after the last keyframe, one direction only) with the
   AAM search of ``fitting.Fitter``, started at the keyframe's own landmarks
   (no detection), each frame from the previous frame's fit. A fit whose
   residual is over ``tracking``'s lost threshold (``max(0.15, 5 x`` the run's
   median residual), at most ``0.35``), or which left the image, is retried
   from the keyframe's shape at the last pose, at the keyframe's pose, and from
   each face the Haar detector finds (its box mapped to the eyes by a
   calibration measured on the keyframes); the best fit is kept. The run goes
   on from it if its residual is at most the looser ``CONTINUE_RESIDUAL`` /
   ``CONTINUE_MAX`` (a right fit on texture the model has not seen yet has a
   high residual), else it restarts on the next frame. Of the two runs through
   a frame the fit with the lower residual is kept, and their distance is the
   frame's *agreement*.
3. **Lost frames.** A kept fit whose residual is over ``tracking``'s lost rule
   applied to all kept residuals (``lost_threshold``: the same defaults as
   ``facemap fit``; ``lost_residual`` raises the floor) is **lost**: its
   landmarks are missing in the output (or left out), and it is first in the
   review. Frames with no face, a hand over the face or a large head turn the
   model has not seen end up here.
4. **Rounds.** Round ``r >= 2`` rebuilds the standard model from the keyframes
   and the good frames of round ``r - 1`` (``_good_frames``: tracked, residual
   at most ``GOOD_RESIDUAL_FACTOR`` x the median, or the two runs agreeing
   within ``AGREEMENT`` with a residual at most ``AGREED_MAX_RESIDUAL``; whole
   face inside the image; at most ``MAX_MODEL_FRAMES`` of them, spread over the
   clip) and propagates again. The keyframes' own landmarks never change.
5. **Review.** ``Annotation.review_order`` ranks the frames worth checking:
   lost frames first, then tracked frames by increasing fit quality
   (``1 - residual``); ``flagged`` marks lost frames and those over
   ``FLAG_FACTOR`` x the median residual. ``write_review`` writes the ranking as
   CSV, a contact sheet PNG of the worst frames with their landmarks (red: the
   best fit found for a lost frame, not written to the output), a quality plot
   and a JSON summary. To correct the annotation, add the worst frames to the
   keyframes and run again.

Frames are numbered in decoding order from 0 (as every FaceMap landmarks file
is); their container timestamps are kept for the review (variable frame rate).
``deinterlace`` tracks on each frame's first field. Keyframes' own landmarks
are kept exactly in the output (CSV: full precision; JSON: 6 decimals; ``.pts``:
3 decimals).
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..fit.detect import BoxCalibration, FaceDetector
from ..fit.search import FitResult, Fitter, get_fitter
from ..fit.tracking import DEFAULT_LOST_FACTOR, DEFAULT_LOST_RESIDUAL, DEFAULT_MAX_RESIDUAL, face_inside_image
from ..io.files import ensure_dir, write_bytes_atomic, write_text_atomic
from ..io.landmark_formats import LandmarkSet, check_in_image, format_landmarks_json, read_landmarks, write_landmarks
from ..io.landmarks import landmarks_header
from ..io.video import VideoReader
from ..model.appearance import AppearanceModel, normalise_texture, sample_texture
from ..model.build import TrainingData, build_model, resolve_scheme
from ..model.schemes import Scheme, inter_ocular_distance
from ..model.shapes import Similarity, generalised_procrustes
from ..model.warp import ReferenceFrame
from ..progress import Progress

#: Default number of model-building and tracking rounds.
DEFAULT_ROUNDS = 2
#: Reference-frame width of the annotation model (pixels).
TEXTURE_WIDTH = 64
#: Augmented shapes per keyframe in the first round (generic moves, see the module notes).
AUGMENT_PER_KEYFRAME = 12
#: Good frames for a later round: residual at most this times the median tracked residual.
GOOD_RESIDUAL_FACTOR = 1.5
#: At most this many tracked frames (plus the keyframes) build a later round's model.
MAX_MODEL_FRAMES = 200
#: Frames held in memory before spilling the grey frames to a temporary file.
MEMORY_BUDGET_BYTES = 1 << 30
#: Status codes of ``Annotation.status``.
KEYFRAME, TRACKED, LOST = 0, 1, 2
STATUS_NAMES = {KEYFRAME: "keyframe", TRACKED: "tracked", LOST: "lost"}
#: A run goes on from fits up to this residual (or ``lost_factor`` x its median, up to ``CONTINUE_MAX``).
CONTINUE_RESIDUAL = 0.3
CONTINUE_MAX = 0.6
#: Frames whose forward and backward fits agree within this (IODs), with a residual at most
#: ``AGREED_MAX_RESIDUAL``, count as good for the next round even when their texture is new to the model.
AGREEMENT = 0.02
AGREED_MAX_RESIDUAL = DEFAULT_LOST_RESIDUAL
#: Placements of the mean shape tried in a detected box: (vertical shift in box widths, zoom).
PLACEMENTS = ((0.0, 1.0), (-0.05, 1.0), (0.05, 1.0), (0.0, 0.9), (0.0, 1.1))

#: Fraction of variance the annotation models keep: round 1 (keyframes and augmented shapes), later rounds.
FIRST_ROUND_VARIANCE = 0.99
LATER_ROUND_VARIANCE = 0.98
#: Texture modes of the annotation models at most (more only slows the fitter down, for no accuracy).
MAX_TEXTURE_MODES = 30
#: A tracked frame is flagged for review when its residual is over this times the median tracked residual.
FLAG_FACTOR = 8.0

# Generic facial movements in iBUG-68 point order: {point: (dx, dy)} in inter-ocular distances, in the face's
# own axes (x from the subject's right eye to the left, y up the face), and the standard deviation of the
# random amount applied in augmentation.
_JAW_DROP = {8: (0, -0.16), 7: (0, -0.14), 9: (0, -0.14), 6: (0, -0.10), 10: (0, -0.10), 5: (0, -0.06),
             11: (0, -0.06), 4: (0, -0.03), 12: (0, -0.03), 57: (0, -0.14), 56: (0, -0.13), 58: (0, -0.13),
             55: (0, -0.08), 59: (0, -0.08), 66: (0, -0.14), 65: (0, -0.12), 67: (0, -0.12), 48: (0, -0.04),
             54: (0, -0.04), 60: (0, -0.03), 64: (0, -0.03)}
_MOUTH_WIDEN = {48: (-0.07, 0.02), 54: (0.07, 0.02), 60: (-0.06, 0.015), 64: (0.06, 0.015), 49: (-0.04, 0.01),
                53: (0.04, 0.01), 59: (-0.04, 0.01), 55: (0.04, 0.01), 61: (-0.02, 0), 63: (0.02, 0),
                67: (-0.02, 0), 65: (0.02, 0), 50: (-0.015, 0), 52: (0.015, 0), 58: (-0.015, 0), 56: (0.015, 0)}
_LIP_RAISE = {50: (0, 0.03), 51: (0, 0.035), 52: (0, 0.03), 61: (0, 0.025), 62: (0, 0.03), 63: (0, 0.025),
              49: (0, 0.015), 53: (0, 0.015)}
_BROW_RAISE = {17: (0, 0.05), 18: (0, 0.06), 19: (0, 0.07), 20: (0, 0.07), 21: (0, 0.06), 22: (0, 0.06),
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


# ----------------------------------------------------------------------------------------------- tracking


def _q(pose: Similarity) -> np.ndarray:
    m = pose.matrix
    return np.array([m[0, 0], m[1, 0], pose.translation[0], pose.translation[1]])


def _pose(q: np.ndarray) -> Similarity:
    return Similarity(float(np.hypot(q[0], q[1])), float(np.arctan2(q[1], q[0])), np.array(q[2:4], dtype=float))


def keyframe_calibration(store: FrameStore, keyframes: np.ndarray, points: np.ndarray, scheme: Scheme,
                         detector: FaceDetector) -> BoxCalibration:
    """The Haar box -> eyes mapping measured on the keyframes (the default one if no keyframe has a face)."""
    i, j = scheme.inter_ocular
    rows = []
    for f, p in zip(keyframes, points):
        eyes = p[[i, j]]
        for box in detector.detect(store[f], max_faces=2):
            x, y, w, h = box
            if all(x <= e[0] <= x + w and y <= e[1] <= y + h for e in eyes):
                rows.append(BoxCalibration.measure(box, eyes))
                break
    if not rows:
        return BoxCalibration()
    dx, dy, k = (float(v) for v in np.median(np.array(rows), axis=0))
    return BoxCalibration(dx, dy, k, len(rows), "keyframes")


@dataclass
class _Run:
    """One direction of tracking from one keyframe."""

    frames: list[int] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)  # extended points (best guess, even when lost)
    residual: list[float] = field(default_factory=list)
    ok: list[bool] = field(default_factory=list)


class _Propagator:
    def __init__(self, model: AppearanceModel, store: FrameStore, calibration: BoxCalibration,
                 detector: FaceDetector, continue_residual: float, lost_factor: float, continue_max: float,
                 lost_residual: float, max_residual: float):
        self.model, self.store, self.cal, self.detector = model, store, calibration, detector
        self.fitter: Fitter = get_fitter(model)
        self.levels = len(self.fitter.levels) + 4
        self.floor, self.factor, self.cap = continue_residual, lost_factor, continue_max
        self.strict_floor, self.strict_cap = lost_residual, max_residual
        self.n_points = model.scheme.n_points

    def _inside(self, pts: np.ndarray) -> bool:
        w, h = self.store.size
        return face_inside_image(pts, w, h)

    def _threshold(self, recent: deque, floor: float, cap: float) -> float:
        base = floor
        if len(recent) >= 3:
            base = max(base, self.factor * float(np.median(recent)))
        return min(base, cap)

    def keyframe_residual(self, frame: int, ext_points: np.ndarray) -> float:
        pose, p = self.fitter.project_points(ext_points)
        pyr = self.fitter.pyramid(self.store[frame], self.levels)
        return self.fitter.fit(None, pose, p, pyramid=pyr, levels=()).residual

    def _recover(self, pyr: list[np.ndarray], image: np.ndarray, key_q: np.ndarray, key_p: np.ndarray,
                 last_q: np.ndarray | None) -> FitResult | None:
        """Best of: keyframe shape at the last good pose, at the keyframe pose, and at each detected face."""
        fitter = self.fitter
        starts: list[tuple[Similarity, np.ndarray | None]] = []
        if last_q is not None:
            starts.append((_pose(last_q), key_p))
        starts.append((_pose(key_q), key_p))
        for box in self.detector.detect(image):
            for shift, zoom in PLACEMENTS:
                eyes = self.cal.eyes(box)
                mid = eyes.mean(axis=0) + np.array([0.0, shift * box[2]])
                eyes = mid + zoom * (eyes - eyes.mean(axis=0))
                starts.append((fitter.pose_from_eyes(eyes), None))
        best: FitResult | None = None
        for pose, p in starts:
            fit = fitter.fit(None, pose, p, pyramid=pyr, levels=fitter.detect_levels)
            if self._inside(fit.points) and (best is None or fit.residual < best.residual):
                best = fit
        return best

    def run(self, key: int, key_points: np.ndarray, stop: int, step: int, key_residual: float,
            bar: Progress | None = None) -> _Run:
        """Track from keyframe ``key`` (its extended points) towards ``stop`` (exclusive) in ``step`` (+1/-1)."""
        fitter = self.fitter
        pose, p = fitter.project_points(key_points)
        key_q, key_p = _q(pose), p.copy()
        prev_q: np.ndarray | None = key_q.copy()
        prev_p = key_p.copy()
        last_good_q: np.ndarray | None = key_q.copy()
        velocity = np.zeros(4)
        recent: deque = deque([key_residual], maxlen=50)
        out = _Run()
        for f in range(key + step, stop, step):
            image = self.store[f]
            pyr = fitter.pyramid(image, self.levels)
            strict = self._threshold(recent, self.strict_floor, self.strict_cap)
            thr = self._threshold(recent, self.floor, self.cap)
            fit = None
            if prev_q is not None:
                fit = fitter.fit(None, _pose(prev_q + 0.5 * velocity), prev_p, pyramid=pyr)
            recovered = False
            if fit is None or fit.residual > strict or not self._inside(fit.points):
                # a poor fit: try fresh starts, and keep the best (it may be a drift, not new texture)
                again = self._recover(pyr, image, key_q, key_p, last_good_q)
                if again is not None and (fit is None or again.residual < fit.residual):
                    fit = again
                    recovered = True
            good = fit is not None and fit.residual <= thr and self._inside(fit.points)
            out.frames.append(f)
            if fit is None:
                out.points.append(np.full((self.model.scheme.n_model_points, 2), np.nan))
                out.residual.append(math.inf)
                out.ok.append(False)
            else:
                out.points.append(fit.points)
                out.residual.append(fit.residual)
                out.ok.append(bool(good))
            if good and fit is not None:
                q = _q(fit.pose)
                velocity = (q - prev_q) if prev_q is not None and not recovered else np.zeros(4)
                prev_q, prev_p, last_good_q = q, fit.p, q
                recent.append(fit.residual)
            else:
                prev_q, velocity = None, np.zeros(4)
            if bar is not None:
                bar.update()
        return out


@dataclass
class RoundStats:
    """What one round did."""

    round: int
    model_frames: int  # real frames the model was built from
    augmented: int  # augmented shapes added
    shape_modes: int
    texture_modes: int
    modes: int
    tracked: int
    lost: int
    median_residual: float
    lost_threshold: float
    seconds: float

    def to_json(self) -> dict:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


@dataclass
class Propagation:
    """``propagate``'s result, per frame of the video."""

    points: np.ndarray  # (F, n, 2) stored points: keyframes exact, NaN where lost
    guess: np.ndarray  # (F, n, 2) the kept fit even where lost (NaN if nothing was fitted)
    residual: np.ndarray  # (F,) texture residual of the kept fit (0 at keyframes, inf if none)
    status: np.ndarray  # (F,) KEYFRAME, TRACKED or LOST
    source: np.ndarray  # (F,) keyframe whose run gave the kept fit (-1 if none)
    agreement: np.ndarray  # (F,) mean distance between the forward and backward fits, in IODs (NaN: one run)
    threshold: float  # the lost threshold applied to the kept residuals


def lost_threshold(residuals: np.ndarray, lost_residual: float = DEFAULT_LOST_RESIDUAL,
                   lost_factor: float = DEFAULT_LOST_FACTOR, max_residual: float = DEFAULT_MAX_RESIDUAL) -> float:
    """``tracking``'s lost rule on a set of residuals: ``max(lost_residual, lost_factor x median)``, capped."""
    r = np.asarray(residuals, dtype=np.float64)
    r = r[np.isfinite(r)]
    base = max(lost_residual, lost_factor * float(np.median(r))) if len(r) else lost_residual
    return min(base, max_residual)


def propagate(model: AppearanceModel, store: FrameStore, keyframes: np.ndarray, key_points: np.ndarray,
              calibration: BoxCalibration | None = None, detector: FaceDetector | None = None,
              lost_residual: float = DEFAULT_LOST_RESIDUAL, lost_factor: float = DEFAULT_LOST_FACTOR,
              max_residual: float = DEFAULT_MAX_RESIDUAL, continue_residual: float = CONTINUE_RESIDUAL,
              continue_max: float = CONTINUE_MAX, progress: bool = False) -> Propagation:
    """Track ``model`` through every frame from the keyframes, forwards and backwards (module notes, 2).

    ``key_points``: (K, n_points, 2) stored points of the sorted ``keyframes``. A fit over
    ``min(max(lost_residual, lost_factor x`` the run's median``), max_residual)`` is retried from fresh
    starts; a run goes on from a fit at most ``min(max(continue_residual, lost_factor x`` its median``),
    continue_max)`` (texture the model has not seen yet raises the residual of a right fit). Of the two runs
    through a frame the fit with the lower residual is kept, and a kept fit is lost when its residual is
    over ``lost_threshold`` of all kept residuals (``tracking``'s rule and defaults).
    """
    scheme = model.scheme
    n_frames = len(store)
    detector = detector or FaceDetector()
    key_points = np.asarray(key_points, dtype=np.float64)
    keyframes = np.asarray(keyframes, dtype=np.int64)
    cal = calibration or keyframe_calibration(store, keyframes, key_points, scheme, detector)
    continue_residual, continue_max = max(continue_residual, lost_residual), max(continue_max, max_residual)
    prop = _Propagator(model, store, cal, detector, continue_residual, lost_factor, continue_max, lost_residual,
                       max_residual)
    n = scheme.n_points
    fits: list[list[tuple[bool, float, int, np.ndarray]]] = [[] for _ in range(n_frames)]
    ext_keys = scheme.extend(key_points)
    bounds = [-1, *[int(k) for k in keyframes], n_frames]
    total = sum(bounds[i + 2] - bounds[i] - 2 for i in range(len(keyframes)))
    bar = Progress(total, "propagating") if progress else None
    for i, k in enumerate(keyframes):
        k = int(k)
        res_k = prop.keyframe_residual(k, ext_keys[i])
        for stop, step in ((bounds[i + 2], 1), (bounds[i], -1)):
            run = prop.run(k, ext_keys[i], stop, step, res_k, bar)
            for f, pts, r, ok in zip(run.frames, run.points, run.residual, run.ok):
                fits[f].append((ok, r, k, pts[:n]))
    if bar is not None:
        bar.close()
    best_res = np.full(n_frames, np.inf)
    status = np.full(n_frames, LOST, dtype=np.int8)
    guess = np.full((n_frames, n, 2), np.nan)
    source = np.full(n_frames, -1, dtype=np.int64)
    agreement = np.full(n_frames, np.nan)
    for f, cands in enumerate(fits):
        if not cands:
            continue
        cands.sort(key=lambda c: (not c[0], c[1]))  # fits the run went on from first, then by residual
        ok, r, k, pts = cands[0]
        best_res[f], source[f], guess[f] = r, k, pts
        status[f] = TRACKED if ok else LOST
        if len(cands) > 1 and cands[1][0] and ok:
            iod = max(float(inter_ocular_distance(pts, scheme)), 1e-9)
            agreement[f] = float(np.linalg.norm(pts - cands[1][3], axis=1).mean()) / iod
    status[keyframes] = KEYFRAME
    guess[keyframes] = key_points
    best_res[keyframes] = 0.0
    source[keyframes] = keyframes
    agreement[keyframes] = 0.0
    thr = lost_threshold(best_res[status == TRACKED], lost_residual, lost_factor, max_residual)
    status[(status == TRACKED) & (best_res > thr)] = LOST
    points = guess.copy()
    points[status == LOST] = np.nan
    return Propagation(points, guess, best_res, status, source, agreement, thr)


# ----------------------------------------------------------------------------------------------- annotation


@dataclass
class Annotation:
    """Landmarks of every frame of a video, propagated from keyframes."""

    frames: np.ndarray  # (F,) 0..F-1
    points: np.ndarray  # (F, n, 2) stored-scheme points; keyframes exact; NaN where lost
    guess: np.ndarray  # (F, n, 2) the best fit found even where lost (for review)
    residual: np.ndarray  # (F,) texture residual of the kept fit (0 at keyframes, inf if none)
    status: np.ndarray  # (F,) KEYFRAME, TRACKED or LOST
    source: np.ndarray  # (F,) keyframe whose run gave the kept fit (-1 if none)
    keyframes: np.ndarray  # (K,)
    scheme: Scheme
    time_s: np.ndarray  # (F,) container timestamps
    fps: float
    size: tuple[int, int]
    rounds: list[RoundStats] = field(default_factory=list)
    video: str = ""
    agreement: np.ndarray | None = None  # (F,) forward/backward fit distance, IODs (NaN: one run only)
    threshold: float = DEFAULT_MAX_RESIDUAL  # the last round's lost threshold

    @property
    def quality(self) -> np.ndarray:
        """1 - residual in [0, 1]; 1 at keyframes, 0 where lost."""
        q = np.clip(1.0 - self.residual, 0.0, 1.0)
        q[self.status == LOST] = 0.0
        q[self.status == KEYFRAME] = 1.0
        return q

    @property
    def n_lost(self) -> int:
        return int(np.sum(self.status == LOST))

    def review_order(self) -> np.ndarray:
        """Frames worth checking, worst first: lost frames, then tracked frames by increasing quality."""
        cand = np.nonzero(self.status != KEYFRAME)[0]
        lost_first = (self.status[cand] != LOST).astype(np.int64)
        order = np.lexsort((cand, -np.where(np.isfinite(self.residual[cand]), self.residual[cand], 1e9),
                            lost_first))
        return cand[order]

    def flagged(self) -> np.ndarray:
        """Lost frames, and tracked frames whose residual is over ``FLAG_FACTOR`` times the median."""
        tracked = self.status == TRACKED
        med = float(np.median(self.residual[tracked])) if tracked.any() else 0.0
        return np.nonzero((self.status == LOST) | (tracked & (self.residual > FLAG_FACTOR * med)))[0]

    def to_landmark_set(self) -> LandmarkSet:
        return LandmarkSet(self.frames, self.points, None)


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


def annotate_video(video: str | Path, keyframes: str | Path | LandmarkSet, scheme: str | Scheme | None = None,
                   rounds: int = DEFAULT_ROUNDS, augment: int | None = None, texture_width: int = TEXTURE_WIDTH,
                   max_model_frames: int = MAX_MODEL_FRAMES, seed: int = 0, progress: bool = False,
                   log: Callable[[str], object] | None = None, store: FrameStore | None = None,
                   deinterlace: bool = False, **tracking_options) -> Annotation:
    """Propagate keyframe landmarks through every frame of ``video`` (see the module notes).

    ``keyframes``: a landmarks file (any format ``read_landmarks`` reads) holding only the keyframes'
    rows, or a ``LandmarkSet``. ``augment``: augmented shapes per keyframe in round 1 (default
    ``AUGMENT_PER_KEYFRAME``; 0 = the keyframes only). ``log``: a callable receiving one line per round.
    ``tracking_options``: ``lost_residual``, ``lost_factor``, ``max_residual`` (see ``tracking``).
    """
    if rounds < 1:
        raise FaceMapError(f"--rounds must be at least 1, got {rounds}")
    own_store = store is None
    store = store or FrameStore(video, progress=progress, deinterlace=deinterlace)
    try:
        if len(store) == 0:
            raise FaceMapError("the video has no frames", video)
        if isinstance(keyframes, LandmarkSet):
            ls = keyframes.present_only()
            check_in_image(ls, store.size[0], store.size[1])
            sch = resolve_scheme(scheme, ls.n_points, ls.source or "keyframes")
            if int(ls.frames[-1]) >= len(store):
                raise FaceMapError(f"keyframe {int(ls.frames[-1])} is beyond the video's last frame "
                                   f"({len(store) - 1})", ls.source)
            kf, kpts = ls.frames.copy(), ls.points.copy()
        else:
            kf, kpts, sch = read_keyframes(keyframes, scheme, store.size, len(store))
        if len(kf) == 0:
            raise FaceMapError("the keyframes file has no frame with landmarks", str(keyframes))
        n_aug = AUGMENT_PER_KEYFRAME if augment is None else int(augment)
        if n_aug <= 0 and len(kf) == 1:
            n_aug = AUGMENT_PER_KEYFRAME  # one keyframe alone cannot make a shape model
        detector = FaceDetector()
        cal = keyframe_calibration(store, kf, kpts, sch, detector)
        stats: list[RoundStats] = []
        model_frames, model_points = kf, kpts
        result = None
        for r in range(1, rounds + 1):
            t0 = time.perf_counter()
            aug = n_aug if r == 1 or len(model_frames) < 8 else 0
            data = training_data(store, model_frames, model_points, sch, augment=aug, seed=seed + r,
                                 texture_width=texture_width)
            model = build_model(data, standard=True, variance=FIRST_ROUND_VARIANCE if r == 1 else LATER_ROUND_VARIANCE,
                                max_texture_modes=MAX_TEXTURE_MODES)
            res = propagate(model, store, kf, kpts, cal, detector, progress=progress, **tracking_options)
            tracked = res.status == TRACKED
            med = float(np.median(res.residual[tracked])) if tracked.any() else math.nan
            stats.append(RoundStats(r, len(model_frames), aug * len(model_frames), model.n_shape_modes,
                                    model.n_texture_modes, model.n_modes, int(tracked.sum()),
                                    int(np.sum(res.status == LOST)), med, res.threshold,
                                    time.perf_counter() - t0))
            if log is not None:
                s = stats[-1]
                log(f"round {r}: model of {s.model_frames} frames" + (f" + {s.augmented} augmented shapes"
                                                                       if s.augmented else "")
                    + f" ({s.shape_modes} shape, {s.texture_modes} texture modes); tracked {s.tracked}, "
                    f"lost {s.lost}, median residual {s.median_residual:.4f}, {s.seconds:.1f} s")
            result = res
            if r < rounds:
                model_frames, model_points = _good_frames(kf, kpts, res, max_model_frames, sch, store.size)
        assert result is not None
        n = len(store)
        times = store.timestamps[:n] if len(store.timestamps) >= n else np.arange(n) / store.fps
        return Annotation(np.arange(n), result.points, result.guess, result.residual, result.status,
                          result.source, kf, sch, times, store.fps, store.size, stats, str(video),
                          result.agreement, result.threshold)
    finally:
        if own_store:
            store.close()


def _good_frames(kf: np.ndarray, kpts: np.ndarray, res: Propagation, max_frames: int, scheme: Scheme,
                 size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Keyframes plus up to ``max_frames`` good tracked frames spread over the clip: residual at most
    ``GOOD_RESIDUAL_FACTOR`` x the median, or forward and backward fits agreeing within ``AGREEMENT`` with a
    residual at most ``AGREED_MAX_RESIDUAL`` (so an occluder the runs agree on is not learnt); and
    the whole face (derived points too) inside the image, since texture from beyond the border is made up."""
    tracked = np.nonzero(res.status == TRACKED)[0]
    if len(tracked) == 0:
        return kf, kpts
    med = float(np.median(res.residual[tracked]))
    with np.errstate(invalid="ignore"):
        r = res.residual[tracked]
        keep = (r <= GOOD_RESIDUAL_FACTOR * med) | ((res.agreement[tracked] <= AGREEMENT) & (r <= AGREED_MAX_RESIDUAL))
    ext = scheme.extend(res.points[tracked])
    w, h = size
    keep &= ((ext[..., 0] >= 0) & (ext[..., 0] <= w - 1) & (ext[..., 1] >= 0) & (ext[..., 1] <= h - 1)).all(axis=1)
    good = tracked[keep]
    if len(good) > max_frames:
        good = good[np.round(np.linspace(0, len(good) - 1, max_frames)).astype(int)]
    frames = np.union1d(kf, good)
    pts = res.points[frames].copy()
    pts[np.searchsorted(frames, kf)] = kpts
    return frames, pts


# ----------------------------------------------------------------------------------------------- output


def _exact(v: float) -> str:
    return repr(float(v))


def format_annotation_csv(ann: Annotation, omit_lost: bool = False) -> str:
    """FaceMap landmarks CSV of every frame: keyframes at full precision, tracked frames to 0.01 px, lost
    frames empty (or left out, with ``omit_lost``)."""
    n = ann.points.shape[1]
    lines = [",".join(landmarks_header(n))]
    key = set(int(k) for k in ann.keyframes)
    for f, p in zip(ann.frames, ann.points):
        vals = np.concatenate([p[:, 0], p[:, 1]])
        if not np.isfinite(vals).all():
            if not omit_lost:
                lines.append(str(int(f)) + "," * (2 * n))
        elif int(f) in key:
            lines.append(str(int(f)) + "," + ",".join(_exact(v) for v in vals))
        else:
            lines.append(str(int(f)) + "," + ",".join(f"{v:.2f}" for v in vals))
    return "\n".join(lines) + "\n"


def write_annotation(path: str | Path, ann: Annotation, omit_lost: bool = False) -> None:
    """Write the landmarks by extension (``.csv``, ``.json``, or a folder of ``.pts`` files). Lost frames are
    written as missing, or left out with ``omit_lost`` (``facemap build`` needs every frame it is given to
    have landmarks)."""
    p = Path(path)
    ext = p.suffix.lower()
    ls = ann.to_landmark_set()
    if omit_lost:
        ls = ls.present_only()
    if ext == ".csv":
        write_text_atomic(p, format_annotation_csv(ann, omit_lost))
    elif ext == ".json":
        write_text_atomic(p, format_landmarks_json(ls, decimals=6, source="facemap annotate",
                                                   keyframes=[int(k) for k in ann.keyframes]))
    else:
        write_landmarks(p, ls)


REVIEW_HEADER = ["rank", "frame", "time_s", "status", "quality", "residual", "from_keyframe", "flagged"]


def format_review_csv(ann: Annotation) -> str:
    """Every non-keyframe frame, worst first (``Annotation.review_order``)."""
    flagged = set(int(f) for f in ann.flagged())
    q = ann.quality
    lines = [",".join(REVIEW_HEADER)]
    for rank, f in enumerate(ann.review_order(), 1):
        r = ann.residual[f]
        lines.append(",".join([str(rank), str(int(f)), f"{ann.time_s[f]:.4f}", STATUS_NAMES[int(ann.status[f])],
                               f"{q[f]:.4f}", f"{r:.5f}" if math.isfinite(r) else "", str(int(ann.source[f])),
                               str(int(int(f) in flagged))]))
    return "\n".join(lines) + "\n"


THUMB = 160


def _tile(image: np.ndarray | None, pts: np.ndarray | None, centre: np.ndarray, side: float, label: str,
          colour: tuple[int, int, int]) -> np.ndarray:
    s = THUMB / max(side, 8.0)
    m = np.array([[s, 0.0, THUMB / 2 - s * centre[0]], [0.0, s, THUMB / 2 - s * centre[1]]])
    if image is None:
        tile = np.full((THUMB, THUMB, 3), 40, np.uint8)
    else:
        tile = cv2.warpAffine(image, m, (THUMB, THUMB), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(40, 40, 40))
    if pts is not None and np.isfinite(pts).all():
        for x, y in pts @ m[:, :2].T + m[:, 2]:
            cv2.circle(tile, (int(round(x)), int(round(y))), 1, colour, -1, cv2.LINE_AA)
    cv2.rectangle(tile, (0, THUMB - 16), (THUMB, THUMB), (0, 0, 0), -1)
    cv2.putText(tile, label, (3, THUMB - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def contact_sheet(ann: Annotation, video: str | Path, frames: list[int], cols: int = 6) -> np.ndarray:
    """BGR sheet of ``frames``, each cropped to the face with its landmarks (green tracked, red lost: the
    best fit found, not written to the output)."""
    wanted = set(int(f) for f in frames)
    images: dict[int, np.ndarray] = {}
    if wanted:
        reader = VideoReader(video)
        last = max(wanted)
        for i, image in enumerate(reader):
            if i in wanted:
                images[i] = image
            if i >= last:
                break
        reader.close()
    ok = ann.status != LOST
    iod = inter_ocular_distance(ann.guess[ok & np.isfinite(ann.guess).all(axis=(1, 2))], ann.scheme)
    side = 3.2 * float(np.median(iod)) if len(iod) else 200.0
    rows = max(1, math.ceil(len(frames) / cols))
    header = 22
    sheet = np.full((header + rows * (THUMB + 4), cols * (THUMB + 4), 3), 255, np.uint8)
    title = f"{Path(str(video)).name}: {len(frames)} frames worth checking, worst first"
    cv2.putText(sheet, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    q = ann.quality
    for n, f in enumerate(frames):
        pts = ann.guess[f]
        if np.isfinite(pts).all():
            centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        else:
            near = np.nonzero(ok)[0]
            g = near[np.argmin(np.abs(near - f))] if len(near) else None
            centre = (0.5 * (ann.guess[g].min(axis=0) + ann.guess[g].max(axis=0)) if g is not None
                      else np.array(ann.size, float) / 2)
            pts = None
        lost = ann.status[f] == LOST
        label = f"#{f} " + ("LOST" if lost else f"q {q[f]:.3f}")
        tile = _tile(images.get(int(f)), pts, centre, side, label, (0, 0, 255) if lost else (0, 220, 0))
        r, c = divmod(n, cols)
        y0, x0 = header + r * (THUMB + 4), c * (THUMB + 4)
        sheet[y0:y0 + THUMB, x0:x0 + THUMB] = tile
    return sheet


def plot_quality(ann: Annotation, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.files import atomic_path

    fig, ax = plt.subplots(figsize=(10, 3))
    q = ann.quality
    ax.plot(ann.frames, q, lw=0.8, color="tab:blue", label="fit quality (1 - residual)")
    lost = np.nonzero(ann.status == LOST)[0]
    if len(lost):
        ax.scatter(lost, np.zeros(len(lost)), s=6, color="tab:red", label=f"lost ({len(lost)})", zorder=3)
    for k in ann.keyframes:
        ax.axvline(k, color="tab:green", lw=0.8, alpha=0.7)
    tracked = q[ann.status == TRACKED]
    lo = float(np.min(tracked)) if len(tracked) else 0.0
    ax.set_ylim(max(0.0, lo - 0.05) if not len(lost) else -0.03, 1.005)
    ax.set_xlabel("frame (green lines: keyframes)")
    ax.set_ylabel("quality")
    ax.legend(loc="lower right", fontsize=8)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100, bbox_inches="tight")
    plt.close(fig)


def summary(ann: Annotation) -> dict:
    q = ann.quality
    tracked = ann.status == TRACKED
    return {
        "video": ann.video, "frames": int(len(ann.frames)), "fps": ann.fps, "size": list(ann.size),
        "scheme": ann.scheme.name, "keyframes": [int(k) for k in ann.keyframes],
        "tracked": int(tracked.sum()), "lost": ann.n_lost, "flagged": int(len(ann.flagged())),
        "median_quality_tracked": float(np.median(q[tracked])) if tracked.any() else None,
        "worst": [int(f) for f in ann.review_order()[:20]],
        "rounds": [s.to_json() for s in ann.rounds],
    }


def write_review(out_dir: str | Path, ann: Annotation, video: str | Path, n_sheet: int = 24) -> dict[str, Path]:
    """``review.csv`` (ranking), ``review.png`` (contact sheet of the ``n_sheet`` worst frames),
    ``quality.png`` and ``annotate.json`` in ``out_dir``."""
    d = ensure_dir(out_dir, "report folder")
    paths = {"review": d / "review.csv", "sheet": d / "review.png", "quality": d / "quality.png",
             "summary": d / "annotate.json"}
    write_text_atomic(paths["review"], format_review_csv(ann))
    worst = [int(f) for f in ann.review_order()[:max(n_sheet, 0)]]
    if worst:
        ok, buf = cv2.imencode(".png", contact_sheet(ann, video, worst))
        if not ok:
            raise FaceMapError("cannot encode the contact sheet as PNG", paths["sheet"])
        write_bytes_atomic(paths["sheet"], buf.tobytes())
    else:
        paths.pop("sheet")
    plot_quality(ann, paths["quality"])
    write_text_atomic(paths["summary"], json.dumps(summary(ann), indent=1) + "\n")
    return paths


def landmark_error(points: np.ndarray, reference: np.ndarray, scheme: Scheme) -> np.ndarray:
    """Per frame: mean point-to-point distance over the stored points, in the reference's inter-ocular
    distances (NaN where either is missing)."""
    p = np.asarray(points, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    n = min(p.shape[1], r.shape[1])
    err = np.linalg.norm(p[:, :n] - r[:, :n], axis=2).mean(axis=1)
    return err / inter_ocular_distance(r, scheme)


__all__ = ["Annotation", "FrameStore", "RoundStats", "annotate_video", "augment_shapes", "propagate",
           "training_data", "write_annotation", "write_review", "format_annotation_csv", "format_review_csv",
           "landmark_error", "GENERIC_MOVES", "DEFAULT_ROUNDS", "KEYFRAME", "TRACKED", "LOST"]
