"""Synthesis: turn appearance parameters c back into pictures (§3.2, Figs. 3, 6, 9).

A synthesised face is the model texture, denormalised, warped from the mean
shape (the reference frame) to the synthesised shape, either within the
reference frame (for mode pictures) or placed in an image by a similarity
(for retargeted video).

Edges. The texture is one piecewise-affine warp over the whole triangulation,
continuous across triangle edges, so there is no tearing inside the face. At
the face outline two things would otherwise show: bilinear sampling just
inside the outline reaches reference pixels outside the face (black), and a
hard binary outline is jagged. So the reference texture's colours are first
extended a few pixels beyond the face (normalised convolution), and in the
image the face is blended onto the background by a ramp that lies *outside*
the outline (``feather`` pixels wide). Every pixel inside the outline is the
model's texture exactly, which keeps a re-projection of the rendered frame
faithful to c.
"""

from __future__ import annotations

import weakref

import cv2
import numpy as np

from ..model.appearance import AppearanceModel
from ..model.shapes import Similarity
from ..model.warp import warp_triangles


def extend_colours(image: np.ndarray, mask: np.ndarray, passes: int = 3) -> np.ndarray:
    """Fill the pixels outside ``mask`` near it with the colours just inside (normalised convolution).

    ``image`` (h, w[, c]) any dtype, ``mask`` (h, w) bool or {0, 1}. Pixels inside the mask are unchanged;
    pixels more than about ``2 ** passes`` pixels away keep their value.
    """
    m = (np.asarray(mask) > 0).astype(np.float32)
    img = image.astype(np.float32)
    out = img.copy()
    filled = m.copy()
    for p in range(passes):
        k = 2 * (2**p) + 1
        num = cv2.blur(out * (filled[..., None] if out.ndim == 3 else filled), (k, k))
        den = cv2.blur(filled, (k, k))
        new = (den > 1e-4) & (filled == 0)
        if not new.any():
            break
        est = num / np.maximum(den, 1e-4)[..., None] if out.ndim == 3 else num / np.maximum(den, 1e-4)
        out[new] = est[new]
        filled[new] = 1.0
    if np.issubdtype(image.dtype, np.integer):
        out = np.clip(np.rint(out), 0, np.iinfo(image.dtype).max)
    return out.astype(image.dtype)


def texture_to_image(model: AppearanceModel, texture: np.ndarray, offset: float, gain: float,
                     extend: bool = False) -> np.ndarray:
    """Normalised texture -> uint8 reference-frame image (0 outside the face, or, with ``extend``,
    the face's edge colours continued a few pixels outward)."""
    t = np.asarray(texture, dtype=np.float32).reshape(model.frame.n_pixels, model.channels) * gain + offset
    img = model.frame.to_image(np.clip(t * 255.0, 0, 255).astype(np.uint8), fill=0)
    if extend:
        img = extend_colours(img, model.frame.mask)
    return img[..., 0] if model.channels == 1 else img


def synthesise_in_frame(model: AppearanceModel, c: np.ndarray, offset: float = 0.55, gain: float = 0.2,
                        pad: float = 0.15) -> np.ndarray:
    """Face for parameters c, drawn in a (padded) reference frame at its synthesised shape."""
    shape = model.shape_from_params(np.asarray(c))
    texture = np.asarray(model.texture_from_params(np.asarray(c)), dtype=np.float32)
    t = clean_edge(model, texture.reshape(model.frame.n_pixels, model.channels) * gain + offset, edge_ring(model))
    tex_img = model.frame.to_image(np.clip(t * 255.0 + 0.5, 0, 255).astype(np.uint8), fill=0)
    tex_img = extend_colours(tex_img, model.frame.mask)
    if model.channels == 1:
        tex_img = tex_img[..., 0]
    w, h = model.frame.size
    px, py = int(pad * w), int(pad * h)
    dst = model.to_frame_points(shape) + np.array([px, py])
    src = model.frame.points
    canvas_size = (w + 2 * px, h + 2 * py)
    out, mask = warp_triangles(tex_img, src, dst, model.frame.triangles, canvas_size)
    if out.ndim == 3:
        mask = mask[..., None]
    return (out * mask).astype(np.uint8)


def edge_alpha(mask: np.ndarray, feather: float) -> np.ndarray:
    """Blend weights: 1 inside ``mask``, falling linearly to 0 over ``feather`` pixels outside it."""
    m = (np.asarray(mask) > 0).astype(np.uint8)
    if feather <= 0:
        return m.astype(np.float32)
    dist = cv2.distanceTransform(1 - m, cv2.DIST_L2, 3)
    return np.clip(1.0 - dist / (float(feather) + 1.0), 0.0, 1.0).astype(np.float32)


#: Width in reference-frame pixels of the face's outermost ring whose colours are replaced by the colours just
#: inside it when rendering into an image (that ring of a training texture mixes in the training background).
DEFAULT_EDGE_RING = 1.5


