"""Synthesis: turn appearance parameters c back into pictures (§3.2, Figs. 3, 6, 9).

A synthesised face is the model texture, denormalised, warped from the mean
shape (the reference frame) to the synthesised shape, either within the
reference frame (for mode pictures) or placed in an image by a similarity
(for retargeted video).
"""

from __future__ import annotations

import numpy as np

from .appearance import AppearanceModel
from .shapes import Similarity
from .warp import warp_triangles


def texture_to_image(model: AppearanceModel, texture: np.ndarray, offset: float, gain: float) -> np.ndarray:
    """Normalised texture -> uint8 reference-frame image (0 outside the face)."""
    t = np.asarray(texture, dtype=np.float32).reshape(model.frame.n_pixels, model.channels) * gain + offset
    img = model.frame.to_image(np.clip(t * 255.0, 0, 255).astype(np.uint8), fill=0)
    return img[..., 0] if model.channels == 1 else img


def synthesise_in_frame(model: AppearanceModel, c: np.ndarray, offset: float = 0.55, gain: float = 0.2,
                        pad: float = 0.15) -> np.ndarray:
    """Face for parameters c, drawn in a (padded) reference frame at its synthesised shape."""
    shape = model.shape_from_params(np.asarray(c))
    texture = model.texture_from_params(np.asarray(c))
    tex_img = texture_to_image(model, texture, offset, gain)
    w, h = model.frame.size
    px, py = int(pad * w), int(pad * h)
    dst = model.to_frame_points(shape) + np.array([px, py])
    src = model.frame.points
    canvas_size = (w + 2 * px, h + 2 * py)
    out, mask = warp_triangles(tex_img, src, dst, model.frame.triangles, canvas_size)
    if out.ndim == 3:
        mask = mask[..., None]
    return (out * mask).astype(np.uint8)


def synthesise_in_image(model: AppearanceModel, c: np.ndarray, pose: Similarity, background: np.ndarray,
                        offset: float, gain: float, feather: int = 2) -> np.ndarray:
    """Composite the face for c onto ``background`` (BGR), placed by ``pose`` (model frame -> image)."""
    shape = model.shape_from_params(np.asarray(c))
    texture = model.texture_from_params(np.asarray(c))
    tex_img = texture_to_image(model, texture, offset, gain)
    if tex_img.ndim == 2:
        tex_img = np.repeat(tex_img[..., None], 3, axis=2)
    dst = pose.apply(shape)
    h, w = background.shape[:2]
    face, mask = warp_triangles(tex_img, model.frame.points, dst, model.frame.triangles, (w, h))
    if feather > 0:
        import cv2

        k = 2 * feather + 1
        mask = cv2.erode(mask, np.ones((3, 3), np.uint8))
        mask = cv2.GaussianBlur(mask, (k, k), 0)
    m = mask[..., None]
    return (face.astype(np.float32) * m + background.astype(np.float32) * (1 - m)).astype(np.uint8)
