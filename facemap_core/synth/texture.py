"""The synthetic actor's textures, drawn once per identity in the canonical frame.

The neutral texture (background, neck, hair, ears, skin shading, eyes, brows,
nose, lips) and, for each action, the texture change it makes at intensity 1
inside its own region (§3.1): forehead lines, smile folds, chin dimpling, nose
wrinkles, brow creases; beyond Table 1, a closed eyelid over the eye and a
stretched chin under an open jaw (its inner mouth is ``mouth.inner_mouth``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from .drawing import SUB, bezier, blend, blob, line_mask, poly_mask, shade, smooth_noise, spline, stroke_polygon
from .geometry import EXTRA_ACTIONS, PAPER_ACTIONS
from .identity import Identity

_SEED_INDEX = {a: i for i, a in enumerate(PAPER_ACTIONS + EXTRA_ACTIONS)}

__all__ = ["Overlay", "action_overlay", "crop_overlay", "neutral_texture", "skin_tint"]


@dataclass
class Overlay:
    y0: int
    y1: int
    x0: int
    x1: int
    delta: np.ndarray  # (y1-y0, x1-x0, 3) float32


def crop_overlay(delta: np.ndarray) -> Overlay:
    """The bounding box of a texture change, so that frames add only the pixels it touches."""
    nz = np.abs(delta).max(axis=2) > 0.05
    if not nz.any():
        return Overlay(0, 1, 0, 1, np.zeros((1, 1, 3), np.float32))
    ys, xs = np.nonzero(nz)
    y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
    return Overlay(int(y0), int(y1), int(x0), int(x1), np.ascontiguousarray(delta[y0:y1, x0:x1]))


def skin_tint(idn: Identity) -> np.ndarray:
    """The skin colour over its mean, so that shading darkens and lightens like skin."""
    return np.asarray(idn.skin_bgr, np.float32) / float(np.mean(idn.skin_bgr))


def neutral_texture(idn: Identity, points: np.ndarray, hair_outline: np.ndarray, size: tuple[int, int],
                    scale: float, backdrop: np.ndarray | float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The neutral canonical texture (h, w, 3) float32 and its soft face mask (h, w).

    ``points`` are the neutral landmarks and ``hair_outline`` the hair polygon, in output pixels.
    ``backdrop`` replaces the identity's backdrop (every drawing step is affine in the image, so two
    backdrops give the person's coverage, as ``render.SynthActor`` uses for another room).
    """
    k, p = scale, points
    w, h = size
    hw = (h, w)
    rng = np.random.default_rng([idn.detail_seed, 1])
    skin = np.asarray(idn.skin_bgr, np.float32)
    tint = skin_tint(idn)
    img = np.empty((h, w, 3), np.float32)
    # background: vertical gradient with a soft vignette
    bg = np.asarray(idn.background_bgr, np.float32)
    ramp = np.linspace(1.08, 0.82, h, dtype=np.float32)[:, None, None]
    noise = smooth_noise(rng, hw, 18 * k)  # drawn either way: the person's details below stay the same
    if backdrop is None:
        img[:] = bg * ramp
        shade(img, noise, 5.0, np.ones(3, np.float32))
    else:
        img[:] = backdrop
    # neck and shoulders
    jaw = p[:17]
    neck_w = (jaw[12, 0] - jaw[4, 0]) * 0.42
    cx = p[27, 0]
    neck = np.array([(cx - neck_w, jaw[5, 1] - 8 * k), (cx + neck_w, jaw[11, 1] - 8 * k),
                     (cx + neck_w * 1.08, h + 20), (cx - neck_w * 1.08, h + 20)])
    blend(img, poly_mask(hw, [neck]), skin * 0.80)
    shade(img, poly_mask(hw, [neck]) * blob(hw, (cx, jaw[8, 1] + 6 * k), 40 * k, 9 * k), -35.0, tint)
    shirt_top = jaw[8, 1] + 34 * k
    shirt = np.array([(cx - neck_w * 1.1, shirt_top), (cx, shirt_top + 10 * k), (cx + neck_w * 1.1, shirt_top),
                      (cx + neck_w * 3.2, shirt_top + 16 * k), (cx + neck_w * 3.5, h + 20),
                      (cx - neck_w * 3.5, h + 20), (cx - neck_w * 3.2, shirt_top + 16 * k)])
    shirt_col = np.array([bg[1] * 0.5 + 30, bg[2] * 0.4 + 20, bg[0] * 0.5 + 25], np.float32)
    blend(img, poly_mask(hw, [shirt]), shirt_col)
    # hair: the outline polygon, with streaky texture
    hair_mask = poly_mask(hw, [hair_outline])
    hair = np.asarray(idn.hair_bgr, np.float32)
    blend(img, hair_mask, hair)
    streak = rng.standard_normal(hw).astype(np.float32)
    streak = cv2.GaussianBlur(streak, (0, 0), sigmaX=0.8 * k, sigmaY=5 * k)
    streak /= max(float(streak.std()), 1e-6)
    img += (hair_mask * streak * (8 + 0.06 * float(hair.mean())))[..., None]
    # ears
    for side, j in ((-1, 1), (1, 15)):
        ear_c = (jaw[j, 0] + side * 4 * k, jaw[j, 1] - 2 * k)
        ear = cv2.ellipse2Poly((int(ear_c[0] * SUB), int(ear_c[1] * SUB)),
                               (int(7 * k * SUB), int(15 * k * SUB)), 0, 0, 360, 10)
        em = poly_mask(hw, [ear.astype(np.float64) / SUB])
        blend(img, em, skin * 0.88)
        shade(img, em * blob(hw, (ear_c[0] + side * 1.5 * k, ear_c[1]), 2.5 * k, 8 * k), -30.0, tint)
    # face skin: jaw then the hairline above the forehead points
    fore = p[68:77]
    hairline = fore.copy()
    hairline[:, 1] -= idn.hairline * k
    hairline[:, 0] = cx + (hairline[:, 0] - cx) * 1.04
    face_poly = np.concatenate([spline(jaw, 48), spline(hairline[::-1], 24)])
    face = poly_mask(hw, [face_poly])
    face = cv2.GaussianBlur(face, (0, 0), 0.7 * k)
    blend(img, face, skin)
    # low-frequency shading: darker towards the face outline, a lit forehead, warm cheeks
    fc = (cx, p[30, 1] - 10 * k)
    edge = 1.0 - blob(hw, fc, (jaw[16, 0] - jaw[0, 0]) * 0.42, (jaw[8, 1] - fore[4, 1]) * 0.46)
    shade(img, face * edge, -30.0, tint)
    shade(img, face * blob(hw, (cx, fore[4, 1] + 10 * k), 26 * k, 12 * k), 10.0, tint)
    for side in (-1, 1):
        cheek = (cx + side * 0.55 * idn.face_half_width * k, p[30, 1] + 2 * k)
        b = face * blob(hw, cheek, 12 * k, 9 * k)
        img += (b * 7.0)[..., None] * np.array([-0.6, -0.4, 1.0], np.float32)
        # eye socket shadow
        ec = p[[36, 39]].mean(axis=0) if side < 0 else p[[42, 45]].mean(axis=0)
        shade(img, face * blob(hw, (ec[0], ec[1] - 3 * k), 12 * k, 7 * k), -16.0, tint)
    # mild blotchy detail so texture PCA is not trivial
    detail = 3.0 * smooth_noise(rng, hw, 4.0 * k) + 1.5 * smooth_noise(rng, hw, 1.2 * k)
    shade(img, face * detail, 1.0, tint)
    # nose
    for side in (-1, 1):
        ridge = np.array([(cx + side * 5.5 * k, p[27, 1] + 2 * k), (cx + side * 6.5 * k, p[29, 1]),
                          (cx + side * 9 * k, p[30, 1] - 1 * k)])
        shade(img, line_mask(hw, [spline(ridge, 16)], 2 * k, 2.2 * k), -16.0, tint)
        wing = p[31] if side < 0 else p[35]
        arc = bezier(wing + np.array([side * -1.0, -7.0]) * k, wing + np.array([side * 4.0, -1.0]) * k,
                      wing + np.array([side * -1.5, 4.0]) * k)
        shade(img, line_mask(hw, [arc], 1.5 * k, 0.9 * k), -30.0, tint)
        nost = p[32] if side < 0 else p[34]
        shade(img, blob(hw, (nost[0] - side * 0.5 * k, nost[1] - 2.0 * k), 2.6 * k, 1.5 * k, 0.25 * side),
               -70.0, tint)
    shade(img, blob(hw, (cx, p[29, 1]), 2.5 * k, 9 * k), 12.0, tint)
    shade(img, blob(hw, (cx, p[30, 1] - 1.5 * k), 4.5 * k, 3.5 * k), 12.0, tint)
    shade(img, blob(hw, (cx, p[33, 1] + 3 * k), 9 * k, 2.5 * k), -14.0, tint)
    # philtrum
    for side in (-1, 1):
        phil = np.array([(cx + side * 2.0 * k, p[33, 1] + 2 * k), p[50 if side < 0 else 52]])
        shade(img, line_mask(hw, [phil], 1.0, 1.0 * k), -9.0, tint)
    # eyes
    idx: tuple[int, ...]
    for side, idx in ((-1, (36, 37, 38, 39, 40, 41)), (1, (42, 43, 44, 45, 46, 47))):
        e = p[list(idx)]
        poly = spline(e, 40, closed=True)
        em = poly_mask(hw, [poly])
        white = np.array([218, 224, 230], np.float32) * (0.9 + 0.1 * skin.mean() / 200)
        blend(img, em, white)
        ec = e.mean(axis=0)
        r_iris = idn.eye_height * 0.56 * k
        im = poly_mask(hw, [cv2.ellipse2Poly((int(ec[0] * SUB), int((ec[1] - 0.3 * k) * SUB)),
                                              (int(r_iris * SUB), int(r_iris * SUB)), 0, 0, 360, 8)
                             .astype(np.float64) / SUB]) * em
        blend(img, im, np.asarray(idn.iris_bgr, np.float32))
        blend(img, blob(hw, (ec[0], ec[1] - 0.3 * k), r_iris * 0.42, r_iris * 0.42) * em * 1.6, (18, 15, 15),
               alpha=0.62)
        blend(img, blob(hw, (ec[0] + 1.2 * k, ec[1] - 1.5 * k), 0.8 * k, 0.8 * k) * em, (250, 250, 250),
               alpha=0.8)
        upper = e[[0, 1, 2, 3]] if side < 0 else e[[3, 2, 1, 0]]
        lower = e[[3, 4, 5, 0]] if side < 0 else e[[0, 5, 4, 3]]
        blend(img, line_mask(hw, [spline(upper, 20)], 2.0 * k, 0.5 * k), (30, 28, 32), alpha=0.9)
        shade(img, line_mask(hw, [spline(lower, 20)], 1.0, 0.6 * k), -35.0, tint)
        crease = spline(upper, 20) + np.array([0, -3.5 * k])
        crease[:, 0] = ec[0] + (crease[:, 0] - ec[0]) * 0.9
        shade(img, line_mask(hw, [crease], 1.0, 1.0 * k), -22.0, tint)
    # brows: thick dark strokes, tapering outwards, with hair texture
    brow_col = np.asarray(idn.hair_bgr, np.float32) * 0.5 + np.float32(14.0)
    bmask = np.zeros(hw, np.float32)
    for idx in ((21, 20, 19, 18, 17), (22, 23, 24, 25, 26)):  # inner -> outer
        c = spline(p[list(idx)], 30)
        t = np.linspace(0, 1, len(c))
        wdt = idn.brow_thickness * k * (1.05 - 0.55 * t ** 1.5) * np.minimum(1.0, 0.55 + 3.0 * t)
        bmask = np.maximum(bmask, poly_mask(hw, [stroke_polygon(c, wdt)]))
    bmask = cv2.GaussianBlur(bmask, (0, 0), 0.6 * k)
    hairs = rng.standard_normal(hw).astype(np.float32)
    hairs = cv2.GaussianBlur(hairs, (0, 0), sigmaX=1.6 * k, sigmaY=0.5 * k)
    hairs /= max(float(hairs.std()), 1e-6)
    blend(img, bmask, brow_col, alpha=0.88)
    img += (bmask * hairs * 5.0)[..., None]
    # lips
    lip = np.asarray(idn.lip_bgr, np.float32)
    upper_out = spline(p[48:55], 28)
    lower_out = spline(p[[54, 55, 56, 57, 58, 59, 48]], 28)
    inner_up = spline(p[60:65], 20)
    inner_lo = spline(p[[64, 65, 66, 67, 60]], 20)
    up_m = poly_mask(hw, [np.concatenate([upper_out, inner_up[::-1]])])
    lo_m = poly_mask(hw, [np.concatenate([lower_out, inner_lo[::-1]])])
    blend(img, up_m, lip * 0.9)
    blend(img, lo_m, lip)
    shade(img, lo_m * blob(hw, (cx, p[57, 1] - idn.lower_lip * 0.45 * k), 9 * k, 2.5 * k), 22.0, tint)
    gap_m = poly_mask(hw, [np.concatenate([inner_up, inner_lo[::-1]])])
    blend(img, gap_m, (35, 28, 40), alpha=0.9)
    blend(img, line_mask(hw, [np.concatenate([p[[48]], inner_up, p[[54]]])], 1.0, 0.6 * k), (45, 35, 55),
           alpha=0.85)
    shade(img, blob(hw, (cx, p[57, 1] + 4 * k), 10 * k, 2.5 * k), -14.0, tint)
    shade(img, face * blob(hw, (cx, (p[57, 1] + p[8, 1]) / 2 + 2 * k), 9 * k, 5 * k), 7.0, tint)
    return img, face


