"""Face regions R1-R4 and the artificial training set of §3.1 (Figs. 4 and 5).

For region j, training sample i gives:

* an artificial shape-free image  r_i^G = m_j * g_i + (1 - m_j) * g_mean, where
  m_j is the region's mask in the reference frame, its boundary ramped by an
  averaging (box) filter so the join is linearly blended;
* an artificial shape  r_i^X = x_mean + M_j (x_i - x_mean), the offsets of the
  region's points added to the mean shape.

Because the textures are already shape-free (warped to the mean shape), the
"piecewise-affine warp of a region over the mean image" is the masked blend.

Beyond R1-R4, a model gets the same region samples for each further region its
actions use (the extended set's mouth and eyes, a user's actions file): one
more block of N samples per region, built exactly as for R1-R4.
"""

from __future__ import annotations

import cv2
import numpy as np

from ..actions import REGIONS, ActionSet
from ..errors import FaceMapError
from .schemes import Scheme
from .warp import ReferenceFrame

#: Region mask growth, as a fraction of the reference width (brow hair lies below the brow points).
DEFAULT_DILATE = 0.04
#: Width of the averaging filter that blends region boundaries, as a fraction of the reference width.
DEFAULT_BLEND = 0.08


def resolve_action_regions(actions: ActionSet, scheme: Scheme) -> dict[str, list[int]]:
    """Each action's region as model points: ``{region key: indices}``, validated against ``scheme``.

    A named region must be one of the scheme's; landmark indices must lie in the
    scheme's points (derived points included). Errors name the actions file.
    """
    n = scheme.n_model_points
    out: dict[str, list[int]] = {}
    for a in actions.actions:
        if isinstance(a.region, str):
            if a.region not in scheme.regions:
                raise FaceMapError(f"action {a.name!r}: unknown region {a.region!r}; scheme {scheme.name} has "
                                   f"regions {sorted(scheme.regions)}", a.source or actions.source or None)
            out[a.region_key] = list(scheme.regions[a.region])
            continue
        bad = [k for k in a.region if not 0 <= k < n]
        if bad:
            raise FaceMapError(f"action {a.name!r}: landmark(s) {bad} are outside scheme {scheme.name} "
                               f"(points 0..{n - 1})", a.source or actions.source or None)
        out[a.region_key] = list(a.region)
    return out


def paper_regions(scheme: Scheme) -> dict[str, list[int]]:
    """R1-R4 of §3.1 as the scheme defines them."""
    return {r: list(scheme.regions[r]) for r in REGIONS}


def point_masks(scheme: Scheme, regions: dict[str, list[int]] | None = None) -> dict[str, np.ndarray]:
    """Per region (default R1-R4), a float (n,) vector: 1 for the region's points, 0 elsewhere."""
    n = scheme.n_model_points
    out = {}
    for r, idx in (regions or paper_regions(scheme)).items():
        m = np.zeros(n)
        m[idx] = 1.0
        out[r] = m
    return out


def texture_masks(frame: ReferenceFrame, scheme: Scheme, dilate: float = DEFAULT_DILATE,
                  blend: float = DEFAULT_BLEND, regions: dict[str, list[int]] | None = None) -> dict[str, np.ndarray]:
    """Per region (default R1-R4), a soft mask (P,) over the reference pixels, in [0, 1].

    A region covers the mean-shape triangles whose three vertices all belong to
    it, grown by ``dilate`` and ramped over ``blend`` (fractions of the width).
    """
    w, h = frame.size
    out = {}
    for r, idx in (regions or paper_regions(scheme)).items():
        members = np.zeros(scheme.n_model_points, dtype=bool)
        members[idx] = True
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


def realign_shapes(shapes: np.ndarray, mean_shape: np.ndarray) -> np.ndarray:
    """Artificial shapes (N, n, 2) aligned to ``mean_shape`` by a similarity each, as a tracked face's shape is."""
    from .shapes import fit_similarity

    return np.stack([fit_similarity(s, mean_shape).apply(s) for s in shapes])


def anchor_shapes(shapes: np.ndarray, mean_shape: np.ndarray, point_mask: np.ndarray) -> np.ndarray:
    """Shapes (N, n, 2) aligned to ``mean_shape`` by a similarity fitted on the points outside ``point_mask``.

    The training shapes come aligned over all their points, so a region's action (the jaw dropping)
    has already shifted the rest of the face; anchored on the rest, the region's points carry the
    action alone, and ``realign_shapes`` then applies the tracked face's shift exactly once.
    """
    from .shapes import fit_similarity

    rest = np.asarray(point_mask) < 0.5
    if rest.sum() < 3:
        return np.asarray(shapes, dtype=np.float64)
    return np.stack([fit_similarity(s[rest], mean_shape[rest]).apply(s) for s in shapes])


def artificial_training_set(shapes: np.ndarray, textures: np.ndarray, mean_shape: np.ndarray,
                            mean_texture: np.ndarray, p_masks: dict[str, np.ndarray],
                            t_masks: dict[str, np.ndarray], channels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 4N artificial samples of §3.1: (shapes (4N, n, 2), textures (4N, D) float32, region index (4N,)).

    One block of N per region of ``p_masks``, in its order (R1-R4, then any further regions).
    """
    n = len(shapes)
    names = list(p_masks)
    out_s = np.empty((len(names) * n, *shapes.shape[1:]), dtype=np.float64)
    out_t = np.empty((len(names) * n, textures.shape[1]), dtype=np.float32)
    region_of = np.repeat(np.arange(len(names)), n)
    mt = mean_texture.astype(np.float32)
    for j, r in enumerate(names):
        tm = expand_mask(t_masks[r], channels).astype(np.float32)
        sl = slice(j * n, (j + 1) * n)
        out_s[sl] = mean_shape + p_masks[r][None, :, None] * (shapes - mean_shape)
        np.subtract(textures, mt, out=out_t[sl])
        out_t[sl] *= tm
        out_t[sl] += mt
    return out_s, out_t, region_of