_RING_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def edge_ring(model: AppearanceModel, ring: float = DEFAULT_EDGE_RING) -> np.ndarray:
    """Bool (P,): the reference pixels within ``ring`` pixels of the face outline (cached per reference frame)."""
    if ring <= 0:
        return np.zeros(model.frame.n_pixels, dtype=bool)
    cached = _RING_CACHE.get(model.frame)
    if cached is not None and cached[0] == ring:
        return cached[1]
    m = np.pad(model.frame.mask.astype(np.uint8), 1)
    dist = cv2.distanceTransform(m, cv2.DIST_L2, 3)[1:-1, 1:-1]
    out = dist[model.frame.pixel_rows, model.frame.pixel_cols] <= float(ring)
    _RING_CACHE[model.frame] = (ring, out)
    return out


def clean_edge(model: AppearanceModel, texture: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """``texture`` (P, ch) with the ``ring`` pixels' colours extended from the pixels inside them."""
    if not ring.any():
        return texture
    inner = np.zeros(model.frame.mask.shape, dtype=bool)
    inner[model.frame.pixel_rows[~ring], model.frame.pixel_cols[~ring]] = True
    img = model.frame.to_image(np.asarray(texture, dtype=np.float32), fill=0.0)
    filled = extend_colours(img, inner, passes=3)
    out = np.array(texture, dtype=np.float32, copy=True)
    vals = filled[model.frame.pixel_rows[ring], model.frame.pixel_cols[ring]]
    out[ring] = vals.reshape(out[ring].shape)
    return out


def _upsampling(model: AppearanceModel, pose: Similarity) -> int:
    """Integer factor by which the reference texture is magnified in the image (1..4)."""
    ratio = float(pose.scale) / float(model.frame.shape_to_frame[0])
    return int(np.clip(np.ceil(ratio - 0.25), 1, 4))


def _warp_maps(src: np.ndarray, dst: np.ndarray, triangles: np.ndarray, src_size: tuple[int, int],
               out_size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(map_x, map_y, mask) of the piecewise-affine warp taking ``src`` points onto ``dst`` points.

    Warping an image of its own pixel coordinates gives the maps exactly (bilinear interpolation of a linear
    function is exact), so the texture can then be warped several times with one ``cv2.remap`` each.
    """
    sw, sh = src_size
    xs, ys = np.meshgrid(np.arange(sw, dtype=np.float32), np.arange(sh, dtype=np.float32))
    coords, mask = warp_triangles(np.dstack([xs, ys]), src, dst, triangles, out_size)
    return np.ascontiguousarray(coords[..., 0]), np.ascontiguousarray(coords[..., 1]), mask


def _render_crop(model: AppearanceModel, shape: np.ndarray, texture: np.ndarray, pose: Similarity,
                 size: tuple[int, int], offset: float, gain: float, refine: int, background: np.ndarray | None,
                 feather: float, ring: float = DEFAULT_EDGE_RING
                 ) -> tuple[np.ndarray | None, np.ndarray | None, tuple[int, int, int, int], np.ndarray]:
    """The face of aligned ``shape`` and normalised ``texture`` warped into its bounding box.

    Returns (face crop, mask crop, (x0, y0, x1, y1), image landmarks).

    The reference texture is magnified with cubic interpolation before the piecewise-affine warp.
    ``refine`` > 0 closes the loop: the rendered face is sampled back into the reference frame (as
    ``AppearanceModel.project`` would) and the texture corrected by the difference, ``refine`` times, so
    that the frame's shape-free texture is the synthesised one (resampling blur undone). With
    ``background`` the loop samples the composited frame (``feather`` as in ``composite``).
    """
    w, h = int(size[0]), int(size[1])
    dst = pose.apply(np.asarray(shape, dtype=np.float64))
    ch = model.channels
    target = np.asarray(texture, dtype=np.float32).reshape(-1, ch) * gain + offset
    target = np.clip(clean_edge(model, target, edge_ring(model, ring)), 0.0, 1.0)
    up = _upsampling(model, pose)
    src = (model.frame.points + 0.5) * up - 0.5 if up > 1 else model.frame.points
    # work in the face's bounding box only
    margin = int(np.ceil(feather)) + 3
    x0 = int(np.clip(np.floor(dst[:, 0].min()) - margin, 0, w))
    y0 = int(np.clip(np.floor(dst[:, 1].min()) - margin, 0, h))
    x1 = int(np.clip(np.ceil(dst[:, 0].max()) + margin + 1, 0, w))
    y1 = int(np.clip(np.ceil(dst[:, 1].max()) + margin + 1, 0, h))
    if x1 - x0 < 2 or y1 - y0 < 2:
        return None, None, (x0, y0, x1, y1), dst
    local = dst - np.array([x0, y0], dtype=np.float64)
    fw, fh = model.frame.size
    map_x, map_y, m_crop = _warp_maps(src, local, model.frame.triangles, (fw * up, fh * up), (x1 - x0, y1 - y0))
    bg_crop = background[y0:y1, x0:x1] if background is not None else None
    current = target
    f_crop = None
    for it in range(max(0, int(refine)) + 1):
        tex_img = model.frame.to_image(np.clip(current * 255.0 + 0.5, 0, 255).astype(np.uint8), fill=0)
        tex_img = extend_colours(tex_img, model.frame.mask)
        if up > 1:
            tex_img = cv2.resize(tex_img, None, fx=up, fy=up, interpolation=cv2.INTER_CUBIC)
        if tex_img.ndim == 2:
            tex_img = np.repeat(tex_img[..., None], 3, axis=2)
        f_crop = cv2.remap(tex_img, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        if it == refine:
            break
        seen = composite(f_crop, m_crop, bg_crop, feather) if bg_crop is not None else f_crop
        if ch == 1:
            seen = cv2.cvtColor(seen, cv2.COLOR_BGR2GRAY)
        got = model.frame.sample(seen, local).reshape(-1, ch).astype(np.float32) / 255.0
        current = np.clip(current + (target - got), 0.0, 1.0)
    return f_crop, m_crop, (x0, y0, x1, y1), dst


def face_image(model: AppearanceModel, c: np.ndarray, pose: Similarity, size: tuple[int, int],
               offset: float, gain: float, refine: int = 0, background: np.ndarray | None = None,
               feather: float = 2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The face for c placed by ``pose`` in a BGR image of ``size`` (w, h).

    Returns (face image uint8, binary face mask float32 (h, w), image landmarks (n_model_points, 2)).
    Outside the mask the face image holds the edge colours extended outward (or 0 far away).
    ``refine``, ``background``, ``feather``: see ``_render_crop``.
    """
    w, h = int(size[0]), int(size[1])
    c = np.asarray(c, dtype=np.float64)
    f_crop, m_crop, (x0, y0, x1, y1), dst = _render_crop(
        model, model.shape_from_params(c), model.texture_from_params(c), pose, (w, h), offset, gain, refine,
        background, feather)
    face = np.zeros((h, w, 3), np.uint8)
    mask = np.zeros((h, w), np.float32)
    if f_crop is not None:
        face[y0:y1, x0:x1] = f_crop
        mask[y0:y1, x0:x1] = m_crop
    return face, mask, dst


def render_frame(model: AppearanceModel, c: np.ndarray | None, pose: Similarity, background: np.ndarray,
                 offset: float, gain: float, feather: float = 2, refine: int = 0,
                 ring: float = DEFAULT_EDGE_RING, shape: np.ndarray | None = None,
                 texture: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``background`` (BGR uint8, not modified) with the face for c composited on it; and the face's landmarks.

    Same result as ``synthesise_in_image``, computed in the face's bounding box only. ``shape`` and
    ``texture`` (the model's synthesis for c, e.g. computed for many frames at once) may be given instead of c.
    """
    h, w = background.shape[:2]
    if shape is None or texture is None:
        c = np.asarray(c, dtype=np.float64)
        shape = model.shape_from_params(c) if shape is None else shape
        texture = model.texture_from_params(c) if texture is None else texture
    f_crop, m_crop, (x0, y0, x1, y1), dst = _render_crop(model, shape, texture, pose, (w, h), offset, gain, refine,
                                                         background, feather, ring)
    out = background.copy()
    if f_crop is not None and m_crop is not None:  # both None when the face is off the image
        out[y0:y1, x0:x1] = composite(f_crop, m_crop, background[y0:y1, x0:x1], feather)
    return out, dst


def composite(face: np.ndarray, mask: np.ndarray, background: np.ndarray, feather: float = 2) -> np.ndarray:
    """Blend a warped face onto ``background`` with an outside-the-outline ramp of ``feather`` pixels."""
    if feather > 0:
        face = extend_colours(face, mask, passes=max(1, int(np.ceil(np.log2(feather + 1)))))
    alpha = edge_alpha(mask, feather)[..., None]
    bg = background.astype(np.float32)
    if bg.ndim == 2:
        bg = np.repeat(bg[..., None], 3, axis=2)
    return np.clip(face.astype(np.float32) * alpha + bg * (1 - alpha) + 0.5, 0, 255).astype(np.uint8)


def synthesise_in_image(model: AppearanceModel, c: np.ndarray, pose: Similarity, background: np.ndarray,
                        offset: float, gain: float, feather: int = 2, refine: int = 0) -> np.ndarray:
    """Composite the face for c onto ``background`` (BGR), placed by ``pose`` (model frame -> image).

    ``refine``: closed-loop texture corrections (see ``face_image``).
    """
    bg = background if background.ndim == 3 else cv2.cvtColor(background, cv2.COLOR_GRAY2BGR)
    return render_frame(model, c, pose, bg, offset, gain, feather, refine)[0]
