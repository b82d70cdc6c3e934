"""Tracking a face through a video with its person's model (§3.2): ``fit_video(model, frames) -> Track``.

Each frame starts from the previous fit and runs the project-out inverse compositional AAM
search (Matthews & Baker 2004, ``search.py``); a fit whose texture residual is above an adaptive
threshold is a lost face, detected again. c is refined and the action values read off it.
Lost-frame policy, thresholds, smoothing and streaming: docs/notes/fitting.md.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import FaceMapError
from ..io.video import VideoReader
from ..model.action_modes import action_values
from ..model.appearance import AppearanceModel
from ..model.fit_quality import FitQuality
from .detect import BoxCalibration, FaceDetector, model_calibration
from .quality import region_residual_rows
from .search import FitResult, Fitter, get_fitter, pose_from_params, pose_params
from .threads import blas_threads, prefetch
from .track import FrameFit, Track

if TYPE_CHECKING:
    from ..model.schemes import Scheme
    from ..progress import Progress

#: Lost-threshold floor on the residual, its multiple of the take's median residual, and its cap.
DEFAULT_LOST_RESIDUAL = 0.15
DEFAULT_LOST_FACTOR = 5.0
DEFAULT_MAX_RESIDUAL = 0.35
#: A tracked frame whose residual is above this multiple of the take's usual residual (and above
#: REFIT_FLOOR) is also fitted from a fresh detection, at most once every REFIT_COOLDOWN frames.
DEFAULT_REFIT_FACTOR = 2.5
REFIT_FLOOR = 0.02
REFIT_COOLDOWN = 5
LOST_CHOICES = ("nan", "hold")
#: Placements of the mean shape tried in a detected box: (vertical shift as a fraction of the box width, zoom).
PLACEMENTS = ((0.0, 1.0), (-0.05, 1.0), (0.05, 1.0), (0.0, 0.9), (0.0, 1.1))


class OneEuroFilter:
    """One Euro filter (Casiez, Roussel & Vogel 2012) over a vector signal; ``reset`` starts afresh."""

    def __init__(self, min_cutoff: float = 1.0, beta: float = 0.05, d_cutoff: float = 1.0):
        self.min_cutoff, self.beta, self.d_cutoff = min_cutoff, beta, d_cutoff
        self.reset()

    def reset(self) -> None:
        self._x: np.ndarray | None = None
        self._dx: np.ndarray | None = None
        self._t: float | None = None

    @staticmethod
    def _alpha(cutoff: np.ndarray | float, dt: float) -> np.ndarray | float:
        tau = 1.0 / (2 * math.pi * cutoff)
        return 1.0 / (1.0 + tau / dt)

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if self._x is None or self._dx is None or self._t is None:
            self._x, self._dx, self._t = x.copy(), np.zeros_like(x), t
            return x.copy()
        dt = max(t - self._t, 1e-6)
        dx = (x - self._x) / dt
        a_d = self._alpha(self.d_cutoff, dt)
        self._dx = a_d * dx + (1 - a_d) * self._dx
        cutoff = self.min_cutoff + self.beta * np.abs(self._dx)
        a = self._alpha(cutoff, dt)
        self._x = a * x + (1 - a) * self._x
        self._t = t
        return self._x.copy()


def face_inside_image(points: np.ndarray, width: int, height: int, min_fraction: float = 0.7) -> bool:
    """True when the landmarks' box is at least 8 px and ``min_fraction`` of it lies in the image."""
    if not np.isfinite(points).all():
        return False
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = hi - lo
    if size.min() < 8:
        return False
    ix = max(0.0, min(hi[0], width) - max(lo[0], 0.0))
    iy = max(0.0, min(hi[1], height) - max(lo[1], 0.0))
    return ix * iy >= min_fraction * size[0] * size[1]


def check_frame_size(model: AppearanceModel, width: int, height: int, source: str | None = None) -> None:
    """Refuse a video far smaller than the model's reference frame (the face could not be resolved)."""
    fw, fh = model.frame.size
    if width < 0.5 * fw or height < 0.5 * fh or min(width, height) < 24:
        raise FaceMapError(f"video is {width}x{height} pixels, far smaller than the model's {fw}x{fh} reference "
                           f"frame: a face this small cannot be fitted (use a larger video)", source)


