"""Tracking a face through a video with its person's model (§3.2): ``fit_video(model, frames) -> Track``.

Per frame:

1. Start from the previous frame's fit (pose extrapolated by half the last
   frame-to-frame motion) and run the AAM search (``fitting.Fitter``).
2. Score the fit by its texture residual: the mean squared part of the
   photometrically normalised luminance texture that the model's texture
   subspace does not explain (0 is a perfect fit, 1 is no better than a
   flat texture). ``quality`` = 1 - residual, clipped to [0, 1].
3. A fit whose residual is above the lost threshold, or whose shape left the
   image, is a lost face. Then the face is detected again (Haar cascade,
   ``detect.py``) in the same frame; each candidate box is fitted from five
   placements of the mean shape at the coarse level, the best two are refined,
   and the best fit is kept if it is below the threshold. Otherwise the frame
   is **lost**. While lost, every frame is detected again. A tracked fit whose
   residual is merely high (above ``refit_factor`` = 2.5 times the take's usual
   residual, and above 0.02) is also compared with a fresh detection's fit, at
   most once every 5 frames: this pulls the tracker out of a wrong local minimum
   after fast motion.
4. For a tracked frame, c is the projection of the image with the fitted
   landmarks into the model (``AppearanceModel.project``), refined in the
   combined model's own parameters (``refine.py``: a few fixed-Jacobian
   Gauss-Newton steps on c, so shape follows texture where an action shows
   mostly as texture), and the 10 action values are read off c
   (``action_modes.action_values``); a model built with no labels has no
   action table and its action columns are NaN.

Lost threshold. ``max(lost_residual, lost_factor * baseline)`` capped at
``max_residual`` (0.15, 5, 0.35), where the baseline is the 30th percentile of
the residuals of the last 250 tracked frames (before 5 frames are tracked the
cap applies): it adapts to the take's lighting, noise and compression, and a
residual many times the take's usual one means the model is not on the face.
Typical residuals: 0.005-0.02 on real webcam takes, 0.02-0.1 on the noisy
synthetic takes, 0.5-0.9 off the face.

Lost frames. Their values are never invented. ``lost="nan"`` (default) writes
NaN landmarks, c and action values; ``lost="hold"`` repeats the last tracked
frame's values (NaN before the first tracked frame). Either way the frame's
``lost`` flag is 1 and its quality is 0.

Smoothing. ``smooth=True`` runs a One Euro filter (Casiez et al. 2012) over c
and the landmarks of tracked frames, reset after every lost stretch. It is off
by default: the paper found the raw trajectories better.

Streaming. Frames are read, fitted and handed on one at a time: ``track_frames``
is a generator of ``FrameFit`` and keeps O(1) state; ``fit_video`` collects
small per-frame arrays (no images) unless ``keep=False``, and passes each
frame to ``sink`` (e.g. ``TrackWriter``, which writes CSV rows as it goes).
"""

from __future__ import annotations

import contextlib
import csv
import ctypes
import glob
import math
import os
import queue
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..actions import ACTIONS
from ..errors import FaceMapError
from ..io.files import check_writable
from ..io.trajectories import Trajectories
from ..io.video import VideoReader
from ..model.action_modes import action_values
from ..model.appearance import AppearanceModel
from .detect import BoxCalibration, FaceDetector, model_calibration
from .refine import get_refiner
from .search import FitResult, Fitter, get_fitter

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


@dataclass
class FrameFit:
    """One frame's result."""

    index: int
    time_s: float
    points: np.ndarray  # (n_points, 2) stored-scheme landmarks (NaN when lost and lost="nan")
    c: np.ndarray  # (k,)
    values: np.ndarray  # (10,)
    quality: float
    residual: float
    lost: bool
    detected: bool  # a detection (re)started the fit on this frame
    iterations: int


