"""The default head's face as fields over front coordinates (x, z): its layout, relief and feature masks.

numpy + stdlib only (vendored into the Blender add-on with ``head``). Relief is
outward displacement toward -Y; the character's left is +X (see ``head``).
"""

from __future__ import annotations

import numpy as np

# Facial layout (x, z) on the front of the head.
EYE_X, EYE_Z, EYE_R = 0.25, 0.05, 0.105
BROW_Z = 0.27
NOSE_TIP_Z = -0.25
MOUTH_Z, MOUTH_HALF_W = -0.53, 0.21
CHIN_Z = -0.76


# --------------------------------------------------------------------------- small field helpers


def bump(u: np.ndarray) -> np.ndarray:
    """Smooth compact bump: (1 - u²)³ for |u| < 1, exactly 0 outside."""
    u2 = np.minimum(u * u, 1.0)
    return (1.0 - u2) ** 3


def blob(x: np.ndarray, z: np.ndarray, cx: float, cz: float, rx: float, rz: float) -> np.ndarray:
    return bump(np.sqrt(((x - cx) / rx) ** 2 + ((z - cz) / rz) ** 2))


def smoothstep(e0: float, e1: float, x: np.ndarray) -> np.ndarray:
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def band(x: np.ndarray, z: np.ndarray, zc: np.ndarray, rz: float, half_w: float) -> np.ndarray:
    """A horizontal ridge centred on the curve z = zc(x), width ``rz``, tapering to 0 at |x| = half_w."""
    return bump((z - zc) / rz) * bump(x / half_w)


def seg_dist(x: np.ndarray, z: np.ndarray, a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
    ax, az = a
    bx, bz = b
    dx, dz = bx - ax, bz - az
    t = np.clip(((x - ax) * dx + (z - az) * dz) / (dx * dx + dz * dz), 0.0, 1.0)
    return np.hypot(x - (ax + t * dx), z - (az + t * dz))


def brow_curve(ax: np.ndarray) -> np.ndarray:
    """Height of the eyebrow centre line over |x| (an arch peaking above the outer iris)."""
    t = np.clip((ax - 0.07) / 0.38, 0.0, 1.0)
    return BROW_Z - 0.01 + 0.045 * np.sin(np.pi * np.minimum(t * 0.85 + 0.1, 1.0)) - 0.03 * t * t



# --------------------------------------------------------------------------- the face


def neutral_relief(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Outward relief (toward -Y) of the neutral face over front coordinates (x, z)."""
    ax = np.abs(x)
    h = np.zeros_like(x)
    # Brow ridge (bone) and eyebrows.
    h += 0.05 * bump((z - (BROW_Z - 0.02)) / 0.1) * bump(x / 0.58)
    h += 0.018 * brow_mask(x, z)
    # Eye sockets (shallow) and the almond lid openings (deep, steep-sided).
    for sx in (-1.0, 1.0):
        h -= 0.07 * blob(x, z, sx * EYE_X, EYE_Z + 0.01, 0.2, 0.15)
        h -= 0.09 * almond(x, z, sx)
        h += 0.018 * bump(np.hypot((x - sx * EYE_X) / 0.11, (z - (EYE_Z + 0.055)) / 0.03)) * (1 - almond(x, z, sx))
        h += 0.012 * bump(np.hypot((x - sx * EYE_X) / 0.1, (z - (EYE_Z - 0.05)) / 0.025)) * (1 - almond(x, z, sx))
    # Nose: bridge rising to the tip, the tip, the wings, a shadowed underside.
    t = smoothstep(0.14, NOSE_TIP_Z, z)
    width = 0.045 + 0.05 * t
    profile = (0.02 + 0.19 * t ** 1.6) * (1.0 - smoothstep(NOSE_TIP_Z - 0.015, NOSE_TIP_Z - 0.075, z))
    h += profile * bump(x / width) * (z < 0.2)
    h += 0.05 * blob(x, z, 0.0, NOSE_TIP_Z + 0.005, 0.075, 0.065)
    for sx in (-1.0, 1.0):
        h += 0.07 * blob(x, z, sx * 0.09, NOSE_TIP_Z - 0.04, 0.055, 0.05)
        h -= 0.02 * blob(x, z, sx * 0.135, NOSE_TIP_Z - 0.035, 0.025, 0.06)
    # Muzzle, lips and mouth line.
    h += 0.07 * blob(x, z, 0.0, MOUTH_Z + 0.02, 0.36, 0.24)
    h += lip_relief(x, z)
    # Philtrum, chin, the groove under the lower lip.
    h -= 0.008 * blob(x, z, 0.0, -0.41, 0.018, 0.06)
    h += 0.06 * blob(x, z, 0.0, CHIN_Z, 0.16, 0.12)
    h -= 0.018 * blob(x, z, 0.0, MOUTH_Z - 0.095, 0.14, 0.035)
    # Cheekbones, cheeks and the nasolabial folds.
    for sx in (-1.0, 1.0):
        h += 0.035 * blob(x, z, sx * 0.40, -0.06, 0.18, 0.11)
        h += 0.015 * blob(x, z, sx * 0.30, -0.30, 0.2, 0.18)
        d = seg_dist(x, z, (sx * 0.13, NOSE_TIP_Z - 0.04), (sx * (MOUTH_HALF_W + 0.04), MOUTH_Z - 0.03))
        h -= 0.006 * bump(d / 0.035) * (ax > 0.1)
    return h


def brow_mask(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    ax = np.abs(x)
    thick = 0.03 + 0.014 * bump((ax - 0.12) / 0.1)
    return bump((z - brow_curve(ax)) / thick) * smoothstep(0.05, 0.1, ax) * smoothstep(0.49, 0.42, ax)


def almond(x: np.ndarray, z: np.ndarray, sx: float) -> np.ndarray:
    """1 inside the eye opening of side ``sx`` (+1 = left), falling steeply to 0 at its rim."""
    u = (x - sx * EYE_X) / 0.095
    half_h = 0.046 * np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0)) * (1.0 + 0.15 * sx * u)
    v = (z - EYE_Z) / np.maximum(half_h, 1e-6)
    inside = np.clip(1.0 - np.abs(u), 0.0, 1.0)
    return smoothstep(1.15, 0.75, np.abs(v)) * smoothstep(0.0, 0.12, inside)


def lip_relief(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    w = np.sqrt(np.clip(1.0 - (x / MOUTH_HALF_W) ** 2, 0.0, 1.0))
    bow = 0.012 * bump((np.abs(x) - 0.035) / 0.05)
    upper = 0.04 * bump((z - (MOUTH_Z + 0.03 + bow * 0.5)) / 0.03) * w
    lower = 0.05 * bump((z - (MOUTH_Z - 0.035)) / 0.035) * w ** 0.8
    line = 0.045 * bump((z - MOUTH_Z) / 0.012) * bump(x / (MOUTH_HALF_W + 0.015))
    return upper + lower - line


def lip_mask(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    w = np.clip(1.0 - (x / MOUTH_HALF_W) ** 2, 0.0, 1.0)
    return (z < MOUTH_Z + 0.058 * w ** 0.5) & (z > MOUTH_Z - 0.07 * w ** 0.5) & (w > 0.0)

