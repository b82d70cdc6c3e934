"""How far a face moves from its neutral in a region, by its appearance: the region's shape and its texture.

A region (§3.1's R1-R4, or an extended action's: ``model.regions``) is its landmarks' aligned positions and the
shape-free texture inside its mask, as a model's training frames hold them (``model.build.TrainingData``). Over
a clip each is reduced to its leading principal components and whitened by the scatter of the clip's neutral
frames, so that a distance counts *times the neutral noise* for every person, camera and light. Two measures
come out: a frame's distance from the neutral mean in every direction (is the region at rest?) and its signed
distance along the direction in which a window's frames moved (how strongly does the frame show the window's
action?). The apex frames of a window are those that reach a share of its peak. docs/recording.md ("The apex and
the neutral frames") says why.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.linalg import solve_triangular
from scipy.ndimage import median_filter
from scipy.stats import chi2

if TYPE_CHECKING:
    from ..model.build import TrainingData

#: Principal components of a region's shape and of its texture kept over a clip.
SHAPE_DIMS, TEXTURE_DIMS = 6, 12
#: Pixels whose region-mask weight is at least this belong to the region's texture.
MASK_LEVEL = 0.5
#: Frames of the neutral reference a measure needs at least (fewer: the whole clip stands in for the scatter).
MIN_REFERENCE = 5
#: A window's apex frames reach this share of its peak movement.
APEX_SHARE = 0.5
#: Apex frames a window keeps at least (its most moved ones), however weakly it moves.
MIN_APEX = 3
#: A window whose region moves less than this many times its neutral noise barely moves: it is built
#: from its most moved frames, with a warning.
WEAK_MOVE = 8.0
#: A neutral frame lies within this many neutral standard deviations along every action's direction.
REST_MOVE = 3.0
#: A neutral frame's distance from the neutral mean, over all of a region's dimensions, is at most the
#: neutral frames' own distances' quantile of this probability (chi-square, scaled to their median).
REST_QUANTILE = 0.99
#: Seconds of the median filter on a movement before its apex is taken: longer than a blink, shorter than a
#: held prompt (as the protocol alignment's, ``motion.MEDIAN_S``), so a blink in a brow's window is no apex.
SMOOTH_S = 0.4


@dataclass(frozen=True)
class RegionSpace:
    """A region's appearance over a clip's frames (rows, in time order): ``y`` (R, K), the leading principal
    components of its shape and of its grey texture side by side."""

    name: str
    y: np.ndarray

    def measure(self, reference: np.ndarray) -> RegionMotion:
        """The appearance whitened by the ``reference`` frames' scatter (a mask over the rows)."""
        ref = np.asarray(reference, dtype=bool)
        if ref.sum() < MIN_REFERENCE:
            ref = np.ones(len(self.y), dtype=bool)
        y = self.y[ref]
        mu = y.mean(axis=0)
        k = y.shape[1]
        cov = np.cov(y.T).reshape(k, k) if len(y) > 1 else np.zeros((k, k))
        diag = np.diag(np.diag(cov))
        lam = float(np.clip(k / len(y), 0.1, 1.0))  # shrink towards the diagonal: few frames, many dimensions
        cov = (1 - lam) * cov + lam * diag
        floor = 1e-9 * max(float(np.trace(cov)) / k, 1e-300)
        cov = cov + floor * np.eye(k)
        g = np.linalg.cholesky(cov)
        z = solve_triangular(g, (self.y - mu).T, lower=True).T
        return RegionMotion(self.name, z, ref)


@dataclass(frozen=True)
class RegionMotion:
    """A region's appearance in units of its neutral noise: ``z`` (R, K), the reference frames at mean 0 and
    unit covariance."""

    name: str
    z: np.ndarray
    reference: np.ndarray

    def distance2(self) -> np.ndarray:
        """Each frame's squared distance from the neutral mean over every dimension (K on average at rest)."""
        return np.sum(self.z**2, axis=1)

    def at_rest(self, quantile: float = REST_QUANTILE) -> np.ndarray:
        """Frames whose distance from the neutral mean is within what the neutral frames themselves show."""
        d2 = self.distance2()
        k = self.z.shape[1]
        scale = float(np.median(d2[self.reference])) / chi2.ppf(0.5, k)
        return d2 <= chi2.ppf(quantile, k) * max(scale, 1e-12)

    def along(self, moved: np.ndarray) -> np.ndarray:
        """Each frame's signed distance, in neutral standard deviations, along the direction from the neutral
        mean to the mean of the ``moved`` frames (positive towards them)."""
        m = np.asarray(moved, dtype=bool)
        if not m.any():
            return np.zeros(len(self.z))
        u = self.z[m].mean(axis=0)
        n = float(np.linalg.norm(u))
        return self.z @ (u / n) if n > 0 else np.zeros(len(self.z))


@dataclass(frozen=True)
class Apex:
    """A window's apex frames in one region (a mask over the clip's rows), its peak movement in neutral
    standard deviations, and whether it barely moved (peak below ``WEAK_MOVE``)."""

    frames: np.ndarray
    peak: float
    movement: np.ndarray = field(repr=False)  # (R,) the smoothed movement along the window's direction

    @property
    def weak(self) -> bool:
        return not self.peak >= WEAK_MOVE

    @property
    def count(self) -> int:
        return int(self.frames.sum())