@dataclass
class Track:
    """A tracked video: per-frame small arrays, no images."""

    frames: np.ndarray  # (F,) int
    time_s: np.ndarray  # (F,)
    landmarks: np.ndarray  # (F, n_points, 2)
    params: np.ndarray  # (F, k)
    values: np.ndarray  # (F, 10)
    quality: np.ndarray  # (F,)
    lost: np.ndarray  # (F,) bool
    fps: float = 25.0
    frames_read: int = 0
    truncated: bool = False
    detections: int = 0
    lost_mode: str = "nan"

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def n_lost(self) -> int:
        return int(self.lost.sum())

    @property
    def lost_fraction(self) -> float:
        return self.n_lost / max(len(self.frames), 1)

    def to_trajectories(self) -> Trajectories:
        return Trajectories(self.frames.copy(), self.time_s.copy(), self.values.copy(), ACTIONS, self.fps,
                            {"quality": self.quality.copy(), "lost": self.lost.astype(np.int64)})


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
        if self._x is None or self._t is None:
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


# ---------------------------------------------------------------------- threads
def _openblas_setters() -> tuple[Callable[[], int], Callable[[int], None]] | None:
    """numpy's bundled OpenBLAS thread getter and setter, if there is one."""
    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), "..", "numpy.libs", "*openblas*"))
    for path in libs:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for suffix in ("64_", ""):
            get, put = f"openblas_get_num_threads{suffix}", f"openblas_set_num_threads{suffix}"
            if hasattr(lib, get) and hasattr(lib, put):
                return getattr(lib, get), getattr(lib, put)
    return None


_BLAS = _openblas_setters()


@contextlib.contextmanager
def blas_threads(n: int) -> Iterator[None]:
    """Run a block with numpy's BLAS limited to ``n`` threads (no-op when it cannot be controlled).

    The search's matrix products are small (a few thousand by a few dozen): BLAS threads only add
    synchronisation, and on a busy machine spinning threads cost several times the work itself.
    """
    if _BLAS is None:
        yield
        return
    get, put = _BLAS
    before = int(get())
    put(int(n))
    try:
        yield
    finally:
        put(before)


def set_threads(n: int) -> None:
    """OpenCV's thread count and numpy's BLAS thread count (as far as they can be set at run time)."""
    cv2.setNumThreads(int(n))
    if _BLAS is not None:
        _BLAS[1](int(n))


_END = object()


