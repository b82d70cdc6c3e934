"""How far each face region is from its rest, frame by frame, from landmarks alone.

Each frame is similarity-aligned (§2) onto a reference shape, with weights that shrink for points far from
it (iteratively reweighted, so a dropped jaw or raised brows do not drag the alignment), in inter-ocular units.
The face is cut into *channels*: sets of stored points that belong to the same regions of the scheme among
those an action set uses (a scheme's derived points are left out: they follow the eyes). A channel's signal is
its points' mean distance from the channel's rest shape, median-filtered over a fraction of a second so a
blink or a detector jump does not count as a held movement. docs/recording.md says why.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from ..actions import ActionSet
from ..errors import FaceMapError
from ..model.regions import resolve_action_regions
from ..model.schemes import Scheme

#: A point this far from the reference (inter-ocular distances) has half the weight in the alignment.
ROBUST_SCALE = 0.05
#: Reweighting rounds of the alignment.
ROBUST_ROUNDS = 4
#: Width (seconds) of the median filter on each signal: longer than a blink, shorter than a held prompt.
MEDIAN_S = 0.4
#: A channel needs this many points.
MIN_CHANNEL_POINTS = 2


@dataclass(frozen=True)
class Channel:
    """Stored points that share their regions: ``regions`` (region keys of the action set) move them."""

    name: str
    points: tuple[int, ...]
    regions: frozenset[str]


def channels_for(scheme: Scheme, action_set: ActionSet, actions: Iterable[str]) -> list[Channel]:
    """The channels of the regions that ``actions`` (names in ``action_set``) move, in the scheme's point order.

    Points are grouped by the set of those regions containing them; each group is named after its smallest
    region (``mouth`` for the lips and chin, which are in both the mouth and the lower face).
    """
    used = ActionSet(tuple(action_set.get(a) for a in dict.fromkeys(actions)))
    if not len(used):
        raise FaceMapError("no actions to align: the protocol prompts none")
    regions = resolve_action_regions(used, scheme)
    sizes = {k: len(v) for k, v in regions.items()}
    groups: dict[frozenset[str], list[int]] = {}
    for i in range(scheme.n_points):
        sig = frozenset(k for k, idx in regions.items() if i in idx)
        if sig:
            groups.setdefault(sig, []).append(i)
    out: list[Channel] = []
    names: dict[str, int] = {}
    for sig, pts in groups.items():
        if len(pts) < MIN_CHANNEL_POINTS:
            continue
        order = sorted(sig, key=lambda k: (sizes[k], k))
        names[order[0]] = names.get(order[0], 0) + 1
        out.append(Channel(order[0], tuple(pts), sig))
    return [c if names[c.name] == 1 else Channel("+".join(sorted(c.regions, key=lambda k: (sizes[k], k))),
                                                 c.points, c.regions) for c in out]


def _complex(points: np.ndarray, scheme: Scheme) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[1] < scheme.n_points:
        raise FaceMapError(f"landmarks must be (frames, {scheme.n_points}, 2) for scheme {scheme.name}, "
                           f"got {p.shape}")
    p = p[:, :scheme.n_points]
    return p[..., 0] + 1j * p[..., 1]


def _cmedian(z: np.ndarray, axis: int = 0) -> np.ndarray:
    return np.median(z.real, axis=axis) + 1j * np.median(z.imag, axis=axis)


def _fit(z: np.ndarray, ref: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Each row of ``z`` (F, n) by the weighted least-squares similarity onto ``ref`` (n,)."""
    ws = w.sum(axis=1, keepdims=True)
    mz = (w * z).sum(axis=1, keepdims=True) / ws
    mr = (w * ref).sum(axis=1, keepdims=True) / ws
    zc = z - mz
    a = (w * np.conj(zc) * (ref - mr)).sum(axis=1, keepdims=True) / np.maximum(
        (w * np.abs(zc) ** 2).sum(axis=1, keepdims=True), 1e-18)
    return a * zc + mr


def aligned_shapes(points: np.ndarray, scheme: Scheme) -> tuple[np.ndarray, np.ndarray]:
    """(shapes, valid): every frame's stored points as complex numbers, robustly similarity-aligned onto the
    frames' median shape, inter-ocular distance 1 and eye line level; ``valid`` marks frames with every point."""
    z = _complex(points, scheme)
    valid = np.isfinite(z).all(axis=1)
    if valid.sum() < 2:
        raise FaceMapError("fewer than 2 frames have landmarks: nothing to align")
    a, b = scheme.inter_ocular
    zv = z[valid]
    eye = zv[:, b] - zv[:, a]
    if np.any(np.abs(eye) < 1e-9):
        raise FaceMapError("a frame has both inter-ocular points at one place")
    zv = (zv - zv.mean(axis=1, keepdims=True)) * (np.conj(eye) / np.abs(eye) ** 2)[:, None]
    ref = _cmedian(zv)
    w = np.ones(zv.shape)
    for _ in range(ROBUST_ROUNDS):
        al = _fit(zv, ref, w)
        w = 1.0 / (1.0 + (np.abs(al - ref) / ROBUST_SCALE) ** 2)
    out = np.full(z.shape, np.nan + 0j)
    out[valid] = al
    return out, valid


def channel_signals(shapes: np.ndarray, valid: np.ndarray, channels: list[Channel], fps: float,
                    at_rest: Mapping[str, np.ndarray] | None = None) -> np.ndarray:
    """(C, F) each channel's mean point distance from its rest (inter-ocular units), median-filtered in time.

    The rest is the median shape of the frames ``at_rest[name]`` marks, else of every frame (a protocol keeps
    each region at rest most of the time). Frames without landmarks are bridged for the filter; the caller
    masks them (``valid``).
    """
    n = shapes.shape[0]
    width = max(1, int(round(MEDIAN_S * fps)) | 1)
    out = np.zeros((len(channels), n))
    idx = np.flatnonzero(valid)
    for c, ch in enumerate(channels):
        x = shapes[:, list(ch.points)]
        if at_rest is not None and ch.name in at_rest and (at_rest[ch.name] & valid).sum() >= 3:
            rest = _cmedian(x[at_rest[ch.name] & valid])
        else:
            rest = _cmedian(x[valid])
        d = np.abs(x[valid] - rest).mean(axis=1)
        full = np.interp(np.arange(n), idx, d)
        out[c] = median_filter(full, size=width, mode="nearest")
    return out