def _frame_source(frames: str | Path | VideoReader | Iterable[np.ndarray], fps: float | None
                  ) -> tuple[Iterable[np.ndarray], VideoReader | None, float]:
    if isinstance(frames, (str, Path)):
        frames = VideoReader(frames)
    if isinstance(frames, VideoReader):
        return frames, frames, fps or frames.fps
    return frames, None, fps or 25.0


class _Tracker:
    """Per-frame tracking state (O(1) in the video length)."""

    def __init__(self, model: AppearanceModel, fitter: Fitter, detector: FaceDetector, calibration: BoxCalibration,
                 lost_residual: float, lost_factor: float, max_residual: float, refit_factor: float = DEFAULT_REFIT_FACTOR):
        self.model, self.fitter, self.detector, self.cal = model, fitter, detector, calibration
        self.lost_residual, self.lost_factor, self.max_residual = lost_residual, lost_factor, max_residual
        self.refit_factor = refit_factor
        self.prev: FitResult | None = None
        self.pyramid: list[np.ndarray] = []  # the last frame's image pyramid
        self.prev_q: np.ndarray | None = None
        self.velocity = np.zeros(4)
        self.recent: deque[float] = deque(maxlen=250)
        self._baseline: float | None = None
        self.detections = 0
        self.frames_with_box = 0  # detections that found a face box (whether or not the fit was kept)
        self.best_rejected = math.inf  # the lowest residual of a detection's fit
        self.since_refit = REFIT_COOLDOWN

    def _update_baseline(self, residual: float) -> None:
        self.recent.append(residual)
        if len(self.recent) >= 5 and (self._baseline is None or len(self.recent) % 10 == 0 or len(self.recent) < 50):
            self._baseline = _percentile30(self.recent)

    @property
    def threshold(self) -> float:
        """Residual above which the face is lost."""
        if self._baseline is None:
            return self.max_residual
        return min(max(self.lost_residual, self.lost_factor * self._baseline), self.max_residual)

    @property
    def refit_threshold(self) -> float:
        """Residual above which a tracked frame is also fitted again from a fresh detection."""
        if self._baseline is None:
            return self.threshold
        return min(max(REFIT_FLOOR, self.refit_factor * self._baseline), self.threshold)

    def _inside(self, fit: FitResult, shape: tuple[int, ...]) -> bool:
        return face_inside_image(fit.points, shape[1], shape[0])

    def step(self, image: np.ndarray) -> tuple[FitResult | None, bool]:
        """Fit one frame; returns (fit or None if lost, whether a detection was run)."""
        self.pyramid = pyr = self.fitter.prepare(image)  # kept: the frame's polish uses it too
        fit = None
        if self.prev is not None and self.prev_q is not None:
            q = self.prev_q + 0.5 * self.velocity
            fit = self.fitter.fit(None, pose_from_params(q), self.prev.p, pyramid=pyr)
            if not self._inside(fit, image.shape):
                fit = None
        self.since_refit += 1
        lost_at = self.threshold
        detected = False
        need = fit is None or fit.residual > lost_at
        want = fit is not None and fit.residual > self.refit_threshold and self.since_refit >= REFIT_COOLDOWN
        fresh = False
        if need or want:
            detected = True
            self.since_refit = 0
            found = self._redetect(image, pyr)
            if found is not None and self._inside(found, image.shape) and (fit is None or found.residual < fit.residual):
                fit, fresh = found, True
        if fit is None or fit.residual > lost_at:
            self.prev = None
            self.prev_q = None
            self.velocity = np.zeros(4)
            return None, detected
        q = pose_params(fit.pose)
        self.velocity = (q - self.prev_q) if self.prev_q is not None and not fresh else np.zeros(4)
        self.prev, self.prev_q = fit, q
        self._update_baseline(fit.residual)
        return fit, detected

    def _redetect(self, image: np.ndarray, pyr: list[np.ndarray]) -> FitResult | None:
        """Detect faces and fit each box from several placements of the mean shape; keep the best fit."""
        self.detections += 1
        boxes = self.detector.detect(image)
        if len(boxes):
            self.frames_with_box += 1
        coarse = self.fitter.detect_levels[:-1] or self.fitter.detect_levels
        cands: list[tuple[float, FitResult, np.ndarray]] = []
        for box in boxes:
            for shift, zoom in PLACEMENTS:
                eyes = self.cal.eyes(box)
                mid = eyes.mean(axis=0) + np.array([0.0, shift * box[2]])
                eyes = mid + zoom * (eyes - eyes.mean(axis=0))
                fit = self.fitter.fit(None, self.fitter.pose_from_eyes(eyes), None, pyramid=pyr, levels=coarse)
                cands.append((fit.residual, fit, box))
        if not cands:
            return None
        cands.sort(key=lambda c: c[0])
        best: tuple[FitResult, np.ndarray] | None = None
        for _, start, box in cands[:2]:
            fit = self.fitter.fit(None, start.pose, start.p, pyramid=pyr, levels=self.fitter.detect_levels[-1:])
            if best is None or fit.residual < best[0].residual:
                best = (fit, box)
        if best is None:
            return None
        fit, box = best
        self.best_rejected = min(self.best_rejected, fit.residual)
        if fit.residual <= self.threshold and self._inside(fit, image.shape):
            i, j = self.model.scheme.inter_ocular
            self.cal.update(box, fit.points[[i, j]])
        return fit


