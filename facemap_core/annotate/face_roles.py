"""The landmark points the label proposals measure (§2's labelled frames, Table 1's actions), by role: a scheme's
``roles`` (``model.schemes.ROLES``) resolved once, so the measures name the mouth corners or the lids and never a
point number; and the similarity alignment on the rigid points.

A scheme that names no roles at all, with 68 or more points, is read with ``ibug68``'s roles: its first 68 points
are taken to be in iBUG 68 order, as the built-in schemes' are (docs/notes/annotation.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import FaceMapError
from ..model.schemes import Scheme, load_scheme

Pairs = tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class FaceRoles:
    """Stored point indices of each role the measures use (``model.schemes.ROLES`` says what each is)."""

    scheme: str
    n_points: int  # points a frame needs: one past the largest index used
    inter_ocular: tuple[int, int]
    rigid: tuple[int, ...]
    right_brow: tuple[int, ...]
    left_brow: tuple[int, ...]
    inner_brow: tuple[int, ...]
    outer_brow: tuple[int, ...]
    brow_inner_ends: tuple[int, int]
    right_eye_corners: tuple[int, int]
    left_eye_corners: tuple[int, int]
    right_lids: Pairs
    left_lids: Pairs
    nose_bottom: tuple[int, ...]
    nostril_wings: tuple[int, ...]
    mouth_corners: tuple[int, int]
    mouth_centre: tuple[int, ...]
    upper_lip_top: tuple[int, ...]
    lower_lip: tuple[int, ...]
    inner_lip_middle: tuple[int, int]
    inner_lips: Pairs

    @property
    def eye_corners(self) -> tuple[int, ...]:
        """Both eyes' corners, right eye first."""
        return self.right_eye_corners + self.left_eye_corners


#: The roles ``FaceRoles`` holds, in its field order.
ROLE_NAMES: tuple[str, ...] = tuple(f for f in FaceRoles.__dataclass_fields__
                                    if f not in ("scheme", "n_points", "inter_ocular"))


def _scheme(scheme: Scheme | str | None, n_points: int) -> Scheme:
    if isinstance(scheme, Scheme):
        return scheme
    if scheme is None:
        scheme = "ibug68" if n_points < 77 else "facemap77"
    return load_scheme(scheme)


def face_roles(scheme: Scheme | str | FaceRoles | None, n_points: int = 68) -> FaceRoles:
    """The roles of ``scheme`` (a Scheme, a built-in name or a scheme file; None: ``ibug68`` for fewer than 77
    points, else ``facemap77``); a FaceMapError naming the role a scheme lacks."""
    if isinstance(scheme, FaceRoles):
        return scheme
    sch = _scheme(scheme, n_points)
    source = sch
    if not sch.roles:
        if sch.n_points < 68:
            raise FaceMapError(f"landmark scheme {sch.name!r} names no landmark roles (the mouth corners, the "
                               "lids, ...): the label proposals need its \"roles\"")
        source = load_scheme("ibug68")
    got = {name: source.role(name) for name in ROLE_NAMES}
    used = [i for v in got.values() for x in v for i in (x if isinstance(x, tuple) else (x,))]
    used += list(sch.inter_ocular)
    return FaceRoles(scheme=sch.name, n_points=max(used) + 1, inter_ocular=sch.inter_ocular, **got)


def check_points(points: np.ndarray, roles: FaceRoles | None = None) -> np.ndarray:
    """(F, n, 2) landmarks as float64, with at least the points ``roles`` use (68 without ``roles``); a
    ValueError otherwise."""
    p = np.asarray(points, dtype=np.float64)
    need = 68 if roles is None else roles.n_points
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[1] < need:
        raise ValueError(f"points must be (F, {need} or more, 2), got {p.shape}")
    return p


def similarity_align(points: np.ndarray, target: np.ndarray, use: Sequence[int]) -> np.ndarray:
    """Each frame of ``points`` (F, n, 2) moved by the similarity transform that best maps its
    ``use`` points onto ``target``'s (n, 2) (least squares). NaN frames stay NaN."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    idx = list(use)
    z = p[:, idx, 0] + 1j * p[:, idx, 1]
    w = t[idx, 0] + 1j * t[idx, 1]
    zc = z - z.mean(axis=1, keepdims=True)
    wc = w - w.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.sum(np.conj(zc) * wc[None], axis=1) / np.sum(np.abs(zc) ** 2, axis=1)
    b = w.mean() - a * z.mean(axis=1)
    full = p[..., 0] + 1j * p[..., 1]
    out = a[:, None] * full + b[:, None]
    return np.stack([out.real, out.imag], axis=-1)


def pair_gap(points: np.ndarray, pairs: Pairs) -> np.ndarray:
    """(F,) mean distance between the points of each pair, in the points' units."""
    p = np.asarray(points, dtype=np.float64)
    a, b = [i for i, _ in pairs], [j for _, j in pairs]
    return np.linalg.norm(p[:, a] - p[:, b], axis=2).mean(axis=1)


def inter_ocular(points: np.ndarray, roles: FaceRoles) -> np.ndarray:
    """(F,) each frame's inter-ocular distance (the scheme's ``inter_ocular`` points), in pixels."""
    a, b = roles.inter_ocular
    return np.linalg.norm(np.asarray(points, dtype=np.float64)[:, b] - np.asarray(points)[:, a], axis=1)


__all__ = ["ROLE_NAMES", "FaceRoles", "check_points", "face_roles", "inter_ocular", "pair_gap", "similarity_align"]
