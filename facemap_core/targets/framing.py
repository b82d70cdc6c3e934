"""Framing a face for a render (§3.3's 3D head): the vertices its shape keys move, and a front view of them.

numpy only: the Blender add-on vendors this module (``blender_addon/scene.py`` places its camera with it).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

#: A vertex belongs to the face when some shape key moves it by more than this share of the mesh's size.
MOVED_SHARE = 1e-3
#: Fewer moved vertices than this: the keys say little about where the face is; the whole mesh is framed.
MIN_FACE_VERTICES = 12
#: The face is the nearest part of the moved vertices, this share of their depth.
FRONT_SHARE = 0.5
#: Room around the framed box, as a factor on its larger side (1.0: the box touches the frame's edges).
FACE_MARGIN = 1.1
WHOLE_MARGIN = 1.12


def moved_vertices(basis: np.ndarray, keys: Iterable[np.ndarray], share: float = MOVED_SHARE) -> np.ndarray:
    """(N,) mask of the vertices that any shape key (each (N, 3), absolute positions) moves away from ``basis``."""
    basis = np.asarray(basis, dtype=np.float64)
    size = float(np.ptp(basis, axis=0).max()) if len(basis) else 0.0
    moved = np.zeros(len(basis), dtype=bool)
    for k in keys:
        moved |= np.linalg.norm(np.asarray(k, dtype=np.float64) - basis, axis=1) > share * size
    return moved


def face_box(basis: np.ndarray, keys: Iterable[np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool]:
    """The box (lo, hi) to frame from the front (-Y): the front part (``FRONT_SHARE`` of the depth, from the
    nearest) of the vertices the shape keys move, which is the face (the keys also move the jaw's underside
    and the lids' inside, behind it); every vertex where they move fewer than ``MIN_FACE_VERTICES``. Returns
    (lo, hi, whether it is the face)."""
    basis = np.asarray(basis, dtype=np.float64)
    moved = moved_vertices(basis, keys)
    if moved.sum() < MIN_FACE_VERTICES:
        return basis.min(axis=0), basis.max(axis=0), False
    pts = basis[moved]
    near, far = pts[:, 1].min(), pts[:, 1].max()
    front = pts[pts[:, 1] <= near + FRONT_SHARE * (far - near)]
    return front.min(axis=0), front.max(axis=0), True


def front_view(lo: np.ndarray, hi: np.ndarray, half_fov: float, aspect: float = 1.0,
               margin: float = WHOLE_MARGIN) -> tuple[np.ndarray, float]:
    """A camera on the -Y side looking along +Y at the box (lo, hi), z up: its location and its distance to the
    box's front, so that the box's width (x) and height (z), times ``margin``, fit the view: ``half_fov`` is half
    the field of view across the frame's larger side (radians), ``aspect`` its width / height."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre = 0.5 * (lo + hi)
    width, height = hi[0] - lo[0], hi[2] - lo[2]
    # Blender fits the sensor to the frame's larger side: the field of view spans the width of a wide frame
    # and the height of a tall one
    size = max(width, height * aspect) if aspect >= 1.0 else max(height, width / max(aspect, 1e-6))
    dist = 0.5 * size * margin / math.tan(half_fov)
    location = np.array([centre[0], lo[1] - dist, centre[2]])
    return location, float(dist)


__all__ = ["FACE_MARGIN", "FRONT_SHARE", "MIN_FACE_VERTICES", "MOVED_SHARE", "WHOLE_MARGIN", "face_box", "front_view",
           "moved_vertices"]