def _percentile30(values: Iterable[float]) -> float:
    """``np.percentile(values, 30)`` (linear interpolation) by a partial sort: ~20x cheaper, run every frame."""
    a = np.fromiter(values, dtype=np.float64)
    h = 0.3 * (len(a) - 1)
    lo = int(h)
    hi = min(lo + 1, len(a) - 1)
    part = np.partition(a, (lo, hi))
    return float(part[lo] + (h - lo) * (part[hi] - part[lo]))


POLISH_MAX_RESIDUAL = 0.15  # a polished fit above this residual is not trusted
POLISH_MAX_MOVE = 0.05  # nor one that moves the points by more than this (mean, in inter-ocular distances)


def _polish(reader: Fitter, tracker: Fitter, image: np.ndarray, pyr: list[np.ndarray], fit: FitResult,
            scheme: Scheme) -> np.ndarray:
    """The model's own fit at its finest level, started from the tracker's; kept where both models agree.

    ``pyr`` is the tracker's pyramid of ``image``. Kept only if it stays close (``POLISH_MAX_MOVE``), fits
    (``POLISH_MAX_RESIDUAL``) and does not fit the tracker's own appearance model worse than the tracker's
    points do.
    """
    points = fit.points
    pose, p = reader.project_points(points)
    same = reader.fit_channels == tracker.fit_channels and len(reader.levels) == len(tracker.levels)
    polished = reader.fit(None, pose, p, pyramid=pyr if same else reader.prepare(image),
                          levels=reader.track_levels[-1:])
    i, j = scheme.inter_ocular
    iod = float(np.linalg.norm(points[i] - points[j])) or 1.0
    move = float(np.linalg.norm(polished.points - points, axis=1).mean()) / iod
    if polished.residual > POLISH_MAX_RESIDUAL or move > POLISH_MAX_MOVE:
        return points
    finest = tracker.track_levels[-1]
    before = tracker.residual(pyr, points, finest)
    after = tracker.residual(pyr, polished.points, finest)
    return polished.points if after <= before else points


