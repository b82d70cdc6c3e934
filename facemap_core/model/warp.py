"""Piecewise-affine warps between a shape-free reference frame and images (§2).

The reference frame is the mean shape, scaled into a small image. Its Delaunay
triangulation is fixed; for every reference pixel we precompute the triangle it
lies in and its barycentric coordinates. Warping an image with landmarks ``x``
to the reference frame is then one sparse product (pixel coordinates as a
linear function of the landmarks: ``PixelMap``, three weights a pixel) and one
``cv2.remap``. scipy is imported only to triangulate a new model (not to load one).
"""

from __future__ import annotations

import cv2
import numpy as np

#: Hull slivers with a corner below this many degrees are dropped (they stall warp updates).
MIN_ANGLE_DEG = 1.0


def _min_angles(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Smallest corner angle (degrees) of each triangle."""
    v = p[tri]  # (T, 3, 2)
    out = np.full(len(tri), 180.0)
    for k in range(3):
        a, b, c = v[:, k], v[:, (k + 1) % 3], v[:, (k + 2) % 3]
        u, w = b - a, c - a
        cos = np.sum(u * w, axis=1) / np.maximum(np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1), 1e-12)
        out = np.minimum(out, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
    return out


def triangulate(points: np.ndarray, min_angle: float = MIN_ANGLE_DEG) -> np.ndarray:
    """Delaunay triangles (T, 3) of ``points`` (n, 2), without degenerate slivers.

    Delaunay triangulation of a face's outline leaves needle-thin triangles on
    the convex hull (e.g. along the jaw). A triangle with a corner under
    ``min_angle`` degrees is dropped, thinnest first, as long as each of its
    points still belongs to another triangle.
    """
    from scipy.spatial import Delaunay  # only when a model is built: loading and fitting need no scipy

    p = np.asarray(points, dtype=np.float64)
    tri = Delaunay(p).simplices.astype(np.int32)
    angles = _min_angles(p, tri)
    keep = np.ones(len(tri), dtype=bool)
    uses = np.bincount(tri.ravel(), minlength=len(p))
    for t in np.argsort(angles):
        if angles[t] >= min_angle:
            break
        if np.all(uses[tri[t]] > 1):
            keep[t] = False
            uses[tri[t]] -= 1
    return tri[keep]


def rasterize_triangles(points: np.ndarray, triangles: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Triangle index per pixel of a (h, w) image, -1 outside all triangles.

    Edges are drawn as well as interiors, so neighbouring triangles leave no gaps.
    """
    width, height = size
    index = np.full((height, width), -1, dtype=np.int32)
    pts = np.round(np.asarray(points) * 16).astype(np.int32)  # 4 bits of sub-pixel precision
    for t, tri in enumerate(triangles):
        poly = pts[tri].reshape(-1, 1, 2)
        cv2.fillConvexPoly(index, poly, int(t), lineType=cv2.LINE_8, shift=4)
        cv2.polylines(index, [poly], True, int(t), thickness=1, lineType=cv2.LINE_8, shift=4)
    return index


def barycentric(points: np.ndarray, triangles: np.ndarray, tri_index: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Barycentric coordinates (P, 3) of ``pixels`` (P, 2) in their triangles ``tri_index`` (P,)."""
    p = np.asarray(points, dtype=np.float64)
    verts = p[triangles[tri_index]]  # (P, 3, 2)
    a, b, c = verts[:, 0], verts[:, 1], verts[:, 2]
    v0, v1, v2 = b - a, c - a, pixels - a
    den = v0[:, 0] * v1[:, 1] - v1[:, 0] * v0[:, 1]
    den = np.where(np.abs(den) < 1e-12, 1e-12, den)
    beta = (v2[:, 0] * v1[:, 1] - v1[:, 0] * v2[:, 1]) / den
    gamma = (v0[:, 0] * v2[:, 1] - v2[:, 0] * v0[:, 1]) / den
    return np.stack([1.0 - beta - gamma, beta, gamma], axis=1)


class PixelMap:
    """Sparse (P, n) matrix with three entries a row (a pixel's barycentric weights on its triangle's vertices).

    ``pm @ x`` for an (n, ...) array is ``sum_k weights[:, k] * x[index[:, k]]``; ``pm[rows]`` keeps those rows.
    """

    def __init__(self, index: np.ndarray, weights: np.ndarray, n: int):
        self.index = np.ascontiguousarray(index, dtype=np.intp)  # (P, 3) vertex of each weight
        self.weights = np.ascontiguousarray(weights, dtype=np.float64)  # (P, 3)
        self._flat = self.index.reshape(-1)
        self.shape = (len(self.index), int(n))

    def __matmul__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if x.shape[0] != self.shape[1]:
            raise ValueError(f"PixelMap of shape {self.shape} times an array of {x.shape[0]} rows")
        gathered = np.take(x, self._flat, axis=0).reshape(self.shape[0], 3, *x.shape[1:])
        return np.einsum("pk,pk...->p...", self.weights, gathered)

    def __getitem__(self, rows: np.ndarray | slice) -> PixelMap:
        return PixelMap(self.index[rows], self.weights[rows], self.shape[1])

    def toarray(self) -> np.ndarray:
        """The dense (P, n) matrix."""
        out = np.zeros(self.shape)
        np.add.at(out, (np.repeat(np.arange(self.shape[0]), 3), self.index.reshape(-1)), self.weights.reshape(-1))
        return out


class ReferenceFrame:
    """The shape-free frame: mean shape in pixel units, its triangles and pixel maps.

    Attributes
    ----------
    points : (n, 2) landmark positions of the mean shape in this frame's pixels.
    triangles : (T, 3) vertex indices.
    size : (width, height).
    mask : (h, w) bool, pixels covered by the triangulation.
    pixel_rows, pixel_cols : (P,) coordinates of the covered pixels (texture order).
    pixel_map : ``PixelMap`` (P, n): pixel position = pixel_map @ landmark coordinate.
    """

    #: (scale, the shape's lower corner, margin in pixels): shape coordinates to this frame's pixels
    #: (set by ``from_shape``, or read from a model file)
    shape_to_frame: tuple[float, np.ndarray, float]

    def __init__(self, points: np.ndarray, triangles: np.ndarray, size: tuple[int, int]):
        self.points = np.asarray(points, dtype=np.float64)
        self.triangles = np.asarray(triangles, dtype=np.int32)
        self.size = (int(size[0]), int(size[1]))
        index = rasterize_triangles(self.points, self.triangles, self.size)
        self.mask = index >= 0
        self.pixel_rows, self.pixel_cols = np.nonzero(self.mask)
        self.pixel_triangle = index[self.pixel_rows, self.pixel_cols]
        pixels = np.stack([self.pixel_cols, self.pixel_rows], axis=1).astype(np.float64)
        bary = barycentric(self.points, self.triangles, self.pixel_triangle, pixels)
        self.pixel_map = PixelMap(self.triangles[self.pixel_triangle], bary, len(self.points))

    @classmethod
    def from_shape(cls, shape: np.ndarray, width: int, margin: float = 0.05, triangles: np.ndarray | None = None) -> ReferenceFrame:
        """Scale a (centred) mean shape so that it spans ``width`` pixels with a margin."""
        shape = np.asarray(shape, dtype=np.float64)
        lo, hi = shape.min(axis=0), shape.max(axis=0)
        extent = hi - lo
        scale = width * (1 - 2 * margin) / extent[0]
        height = int(np.ceil(extent[1] * scale + 2 * margin * width))
        points = (shape - lo) * scale + margin * width
        tri = triangulate(points) if triangles is None else triangles
        frame = cls(points, tri, (width, height))
        frame.shape_to_frame = (scale, lo.copy(), margin * width)
        return frame

    @property
    def n_pixels(self) -> int:
        return len(self.pixel_rows)

    def sample_coordinates(self, image_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates (map_x, map_y), each (1, P) float32, of every reference pixel."""
        coords = self.pixel_map @ np.asarray(image_points, dtype=np.float64)
        return (coords[:, 0].astype(np.float32).reshape(1, -1), coords[:, 1].astype(np.float32).reshape(1, -1))

    def sample(self, image: np.ndarray, image_points: np.ndarray) -> np.ndarray:
        """Shape-free texture (P,) or (P, c) of ``image`` whose landmarks are ``image_points``."""
        map_x, map_y = self.sample_coordinates(image_points)
        out = cv2.remap(image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(self.n_pixels, -1).squeeze(-1) if out.ndim == 2 or out.shape[-1] == 1 else out.reshape(self.n_pixels, -1)

    def to_image(self, texture: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Place a texture vector (P,) or (P, c) back into a (h, w[, c]) image."""
        w, h = self.size
        texture = np.asarray(texture)
        shape = (h, w) if texture.ndim == 1 else (h, w, texture.shape[1])
        img = np.full(shape, fill, dtype=texture.dtype)
        img[self.pixel_rows, self.pixel_cols] = texture
        return img

    def render(self, texture_image: np.ndarray, image_points: np.ndarray, out_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Warp a reference-frame image onto landmarks ``image_points`` in an image of ``out_size``.

        Returns the warped image and a float mask (1 inside the face, 0 outside).
        """
        return warp_triangles(texture_image, self.points, image_points, self.triangles, out_size)


def warp_triangles(src_image: np.ndarray, src_points: np.ndarray, dst_points: np.ndarray, triangles: np.ndarray,
                   out_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-affine warp of ``src_image`` so that ``src_points`` land on ``dst_points``.

    Every output pixel inside the destination triangulation is mapped back into
    the source through its triangle's affine map (continuous across edges, so
    there is no tearing). Returns (image, mask) with mask in {0, 1} as float32.
    """
    width, height = out_size
    dst = np.asarray(dst_points, dtype=np.float64)
    src = np.asarray(src_points, dtype=np.float64)
    index = rasterize_triangles(dst, triangles, out_size)
    rows, cols = np.nonzero(index >= 0)
    tri_idx = index[rows, cols]
    pixels = np.stack([cols, rows], axis=1).astype(np.float64)
    bary = barycentric(dst, triangles, tri_idx, pixels)
    src_xy = np.einsum("pk,pkd->pd", bary, src[triangles[tri_idx]])
    map_x = np.full((height, width), -1.0, dtype=np.float32)
    map_y = np.full((height, width), -1.0, dtype=np.float32)
    map_x[rows, cols] = src_xy[:, 0]
    map_y[rows, cols] = src_xy[:, 1]
    out = cv2.remap(src_image, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    mask = np.zeros((height, width), dtype=np.float32)
    mask[rows, cols] = 1.0
    return out, mask
