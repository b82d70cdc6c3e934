"""Propagation (§2): an annotation model tracked through a video from each keyframe, forwards and backwards,
with fresh starts after a poor fit and the lost-frame rule (rationale: docs/notes/annotation.md)."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..fit.detect import BoxCalibration, FaceDetector
from ..fit.search import FitResult, Fitter, get_fitter, pose_from_params, pose_params
from ..fit.tracking import DEFAULT_LOST_FACTOR, DEFAULT_LOST_RESIDUAL, DEFAULT_MAX_RESIDUAL, face_inside_image
from ..model.appearance import AppearanceModel
from ..model.schemes import Scheme, inter_ocular_distance
from ..model.shapes import Similarity
from ..progress import Progress
from .keyframes import FrameStore

#: Status codes of ``Annotation.status``.
KEYFRAME, TRACKED, LOST = 0, 1, 2
STATUS_NAMES = {KEYFRAME: "keyframe", TRACKED: "tracked", LOST: "lost"}
#: A run goes on from fits up to this residual (or ``lost_factor`` x its median, up to ``CONTINUE_MAX``).
CONTINUE_RESIDUAL = 0.3
CONTINUE_MAX = 0.6
#: Placements of the mean shape tried in a detected box: (vertical shift in box widths, zoom).
PLACEMENTS = ((0.0, 1.0), (-0.05, 1.0), (0.05, 1.0), (0.0, 0.9), (0.0, 1.1))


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
            starts.append((pose_from_params(last_q), key_p))
        starts.append((pose_from_params(key_q), key_p))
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
        key_q, key_p = pose_params(pose), p.copy()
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
                fit = fitter.fit(None, pose_from_params(prev_q + 0.5 * velocity), prev_p, pyramid=pyr)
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
                q = pose_params(fit.pose)
                velocity = (q - prev_q) if prev_q is not None and not recovered else np.zeros(4)
                prev_q, prev_p, last_good_q = q, fit.p, q
                recent.append(fit.residual)
            else:
                prev_q, velocity = None, np.zeros(4)
            if bar is not None:
                bar.update()
        return out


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
    """Track ``model`` through every frame from the keyframes, forwards and backwards (docs/notes/annotation.md).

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


__all__ = ["Propagation", "keyframe_calibration", "lost_threshold", "propagate", "KEYFRAME", "TRACKED", "LOST",
           "STATUS_NAMES"]
