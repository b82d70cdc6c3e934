"""Drawing primitives for the synthetic actor's textures, and its fast warp.

Anti-aliased masks, soft blobs, splines and skin-tinted shading on float32 BGR
images (coordinates in output pixels), and the piecewise-affine warp of §2
with one affine map per triangle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np
from numpy.typing import ArrayLike
from scipy.interpolate import CubicSpline

from ..model.warp import rasterize_triangles

__all__ = ["SUB", "bezier", "blend", "blob", "fast_warp", "line_mask", "poly_mask", "shade", "smooth_noise",
           "spline", "stroke_polygon"]

_SHIFT = 4
SUB = 1 << _SHIFT


def _ipts(pts: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(pts, dtype=np.float64) * SUB).astype(np.int32).reshape(-1, 1, 2)


def poly_mask(hw: tuple[int, int], polys: Sequence[np.ndarray]) -> np.ndarray:
    m = np.zeros(hw, np.uint8)
    cv2.fillPoly(m, [_ipts(p) for p in polys], 255, cv2.LINE_AA, shift=_SHIFT)
    return m.astype(np.float32) / 255.0


def line_mask(hw: tuple[int, int], curves: Sequence[np.ndarray], thickness: float, blur: float) -> np.ndarray:
    m = np.zeros(hw, np.uint8)
    t = max(1, int(round(thickness)))
    cv2.polylines(m, [_ipts(c) for c in curves], False, 255, t, cv2.LINE_AA, shift=_SHIFT)
    out = m.astype(np.float32) / 255.0
    if blur > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur)
        peak = float(out.max())
        if peak > 1e-6:
            out *= 1.0 / peak  # keep the drawn strength: thin blurred lines would lose half of it
    return out


def blob(hw: tuple[int, int], centre: Sequence[float], sx: float, sy: float, angle: float = 0.0) -> np.ndarray:
    h, w = hw
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = x - centre[0], y - centre[1]
    u = (c * dx + s * dy) / sx
    v = (-s * dx + c * dy) / sy
    return np.exp(-0.5 * (u * u + v * v)).astype(np.float32)


def blend(img: np.ndarray, mask: np.ndarray, colour: Sequence[float] | np.ndarray, alpha: float = 1.0) -> None:
    m = (mask * alpha)[..., None]
    img += m * (np.asarray(colour, np.float32).reshape(1, 1, -1) - img)


def shade(img: np.ndarray, mask: np.ndarray, amount: float, tint: np.ndarray) -> None:
    """Add ``amount`` grey levels (negative = darker) weighted by ``mask``, tinted like the skin."""
    img += (mask * amount)[..., None] * tint.reshape(1, 1, 3)


def smooth_noise(rng: np.random.Generator, hw: tuple[int, int], sigma: float) -> np.ndarray:
    n = rng.standard_normal(hw).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma)
    return n / max(float(n.std()), 1e-6)


def spline(pts: np.ndarray, n: int = 32, closed: bool = False) -> np.ndarray:
    p = np.asarray(pts, dtype=np.float64)
    if closed:
        p = np.concatenate([p, p[:1]])
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(np.maximum(seg, 1e-6))])
    cs = CubicSpline(t, p, bc_type="periodic" if closed else "natural")
    return cs(np.linspace(0, t[-1], n))


def bezier(p0: ArrayLike, p1: ArrayLike, p2: ArrayLike, n: int = 20) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    a, b, c = np.asarray(p0, float), np.asarray(p1, float), np.asarray(p2, float)
    return (1 - t) ** 2 * a + 2 * (1 - t) * t * b + t ** 2 * c


def stroke_polygon(centre: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Polygon around a curve with the given full widths along it."""
    d = np.gradient(centre, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    top = centre + nrm * widths[:, None] / 2
    bot = centre - nrm * widths[:, None] / 2
    return np.concatenate([top, bot[::-1]])


def fast_warp(src_image: np.ndarray, src_points: np.ndarray, dst_points: np.ndarray, triangles: np.ndarray,
          size: tuple[int, int], grid: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Piecewise-affine warp, as ``warp.warp_triangles`` but with one affine map per triangle.

    Same mapping (each output pixel goes back through its destination triangle's
    affine map), several times faster than per-pixel barycentric coordinates.
    """
    src = np.asarray(src_points, np.float64)
    dst = np.asarray(dst_points, np.float64)
    d0, s0 = dst[triangles[:, 0]], src[triangles[:, 0]]
    de = np.stack([dst[triangles[:, 1]] - d0, dst[triangles[:, 2]] - d0], axis=2)  # (T, 2, 2) edge columns
    se = np.stack([src[triangles[:, 1]] - s0, src[triangles[:, 2]] - s0], axis=2)
    det = de[:, 0, 0] * de[:, 1, 1] - de[:, 0, 1] * de[:, 1, 0]
    det = np.where(np.abs(det) < 1e-12, 1e-12, det)
    inv = np.stack([np.stack([de[:, 1, 1], -de[:, 0, 1]], axis=1),
                    np.stack([-de[:, 1, 0], de[:, 0, 0]], axis=1)], axis=1) / det[:, None, None]
    a = se @ inv  # (T, 2, 2): source = a @ (p - d0) + s0
    b = s0 - np.einsum("tij,tj->ti", a, d0)
    coeff = np.zeros((len(triangles) + 1, 6), np.float32)
    coeff[:-1] = np.stack([a[:, 0, 0], a[:, 1, 0], a[:, 0, 1], a[:, 1, 1], b[:, 0], b[:, 1]], axis=1)
    coeff[-1, [4, 5]] = -1.0  # pixels outside every triangle sample outside the source
    index = rasterize_triangles(dst, triangles, size)
    c = coeff[index]  # (h, w, 6); index -1 picks the last row
    xx, yy = grid
    map_x = c[..., 0] * xx + c[..., 2] * yy + c[..., 4]
    map_y = c[..., 1] * xx + c[..., 3] * yy + c[..., 5]
    return cv2.remap(src_image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)

