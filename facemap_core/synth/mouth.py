"""The inside of the synthetic actor's open mouth, drawn in the image between the posed inner lips.

The paper's future work is the inner mouth (§5): a jaw drop shows a dark cavity,
the upper teeth under the upper lip, a little of the lower teeth and the tongue.
The canonical texture has only a closed lip line there, which a piecewise-affine
warp can only stretch, so the cavity is drawn per frame from the posed inner-lip
points (60-67) instead, before lighting and sensor noise.
"""

from __future__ import annotations

import numpy as np

from .drawing import blob, poly_mask, spline
from .identity import Identity

__all__ = ["inner_mouth"]

_CAVITY = np.array([24.0, 18.0, 42.0], np.float32)  # BGR, dark red-brown
_TEETH = np.array([196.0, 212.0, 224.0], np.float32)


def _window(x: np.ndarray, centre: float, half: float, soft: float) -> np.ndarray:
    """1 within ``half`` of ``centre``, falling to 0 over ``soft`` pixels."""
    return np.clip((half - np.abs(x - centre)) / max(soft, 1e-6), 0.0, 1.0)


def _curve_y(curve: np.ndarray, x: np.ndarray) -> np.ndarray:
    order = np.argsort(curve[:, 0])
    return np.interp(x, curve[order, 0], curve[order, 1])


def inner_mouth(img: np.ndarray, landmarks: np.ndarray, idn: Identity, scale: float, amount: float) -> None:
    """Draw the open mouth's inside onto ``img`` (h, w, 3) float32 in place.

    ``landmarks`` (77, 2) are the frame's posed points (output pixels); ``amount``
    is the jaw's intensity (it fades the drawing in over the first few percent,
    while the lips are still as close as the canonical lip line).
    """
    k = scale
    up = spline(landmarks[60:65], 28)
    lo = spline(landmarks[[64, 65, 66, 67, 60]], 28)
    poly = np.concatenate([up, lo])
    h, w = img.shape[:2]
    x0, y0 = (int(max(np.floor(v) - 3, 0)) for v in poly.min(axis=0))
    x1, y1 = int(min(np.ceil(poly[:, 0].max()) + 4, w)), int(min(np.ceil(poly[:, 1].max()) + 4, h))
    if x1 <= x0 or y1 <= y0:
        return
    off = np.array([x0, y0], np.float64)
    hw = (y1 - y0, x1 - x0)
    mask = poly_mask(hw, [poly - off])
    if not mask.any():
        return
    yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
    xs = xx[0]
    top, bottom = _curve_y(up, xs)[None, :], _curve_y(lo, xs)[None, :]
    gap = float(np.linalg.norm(landmarks[[61, 62, 63]] - landmarks[[67, 66, 65]], axis=1).mean())
    cx = 0.5 * float(landmarks[60, 0] + landmarks[64, 0])
    half = 0.5 * float(landmarks[64, 0] - landmarks[60, 0])
    inside = np.empty(hw + (3,), np.float32)
    inside[:] = _CAVITY
    # deeper at the back: darker towards the middle of the opening
    mid = (cx - x0, 0.5 * float(landmarks[62, 1] + landmarks[66, 1]) - y0)
    inside *= (1.0 - 0.35 * blob(hw, mid, 0.55 * half + 1, 0.35 * gap + 1))[..., None]
    # tongue: a reddish mound resting behind the lower teeth
    lip = np.asarray(idn.lip_bgr, np.float32)
    tongue = blob(hw, (cx - x0, float(landmarks[66, 1]) - y0 - 0.2 * gap), 0.5 * half + 1, 0.28 * gap + 1)
    inside += (0.75 * tongue)[..., None] * (lip * 0.62 - inside)
    # upper teeth hang from the upper lip, the lower ones show a little above the lower lip
    t_up = min(0.4 * gap, 6.0 * k)
    band_up = np.clip(np.minimum(yy - top + 0.5, top + t_up - yy + 0.5), 0.0, 1.0)
    band_up *= _window(xx, cx, 0.62 * half, 2.5 * k)
    t_lo = min(0.16 * gap, 3.0 * k)
    band_lo = np.clip(np.minimum(yy - (bottom - t_lo) + 0.5, bottom - yy + 0.5), 0.0, 1.0)
    band_lo *= _window(xx, cx, 0.48 * half, 2.5 * k)
    # the gaps between teeth: faint dark lines across the bands
    spacing = max(0.19 * half, 2.0)
    phase = np.abs(((xx - cx) / spacing + 0.5) % 1.0 - 0.5) * spacing  # distance to the nearest tooth edge
    seams = np.clip(1.0 - phase / (0.5 + 0.25 * k), 0.0, 1.0) * 0.45
    shade_down = np.clip((yy - top) / max(t_up, 1.0), 0.0, 1.0)  # teeth darker towards their tips
    teeth_up = _TEETH[None, None] * (1.0 - seams - 0.12 * shade_down)[..., None]
    inside += band_up[..., None] * (teeth_up - inside)
    inside += (0.8 * band_lo)[..., None] * (_TEETH * 0.85 * (1.0 - seams)[..., None] - inside)
    m = (mask * float(np.clip(amount / 0.06, 0.0, 1.0)))[..., None]
    crop = img[y0:y1, x0:x1]
    crop += m * (inside - crop)
