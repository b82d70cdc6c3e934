"""A deterministic synthetic actor: face videos with ground truth (landmarks, action intensities, labels).

The test-suite and the demo need faces on which the appearance-model method
(§2: shape PCA, shape-free texture PCA, combined PCA; §3.1: the region-specific
training set) has something real to find. Each identity (an integer seed) is a
person with its own face outline, proportions, feature sizes and colours. Each
of the 10 actions of Table 1 moves landmarks *and* changes the texture inside
its own region (§3.1: 1, 3, 5 forehead with both brows; 2, 4, 6 lower face;
7, 8 the subject's left brow; 9, 10 the right brow), linearly in its intensity.

Rendering: a neutral texture of the identity is drawn once in a canonical
frame (the neutral landmarks plus a ring of head, hair and neck points and a
static border); each frame adds the action texture overlays weighted by their
intensities, then piecewise-affine warps that texture from the canonical
points to the posed points (expression displacements, then a small rigid head
motion). Slow lighting drift and Gaussian sensor noise are applied in the
image. The landmarks written out are exactly the posed points.

A *training* take follows §2: the three expressions of Table 1 (each a
forehead action together with a lower-face action), then the four eyebrow
actions one at a time, each ramping up, holding and ramping down between
neutral frames. A *performance* take has smooth, random, overlapping
trajectories of all 10 actions.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
from scipy.interpolate import CubicSpline

from ..actions import ACTIONS, EXPRESSIONS
from ..errors import FaceMapError
from ..io.files import check_writable, write_text_atomic
from ..io.landmarks import format_landmarks_csv
from ..io.trajectories import Trajectories, format_csv
from ..io.video import VideoWriter
from ..model.warp import rasterize_triangles, triangulate
from ..progress import progress

__all__ = [
    "PERFORMANCE_FRAMES",
    "TRAINING_FRAMES",
    "Identity",
    "SynthActor",
    "SynthTake",
    "TRAINING_SEGMENTS",
    "contact_sheet",
    "get_actor",
    "make_take",
    "render_expression",
    "synth_identity",
    "write_take",
]

N_POINTS = 77
BASE = 256.0  # all geometry is specified in pixels of a 256 x 256 image, then scaled
NOISE_SIGMA = 2.0

#: The training schedule of §2: each entry is performed together (ramp up, hold, ramp down).
TRAINING_SEGMENTS: tuple[tuple[str, ...], ...] = (
    *(EXPRESSIONS[e] for e in ("happiness", "sadness", "disgust")),
    ("left_brow_raise",),
    ("left_brow_lower",),
    ("right_brow_raise",),
    ("right_brow_lower",),
)
# Base training timing in frames (scaled to fit ``n_frames``).
_T_LEAD, _T_UP, _T_HOLD, _T_DOWN, _T_GAP = 16.0, 10.0, 30.0, 10.0, 14.0
_T_SEGMENT = _T_UP + _T_HOLD + _T_DOWN + _T_GAP
TRAINING_FRAMES = int(_T_LEAD + len(TRAINING_SEGMENTS) * _T_SEGMENT)  # 464
PERFORMANCE_FRAMES = 300
LABEL_THRESHOLD = 0.5

# ---------------------------------------------------------------------------------------------
# Identities
# ---------------------------------------------------------------------------------------------

_HAIR_PALETTE = ((28, 26, 30), (35, 48, 68), (45, 75, 110), (105, 165, 205), (40, 68, 135), (150, 150, 156))
_IRIS_PALETTE = ((40, 70, 110), (165, 120, 70), (85, 125, 80), (60, 105, 125), (125, 128, 120))


@dataclass(frozen=True)
class Identity:
    """One synthetic person. Lengths are pixels at 256 x 256; colours are BGR."""

    identity: int
    face_half_width: float  # half width of the face at jaw point 0 (ear level)
    lower_face_length: float  # jaw point 0 down to the chin
    jaw_squareness: float  # superellipse exponent of the jaw (2 = round, larger = squarer)
    jaw_taper: float  # narrowing of the lower jaw towards the chin
    forehead_height: float  # brow line up to the central forehead point
    eye_y: float
    eye_spacing: float  # centre to centre
    eye_width: float
    eye_height: float
    eye_tilt: float  # outer corners up (px)
    brow_gap: float  # eye centre up to the brow line
    brow_thickness: float
    brow_arch: float
    nose_length: float  # eye line down to the nose tip
    nose_width: float  # half width at the nostril wings
    mouth_gap: float  # nose base down to the lip line
    mouth_half_width: float
    upper_lip: float
    lower_lip: float
    hair_volume: float  # hairline up to the top of the hair
    hair_side: float  # face side out to the hair outline
    hairline: float  # forehead points up to the hairline
    skin_bgr: tuple[float, float, float]
    lip_bgr: tuple[float, float, float]
    hair_bgr: tuple[float, float, float]
    iris_bgr: tuple[float, float, float]
    background_bgr: tuple[float, float, float]
    detail_seed: int


def _seed_words(*parts: int | str) -> list[int]:
    out = []
    for p in parts:
        if isinstance(p, str):
            out.extend(p.encode())
        else:
            if p < 0:
                raise ValueError(f"seeds must be non-negative integers, got {p}")
            out.append(int(p))
    return out


def synth_identity(identity: int) -> Identity:
    """The per-person parameters of identity ``identity`` (a non-negative integer seed)."""
    rng = np.random.default_rng(_seed_words(int(identity), "identity"))
    u = rng.uniform
    tone = u(0.0, 1.0)
    light, dark = np.array([168.0, 194.0, 236.0]), np.array([56.0, 80.0, 122.0])
    skin = light * (1 - tone) + dark * tone + rng.normal(0, 3, 3)
    skin[2] += u(-4, 8)  # warmth
    lip = skin * np.array([0.72, 0.66, 0.98]) + np.array([10.0, 5.0, 12.0]) + rng.normal(0, 4, 3)
    hair = np.array(_HAIR_PALETTE[int(rng.integers(len(_HAIR_PALETTE)))], float) + rng.normal(0, 6, 3)
    iris = np.array(_IRIS_PALETTE[int(rng.integers(len(_IRIS_PALETTE)))], float) + rng.normal(0, 6, 3)
    hsv = np.uint8([[[int(u(0, 180)), int(u(40, 130)), int(u(120, 215))]]])
    bg = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(float)
    eye_y = u(106.0, 114.0)
    nose_length = u(38.0, 50.0)
    mouth_gap = u(14.0, 20.0)
    lower_lip = u(7.5, 11.5)
    mouth_y = eye_y + nose_length + 4.0 + mouth_gap
    lower_len = max(u(86.0, 102.0), mouth_y + lower_lip + 17.0 - (eye_y + 4.0))

    def col(c: np.ndarray) -> tuple[float, float, float]:
        c = np.clip(c, 8, 247)
        return (float(c[0]), float(c[1]), float(c[2]))

    return Identity(
        identity=int(identity), face_half_width=u(56.0, 68.0), lower_face_length=float(lower_len),
        jaw_squareness=u(1.8, 3.0), jaw_taper=u(0.0, 0.22), forehead_height=u(31.0, 39.0), eye_y=eye_y,
        eye_spacing=u(50.0, 60.0), eye_width=u(20.0, 26.0), eye_height=u(8.0, 11.5), eye_tilt=u(-1.0, 2.0),
        brow_gap=u(20.0, 25.0), brow_thickness=u(3.0, 6.5), brow_arch=u(2.5, 6.0), nose_length=nose_length,
        nose_width=u(12.5, 17.5), mouth_gap=mouth_gap, mouth_half_width=u(19.0, 26.0), upper_lip=u(5.0, 8.0),
        lower_lip=lower_lip, hair_volume=u(12.0, 24.0), hair_side=u(10.0, 18.0), hairline=u(8.0, 14.0),
        skin_bgr=col(skin), lip_bgr=col(lip), hair_bgr=col(hair), iris_bgr=col(iris), background_bgr=col(bg),
        detail_seed=int(rng.integers(0, 2**31 - 1)))


# ---------------------------------------------------------------------------------------------
# Geometry: neutral landmarks, ring and action displacements (base 256 pixels)
# ---------------------------------------------------------------------------------------------

def _mirror_index() -> np.ndarray:
    m = np.arange(N_POINTS)
    pairs = [(i, 16 - i) for i in range(17)]
    pairs += list(zip(range(17, 22), range(26, 21, -1)))
    pairs += [(31, 35), (32, 34), (36, 45), (37, 44), (38, 43), (39, 42), (40, 47), (41, 46)]
    pairs += [(48, 54), (49, 53), (50, 52), (55, 59), (56, 58), (60, 64), (61, 63), (65, 67)]
    pairs += [(68 + j, 76 - j) for j in range(9)]
    for a, b in pairs:
        m[a], m[b] = b, a
    return m


MIRROR = _mirror_index()


def _neutral_points(idn: Identity) -> np.ndarray:
    """The 77 neutral landmarks (base pixels)."""
    cx = BASE / 2
    p = np.zeros((N_POINTS, 2))
    a, ey = idn.face_half_width, idn.eye_y
    jaw0_y = ey + 4.0
    n = idn.jaw_squareness
    for i in range(17):
        phi = math.pi * i / 16
        c, s = math.cos(phi), math.sin(phi)
        xs = math.copysign(abs(c) ** (2 / n), c) * (1 - idn.jaw_taper * s ** 2)
        p[i] = (cx - a * xs, jaw0_y + idn.lower_face_length * s ** (2 / n))
    # eyes: right eye (image left) 36 outer .. 39 inner, 40, 41 lower; left eye 42 inner .. 45 outer
    ex, ew, eh = idn.eye_spacing / 2, idn.eye_width, idn.eye_height
    for side in (-1, 1):
        ecx = cx + side * ex
        outer = (ecx + side * ew / 2, ey - idn.eye_tilt)
        inner = (ecx - side * ew / 2, ey)
        up_o = (ecx + side * ew / 6, ey - eh / 2)
        up_i = (ecx - side * ew / 6, ey - eh / 2 + 0.3)
        lo_o = (ecx + side * ew / 6, ey + eh * 0.42)
        lo_i = (ecx - side * ew / 6, ey + eh * 0.40)
        if side < 0:
            p[36], p[37], p[38], p[39], p[40], p[41] = outer, up_o, up_i, inner, lo_i, lo_o
        else:
            p[42], p[43], p[44], p[45], p[46], p[47] = inner, up_i, up_o, outer, lo_o, lo_i
    # brows: 17 (outer) .. 21 (inner) on the image left; 22 (inner) .. 26 (outer) on the image right
    by = ey - idn.brow_gap
    bi, bo = ex - ew / 2 - 3.0, ex + ew / 2 + 6.0
    for k in range(5):
        t = k / 4  # inner -> outer
        x = bi + t * (bo - bi)
        y = by - idn.brow_arch * max(0.0, 1 - ((t - 0.6) / 0.62) ** 2) + 1.5 * t ** 3
        p[22 + k] = (cx + x, y)
        p[21 - k] = (cx - x, y)
    # nose
    nl, nw = idn.nose_length, idn.nose_width
    p[27] = (cx, ey - 1.0)
    p[28] = (cx, ey + nl * 0.32)
    p[29] = (cx, ey + nl * 0.64)
    p[30] = (cx, ey + nl)
    base_y = ey + nl + 4.0
    p[31], p[32], p[33] = (cx - nw, base_y - 3.0), (cx - nw * 0.5, base_y + 0.5), (cx, base_y + 1.5)
    p[34], p[35] = (cx + nw * 0.5, base_y + 0.5), (cx + nw, base_y - 3.0)
    # lips
    my = base_y + idn.mouth_gap
    mw, ul, ll = idn.mouth_half_width, idn.upper_lip, idn.lower_lip
    p[48], p[54] = (cx - mw, my), (cx + mw, my)
    p[49], p[53] = (cx - 0.62 * mw, my - ul * 0.80), (cx + 0.62 * mw, my - ul * 0.80)
    p[50], p[52] = (cx - 0.22 * mw, my - ul * 1.05), (cx + 0.22 * mw, my - ul * 1.05)
    p[51] = (cx, my - ul * 0.82)
    p[55], p[59] = (cx + 0.60 * mw, my + ll * 0.78), (cx - 0.60 * mw, my + ll * 0.78)
    p[56], p[58] = (cx + 0.28 * mw, my + ll * 0.98), (cx - 0.28 * mw, my + ll * 0.98)
    p[57] = (cx, my + ll)
    g = 1.0
    p[60], p[64] = (cx - 0.86 * mw, my), (cx + 0.86 * mw, my)
    p[61], p[62], p[63] = (cx - 0.4 * mw, my - g), (cx, my - g), (cx + 0.4 * mw, my - g)
    p[65], p[66], p[67] = (cx + 0.4 * mw, my + g), (cx, my + g), (cx - 0.4 * mw, my + g)
    # forehead 68 (subject's right temple, image left) .. 76
    fw = a * 0.93
    for j in range(9):
        t = (j - 4) / 4
        p[68 + j] = (cx + t * fw, by - idn.forehead_height * (0.55 + 0.45 * (1 - t * t)))
    return p


def _midline_points(pts: np.ndarray, disp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Warp vertices on the face's centre line between the brows (not landmarks).

    They split the mesh at the midline so that a single brow's action cannot
    drag pixels on the other side of the face; the symmetric forehead actions
    move them with the inner brow ends. Returns points (H, 2) and their
    displacements (10, H, 2), base pixels.
    """
    cx = BASE / 2
    g_y = 0.5 * (pts[21, 1] + pts[22, 1]) + 2.0
    top = pts[72, 1]
    ys = [g_y - f * (g_y - top) for f in (0.0, 0.25, 0.5, 0.75)] + [0.5 * (g_y + pts[27, 1])]
    hidden = np.array([(cx, y) for y in ys])
    hd = np.zeros((len(ACTIONS), len(hidden), 2))
    for a in ("surprised_forehead", "sad_forehead", "annoyed_forehead"):
        j = ACTIONS.index(a)
        inner = 0.5 * (disp[j, 21, 1] + disp[j, 22, 1])
        for h, f in enumerate((0.0, 0.25, 0.5, 0.75)):
            hd[j, h, 1] = (1 - f) * 0.8 * inner + f * disp[j, 72, 1]
        hd[j, 4, 1] = 0.3 * inner
    return hidden, hd


