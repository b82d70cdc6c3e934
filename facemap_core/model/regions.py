"""Face regions R1-R4 and the artificial training set of §3.1 (Figs. 4 and 5).

For region j, training sample i gives:

* an artificial shape-free image  r_i^G = m_j * g_i + (1 - m_j) * g_mean, where
  m_j is the region's mask in the reference frame, its boundary ramped by an
  averaging (box) filter so the join is linearly blended;
* an artificial shape  r_i^X = x_mean + M_j (x_i - x_mean), the offsets of the
  region's points added to the mean shape.

Because the textures are already shape-free (warped to the mean shape), the
"piecewise-affine warp of a region over the mean image" is the masked blend.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..actions import REGIONS
from .schemes import Scheme
from .warp import ReferenceFrame

#: Region mask growth, as a fraction of the reference width (brow hair lies below the brow points).
DEFAULT_DILATE = 0.04
#: Width of the averaging filter that blends region boundaries, as a fraction of the reference width.
DEFAULT_BLEND = 0.08


def point_masks(scheme: Scheme) -> dict[str, np.ndarray]:
    """Per region, a float (n,) vector: 1 for the region's points, 0 elsewhere."""
    n = scheme.n_model_points
    out = {}
    for r in REGIONS:
        m = np.zeros(n)
        m[scheme.regions[r]] = 1.0
        out[r] = m
    return out


def texture_masks(frame: ReferenceFrame, scheme: Scheme, dilate: float = DEFAULT_DILATE,
                  blend: float = DEFAULT_BLEND) -> dict[str, np.ndarray]:
    """Per region, a soft mask (P,) over the reference pixels, in [0, 1].

    A region covers the mean-shape triangles whose three vertices all belong to
    it, grown by ``dilate`` and ramped over ``blend`` (fractions of the width).
    """
    w, h = frame.size
    out = {}
    for r in REGIONS:
        members = np.zeros(scheme.n_model_points, dtype=bool)
        members[scheme.regions[r]] = True
        tris = frame.triangles[members[frame.triangles].all(axis=1)]
        img = np.zeros((h, w), dtype=np.uint8)
        pts = np.round(frame.points * 16).astype(np.int32)
        for t in tris:
            cv2.fillConvexPoly(img, pts[t].reshape(-1, 1, 2), 255, lineType=cv2.LINE_8, shift=4)
        rad = max(1, int(round(dilate * w)))
        img = cv2.dilate(img, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * rad + 1, 2 * rad + 1)))
        k = max(3, int(round(blend * w)) | 1)
        soft = cv2.blur(img.astype(np.float32) / 255.0, (k, k), borderType=cv2.BORDER_REPLICATE)
        out[r] = soft[frame.pixel_rows, frame.pixel_cols].astype(np.float32)
    return out


def expand_mask(mask: np.ndarray, channels: int) -> np.ndarray:
    """A per-pixel mask (P,) repeated for a texture vector laid out (P, channels) row-major."""
    return np.repeat(mask, channels) if channels > 1 else mask


def region_sample(shape: np.ndarray, texture: np.ndarray, mean_shape: np.ndarray, mean_texture: np.ndarray,
                  point_mask: np.ndarray, texture_mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One artificial (shape, texture) for one region; works on single samples or stacks."""
    art_shape = mean_shape + point_mask[:, None] * (shape - mean_shape)
    art_texture = mean_texture + texture_mask * (texture - mean_texture)
    return art_shape, art_texture


def artificial_training_set(shapes: np.ndarray, textures: np.ndarray, mean_shape: np.ndarray,
                            mean_texture: np.ndarray, p_masks: dict[str, np.ndarray],
                            t_masks: dict[str, np.ndarray], channels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 4N artificial samples of §3.1: (shapes (4N, n, 2), textures (4N, D) float32, region index (4N,))."""
    n = len(shapes)
    out_s = np.empty((len(REGIONS) * n, *shapes.shape[1:]), dtype=np.float64)
    out_t = np.empty((len(REGIONS) * n, textures.shape[1]), dtype=np.float32)
    region_of = np.repeat(np.arange(len(REGIONS)), n)
    mt = mean_texture.astype(np.float32)
    for j, r in enumerate(REGIONS):
        tm = expand_mask(t_masks[r], channels).astype(np.float32)
        sl = slice(j * n, (j + 1) * n)
        out_s[sl] = mean_shape + p_masks[r][None, :, None] * (shapes - mean_shape)
        np.subtract(textures, mt, out=out_t[sl])
        out_t[sl] *= tm
        out_t[sl] += mt
    return out_s, out_t, region_of