def track_frames(model: AppearanceModel, frames: Iterable[np.ndarray], fps: float = 25.0,
                 timestamps: list[float] | None = None, lost: str = "nan", smooth: bool = False,
                 lost_residual: float = DEFAULT_LOST_RESIDUAL, lost_factor: float = DEFAULT_LOST_FACTOR,
                 max_residual: float = DEFAULT_MAX_RESIDUAL, detector: FaceDetector | None = None,
                 calibration: BoxCalibration | None = None, fitter_options: dict | None = None,
                 stats: dict | None = None, refine: bool = True, read_c: bool = True) -> Iterator[FrameFit]:
    """Generator: fit each frame in turn (see docs/notes/fitting.md). ``stats`` (a dict) receives counters.

    ``refine`` (default on) refines c in the combined model after the fit (``refine.py``), so that
    actions that show mostly as texture move the shape with them before the actions are read off;
    a model with no action modes skips it (nothing is read off: c stays the projection).
    ``read_c=False`` leaves c NaN for such a model (no caller reads it), saving its projection.
    """
    if lost not in LOST_CHOICES:
        raise FaceMapError(f"lost must be one of {LOST_CHOICES}, got {lost!r}")
    tracking_model = model.tracker if model.tracker is not None else model  # a standard model tracks for it
    fitter = get_fitter(tracking_model, **(fitter_options or {}))
    reader = fitter if tracking_model is model else get_fitter(model)  # reads c in the model at the fit
    refiner = None
    if refine and model.has_action_modes:
        from .refine import get_refiner  # imported only where c is refined (scipy.ndimage)

        refiner = get_refiner(model)
    tracker = _Tracker(tracking_model, fitter, detector or FaceDetector(),
                       calibration or model_calibration(tracking_model),
                       lost_residual, lost_factor, max_residual)
    n_stored = model.scheme.n_points
    k = model.n_modes
    has_actions = model.has_action_modes
    nan_pts = np.full((n_stored, 2), np.nan)
    nan_c = np.full(k, np.nan)
    nan_v = np.full(len(model.action_names), np.nan)
    held: tuple[np.ndarray, np.ndarray, np.ndarray] = (nan_pts, nan_c, nan_v)
    f_c, f_pts = OneEuroFilter(), OneEuroFilter()
    stats = stats if stats is not None else {}
    stats.update(frames=0, lost=0, detections=0, tracked=0)
    checked = False
    for idx, image in enumerate(frames):
        if not checked:
            check_frame_size(model, image.shape[1], image.shape[0])
            checked = True
        t = timestamps[idx] if timestamps is not None and idx < len(timestamps) else idx / fps
        fit, detected = tracker.step(image)
        stats["frames"] += 1
        stats["detections"] = tracker.detections
        stats["boxes"] = tracker.frames_with_box
        stats["best_residual"] = tracker.best_rejected
        stats["lost_threshold"] = tracker.threshold
        if fit is None:
            stats["lost"] += 1
            f_c.reset()
            f_pts.reset()
            pts, c, v = held if lost == "hold" else (nan_pts, nan_c, nan_v)
            yield FrameFit(idx, t, pts.copy(), c.copy(), v.copy(), 0.0, math.nan, True, detected, 0)
            continue
        stats["tracked"] += 1
        pts = fit.points[:n_stored]
        if reader is not fitter:  # landmarks: the tracker's fit polished in the model itself, where it fits
            pts = _polish(reader, fitter, image, tracker.pyramid, fit, tracking_model.scheme)[:n_stored]
        if read_c or has_actions:
            c = reader.project(image, fit.points, fit if reader is fitter else None)
        else:
            c = nan_c.copy()
        regions = None
        if refiner is not None:
            c, _, _, regions = refiner.refine_regions(image, fit.points, c)
        if smooth:
            c = f_c(c, t)
            pts = f_pts(pts, t)
        v = action_values(model, c[None], tracked=True, points=pts[None])[0] if has_actions else nan_v.copy()
        held = (pts, c, v)
        yield FrameFit(idx, t, pts.copy(), c, v, fit.quality, fit.residual, False, detected, fit.iterations, regions)


def _collect(fits: Iterable[FrameFit], rows: dict[str, list], sink: Callable[[FrameFit], None] | None, keep: bool,
             bar: Progress | None) -> None:
    for ff in fits:
        if sink is not None:
            sink(ff)
        rows["residual"].append(ff.residual)  # the fit quality's, kept whether or not the arrays are
        rows["regions"].append(ff.regions)
        if keep:
            rows["frames"].append(ff.index)
            rows["time_s"].append(ff.time_s)
            rows["landmarks"].append(ff.points.astype(np.float32))
            rows["params"].append(ff.c.astype(np.float32))
            rows["values"].append(ff.values)
            rows["quality"].append(ff.quality)
            rows["lost"].append(ff.lost)
        if bar is not None:
            bar.update()


