"""The synthetic actor's landmark geometry, in pixels of a 256 x 256 image.

The 77 neutral landmarks of an identity, the head ring and border points that
complete the warp mesh, and each action's landmark displacement at
intensity 1, confined to its region (§3.1: 1, 3, 5 forehead with both brows;
2, 4, 6 lower face; 7, 8 the subject's left brow; 9, 10 the right brow), keyed by
name. Beyond Table 1 (``EXTRA_ACTIONS``): the jaw dropping (lower lip, inner lower
lip and chin down) and each eye's upper lid closing onto its lower lid.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..actions import DEFAULT_ACTIONS
from .identity import Identity

__all__ = ["BASE", "EXTRA_ACTIONS", "MIRROR", "N_POINTS", "PAPER_ACTIONS", "action_displacements",
           "actor_actions", "border_points", "midline_points", "neutral_points", "ring_displacements", "ring_points"]

N_POINTS = 77
BASE = 256.0  # all geometry is specified in pixels of a 256 x 256 image, then scaled

#: Table 1's actions, in its order: what the actor always performs.
PAPER_ACTIONS: tuple[str, ...] = ("surprised_forehead", "smile", "sad_forehead", "frown", "annoyed_forehead",
                                  "nose_wrinkle", "left_brow_raise", "left_brow_lower", "right_brow_raise",
                                  "right_brow_lower")
#: What else the actor can do, beyond Table 1; takes use these where ``actions.DEFAULT_ACTIONS`` names them.
EXTRA_ACTIONS: tuple[str, ...] = ("jaw_open", "left_eye_blink", "right_eye_blink")


def actor_actions() -> tuple[str, ...]:
    """Everything the actor renders: ``DEFAULT_ACTIONS`` first (its order, the takes' truth columns), then any
    of Table 1's or ``EXTRA_ACTIONS`` it lacks."""
    return tuple(DEFAULT_ACTIONS) + tuple(a for a in PAPER_ACTIONS + EXTRA_ACTIONS if a not in DEFAULT_ACTIONS)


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


def neutral_points(idn: Identity) -> np.ndarray:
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


def midline_points(pts: np.ndarray, disp: np.ndarray, names: Sequence[str] | None = None
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Warp vertices on the face's centre line between the brows (not landmarks).

    They split the mesh at the midline so that a single brow's action cannot
    drag pixels on the other side of the face; the symmetric forehead actions
    move them with the inner brow ends. ``disp`` is ``action_displacements`` of
    ``names`` (default ``actor_actions()``). Returns points (H, 2) and their
    displacements (len(names), H, 2), base pixels.
    """
    names = tuple(actor_actions() if names is None else names)
    cx = BASE / 2
    g_y = 0.5 * (pts[21, 1] + pts[22, 1]) + 2.0
    top = pts[72, 1]
    ys = [g_y - f * (g_y - top) for f in (0.0, 0.25, 0.5, 0.75)] + [0.5 * (g_y + pts[27, 1])]
    hidden = np.array([(cx, y) for y in ys])
    hd = np.zeros((len(names), len(hidden), 2))
    for a in ("surprised_forehead", "sad_forehead", "annoyed_forehead"):
        if a not in names:
            continue
        j = names.index(a)
        inner = 0.5 * (disp[j, 21, 1] + disp[j, 22, 1])
        for h, f in enumerate((0.0, 0.25, 0.5, 0.75)):
            hd[j, h, 1] = (1 - f) * 0.8 * inner + f * disp[j, 72, 1]
        hd[j, 4, 1] = 0.3 * inner
    return hidden, hd


def ring_points(idn: Identity, pts: np.ndarray) -> tuple[np.ndarray, int]:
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


def ring_displacements(n_ring: int, n_hair: int, disp: np.ndarray, names: Sequence[str]) -> np.ndarray:
    """(len(names), n_ring, 2) motion of the head ring: rigid, except that the outline just outside the
    lower jaw (``ring_points``' 9 points after the hair, beside jaw points 4-12) follows the jaw's drop."""
    out = np.zeros((len(names), n_ring, 2))
    for j, a in enumerate(names):
        if a == "jaw_open":
            out[j, n_hair:n_hair + 9] = disp[j, 4:13]
    return out


def border_points(size: tuple[int, int], scale: float) -> np.ndarray:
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


#: Jaw drop at intensity 1 (base pixels, image-right / centre-line points): the lower lip and the chin go down
#: with the mandible, the corners a little down and in, the upper lip barely moves (the inner-lip gap opens by
#: about a quarter of the inter-ocular distance). The jaw line moves from 5 to 11 only (the mouth region).
_JAW = {57: (0, 21.0), 56: (0, 20.0), 55: (-0.5, 16.0), 66: (0, 20.5), 65: (-0.5, 18.5), 54: (-2.0, 7.0),
        64: (-2.0, 6.5), 53: (0, -0.3), 52: (0, -0.5), 51: (0, -0.5), 63: (0, -0.8), 62: (0, -1.0),
        8: (0, 22.0), 9: (-0.3, 21.0), 10: (-0.8, 17.5), 11: (-1.5, 11.0)}


def _blink(pts: np.ndarray, to_right: bool) -> np.ndarray:
    """The subject's left eye (or, ``to_right``, the right) closing: the upper lid (43, 44 / 38, 37) comes down
    to just above the lower lid (47, 46 / 40, 41), which rises a little to meet it; the corners stay."""
    d = np.zeros((N_POINTS, 2))
    pairs = ((38, 40), (37, 41)) if to_right else ((43, 47), (44, 46))
    for up, lo in pairs:
        gap = pts[lo, 1] - pts[up, 1]
        d[up, 1] = 0.86 * gap
        d[lo, 1] = -0.10 * gap
    return d


def action_displacements(pts: np.ndarray, names: Sequence[str] | None = None) -> np.ndarray:
    """(len(names), 77, 2) landmark displacement of each action at intensity 1 (base pixels), by name
    (default ``actor_actions()``); an action the actor cannot perform does not move."""
    fields = {
        "surprised_forehead": lambda: _table_to_field(_SURPRISED, pts, True),
        "smile": lambda: _table_to_field(_SMILE, pts, True),
        "sad_forehead": lambda: _table_to_field(_SAD, pts, True),
        "frown": lambda: _table_to_field(_FROWN, pts, True),
        "annoyed_forehead": lambda: _table_to_field(_ANNOYED, pts, True),
        "nose_wrinkle": lambda: _table_to_field(_NOSE, pts, True),
        "left_brow_raise": lambda: _one_side(_BROW_RAISE, pts, False),
        "left_brow_lower": lambda: _one_side(_BROW_LOWER, pts, False),
        "right_brow_raise": lambda: _one_side(_BROW_RAISE, pts, True),
        "right_brow_lower": lambda: _one_side(_BROW_LOWER, pts, True),
        "jaw_open": lambda: _table_to_field(_JAW, pts, True),
        "left_eye_blink": lambda: _blink(pts, False),
        "right_eye_blink": lambda: _blink(pts, True),
    }
    names = actor_actions() if names is None else names
    zero = np.zeros((N_POINTS, 2))
    return np.stack([fields[a]() if a in fields else zero for a in names]).reshape(len(names), N_POINTS, 2)