def _ring_points(idn: Identity, pts: np.ndarray) -> tuple[np.ndarray, int]:
    """Head/hair outline and neck points that move rigidly with the head (base pixels).

    Returns the points and how many of them are the hair outline (they come first).
    """
    cx = BASE / 2
    a = idn.face_half_width
    hair_top = pts[72, 1] - idn.hairline - idn.hair_volume
    cy = idn.eye_y - 6.0
    ax, ay = a + idn.hair_side, cy - hair_top
    psi = np.radians(np.linspace(-24.0, 204.0, 27))
    hair = np.stack([cx + ax * np.cos(psi), cy - ay * np.sin(psi)], axis=1)
    # keep the hair outline's lower ends clear of the jaw
    jaw = pts[:17]
    for k in range(len(hair)):
        d = np.min(np.linalg.norm(jaw - hair[k], axis=1))
        if d < 9.0 and hair[k, 1] > idn.eye_y:
            hair[k, 0] += np.sign(hair[k, 0] - cx) * (9.0 - d)
    # an outline just outside the lower jaw, then the neck
    outline = []
    centre = np.array([cx, idn.eye_y + 10.0])
    for i in range(4, 13):
        v = jaw[i] - centre
        outline.append(jaw[i] + 11.0 * v / np.linalg.norm(v))
    neck_w = a * 0.58
    neck = [(cx - neck_w, BASE + 12.0), (cx + neck_w, BASE + 12.0), (cx, BASE + 12.0),
            (cx - a - 40.0, BASE + 12.0), (cx + a + 40.0, BASE + 12.0)]
    ring = np.concatenate([hair, np.array(outline), np.array(neck)])
    return ring, len(hair)