def _top_pcs(x: np.ndarray, k: int) -> np.ndarray:
    """Scores (R, <=k) of the rows of ``x`` on their first ``k`` principal axes (centred on their mean)."""
    xc = np.asarray(x, dtype=np.float64)
    xc = xc - xc.mean(axis=0)
    if xc.shape[1] <= xc.shape[0]:
        w, v = np.linalg.eigh(xc.T @ xc)
        axes = v[:, ::-1][:, :k]
        return xc @ axes
    w, v = np.linalg.eigh(xc @ xc.T)
    w, v = w[::-1][:k], v[:, ::-1][:, :k]
    return v * np.sqrt(np.maximum(w, 0.0))


def region_space(name: str, shapes: np.ndarray, textures: np.ndarray, channels: int, rows: np.ndarray,
                 points: Sequence[int], mask: np.ndarray, pixels: np.ndarray | None = None) -> RegionSpace:
    """The ``RegionSpace`` of the frames ``rows`` of aligned ``shapes`` (N, n, 2) and normalised shape-free
    ``textures`` (N, P * channels): the region's ``points`` and its pixels where ``mask`` (P,) is at least
    ``MASK_LEVEL``, their colour channels averaged. ``pixels`` (P, 2): the texture pixels' positions; each
    frame's best-fitting plane over the region's pixels is then taken out of its texture, so that a light that
    slowly changes its direction (a smooth shading across the region) is not taken for a movement."""
    r = np.asarray(rows, dtype=np.int64)
    s = np.asarray(shapes)[r][:, list(points), :].reshape(len(r), -1)
    px = np.flatnonzero(np.asarray(mask) >= MASK_LEVEL)
    tex = np.asarray(textures).reshape(len(textures), -1, channels)
    t = tex[r[:, None], px[None, :], :].mean(axis=2, dtype=np.float64)
    if pixels is not None and len(px) > 3:
        a = np.column_stack([np.ones(len(px)), np.asarray(pixels, dtype=np.float64)[px]])
        q, _ = np.linalg.qr(a)
        t = t - (t @ q) @ q.T
    blocks = [_top_pcs(s, min(SHAPE_DIMS, s.shape[1]))]
    if t.shape[1]:
        blocks.append(_top_pcs(t, min(TEXTURE_DIMS, t.shape[1])))
    return RegionSpace(name, np.concatenate(blocks, axis=1))


def clip_spaces(data: TrainingData, rows: np.ndarray, regions: dict[str, list[int]]) -> dict[str, RegionSpace]:
    """Each region's ``RegionSpace`` over the training frames ``rows`` of ``data`` (one clip, in time order)."""
    from ..model.regions import texture_masks

    masks = texture_masks(data.frame, data.scheme, regions=regions)
    pixels = np.column_stack([data.frame.pixel_cols, data.frame.pixel_rows])
    return {k: region_space(k, data.shapes, data.textures, data.channels, rows, idx, masks[k], pixels)
            for k, idx in regions.items()}


def smooth_rows(frames: np.ndarray, fps: float) -> int:
    """The median filter's length in rows of a clip whose training frames are ``frames`` (every n-th frame)."""
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 1.0
    return max(3, int(round(SMOOTH_S * fps / max(step, 1.0))) | 1)


def smoothed(x: np.ndarray, size: int = 3) -> np.ndarray:
    """``x`` median-filtered over ``size`` rows (odd)."""
    return median_filter(np.asarray(x, dtype=np.float64), size, mode="nearest") if len(x) >= size else x


def apex_in(motion: RegionMotion, window: np.ndarray, share: float = APEX_SHARE, smooth: int = 3) -> Apex:
    """The apex frames of ``window`` (a mask over the rows) in this region: the frames whose movement along
    the window's direction, from the neutral mean to its apex frames' mean, median-filtered over ``smooth``
    rows, reaches ``share`` of the window's peak; at least ``MIN_APEX`` of its most moved frames, however little
    it moves."""
    win = np.asarray(window, dtype=bool)
    if not win.any():
        return Apex(win.copy(), 0.0, np.zeros(len(win)))
    moved = win
    for _ in range(3):  # the direction of the whole window, then of its apex frames
        z = smoothed(motion.along(moved), smooth)
        peak = float(np.max(z[win]))
        apex = win & (z >= share * peak) if peak > 0 else np.zeros_like(win)
        if apex.sum() < min(MIN_APEX, win.sum()):
            top = np.flatnonzero(win)[np.argsort(-z[win])[:MIN_APEX]]
            apex = np.zeros_like(win)
            apex[top] = True
        if np.array_equal(apex, moved):
            break
        moved = apex
    return Apex(apex, max(peak, 0.0), z)


@dataclass
class ClipLabels:
    """One clip's labels (its own frame numbers) and what finding them showed: ``notes`` to print, one line
    each, and ``warnings`` (a window that barely moved, a neutral that could not be found)."""

    labels: dict[str, list[tuple[int, int]]]
    notes: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


__all__ = ["APEX_SHARE", "MIN_APEX", "MIN_REFERENCE", "REST_MOVE", "REST_QUANTILE", "WEAK_MOVE", "Apex",
           "ClipLabels", "RegionMotion", "RegionSpace", "apex_in", "clip_spaces", "region_space", "smooth_rows", "smoothed"]