def _no_face_message(n: int, stats: dict) -> str:
    """Why no frame was tracked: the detector found no face, or the model could not fit the faces it found."""
    boxes = stats.get("boxes", 0)
    if boxes == 0:
        return (f"no face found in any of the {n} frames: OpenCV's face detector found none (is the face frontal, "
                "lit and large enough?)")
    return (f"the detector found a face in {boxes} of the {n} frames, but the model could not fit it (best "
            f"residual {stats.get('best_residual', math.nan):.2f}, the limit is {stats.get('lost_threshold', math.nan):.2f}): "
            "the recording looks unlike the model's training frames (glasses, other light, another person?). "
            "Add a few annotated frames of this recording to the model: `facemap build` again, with this video "
            "as one more clip, `--video VIDEO --landmarks FRAMES.csv` (the landmarks of a few of its frames, no "
            "--labels)")


def fit_video(model: AppearanceModel, frames: str | Path | VideoReader | Iterable[np.ndarray], *,
              fps: float | None = None, lost: str = "nan", smooth: bool = False, keep: bool = True,
              sink: Callable[[FrameFit], None] | None = None, progress: bool = False,
              require_face: bool = True, threads: int | None = None, **options: Any) -> Track:
    """Track a face through ``frames`` (a path, a ``VideoReader`` or an iterable of BGR images).

    Returns a ``Track`` with per-frame landmarks (the scheme's stored points),
    c, action values, quality and lost flags; with ``keep=False`` the Track's
    arrays are empty (use ``sink`` to receive each ``FrameFit`` as it is made,
    for constant memory). A video that stops at a decoding fault gives the
    frames read before it, with ``Track.truncated`` set. ``require_face``
    raises ``FaceMapError`` when no frame had a face. ``threads`` >= 2 decodes
    frames in a background thread while the main thread fits (numpy's BLAS is
    kept to one thread while tracking either way). Other keyword options go to
    ``track_frames``.
    """
    from ..progress import Progress

    source, reader, rate = _frame_source(frames, fps)
    if sink is not None and hasattr(sink, "set_actions"):  # the trajectory columns are the model's actions
        sink.set_actions(model.action_names)
    if reader is not None:
        check_frame_size(model, reader.width, reader.height, str(reader.path))
    timestamps = reader.timestamps if reader is not None else None
    stats: dict = {}
    rows: dict[str, list] = {k: [] for k in ("frames", "time_s", "landmarks", "params", "values", "quality", "lost",
                                             "residual", "regions")}
    bar = Progress(reader.frame_count if reader is not None and reader.frame_count > 0 else None,
                   "tracking") if progress else None
    if threads is not None and threads >= 2:
        source = prefetch(source)
    options.setdefault("read_c", keep or sink is None or bool(getattr(sink, "reads_params", True)))
    with blas_threads(1):
        _collect(track_frames(model, source, fps=rate, timestamps=timestamps, lost=lost, smooth=smooth, stats=stats,
                              **options), rows, sink, keep, bar)
    if bar is not None:
        bar.close()
    n = stats.get("frames", 0)
    name = str(reader.path) if reader is not None else None
    if n == 0:
        raise FaceMapError("the video has no frames", name)
    if require_face and stats.get("tracked", 0) == 0:
        raise FaceMapError(_no_face_message(n, stats), name)
    n_pts, k = model.scheme.n_points, model.n_modes
    names, regions = region_residual_rows(model, rows["regions"])
    track = Track(
        frames=np.asarray(rows["frames"], dtype=np.int64),
        time_s=np.asarray(rows["time_s"], dtype=np.float64),
        landmarks=np.asarray(rows["landmarks"], dtype=np.float64).reshape(-1, n_pts, 2),
        params=np.asarray(rows["params"], dtype=np.float64).reshape(-1, k),
        values=np.asarray(rows["values"], dtype=np.float64).reshape(-1, len(model.action_names)),
        quality=np.asarray(rows["quality"], dtype=np.float64),
        lost=np.asarray(rows["lost"], dtype=bool),
        fps=rate, frames_read=n, truncated=bool(reader.truncated) if reader is not None else False,
        detections=stats.get("detections", 0), lost_mode=lost, actions=model.action_names,
        stats=stats, fit_quality=FitQuality.measure(np.asarray(rows["residual"], dtype=np.float64), regions, names),
        region_residuals=regions if keep else None, region_names=names)
    return track


__all__ = ["OneEuroFilter", "track_frames", "fit_video", "check_frame_size", "face_inside_image", "LOST_CHOICES"]