def _border_points(size: tuple[int, int], scale: float) -> np.ndarray:
    """Static points outside the image so that the warp covers every pixel (output pixels)."""
    w, h = size
    m = max(40.0, 48.0 * scale)
    xs = (-m, 0.2 * w, 0.5 * w, 0.8 * w, w + m)
    ys = (-m, 0.5 * h, 0.75 * h, h + m)
    pts = [(x, -m) for x in xs] + [(x, h + m) for x in xs]
    pts += [(-m, y) for y in ys[1:-1]] + [(w + m, y) for y in ys[1:-1]]
    return np.array(pts, dtype=np.float64)


# Displacements (outward dx, dy) at intensity 1 for points on the image right (subject's left) or on the
# centre line; ``_sym`` mirrors them to the image left. Base pixels. Outward = away from the centre line.
_BROW_L = (22, 23, 24, 25, 26)  # inner -> outer, subject's left brow
_BROW_R = (21, 20, 19, 18, 17)  # inner -> outer, subject's right brow
_FORE_L = (72, 73, 74, 75, 76)  # centre -> subject's left temple
_FORE_R = (72, 71, 70, 69, 68)


def _brow_table(brow: Sequence[int], out: Sequence[float], dy: Sequence[float]) -> dict[int, tuple[float, float]]:
    return {i: (o, d) for i, o, d in zip(brow, out, dy)}


_SURPRISED = {**_brow_table(_BROW_L, (0.5, 0.5, 0, 0, 0), (-8.0, -9.5, -10.0, -9.5, -8.5)),
              72: (0, -3.5), 73: (0, -3.3), 74: (0, -3.0), 75: (0, -2.5), 76: (0, -2.0)}
_SMILE = {54: (7.0, -6.0), 53: (3.5, -3.0), 52: (1.5, -1.5), 51: (0, -1.0), 55: (4.0, -3.5), 56: (1.5, -1.5),
          57: (0, 0.0), 64: (6.0, -5.5), 63: (2.0, -2.0), 62: (0, -1.0), 65: (2.0, -2.5), 66: (0, -0.8),
          9: (0.5, -0.5), 10: (1.0, -1.0), 11: (1.5, -2.0), 12: (1.5, -2.0), 13: (1.0, -2.0), 14: (0.5, -1.0),
          34: (0.5, -0.5), 35: (1.5, -1.0)}
_SAD = {**_brow_table(_BROW_L, (-1.5, -1.0, -0.5, 0, 0), (-9.0, -6.0, -3.0, -1.0, 0.0)), 72: (0, -1.5), 73: (0, -1.0)}
_FROWN = {54: (-1.5, 6.0), 53: (-0.5, 2.0), 52: (0, 0.0), 51: (0, -0.5), 55: (0, 2.5), 56: (0, -0.5), 57: (0, -2.5),
          64: (-1.5, 5.5), 63: (0, 0.5), 62: (0, -0.5), 65: (0, 1.0), 66: (0, -0.5),
          8: (0, -2.5), 9: (0.3, -2.0), 10: (0.5, -1.0)}
_ANNOYED = {**_brow_table(_BROW_L, (-4.0, -3.0, -2.0, -1.0, -0.5), (7.0, 6.0, 5.0, 4.0, 3.0)), 72: (0, 1.0), 73: (0, 0.5)}
_NOSE = {35: (1.5, -5.0), 34: (0.5, -4.0), 33: (0, -3.0), 30: (0, -2.0), 29: (0, -1.5), 28: (0, -0.8),
         54: (-0.5, -1.5), 53: (0, -3.5), 52: (0, -4.5), 51: (0, -4.5), 64: (0, -1.0), 63: (0, -2.5), 62: (0, -3.0),
         55: (0, -0.5)}
_BROW_RAISE = {**_brow_table(_BROW_L, (0, 0, 0, 0, 0), (-8.0, -9.0, -10.0, -9.5, -8.5)),
               73: (0, -1.0), 74: (0, -1.5), 75: (0, -1.5), 76: (0, -1.0)}
_BROW_LOWER = {**_brow_table(_BROW_L, (-2.0, -1.5, -1.0, -0.5, 0.0), (6.5, 6.0, 5.5, 4.5, 3.5)), 73: (0, 0.5)}


def _table_to_field(table: dict[int, tuple[float, float]], pts: np.ndarray, mirror: bool) -> np.ndarray:
    """(77, 2) displacement from an image-right table, mirrored to the image left when ``mirror``."""
    d = np.zeros((N_POINTS, 2))
    cx = BASE / 2
    for i, (o, dy) in table.items():
        side = 0.0 if abs(pts[i, 0] - cx) < 1e-6 else np.sign(pts[i, 0] - cx)
        d[i] = (o * side, dy)
        if mirror and MIRROR[i] != i:
            j = MIRROR[i]
            d[j] = (-o * side, dy)
    return d


def _one_side(table: dict[int, tuple[float, float]], pts: np.ndarray, to_right: bool) -> np.ndarray:
    """A left-brow table as is, or moved onto the subject's right brow (image left)."""
    d = _table_to_field(table, pts, mirror=False)
    if not to_right:
        return d
    out = np.zeros_like(d)
    for i in range(N_POINTS):
        if d[i].any():
            out[MIRROR[i]] = (-d[i, 0], d[i, 1])
    return out


def _displacements(pts: np.ndarray) -> np.ndarray:
    """(10, 77, 2) landmark displacement of each action at intensity 1 (base pixels)."""
    fields = {
        "surprised_forehead": _table_to_field(_SURPRISED, pts, True),
        "smile": _table_to_field(_SMILE, pts, True),
        "sad_forehead": _table_to_field(_SAD, pts, True),
        "frown": _table_to_field(_FROWN, pts, True),
        "annoyed_forehead": _table_to_field(_ANNOYED, pts, True),
        "nose_wrinkle": _table_to_field(_NOSE, pts, True),
        "left_brow_raise": _one_side(_BROW_RAISE, pts, False),
        "left_brow_lower": _one_side(_BROW_LOWER, pts, False),
        "right_brow_raise": _one_side(_BROW_RAISE, pts, True),
        "right_brow_lower": _one_side(_BROW_LOWER, pts, True),
    }
    return np.stack([fields[a] for a in ACTIONS])


# ---------------------------------------------------------------------------------------------
# Drawing helpers (float32 BGR images, coordinates in output pixels)
# ---------------------------------------------------------------------------------------------

_SHIFT = 4
_SUB = 1 << _SHIFT


def _ipts(pts: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(pts, dtype=np.float64) * _SUB).astype(np.int32).reshape(-1, 1, 2)


def _poly_mask(hw: tuple[int, int], polys: Sequence[np.ndarray]) -> np.ndarray:
    m = np.zeros(hw, np.uint8)
    cv2.fillPoly(m, [_ipts(p) for p in polys], 255, cv2.LINE_AA, shift=_SHIFT)
    return m.astype(np.float32) / 255.0


def _line_mask(hw: tuple[int, int], curves: Sequence[np.ndarray], thickness: float, blur: float) -> np.ndarray:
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


def _blob(hw: tuple[int, int], centre: Sequence[float], sx: float, sy: float, angle: float = 0.0) -> np.ndarray:
    h, w = hw
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    c, s = math.cos(angle), math.sin(angle)
    dx, dy = x - centre[0], y - centre[1]
    u = (c * dx + s * dy) / sx
    v = (-s * dx + c * dy) / sy
    return np.exp(-0.5 * (u * u + v * v)).astype(np.float32)


def _blend(img: np.ndarray, mask: np.ndarray, colour: Sequence[float] | np.ndarray, alpha: float = 1.0) -> None:
    m = (mask * alpha)[..., None]
    img += m * (np.asarray(colour, np.float32).reshape(1, 1, -1) - img)


def _shade(img: np.ndarray, mask: np.ndarray, amount: float, tint: np.ndarray) -> None:
    """Add ``amount`` grey levels (negative = darker) weighted by ``mask``, tinted like the skin."""
    img += (mask * amount)[..., None] * tint.reshape(1, 1, 3)


def _smooth_noise(rng: np.random.Generator, hw: tuple[int, int], sigma: float) -> np.ndarray:
    n = rng.standard_normal(hw).astype(np.float32)
    n = cv2.GaussianBlur(n, (0, 0), sigma)
    return n / max(float(n.std()), 1e-6)