def action_overlay(action: str, idn: Identity, points: np.ndarray, size: tuple[int, int], scale: float,
                   face_mask: np.ndarray, base: np.ndarray | None = None) -> np.ndarray:
    """The texture change (h, w, 3) of ``action`` at intensity 1, in the canonical frame (zero for an action
    the actor cannot perform). A blink turns the eye to eyelid, so it needs the neutral texture ``base``."""
    k, p = scale, points
    w, h = size
    hw = (h, w)
    d = np.zeros((h, w, 3), np.float32)
    tint = skin_tint(idn)
    if action not in _SEED_INDEX:  # an action the actor cannot perform changes nothing
        return d
    rng = np.random.default_rng([idn.detail_seed, 2, _SEED_INDEX[action]])
    cx = p[27, 0]

    def wrinkles(curves: list[np.ndarray], amp: float, thick: float = 1.2, blur: float = 0.7,
                 light: float = 0.35) -> None:
        dark = line_mask(hw, curves, thick * k, blur * k)
        lit = line_mask(hw, [c + np.array([0.0, -1.8 * k]) for c in curves], thick * k, 1.2 * k)
        shade(d, dark, -amp, tint)
        shade(d, lit * (1 - dark), amp * light, tint)

    def brow_top(idx: Sequence[int], lift: float) -> np.ndarray:
        c = spline(p[list(idx)], 24)
        c[:, 1] -= (idn.brow_thickness / 2 + lift) * k
        return c

    def level_line(f: float, x0: float, x1: float, n: int = 28) -> np.ndarray:
        """A line a fraction ``f`` of the way from the brows up to the forehead points."""
        xs = np.linspace(x0, x1, n)
        brows = np.concatenate([p[17:22], p[22:27]])
        by = np.interp(xs, brows[:, 0], brows[:, 1] - idn.brow_thickness / 2 * k - 3 * k)
        fy = np.interp(xs, p[68:77, 0], p[68:77, 1] + 3 * k)
        wav = rng.uniform(0.4, 1.0) * k * np.sin(xs / (rng.uniform(7, 12) * k) + rng.uniform(0, 6.28))
        return np.stack([xs, by + f * (fy - by) + wav], axis=1)

    if action == "surprised_forehead":
        span = p[26, 0] - p[17, 0]
        curves = []
        for f, shrink in ((0.22, 0.06), (0.42, 0.1), (0.62, 0.16), (0.82, 0.26)):
            a0 = p[17, 0] + span * (shrink + rng.uniform(-0.03, 0.03))
            a1 = p[26, 0] - span * (shrink + rng.uniform(-0.03, 0.03))
            curves.append(level_line(f, a0, a1))
        wrinkles(curves, 34.0)
    elif action == "sad_forehead":
        curves = []
        for f, half in ((0.25, 13.0), (0.45, 15.0), (0.65, 10.0)):
            c = level_line(f, cx - half * k, cx + half * k, 16)
            c[:, 1] += 3.0 * k * (1 - ((c[:, 0] - cx) / (half * k)) ** 2)  # bows down in the centre
            curves.append(c)
        wrinkles(curves, 32.0)
        for i in (21, 22):  # bunching above the inner brow ends
            shade(d, blob(hw, (p[i, 0], p[i, 1] - 6 * k), 4 * k, 3 * k), -12.0, tint)
    elif action == "annoyed_forehead":
        y_in = 0.5 * (p[21, 1] + p[22, 1])
        curves = []
        for side, dx in ((-1, 3.2), (1, 3.2), (1, 7.5)):
            top = (cx + side * (dx + 1.0) * k, y_in - 12 * k)
            bot = (cx + side * dx * k, y_in + 1.0 * k)
            curves.append(bezier(top, (cx + side * (dx - 0.6) * k, y_in - 5 * k), bot, 10))
        curves[2][:, 0] = 2 * cx - curves[2][:, 0]  # a third, shorter line on the other side
        curves[2] = curves[2][3:]
        dark = line_mask(hw, curves, 1.3 * k, 0.6 * k)
        shade(d, dark, -36.0, tint)
        shade(d, blob(hw, (cx, y_in - 4 * k), 9 * k, 6 * k) * (1 - dark), -10.0, tint)
        for i in (21, 22):
            shade(d, blob(hw, (p[i, 0], p[i, 1] - 2 * k), 4 * k, 2.5 * k), -10.0, tint)
    elif action == "smile":
        for side, wing_i, corner_i in ((-1, 31, 48), (1, 35, 54)):
            wing, corner = p[wing_i], p[corner_i]
            start = wing + np.array([side * 3.0, -4.0]) * k
            end = corner + np.array([side * 4.5, 5.0]) * k
            ctrl = np.array([corner[0] + side * 8.0 * k, 0.5 * (wing[1] + corner[1])])
            fold = bezier(start, ctrl, end, 24)
            dark = line_mask(hw, [fold], 1.8 * k, 1.1 * k)
            shade(d, dark, -38.0, tint)
            cheek = (0.5 * (wing[0] + p[2 if side < 0 else 14, 0]) + side * 2 * k, wing[1] - 2 * k)
            shade(d, blob(hw, cheek, 8 * k, 6 * k) * (1 - dark), 14.0, tint)
            shade(d, blob(hw, (corner[0] + side * 1.5 * k, corner[1]), 1.6 * k, 1.6 * k), -26.0, tint)
            below = (corner[0] + side * 2.0 * k, corner[1] + 9 * k)
            shade(d, blob(hw, below, 6 * k, 3 * k), -10.0, tint)
    elif action == "frown":
        chin_c = np.array([cx, 0.5 * (p[57, 1] + p[8, 1]) + 1.0 * k])
        rx, ry = 0.42 * idn.mouth_half_width * k, 0.30 * (p[8, 1] - p[57, 1])
        spots = np.zeros(hw, np.float32)
        for _ in range(16):
            r, t = math.sqrt(rng.uniform(0, 1)), rng.uniform(0, 2 * math.pi)
            c = chin_c + np.array([r * rx * math.cos(t), r * ry * math.sin(t)])
            spots += blob(hw, c, rng.uniform(1.0, 1.8) * k, rng.uniform(1.0, 1.8) * k)
        spots = np.minimum(spots, 1.0)
        shade(d, spots, -24.0, tint)
        for side, corner_i in ((-1, 48), (1, 54)):
            corner = p[corner_i]
            line = bezier(corner + np.array([side * 1.0, 2.0]) * k, corner + np.array([side * 2.5, 8.0]) * k,
                           corner + np.array([side * 5.5, 15.0]) * k, 12)
            shade(d, line_mask(hw, [line], 1.5 * k, 1.0 * k), -30.0, tint)
            shade(d, blob(hw, corner + np.array([side * 3.0, 4.0]) * k, 4 * k, 3 * k), -12.0, tint)
        sulcus = np.array([(cx - 0.55 * idn.mouth_half_width * k, p[57, 1] + 3.0 * k),
                           (cx, p[57, 1] + 4.5 * k), (cx + 0.55 * idn.mouth_half_width * k, p[57, 1] + 3.0 * k)])
        shade(d, line_mask(hw, [spline(sulcus, 16)], 2.0 * k, 1.6 * k), -22.0, tint)
    elif action == "nose_wrinkle":
        curves = []
        for f, half in ((0.2, 6.0), (0.45, 7.0), (0.7, 7.5)):
            y = p[27, 1] + f * (p[29, 1] - p[27, 1])
            xs = np.linspace(cx - half * k, cx + half * k, 10)
            curves.append(np.stack([xs, y - 1.5 * k * (1 - ((xs - cx) / (half * k)) ** 2)], axis=1))
        wrinkles(curves, 34.0, thick=1.1, blur=0.8)
        for side in (-1, 1):  # oblique lines down the sides of the nose
            side_line = np.array([(cx + side * 6.5 * k, p[28, 1] + 1 * k), (cx + side * 10.0 * k, p[29, 1] - 1 * k)])
            wrinkles([side_line], 22.0, thick=1.0, blur=0.9)
        for side, wing_i in ((-1, 31), (1, 35)):
            wing = p[wing_i]
            line = bezier(wing + np.array([side * 2.0, -3.0]) * k, wing + np.array([side * 4.0, 3.0]) * k,
                           wing + np.array([side * 3.0, 9.0]) * k, 10)
            shade(d, line_mask(hw, [line], 1.5 * k, 1.0 * k), -28.0, tint)
        shade(d, blob(hw, (cx, p[33, 1] + 3.5 * k), 8 * k, 2.5 * k), -12.0, tint)
    elif action in ("left_brow_raise", "right_brow_raise"):
        idx: tuple[int, ...] = (22, 23, 24, 25, 26) if action.startswith("left") else (21, 20, 19, 18, 17)
        curves = []
        for lift, trim in ((6.0, 0.12), (11.0, 0.22)):
            c = brow_top(idx, lift)
            n = len(c)
            curves.append(c[int(n * trim): n - int(n * trim * 0.6)])
        wrinkles(curves, 30.0)
    elif action in ("left_brow_lower", "right_brow_lower"):
        left = action.startswith("left")
        idx = (22, 23, 24, 25, 26) if left else (21, 20, 19, 18, 17)
        band = brow_top(idx, 3.0)
        shade(d, line_mask(hw, [band[2:-4]], 3.0 * k, 2.2 * k), -18.0, tint)
        side = 1 if left else -1
        inner = p[idx[0]]
        crease = np.array([(inner[0] + side * 1.0 * k, inner[1] - 2.5 * k),
                           (inner[0] - side * 1.5 * k, inner[1] - 11.0 * k)])
        crease[:, 0] = np.where(side * (crease[:, 0] - cx) < 2 * k, cx + side * 2 * k, crease[:, 0])
        shade(d, line_mask(hw, [crease], 1.3 * k, 0.7 * k), -30.0, tint)
    elif action in ("left_eye_blink", "right_eye_blink"):
        idx = (42, 43, 44, 45, 46, 47) if action.startswith("left") else (36, 37, 38, 39, 40, 41)
        e = p[list(idx)]
        if base is None:
            raise ValueError("a blink's texture change needs the neutral texture (base)")
        em = poly_mask(hw, [spline(e, 40, closed=True)])

        def grow(m: np.ndarray, r: float) -> np.ndarray:
            n = 2 * max(1, int(round(r))) + 1
            return cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (n, n)))

        cover = cv2.GaussianBlur(grow(em, 2.2 * k), (0, 0), 0.7 * k)  # the eye and its lash lines
        ring = (grow(em, 6.0 * k) > 0.5) & ~(grow(em, 3.5 * k) > 0.5)
        lid = np.median(base[ring], axis=0).astype(np.float32) * np.float32(0.97)  # the skin around the eye
        d += cover[..., None] * (lid - base)  # the eye itself (white, iris, lashes) turns to eyelid
        lower = e[[3, 4, 5, 0]] if action.startswith("right") else e[[0, 5, 4, 3]]
        meet = spline(lower, 20) + np.array([0.0, -0.6 * k])
        lash = (0.8 * line_mask(hw, [meet], 1.4 * k, 0.6 * k))[..., None]
        d += lash * (np.array([30.0, 28.0, 32.0], np.float32) - (base + d))  # the lashes where the lids meet
        return d
    elif action == "jaw_open":
        chin = (cx, 0.5 * (p[57, 1] + p[8, 1]))
        shade(d, blob(hw, chin, 0.5 * idn.mouth_half_width * k, 0.22 * (p[8, 1] - p[57, 1])), 8.0, tint)
        shade(d, blob(hw, (cx, p[57, 1] + 3.5 * k), 0.55 * idn.mouth_half_width * k, 2.0 * k), -10.0, tint)
    return d * face_mask[..., None]