def prefetch(frames: Iterable[np.ndarray], depth: int = 4) -> Iterator[np.ndarray]:
    """Decode ``frames`` in a background thread, at most ``depth`` frames ahead (constant memory)."""
    q: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for f in frames:
                while not stop.is_set():
                    try:
                        q.put(f, timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put(_END)
        except BaseException as e:  # handed to the consumer
            q.put(e)

    t = threading.Thread(target=work, name="facemap-decode", daemon=True)
    t.start()
    try:
        while True:
            item = q.get()
            if item is _END:
                break
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        t.join(timeout=5)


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
        self.prev_q: np.ndarray | None = None
        self.velocity = np.zeros(4)
        self.recent: deque[float] = deque(maxlen=250)
        self._baseline: float | None = None
        self.detections = 0
        self.since_refit = REFIT_COOLDOWN

    def _update_baseline(self, residual: float) -> None:
        self.recent.append(residual)
        if len(self.recent) >= 5 and (self._baseline is None or len(self.recent) % 10 == 0 or len(self.recent) < 50):
            self._baseline = float(np.percentile(np.asarray(self.recent), 30))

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
        pyr = self.fitter.prepare(image)
        fit = None
        if self.prev is not None and self.prev_q is not None:
            q = self.prev_q + 0.5 * self.velocity
            fit = self.fitter.fit(None, Fitter._similarity(q), self.prev.p, pyramid=pyr)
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
        q = Fitter._q(fit.pose)
        self.velocity = (q - self.prev_q) if self.prev_q is not None and not fresh else np.zeros(4)
        self.prev, self.prev_q = fit, q
        self._update_baseline(fit.residual)
        return fit, detected

    def _redetect(self, image: np.ndarray, pyr: list[np.ndarray]) -> FitResult | None:
        """Detect faces and fit each box from several placements of the mean shape; keep the best fit."""
        self.detections += 1
        boxes = self.detector.detect(image)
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
        if fit.residual <= self.threshold and self._inside(fit, image.shape):
            i, j = self.model.scheme.inter_ocular
            self.cal.update(box, fit.points[[i, j]])
        return fit


def track_frames(model: AppearanceModel, frames: Iterable[np.ndarray], fps: float = 25.0,
                 timestamps: list[float] | None = None, lost: str = "nan", smooth: bool = False,
                 lost_residual: float = DEFAULT_LOST_RESIDUAL, lost_factor: float = DEFAULT_LOST_FACTOR,
                 max_residual: float = DEFAULT_MAX_RESIDUAL, detector: FaceDetector | None = None,
                 calibration: BoxCalibration | None = None, fitter_options: dict | None = None,
                 stats: dict | None = None, refine: bool = True) -> Iterator[FrameFit]:
    """Generator: fit each frame in turn (see the module notes). ``stats`` (a dict) receives counters.

    ``refine`` (default on) refines c in the combined model after the fit (``refine.py``), so that
    actions that show mostly as texture move the shape with them before the actions are read off.
    """
    if lost not in LOST_CHOICES:
        raise FaceMapError(f"lost must be one of {LOST_CHOICES}, got {lost!r}")
    fitter = get_fitter(model, **(fitter_options or {}))
    refiner = get_refiner(model) if refine else None
    tracker = _Tracker(model, fitter, detector or FaceDetector(), calibration or model_calibration(model),
                       lost_residual, lost_factor, max_residual)
    n_stored = model.scheme.n_points
    k = model.n_modes
    has_actions = bool(model.actions and model.actions.get("actions"))
    nan_pts = np.full((n_stored, 2), np.nan)
    nan_c = np.full(k, np.nan)
    nan_v = np.full(len(ACTIONS), np.nan)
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
        if fit is None:
            stats["lost"] += 1
            f_c.reset()
            f_pts.reset()
            pts, c, v = held if lost == "hold" else (nan_pts, nan_c, nan_v)
            yield FrameFit(idx, t, pts.copy(), c.copy(), v.copy(), 0.0, math.nan, True, detected, 0)
            continue
        stats["tracked"] += 1
        pts = fit.points[:n_stored]
        c = fitter.project(image, fit.points)
        if refiner is not None:
            c = refiner.refine(image, fit.points, c)[0]
        if smooth:
            c = f_c(c, t)
            pts = f_pts(pts, t)
        v = action_values(model, c[None], tracked=True)[0] if has_actions else nan_v.copy()
        held = (pts, c, v)
        yield FrameFit(idx, t, pts.copy(), c, v, fit.quality, fit.residual, False, detected, fit.iterations)


def _collect(fits: Iterable[FrameFit], rows: dict[str, list], sink: Callable[[FrameFit], None] | None, keep: bool,
             bar) -> None:
    for ff in fits:
        if sink is not None:
            sink(ff)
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


def fit_video(model: AppearanceModel, frames: str | Path | VideoReader | Iterable[np.ndarray], *,
              fps: float | None = None, lost: str = "nan", smooth: bool = False, keep: bool = True,
              sink: Callable[[FrameFit], None] | None = None, progress: bool = False,
              require_face: bool = True, threads: int | None = None, **options) -> Track:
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
    if reader is not None:
        check_frame_size(model, reader.width, reader.height, str(reader.path))
    timestamps = reader.timestamps if reader is not None else None
    stats: dict = {}
    rows: dict[str, list] = {k: [] for k in ("frames", "time_s", "landmarks", "params", "values", "quality", "lost")}
    bar = Progress(reader.frame_count if reader is not None and reader.frame_count > 0 else None,
                   "tracking") if progress else None
    if threads is not None and threads >= 2:
        source = prefetch(source)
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
        raise FaceMapError(f"no face found in any of the {n} frames (OpenCV Haar detector, then the model's fit)",
                           name)
    n_pts, k = model.scheme.n_points, model.n_modes
    track = Track(
        frames=np.asarray(rows["frames"], dtype=np.int64),
        time_s=np.asarray(rows["time_s"], dtype=np.float64),
        landmarks=np.asarray(rows["landmarks"], dtype=np.float64).reshape(-1, n_pts, 2),
        params=np.asarray(rows["params"], dtype=np.float64).reshape(-1, k),
        values=np.asarray(rows["values"], dtype=np.float64).reshape(-1, len(ACTIONS)),
        quality=np.asarray(rows["quality"], dtype=np.float64),
        lost=np.asarray(rows["lost"], dtype=bool),
        fps=rate, frames_read=n, truncated=bool(reader.truncated) if reader is not None else False,
        detections=stats.get("detections", 0), lost_mode=lost)
    track.stats = stats  # type: ignore[attr-defined]
    return track


# ---------------------------------------------------------------------- streaming writers
class _RowFile:
    """A CSV written row by row to a hidden temporary file, renamed into place on ``commit``."""

    def __init__(self, path: str | Path, header: list[str]):
        self.path = check_writable(path)
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        self._fh = open(self.tmp, "w", newline="")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(header)

    def row(self, values: list) -> None:
        self._w.writerow(values)

    def commit(self) -> None:
        self._fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self._fh.close()
        if self.tmp.exists():
            self.tmp.unlink()


def _num(v: float, decimals: int) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.{decimals}f}"


