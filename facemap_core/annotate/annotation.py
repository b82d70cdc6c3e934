"""Semi-automatic annotation (§2): landmarks on a few keyframes -> landmarks on every frame, in rounds of a
grey-level model built from the keyframes, then from the well-tracked frames (rationale: docs/notes/annotation.md)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FaceMapError
from ..fit.detect import FaceDetector
from ..fit.tracking import DEFAULT_LOST_RESIDUAL, DEFAULT_MAX_RESIDUAL
from ..io.landmark_set import LandmarkSet, check_in_image
from ..model.build import build_model, resolve_scheme
from ..model.schemes import Scheme
from .keyframes import AUGMENT_PER_KEYFRAME, TEXTURE_WIDTH, FrameStore, read_keyframes, training_data
from .propagate import KEYFRAME, LOST, TRACKED, Propagation, keyframe_calibration, propagate

#: Default number of model-building and tracking rounds.
DEFAULT_ROUNDS = 2
#: Good frames for a later round: residual at most this times the median tracked residual.
GOOD_RESIDUAL_FACTOR = 1.5
#: At most this many tracked frames (plus the keyframes) build a later round's model.
MAX_MODEL_FRAMES = 200
#: Frames whose forward and backward fits agree within this (IODs), with a residual at most
#: ``AGREED_MAX_RESIDUAL``, count as good for the next round even when their texture is new to the model.
AGREEMENT = 0.02
AGREED_MAX_RESIDUAL = DEFAULT_LOST_RESIDUAL

#: Fraction of variance the annotation models keep: round 1 (keyframes and augmented shapes), later rounds.
FIRST_ROUND_VARIANCE = 0.99
LATER_ROUND_VARIANCE = 0.98
#: Texture modes of the annotation models at most (more only slows the fitter down, for no accuracy).
MAX_TEXTURE_MODES = 30
#: A tracked frame is flagged for review when its residual is over this times the median tracked residual.
FLAG_FACTOR = 8.0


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


def annotate_video(video: str | Path, keyframes: str | Path | LandmarkSet, scheme: str | Scheme | None = None,
                   rounds: int = DEFAULT_ROUNDS, augment: int | None = None, texture_width: int = TEXTURE_WIDTH,
                   max_model_frames: int = MAX_MODEL_FRAMES, seed: int = 0, progress: bool = False,
                   log: Callable[[str], object] | None = None, store: FrameStore | None = None,
                   deinterlace: bool = False, **tracking_options: Any) -> Annotation:
    """Propagate keyframe landmarks through every frame of ``video`` (docs/notes/annotation.md).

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


__all__ = ["Annotation", "RoundStats", "annotate_video", "DEFAULT_ROUNDS"]