def _spline(pts: np.ndarray, n: int = 32, closed: bool = False) -> np.ndarray:
    p = np.asarray(pts, dtype=np.float64)
    if closed:
        p = np.concatenate([p, p[:1]])
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1)
    t = np.concatenate([[0.0], np.cumsum(np.maximum(seg, 1e-6))])
    cs = CubicSpline(t, p, bc_type="periodic" if closed else "natural")
    return cs(np.linspace(0, t[-1], n))


def _bezier(p0: Sequence[float], p1: Sequence[float], p2: Sequence[float], n: int = 20) -> np.ndarray:
    t = np.linspace(0, 1, n)[:, None]
    a, b, c = np.asarray(p0, float), np.asarray(p1, float), np.asarray(p2, float)
    return (1 - t) ** 2 * a + 2 * (1 - t) * t * b + t ** 2 * c


def _stroke_polygon(centre: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """Polygon around a curve with the given full widths along it."""
    d = np.gradient(centre, axis=0)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    nrm = np.stack([-d[:, 1], d[:, 0]], axis=1)
    top = centre + nrm * widths[:, None] / 2
    bot = centre - nrm * widths[:, None] / 2
    return np.concatenate([top, bot[::-1]])


def _warp(src_image: np.ndarray, src_points: np.ndarray, dst_points: np.ndarray, triangles: np.ndarray,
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


# ---------------------------------------------------------------------------------------------
# The actor: canonical geometry, neutral texture, action overlays, per-frame rendering
# ---------------------------------------------------------------------------------------------

@dataclass
class _Overlay:
    y0: int
    y1: int
    x0: int
    x1: int
    delta: np.ndarray  # (y1-y0, x1-x0, 3) float32


class SynthActor:
    """One identity rendered at one image size.

    ``points`` are the neutral landmarks (77, 2) in output pixels; ``displacements``
    (10, 77, 2) the landmark motion of each action at intensity 1; ``base`` the
    neutral canonical texture and ``overlays`` each action's texture change at
    intensity 1, both in the canonical frame.
    """

    def __init__(self, identity: int, size: tuple[int, int] = (256, 256)):
        self.identity = synth_identity(identity)
        self.size = (int(size[0]), int(size[1]))
        w, h = self.size
        if w < 64 or h < 64:
            raise ValueError(f"synthetic frames need at least 64 x 64 pixels, got {w} x {h}")
        self.scale = min(w, h) / BASE
        idn = self.identity
        neutral = _neutral_points(idn)
        ring, self._n_hair = _ring_points(idn, neutral)
        self.points = self._to_image(neutral)
        self.ring = self._to_image(ring)
        self.border = _border_points(self.size, self.scale)
        self.displacements = _displacements(neutral) * self.scale
        hidden, hidden_disp = _midline_points(neutral, self.displacements / self.scale)
        self.hidden = self._to_image(hidden)
        self.hidden_displacements = hidden_disp * self.scale
        self.all_points = np.concatenate([self.points, self.hidden, self.ring, self.border])
        self.triangles = triangulate(self.all_points)
        self.centre = 0.5 * (self.points[[36, 45]].mean(axis=0) + self.points[[48, 54]].mean(axis=0))
        self._tint = np.asarray(idn.skin_bgr, np.float32) / float(np.mean(idn.skin_bgr))
        self.base = self._draw_base()
        self.overlays = [self._crop(self._draw_overlay(a)) for a in ACTIONS]
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self._grid = (xx, yy)
        self._gx = (xx - w / 2) / (w / 2)
        self._gy = (yy - h / 2) / (h / 2)

    # -- geometry ---------------------------------------------------------------------------
    def _to_image(self, p: np.ndarray) -> np.ndarray:
        w, h = self.size
        return (np.asarray(p, np.float64) - BASE / 2) * self.scale + np.array([w / 2, h / 2])

    def shape(self, intensities: np.ndarray | Sequence[float]) -> np.ndarray:
        """Landmarks (77, 2) with these action intensities (ACTIONS order), no head motion."""
        wv = np.asarray(intensities, np.float64).reshape(len(ACTIONS))
        return self.points + np.tensordot(wv, self.displacements, axes=1)

    def rigid(self, pts: np.ndarray, pose: Sequence[float] | np.ndarray | None) -> np.ndarray:
        """Apply a head pose (tx, ty, log-scale, rotation in radians) about the face centre."""
        if pose is None:
            return pts
        tx, ty, ls, rot = (float(v) for v in pose)
        s = math.exp(ls)
        c, sn = math.cos(rot), math.sin(rot)
        r = np.array([[c, -sn], [sn, c]]) * s
        return (pts - self.centre) @ r.T + self.centre + np.array([tx, ty])

    def posed(self, intensities: np.ndarray | Sequence[float], pose: Sequence[float] | np.ndarray | None = None
              ) -> np.ndarray:
        """The true image landmarks (77, 2) for these intensities and head pose."""
        return self.rigid(self.shape(intensities), pose)

    def mesh_points(self, intensities: np.ndarray | Sequence[float], pose: Sequence[float] | np.ndarray | None = None
                    ) -> np.ndarray:
        """Every warp vertex (landmarks, hidden midline points, head ring, border) for this pose."""
        wv = np.asarray(intensities, np.float64).reshape(len(ACTIONS))
        hidden = self.hidden + np.tensordot(wv, self.hidden_displacements, axes=1)
        return np.concatenate([self.rigid(self.shape(wv), pose), self.rigid(hidden, pose), self.rigid(self.ring, pose),
                               self.border])

    # -- rendering --------------------------------------------------------------------------
    def texture(self, intensities: np.ndarray | Sequence[float]) -> np.ndarray:
        """The canonical texture (h, w, 3) float32 with the action overlays added."""
        wv = np.asarray(intensities, np.float64).reshape(len(ACTIONS))
        tex = self.base.copy()
        for wgt, ov in zip(wv, self.overlays):
            if abs(wgt) > 1e-4:
                tex[ov.y0:ov.y1, ov.x0:ov.x1] += np.float32(wgt) * ov.delta
        return tex

    def render(self, intensities: np.ndarray | Sequence[float], pose: Sequence[float] | np.ndarray | None = None,
               lighting: Sequence[float] | np.ndarray | None = None, noise_seed: Sequence[int] | None = None,
               noise_sigma: float = NOISE_SIGMA) -> tuple[np.ndarray, np.ndarray]:
        """Render one BGR uint8 frame; returns (frame, landmarks (77, 2)).

        ``lighting`` is (gain, offset, x-gradient, y-gradient); ``noise_seed`` seeds the
        sensor noise (no noise when None).
        """
        lm = self.posed(intensities, pose)
        dst = self.mesh_points(intensities, pose)
        out = _warp(self.texture(intensities), self.all_points, dst, self.triangles, self.size, self._grid)
        if lighting is not None:
            gain, offset, gx, gy = (np.float32(v) for v in lighting)
            out *= (gain * (1.0 + gx * self._gx + gy * self._gy))[..., None]
            out += offset
        if noise_seed is not None and noise_sigma > 0:
            rng = np.random.default_rng(list(noise_seed))
            out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(noise_sigma)
        np.clip(out, 0, 255, out=out)
        return (out + 0.5).astype(np.uint8), lm

    # -- drawing ----------------------------------------------------------------------------
    def _crop(self, delta: np.ndarray) -> _Overlay:
        nz = np.abs(delta).max(axis=2) > 0.05
        if not nz.any():
            return _Overlay(0, 1, 0, 1, np.zeros((1, 1, 3), np.float32))
        ys, xs = np.nonzero(nz)
        y0, y1, x0, x1 = ys.min(), ys.max() + 1, xs.min(), xs.max() + 1
        return _Overlay(int(y0), int(y1), int(x0), int(x1), np.ascontiguousarray(delta[y0:y1, x0:x1]))

    def _draw_base(self) -> np.ndarray:
        idn, k, p = self.identity, self.scale, self.points
        w, h = self.size
        hw = (h, w)
        rng = np.random.default_rng([idn.detail_seed, 1])
        skin = np.asarray(idn.skin_bgr, np.float32)
        tint = self._tint
        img = np.empty((h, w, 3), np.float32)
        # background: vertical gradient with a soft vignette
        bg = np.asarray(idn.background_bgr, np.float32)
        ramp = np.linspace(1.08, 0.82, h, dtype=np.float32)[:, None, None]
        img[:] = bg * ramp
        _shade(img, _smooth_noise(rng, hw, 18 * k), 5.0, np.ones(3, np.float32))
        ring, nh = self.ring, self._n_hair
        # neck and shoulders
        jaw = p[:17]
        neck_w = (jaw[12, 0] - jaw[4, 0]) * 0.42
        cx = p[27, 0]
        neck = np.array([(cx - neck_w, jaw[5, 1] - 8 * k), (cx + neck_w, jaw[11, 1] - 8 * k),
                         (cx + neck_w * 1.08, h + 20), (cx - neck_w * 1.08, h + 20)])
        _blend(img, _poly_mask(hw, [neck]), skin * 0.80)
        _shade(img, _poly_mask(hw, [neck]) * _blob(hw, (cx, jaw[8, 1] + 6 * k), 40 * k, 9 * k), -35.0, tint)
        shirt_top = jaw[8, 1] + 34 * k
        shirt = np.array([(cx - neck_w * 1.1, shirt_top), (cx, shirt_top + 10 * k), (cx + neck_w * 1.1, shirt_top),
                          (cx + neck_w * 3.2, shirt_top + 16 * k), (cx + neck_w * 3.5, h + 20),
                          (cx - neck_w * 3.5, h + 20), (cx - neck_w * 3.2, shirt_top + 16 * k)])
        shirt_col = np.array([bg[1] * 0.5 + 30, bg[2] * 0.4 + 20, bg[0] * 0.5 + 25], np.float32)
        _blend(img, _poly_mask(hw, [shirt]), shirt_col)
        # hair: the outline polygon, with streaky texture
        hair_poly = ring[:nh]
        hair_mask = _poly_mask(hw, [hair_poly])
        hair = np.asarray(idn.hair_bgr, np.float32)
        _blend(img, hair_mask, hair)
        streak = rng.standard_normal(hw).astype(np.float32)
        streak = cv2.GaussianBlur(streak, (0, 0), sigmaX=0.8 * k, sigmaY=5 * k)
        streak /= max(float(streak.std()), 1e-6)
        img += (hair_mask * streak * (8 + 0.06 * float(hair.mean())))[..., None]
        # ears
        for side, j in ((-1, 1), (1, 15)):
            ear_c = (jaw[j, 0] + side * 4 * k, jaw[j, 1] - 2 * k)
            ear = cv2.ellipse2Poly((int(ear_c[0] * _SUB), int(ear_c[1] * _SUB)),
                                   (int(7 * k * _SUB), int(15 * k * _SUB)), 0, 0, 360, 10)
            em = _poly_mask(hw, [ear.astype(np.float64) / _SUB])
            _blend(img, em, skin * 0.88)
            _shade(img, em * _blob(hw, (ear_c[0] + side * 1.5 * k, ear_c[1]), 2.5 * k, 8 * k), -30.0, tint)
        # face skin: jaw then the hairline above the forehead points
        fore = p[68:77]
        hairline = fore.copy()
        hairline[:, 1] -= idn.hairline * k
        hairline[:, 0] = cx + (hairline[:, 0] - cx) * 1.04
        face_poly = np.concatenate([_spline(jaw, 48), _spline(hairline[::-1], 24)])
        face = _poly_mask(hw, [face_poly])
        face = cv2.GaussianBlur(face, (0, 0), 0.7 * k)
        self._face_mask = face
        _blend(img, face, skin)
        # low-frequency shading: darker towards the face outline, a lit forehead, warm cheeks
        fc = (cx, p[30, 1] - 10 * k)
        edge = 1.0 - _blob(hw, fc, (jaw[16, 0] - jaw[0, 0]) * 0.42, (jaw[8, 1] - fore[4, 1]) * 0.46)
        _shade(img, face * edge, -30.0, tint)
        _shade(img, face * _blob(hw, (cx, fore[4, 1] + 10 * k), 26 * k, 12 * k), 10.0, tint)
        for side in (-1, 1):
            cheek = (cx + side * 0.55 * idn.face_half_width * k, p[30, 1] + 2 * k)
            b = face * _blob(hw, cheek, 12 * k, 9 * k)
            img += (b * 7.0)[..., None] * np.array([-0.6, -0.4, 1.0], np.float32)
            # eye socket shadow
            ec = p[[36, 39]].mean(axis=0) if side < 0 else p[[42, 45]].mean(axis=0)
            _shade(img, face * _blob(hw, (ec[0], ec[1] - 3 * k), 12 * k, 7 * k), -16.0, tint)
        # mild blotchy detail so texture PCA is not trivial
        detail = 3.0 * _smooth_noise(rng, hw, 4.0 * k) + 1.5 * _smooth_noise(rng, hw, 1.2 * k)
        _shade(img, face * detail, 1.0, tint)
        # nose
        for side in (-1, 1):
            ridge = np.array([(cx + side * 5.5 * k, p[27, 1] + 2 * k), (cx + side * 6.5 * k, p[29, 1]),
                              (cx + side * 9 * k, p[30, 1] - 1 * k)])
            _shade(img, _line_mask(hw, [_spline(ridge, 16)], 2 * k, 2.2 * k), -16.0, tint)
            wing = p[31] if side < 0 else p[35]
            arc = _bezier(wing + np.array([side * -1.0, -7.0]) * k, wing + np.array([side * 4.0, -1.0]) * k,
                          wing + np.array([side * -1.5, 4.0]) * k)
            _shade(img, _line_mask(hw, [arc], 1.5 * k, 0.9 * k), -30.0, tint)
            nost = p[32] if side < 0 else p[34]
            _shade(img, _blob(hw, (nost[0] - side * 0.5 * k, nost[1] - 2.0 * k), 2.6 * k, 1.5 * k, 0.25 * side),
                   -70.0, tint)
        _shade(img, _blob(hw, (cx, p[29, 1]), 2.5 * k, 9 * k), 12.0, tint)
        _shade(img, _blob(hw, (cx, p[30, 1] - 1.5 * k), 4.5 * k, 3.5 * k), 12.0, tint)
        _shade(img, _blob(hw, (cx, p[33, 1] + 3 * k), 9 * k, 2.5 * k), -14.0, tint)
        # philtrum
        for side in (-1, 1):
            phil = np.array([(cx + side * 2.0 * k, p[33, 1] + 2 * k), p[50 if side < 0 else 52]])
            _shade(img, _line_mask(hw, [phil], 1.0, 1.0 * k), -9.0, tint)
        # eyes
        for side, idx in ((-1, (36, 37, 38, 39, 40, 41)), (1, (42, 43, 44, 45, 46, 47))):
            e = p[list(idx)]
            poly = _spline(e, 40, closed=True)
            em = _poly_mask(hw, [poly])
            white = np.array([218, 224, 230], np.float32) * (0.9 + 0.1 * skin.mean() / 200)
            _blend(img, em, white)
            ec = e.mean(axis=0)
            r_iris = idn.eye_height * 0.56 * k
            im = _poly_mask(hw, [cv2.ellipse2Poly((int(ec[0] * _SUB), int((ec[1] - 0.3 * k) * _SUB)),
                                                  (int(r_iris * _SUB), int(r_iris * _SUB)), 0, 0, 360, 8)
                                 .astype(np.float64) / _SUB]) * em
            _blend(img, im, np.asarray(idn.iris_bgr, np.float32))
            _blend(img, _blob(hw, (ec[0], ec[1] - 0.3 * k), r_iris * 0.42, r_iris * 0.42) * em * 1.6, (18, 15, 15),
                   alpha=0.62)
            _blend(img, _blob(hw, (ec[0] + 1.2 * k, ec[1] - 1.5 * k), 0.8 * k, 0.8 * k) * em, (250, 250, 250),
                   alpha=0.8)
            upper = e[[0, 1, 2, 3]] if side < 0 else e[[3, 2, 1, 0]]
            lower = e[[3, 4, 5, 0]] if side < 0 else e[[0, 5, 4, 3]]
            _blend(img, _line_mask(hw, [_spline(upper, 20)], 2.0 * k, 0.5 * k), (30, 28, 32), alpha=0.9)
            _shade(img, _line_mask(hw, [_spline(lower, 20)], 1.0, 0.6 * k), -35.0, tint)
            crease = _spline(upper, 20) + np.array([0, -3.5 * k])
            crease[:, 0] = ec[0] + (crease[:, 0] - ec[0]) * 0.9
            _shade(img, _line_mask(hw, [crease], 1.0, 1.0 * k), -22.0, tint)
        # brows: thick dark strokes, tapering outwards, with hair texture
        brow_col = np.asarray(idn.hair_bgr, np.float32) * 0.5 + np.float32(14.0)
        bmask = np.zeros(hw, np.float32)
        for idx in ((21, 20, 19, 18, 17), (22, 23, 24, 25, 26)):  # inner -> outer
            c = _spline(p[list(idx)], 30)
            t = np.linspace(0, 1, len(c))
            wdt = idn.brow_thickness * k * (1.05 - 0.55 * t ** 1.5) * np.minimum(1.0, 0.55 + 3.0 * t)
            bmask = np.maximum(bmask, _poly_mask(hw, [_stroke_polygon(c, wdt)]))
        bmask = cv2.GaussianBlur(bmask, (0, 0), 0.6 * k)
        hairs = rng.standard_normal(hw).astype(np.float32)
        hairs = cv2.GaussianBlur(hairs, (0, 0), sigmaX=1.6 * k, sigmaY=0.5 * k)
        hairs /= max(float(hairs.std()), 1e-6)
        _blend(img, bmask, brow_col, alpha=0.88)
        img += (bmask * hairs * 5.0)[..., None]
        # lips
        lip = np.asarray(idn.lip_bgr, np.float32)
        upper_out = _spline(p[48:55], 28)
        lower_out = _spline(p[[54, 55, 56, 57, 58, 59, 48]], 28)
        inner_up = _spline(p[60:65], 20)
        inner_lo = _spline(p[[64, 65, 66, 67, 60]], 20)
        up_m = _poly_mask(hw, [np.concatenate([upper_out, inner_up[::-1]])])
        lo_m = _poly_mask(hw, [np.concatenate([lower_out, inner_lo[::-1]])])
        _blend(img, up_m, lip * 0.9)
        _blend(img, lo_m, lip)
        _shade(img, lo_m * _blob(hw, (cx, p[57, 1] - idn.lower_lip * 0.45 * k), 9 * k, 2.5 * k), 22.0, tint)
        gap_m = _poly_mask(hw, [np.concatenate([inner_up, inner_lo[::-1]])])
        _blend(img, gap_m, (35, 28, 40), alpha=0.9)
        _blend(img, _line_mask(hw, [np.concatenate([p[[48]], inner_up, p[[54]]])], 1.0, 0.6 * k), (45, 35, 55),
               alpha=0.85)
        _shade(img, _blob(hw, (cx, p[57, 1] + 4 * k), 10 * k, 2.5 * k), -14.0, tint)
        _shade(img, face * _blob(hw, (cx, (p[57, 1] + p[8, 1]) / 2 + 2 * k), 9 * k, 5 * k), 7.0, tint)
        return img

    def _draw_overlay(self, action: str) -> np.ndarray:
        """The texture change (h, w, 3) of ``action`` at intensity 1, in the canonical frame."""
        idn, k, p = self.identity, self.scale, self.points
        w, h = self.size
        hw = (h, w)
        d = np.zeros((h, w, 3), np.float32)
        tint = self._tint
        rng = np.random.default_rng([idn.detail_seed, 2, ACTIONS.index(action)])
        cx = p[27, 0]

        def wrinkles(curves: list[np.ndarray], amp: float, thick: float = 1.2, blur: float = 0.7,
                     light: float = 0.35) -> None:
            dark = _line_mask(hw, curves, thick * k, blur * k)
            lit = _line_mask(hw, [c + np.array([0.0, -1.8 * k]) for c in curves], thick * k, 1.2 * k)
            _shade(d, dark, -amp, tint)
            _shade(d, lit * (1 - dark), amp * light, tint)

        def brow_top(idx: Sequence[int], lift: float) -> np.ndarray:
            c = _spline(p[list(idx)], 24)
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
                _shade(d, _blob(hw, (p[i, 0], p[i, 1] - 6 * k), 4 * k, 3 * k), -12.0, tint)
        elif action == "annoyed_forehead":
            y_in = 0.5 * (p[21, 1] + p[22, 1])
            curves = []
            for side, dx in ((-1, 3.2), (1, 3.2), (1, 7.5)):
                top = (cx + side * (dx + 1.0) * k, y_in - 12 * k)
                bot = (cx + side * dx * k, y_in + 1.0 * k)
                curves.append(_bezier(top, (cx + side * (dx - 0.6) * k, y_in - 5 * k), bot, 10))
            curves[2][:, 0] = 2 * cx - curves[2][:, 0]  # a third, shorter line on the other side
            curves[2] = curves[2][3:]
            dark = _line_mask(hw, curves, 1.3 * k, 0.6 * k)
            _shade(d, dark, -36.0, tint)
            _shade(d, _blob(hw, (cx, y_in - 4 * k), 9 * k, 6 * k) * (1 - dark), -10.0, tint)
            for i in (21, 22):
                _shade(d, _blob(hw, (p[i, 0], p[i, 1] - 2 * k), 4 * k, 2.5 * k), -10.0, tint)
        elif action == "smile":
            for side, wing_i, corner_i in ((-1, 31, 48), (1, 35, 54)):
                wing, corner = p[wing_i], p[corner_i]
                start = wing + np.array([side * 3.0, -4.0]) * k
                end = corner + np.array([side * 4.5, 5.0]) * k
                ctrl = np.array([corner[0] + side * 8.0 * k, 0.5 * (wing[1] + corner[1])])
                fold = _bezier(start, ctrl, end, 24)
                dark = _line_mask(hw, [fold], 1.8 * k, 1.1 * k)
                _shade(d, dark, -38.0, tint)
                cheek = (0.5 * (wing[0] + p[2 if side < 0 else 14, 0]) + side * 2 * k, wing[1] - 2 * k)
                _shade(d, _blob(hw, cheek, 8 * k, 6 * k) * (1 - dark), 14.0, tint)
                _shade(d, _blob(hw, (corner[0] + side * 1.5 * k, corner[1]), 1.6 * k, 1.6 * k), -26.0, tint)
                below = (corner[0] + side * 2.0 * k, corner[1] + 9 * k)
                _shade(d, _blob(hw, below, 6 * k, 3 * k), -10.0, tint)
        elif action == "frown":
            chin_c = np.array([cx, 0.5 * (p[57, 1] + p[8, 1]) + 1.0 * k])
            rx, ry = 0.42 * idn.mouth_half_width * k, 0.30 * (p[8, 1] - p[57, 1])
            spots = np.zeros(hw, np.float32)
            for _ in range(16):
                r, t = math.sqrt(rng.uniform(0, 1)), rng.uniform(0, 2 * math.pi)
                c = chin_c + np.array([r * rx * math.cos(t), r * ry * math.sin(t)])
                spots += _blob(hw, c, rng.uniform(1.0, 1.8) * k, rng.uniform(1.0, 1.8) * k)
            spots = np.minimum(spots, 1.0)
            _shade(d, spots, -24.0, tint)
            for side, corner_i in ((-1, 48), (1, 54)):
                corner = p[corner_i]
                line = _bezier(corner + np.array([side * 1.0, 2.0]) * k, corner + np.array([side * 2.5, 8.0]) * k,
                               corner + np.array([side * 5.5, 15.0]) * k, 12)
                _shade(d, _line_mask(hw, [line], 1.5 * k, 1.0 * k), -30.0, tint)
                _shade(d, _blob(hw, corner + np.array([side * 3.0, 4.0]) * k, 4 * k, 3 * k), -12.0, tint)
            sulcus = np.array([(cx - 0.55 * idn.mouth_half_width * k, p[57, 1] + 3.0 * k),
                               (cx, p[57, 1] + 4.5 * k), (cx + 0.55 * idn.mouth_half_width * k, p[57, 1] + 3.0 * k)])
            _shade(d, _line_mask(hw, [_spline(sulcus, 16)], 2.0 * k, 1.6 * k), -22.0, tint)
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
                line = _bezier(wing + np.array([side * 2.0, -3.0]) * k, wing + np.array([side * 4.0, 3.0]) * k,
                               wing + np.array([side * 3.0, 9.0]) * k, 10)
                _shade(d, _line_mask(hw, [line], 1.5 * k, 1.0 * k), -28.0, tint)
            _shade(d, _blob(hw, (cx, p[33, 1] + 3.5 * k), 8 * k, 2.5 * k), -12.0, tint)
        elif action in ("left_brow_raise", "right_brow_raise"):
            idx = (22, 23, 24, 25, 26) if action.startswith("left") else (21, 20, 19, 18, 17)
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
            _shade(d, _line_mask(hw, [band[2:-4]], 3.0 * k, 2.2 * k), -18.0, tint)
            side = 1 if left else -1
            inner = p[idx[0]]
            crease = np.array([(inner[0] + side * 1.0 * k, inner[1] - 2.5 * k),
                               (inner[0] - side * 1.5 * k, inner[1] - 11.0 * k)])
            crease[:, 0] = np.where(side * (crease[:, 0] - cx) < 2 * k, cx + side * 2 * k, crease[:, 0])
            _shade(d, _line_mask(hw, [crease], 1.3 * k, 0.7 * k), -30.0, tint)
        else:  # pragma: no cover - ACTIONS is fixed
            raise ValueError(action)
        return d * self._face_mask[..., None]


@lru_cache(maxsize=16)
def get_actor(identity: int, size: tuple[int, int] = (256, 256)) -> SynthActor:
    """The (cached) actor of ``identity`` at ``size`` (w, h)."""
    return SynthActor(int(identity), (int(size[0]), int(size[1])))


def render_expression(identity: int, intensities: dict[str, float] | Sequence[float] | np.ndarray,
                      size: tuple[int, int] = (256, 256), pose: Sequence[float] | None = None
                      ) -> tuple[np.ndarray, np.ndarray]:
    """One clean frame (no lighting drift, no noise) and its landmarks, for docs and tests.

    ``intensities`` is a dict ``{action: w}`` or 10 values in ACTIONS order.
    """
    if isinstance(intensities, dict):
        unknown = [a for a in intensities if a not in ACTIONS]
        if unknown:
            raise ValueError(f"unknown action(s) {unknown}")
        wv = np.array([float(intensities.get(a, 0.0)) for a in ACTIONS])
    else:
        wv = np.asarray(intensities, np.float64).reshape(len(ACTIONS))
    return get_actor(identity, tuple(size)).render(wv, pose)


# ---------------------------------------------------------------------------------------------
# Takes
# ---------------------------------------------------------------------------------------------

@dataclass
class SynthTake:
    """A synthetic take: true landmarks, true action intensities, labels; frames rendered lazily."""

    identity: int
    take: str
    fps: float
    size: tuple[int, int]
    landmarks: np.ndarray  # (F, 77, 2) true image positions
    truth: np.ndarray  # (F, 10) intensities in [0, 1], ACTIONS order
    labels: dict[str, list[tuple[int, int]]] | None = None  # training only
    seed: int = 0
    pose: np.ndarray | None = field(default=None, repr=False)  # (F, 4) tx, ty, log-scale, rotation
    lighting: np.ndarray | None = field(default=None, repr=False)  # (F, 4) gain, offset, x/y gradient
    noise_sigma: float = NOISE_SIGMA

    @property
    def n_frames(self) -> int:
        return int(self.truth.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def actor(self) -> SynthActor:
        return get_actor(self.identity, tuple(self.size))

    def render_frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as BGR uint8 (deterministic)."""
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} outside 0..{self.n_frames - 1}")
        pose = None if self.pose is None else self.pose[i]
        light = None if self.lighting is None else self.lighting[i]
        frame, _ = self.actor.render(self.truth[i], pose, light, (self.seed, i, 7), self.noise_sigma)
        return frame

    def frames(self) -> Iterator[np.ndarray]:
        """Render the frames one by one (the same every call)."""
        for i in range(self.n_frames):
            yield self.render_frame(i)

    def trajectories(self) -> Trajectories:
        frames = np.arange(self.n_frames)
        return Trajectories(frames, frames / self.fps, self.truth.copy(), ACTIONS, self.fps)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _bump(t: np.ndarray, start: float, length: float, peak: float, ramp: float) -> np.ndarray:
    """Ramp up, hold, ramp down over [start, start + length]; ``ramp`` is each ramp's share of it."""
    x = (t - start) / length
    env = np.minimum(_smoothstep(x / ramp), _smoothstep((1 - x) / ramp))
    return peak * np.where((x >= 0) & (x <= 1), env, 0.0)


def _training_truth(n: int, rng: np.random.Generator) -> np.ndarray:
    base_len = _T_LEAD + len(TRAINING_SEGMENTS) * _T_SEGMENT
    cycles = max(1, int(round(n / base_len)))
    scale = n / (_T_LEAD + cycles * len(TRAINING_SEGMENTS) * _T_SEGMENT)
    tau = np.arange(n) / scale  # frames on the base timeline
    truth = np.zeros((n, len(ACTIONS)))
    seg_len = _T_UP + _T_HOLD + _T_DOWN
    for c in range(cycles):
        for s, acts in enumerate(TRAINING_SEGMENTS):
            start = _T_LEAD + (c * len(TRAINING_SEGMENTS) + s) * _T_SEGMENT
            peak = 1.0 if c == 0 else float(rng.uniform(0.6, 1.0))  # an expression's two actions share it
            for a in acts:
                truth[:, ACTIONS.index(a)] += _bump(tau, start, seg_len, peak, _T_UP / seg_len)
    return truth


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) ranges of True runs."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def _labels_from_truth(truth: np.ndarray) -> dict[str, list[tuple[int, int]]]:
    labels = {a: _runs(truth[:, j] >= LABEL_THRESHOLD) for j, a in enumerate(ACTIONS)}
    labels["neutral"] = _runs(np.all(truth <= 1e-6, axis=1))
    return labels


def _order_without_repeats(items: list, rng: np.random.Generator, key=lambda x: x) -> list:
    best, best_rep = items, len(items) + 1
    for _ in range(40):
        perm = [items[i] for i in rng.permutation(len(items))]
        rep = sum(key(a) == key(b) for a, b in zip(perm, perm[1:]))
        if rep < best_rep:
            best, best_rep = perm, rep
        if rep == 0:
            break
    return best


def _performance_truth(n: int, rng: np.random.Generator) -> np.ndarray:
    """Random, smooth, overlapping trajectories obeying the physical constraints.

    The upper face is one sequence of slots: a slot holds one forehead action, or a
    left-brow and a right-brow action at random offsets; so at most one forehead action is ever
    active, never together with a single-brow action, and a brow's raise and lower
    never overlap. The lower face is a second, independent sequence whose events
    may overlap their neighbours a little.
    """
    count = max(1, int(round(n / 150)))
    t = np.arange(n, dtype=np.float64)
    truth = np.zeros((n, len(ACTIONS)))
    col = ACTIONS.index
    lead = 0.03 * n
    span = n - 2 * lead

    def add(action: str, start: float, length: float) -> None:
        peak = float(rng.uniform(0.65, 1.0))
        length = max(length, 8.0)
        ramp = float(np.clip(rng.uniform(0.28, 0.4) * length, 5.0, 0.45 * length)) / length
        wobble = 1.0 + 0.08 * np.sin(2 * np.pi * ((t - start) / length * rng.uniform(0.6, 1.4) + rng.uniform(0, 1)))
        truth[:, col(action)] += _bump(t, start, length, peak, ramp) * wobble

    # upper face: forehead slots, and brow slots each holding a left-brow and a right-brow action
    fore = [a for a in ("surprised_forehead", "sad_forehead", "annoyed_forehead") for _ in range(count)]
    left = [str(a) for a in rng.permutation(["left_brow_raise", "left_brow_lower"] * count)]
    right = [str(a) for a in rng.permutation(["right_brow_raise", "right_brow_lower"] * count)]
    slots: list[tuple[str, ...]] = [(a,) for a in fore] + list(zip(left, right))
    slots = _order_without_repeats(slots, rng)
    wts = np.array([rng.uniform(0.8, 1.1) if len(s) == 1 else rng.uniform(1.1, 1.4) for s in slots])
    edges = lead + np.concatenate([[0.0], np.cumsum(wts / wts.sum() * span)])
    for (s0, s1), acts in zip(zip(edges[:-1], edges[1:]), slots):
        ls = s1 - s0
        if len(acts) == 1:
            length = ls * rng.uniform(0.8, 0.92)
            add(acts[0], s0 + rng.uniform(0, ls - length), length)
        else:
            for a in acts:
                length = ls * rng.uniform(0.5, 0.75)
                add(a, s0 + rng.uniform(0, ls - length), length)
    # lower face
    lower = _order_without_repeats([a for a in ("smile", "frown", "nose_wrinkle") for _ in range(count)], rng)
    wts = rng.uniform(0.8, 1.25, len(lower))
    edges = lead + np.concatenate([[0.0], np.cumsum(wts / wts.sum() * span)])
    for (s0, s1), a in zip(zip(edges[:-1], edges[1:]), lower):
        ls = s1 - s0
        length = ls * rng.uniform(0.8, 1.12)
        mid = 0.5 * (s0 + s1) + rng.uniform(-0.06, 0.06) * ls
        add(a, mid - length / 2, length)
    return np.clip(truth, 0.0, 1.0)


def _smooth_signal(rng: np.random.Generator, n: int, fps: float, max_abs: float, f_lo: float = 0.04,
                   f_hi: float = 0.35, comps: int = 3) -> np.ndarray:
    t = np.arange(n) / fps
    sig = np.zeros(n)
    for _ in range(comps):
        sig += rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * rng.uniform(f_lo, f_hi) * t + rng.uniform(0, 2 * np.pi))
    peak = max(float(np.abs(sig).max()), 1e-9)
    return sig / peak * max_abs * rng.uniform(0.7, 1.0)


def _nuisances(rng: np.random.Generator, n: int, fps: float, scale: float) -> tuple[np.ndarray, np.ndarray]:
    pose = np.stack([_smooth_signal(rng, n, fps, 3.0 * scale), _smooth_signal(rng, n, fps, 2.5 * scale),
                     _smooth_signal(rng, n, fps, math.log(1.03)), _smooth_signal(rng, n, fps, math.radians(3.0))],
                    axis=1)
    light = np.stack([1.0 + _smooth_signal(rng, n, fps, 0.05, 0.01, 0.08, 2), _smooth_signal(rng, n, fps, 5.0, 0.01, 0.08, 2),
                      _smooth_signal(rng, n, fps, 0.06, 0.01, 0.06, 2), _smooth_signal(rng, n, fps, 0.04, 0.01, 0.06, 2)],
                     axis=1)
    return pose, light


def _default_seed(identity: int, take: str) -> int:
    return int(np.random.SeedSequence(_seed_words(int(identity), take, 2024)).generate_state(1)[0])


def make_take(identity: int, take: str = "training", seed: int | None = None, n_frames: int | None = None,
              size: tuple[int, int] = (256, 256), fps: float = 25.0) -> SynthTake:
    """A synthetic take of ``identity``: ``take`` is "training" (§2 schedule) or "performance".

    ``seed`` picks the random trajectories, head motion, lighting and noise (default:
    derived from identity and take). ``n_frames`` overrides the default length
    (training 464: a longer take repeats the schedule, the first pass at full
    intensity and later passes with peaks in [0.6, 1]; the schedule is stretched
    or squeezed to fit exactly. Performance: 300, each action at least
    round(n/150) times, at least once). Very short takes are allowed, but a
    training take needs about 60 frames for every action to reach its labels.
    """
    if take not in ("training", "performance"):
        raise ValueError(f"take must be 'training' or 'performance', got {take!r}")
    if int(identity) < 0:
        raise ValueError(f"identity must be a non-negative integer, got {identity}")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    seed = _default_seed(identity, take) if seed is None else int(seed)
    n = (TRAINING_FRAMES if take == "training" else PERFORMANCE_FRAMES) if n_frames is None else int(n_frames)
    if n < 1:
        raise ValueError(f"n_frames must be at least 1, got {n}")
    size = (int(size[0]), int(size[1]))
    rng = np.random.default_rng(_seed_words(seed, take))
    truth = _training_truth(n, rng) if take == "training" else _performance_truth(n, rng)
    actor = get_actor(int(identity), size)
    pose, light = _nuisances(rng, n, fps, actor.scale)
    shapes = actor.points[None] + np.einsum("fa,apd->fpd", truth, actor.displacements)
    landmarks = np.stack([actor.rigid(shapes[i], pose[i]) for i in range(n)])
    labels = _labels_from_truth(truth) if take == "training" else None
    return SynthTake(identity=int(identity), take=take, fps=float(fps), size=size, landmarks=landmarks,
                     truth=truth, labels=labels, seed=seed, pose=pose, lighting=light)


def write_take(take: SynthTake, out_dir: str | Path) -> dict[str, Path]:
    """Write ``video.mp4``, ``landmarks.csv``, ``truth.csv`` and (training) ``labels.json`` into ``out_dir``.

    Every file is written atomically; if anything fails, none of this call's files is left behind.
    """
    from ..io.labels import FORMAT as LABELS_FORMAT
    from ..io.labels import VERSION as LABELS_VERSION

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FaceMapError("cannot write a take here: it is a file, not a folder", out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"video": out / "video.mp4", "landmarks": out / "landmarks.csv", "truth": out / "truth.csv"}
    if take.labels is not None:
        paths["labels"] = out / "labels.json"
    for p in paths.values():
        check_writable(p)
    frames = np.arange(take.n_frames)
    texts = {"landmarks": format_landmarks_csv(frames, take.landmarks, decimals=3),
             "truth": format_csv(take.trajectories())}
    if take.labels is not None:
        doc = {"format": LABELS_FORMAT, "version": LABELS_VERSION, "source": "facemap synthetic actor",
               "identity": take.identity, "take": take.take, "seed": take.seed, "threshold": LABEL_THRESHOLD,
               "actions": {k: [[int(a), int(b)] for a, b in v] for k, v in take.labels.items()}}
        texts["labels"] = json.dumps(doc, indent=1)
    done: list[Path] = []
    try:
        with VideoWriter(paths["video"], take.fps, take.size) as vw:
            for frame in progress(take.frames(), total=take.n_frames, label=f"synth {take.take} {take.identity}"):
                vw.write(frame)
        done.append(paths["video"])
        for key, text in texts.items():
            write_text_atomic(paths[key], text)
            done.append(paths[key])
    except BaseException:
        for p in done:
            p.unlink(missing_ok=True)
        raise
    return paths


# ---------------------------------------------------------------------------------------------
# Contact sheet
# ---------------------------------------------------------------------------------------------

def contact_sheet(take: SynthTake, frame_indices: Sequence[int], cols: int | None = None,
                  captions: bool = True) -> np.ndarray:
    """A BGR grid of the given frames, each captioned with its number and its active actions."""
    idx = [int(i) for i in frame_indices]
    if not idx:
        raise ValueError("no frames to show")
    cols = cols or min(len(idx), 6)
    rows = math.ceil(len(idx) / cols)
    w, h = take.size
    sheet = np.full((rows * h, cols * w, 3), 255, np.uint8)
    short = dict(zip(ACTIONS, ("surp", "smile", "sad", "frown", "annoy", "nose", "LB+", "LB-", "RB+", "RB-")))
    for n, i in enumerate(idx):
        tile = take.render_frame(i).copy()
        if captions:
            active = [f"{short[a]} {take.truth[i, j]:.1f}" for j, a in enumerate(ACTIONS) if take.truth[i, j] >= 0.2]
            fs = 0.35 * w / 256
            for text, y in ((f"#{i}", int(12 * h / 256)), (" ".join(active) or "neutral", h - int(6 * h / 256))):
                cv2.putText(tile, text, (4, y), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 3, cv2.LINE_AA)
                cv2.putText(tile, text, (4, y), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
        r, c = divmod(n, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    return sheet