class TrackWriter:
    """Sink for ``fit_video``: writes trajectories, landmarks and c as CSV rows as frames arrive.

    Memory stays constant. Files appear only on ``close()`` (atomically); ``abort()`` leaves none.
    ``params`` may be ``.csv`` (written as it goes) or ``.npz`` (c is spooled to a temporary
    float32 file on disk and packed on close).
    """

    def __init__(self, trajectories: str | Path, n_points: int, k: int, landmarks: str | Path | None = None,
                 params: str | Path | None = None):
        from ..io.landmarks import landmarks_header

        self.k = k
        self._files: list[_RowFile] = []
        self._traj = _RowFile(trajectories, ["frame", "time_s", *ACTIONS, "quality", "lost"])
        self._files.append(self._traj)
        self._lm = None
        if landmarks is not None:
            self._lm = _RowFile(landmarks, landmarks_header(n_points))
            self._files.append(self._lm)
        self._pc = None
        self._npz = None
        if params is not None:
            p = Path(params)
            if p.suffix.lower() == ".npz":
                self._npz = check_writable(p)
                self._spool_path = p.with_name(f".{p.name}.spool")
                self._spool = open(self._spool_path, "wb")
            else:
                self._pc = _RowFile(p, ["frame", "time_s", *[f"c_{i}" for i in range(k)], "lost"])
                self._files.append(self._pc)
        self.n = 0

    def __call__(self, ff: FrameFit) -> None:
        self._traj.row([ff.index, f"{ff.time_s:.6f}", *[_num(v, 5) for v in ff.values], f"{ff.quality:.4f}",
                        int(ff.lost)])
        if self._lm is not None:
            pts = ff.points
            self._lm.row([ff.index, *["" if not math.isfinite(v) else f"{v:.2f}" for v in np.r_[pts[:, 0], pts[:, 1]]]])
        if self._pc is not None:
            self._pc.row([ff.index, f"{ff.time_s:.6f}", *[_num(v, 6) for v in ff.c], int(ff.lost)])
        if self._npz is not None:
            self._spool.write(np.r_[float(ff.index), np.asarray(ff.c, dtype=np.float64)].tobytes())
        self.n += 1

    def close(self) -> None:
        for f in self._files:
            f.commit()
        if self._npz is not None:
            from ..io.files import atomic_path

            self._spool.close()
            rec = np.fromfile(self._spool_path, dtype=np.float64).reshape(-1, self.k + 1)
            with atomic_path(self._npz, suffix=".npz") as tmp, open(tmp, "wb") as fh:
                np.savez_compressed(fh, frames=rec[:, 0].astype(np.int64), c=rec[:, 1:].astype(np.float32))
            self._spool_path.unlink()

    def abort(self) -> None:
        for f in self._files:
            f.abort()
        if self._npz is not None:
            self._spool.close()
            if self._spool_path.exists():
                self._spool_path.unlink()


__all__ = ["FrameFit", "Track", "OneEuroFilter", "TrackWriter", "track_frames", "fit_video", "check_frame_size",
           "LOST_CHOICES"]
