"""The default head's morph targets (Fig. 8) as displacements of its skin, FaceMap- or ARKit-named.

numpy + stdlib only (vendored into the Blender add-on with ``head``). The 6
targets of Fig. 8 plus left/right brow raise/lower are named after FaceMap's
actions, and the extended set's jaw and lid closings after its extended actions;
the ARKit set splits them per side and adds a few distractors (see ``head``).
Every target is a compact displacement: the lower-face targets leave the
forehead exactly unchanged and vice versa, and each lid closing its own eye only.
"""

from __future__ import annotations

import numpy as np

from ..actions import ACTIONS
from .head_relief import (
    BROW_Z,
    CHIN_Z,
    EYE_X,
    EYE_Z,
    MOUTH_HALF_W,
    MOUTH_Z,
    NOSE_TIP_Z,
    almond,
    blob,
    bump,
    seg_dist,
    smoothstep,
)


def _dxyz(n: int) -> np.ndarray:
    return np.zeros((n, 3))


def target_displacements(x: np.ndarray, z: np.ndarray, front: np.ndarray) -> dict[str, np.ndarray]:
    """Per-action displacement (V, 3) of skin vertices, from their neutral front coordinates."""
    n = len(x)
    ax = np.abs(x)
    sgn = np.where(x >= 0, 1.0, -1.0)
    out: dict[str, np.ndarray] = {}
    above_eyes = smoothstep(EYE_Z + 0.02, EYE_Z + 0.1, z)  # 0 at the eye and below

    # 1 surprised forehead: both brows up, the lids stretched, horizontal wrinkles.
    d = _dxyz(n)
    lift = 0.075 * bump((z - BROW_Z) / 0.32) * above_eyes * bump(x / 0.62)
    d[:, 2] += lift
    wr = sum(bump((z - zc) / 0.022) for zc in (0.46, 0.54, 0.62))
    d[:, 1] -= 0.012 * wr * bump(x / 0.42)
    out["surprised_forehead"] = d

    # 2 smile: mouth corners up and out, cheeks up and forward, deeper folds.
    d = _dxyz(n)
    for sx in (-1.0, 1.0):
        c = blob(x, z, sx * MOUTH_HALF_W, MOUTH_Z, 0.16, 0.13)
        d[:, 0] += sx * 0.04 * c
        d[:, 1] += 0.025 * c
        d[:, 2] += 0.055 * c
        ch = blob(x, z, sx * 0.30, -0.28, 0.16, 0.15)
        d[:, 1] -= 0.03 * ch
        d[:, 2] += 0.03 * ch
        lid = blob(x, z, sx * EYE_X, EYE_Z - 0.07, 0.11, 0.05)
        d[:, 2] += 0.012 * lid
        fold = seg_dist(x, z, (sx * 0.13, NOSE_TIP_Z - 0.04), (sx * (MOUTH_HALF_W + 0.05), MOUTH_Z - 0.02))
        d[:, 1] += 0.015 * bump(fold / 0.03) * (ax > 0.1)
    d[:, 2] += 0.01 * blob(x, z, 0.0, MOUTH_Z, 0.2, 0.06)
    out["smile"] = d

    # 3 sad forehead: inner brows up and together, outer brows slightly down, central wrinkles.
    d = _dxyz(n)
    inner = bump(np.hypot((ax - 0.12) / 0.17, (z - BROW_Z) / 0.22)) * above_eyes
    d[:, 2] += 0.06 * inner
    d[:, 0] -= sgn * 0.012 * inner
    outer = bump(np.hypot((ax - 0.42) / 0.12, (z - BROW_Z) / 0.12)) * above_eyes
    d[:, 2] -= 0.015 * outer
    wr = sum(bump((z - zc) / 0.022) for zc in (0.43, 0.5))
    d[:, 1] -= 0.01 * wr * bump(x / 0.2)
    out["sad_forehead"] = d

    # 4 frown: mouth corners down, chin (mentalis) up and forward, lower lip out.
    d = _dxyz(n)
    for sx in (-1.0, 1.0):
        c = blob(x, z, sx * MOUTH_HALF_W, MOUTH_Z, 0.15, 0.13)
        d[:, 2] -= 0.05 * c
        d[:, 0] -= sx * 0.005 * c
    chin = blob(x, z, 0.0, CHIN_Z + 0.06, 0.16, 0.12)
    d[:, 2] += 0.02 * chin
    d[:, 1] -= 0.02 * chin
    d[:, 1] -= 0.015 * blob(x, z, 0.0, MOUTH_Z - 0.04, 0.15, 0.04)
    out["frown"] = d

    # 5 annoyed forehead: brows down and drawn together, vertical creases between them.
    d = _dxyz(n)
    brows = bump((z - BROW_Z) / 0.26) * bump(x / 0.6) * smoothstep(EYE_Z - 0.02, EYE_Z + 0.06, z)
    inner = bump(np.hypot((ax - 0.1) / 0.16, (z - BROW_Z) / 0.16))
    d[:, 2] -= 0.04 * brows + 0.025 * inner * above_eyes
    d[:, 0] -= sgn * 0.025 * inner
    d[:, 1] -= 0.012 * inner
    for sx in (-1.0, 1.0):
        d[:, 1] += 0.012 * blob(x, z, sx * 0.045, BROW_Z + 0.02, 0.014, 0.09)
    out["annoyed_forehead"] = d

    # 6 nose wrinkle: wrinkles across the bridge, wings and upper lip up.
    d = _dxyz(n)
    bridge = bump(x / 0.085) * bump((z + 0.05) / 0.1)
    d[:, 1] -= 0.014 * np.cos(2 * np.pi * (z + 0.05) / 0.045) * bridge
    d[:, 2] += 0.012 * blob(x, z, 0.0, -0.05, 0.1, 0.12)
    for sx in (-1.0, 1.0):
        w = blob(x, z, sx * 0.09, NOSE_TIP_Z - 0.04, 0.09, 0.09)
        d[:, 2] += 0.045 * w
        d[:, 0] += sx * 0.012 * w
        d[:, 1] -= 0.01 * w
        d[:, 2] += 0.015 * blob(x, z, sx * 0.22, -0.14, 0.12, 0.08)
    d[:, 2] += 0.018 * blob(x, z, 0.0, MOUTH_Z + 0.04, 0.2, 0.08)
    d[:, 2] += 0.008 * blob(x, z, 0.0, NOSE_TIP_Z, 0.08, 0.08)
    out["nose_wrinkle"] = d

    # 7-10 single brows (+x is the character's left).
    for side, sx in (("left", 1.0), ("right", -1.0)):
        region = bump(np.hypot((x - sx * 0.27) / 0.26, (z - BROW_Z) / 0.3)) * (sx * x > -0.05)
        d = _dxyz(n)
        d[:, 2] += 0.065 * region * above_eyes
        d[:, 1] -= 0.008 * sum(bump((z - zc) / 0.022) for zc in (0.47, 0.55)) * region
        out[f"{side}_brow_raise"] = d
        d = _dxyz(n)
        low = region * smoothstep(EYE_Z - 0.02, EYE_Z + 0.06, z)
        d[:, 2] -= 0.045 * low
        d[:, 0] -= sx * 0.012 * low * bump((ax - 0.1) / 0.15)
        d[:, 1] -= 0.01 * low
        out[f"{side}_brow_lower"] = d

    for k in out:
        out[k] *= front[:, None]
    return {a: out[a] for a in ACTIONS}


#: The extended actions the head carries a target for, in order.
EXTENDED_TARGETS: tuple[str, ...] = ("jaw_open", "left_eye_blink", "right_eye_blink")


def extended_displacements(x: np.ndarray, z: np.ndarray, front: np.ndarray) -> dict[str, np.ndarray]:
    """The jaw's opening and each eye's lid closing, as displacements (V, 3) of skin vertices."""
    n = len(x)
    out: dict[str, np.ndarray] = {}
    jaw = _dxyz(n)
    below = smoothstep(MOUTH_Z + 0.005, MOUTH_Z - 0.05, z) * bump(x / 0.62)
    jaw[:, 2] -= 0.12 * below
    jaw[:, 1] += 0.03 * below
    out["jaw_open"] = jaw
    for side, sx in (("left", 1.0), ("right", -1.0)):
        # The lids close over the opening: its skin comes forward past the eyeball and bulges over the
        # cornea, the upper lid's fold comes down, and a lash line is left where the lids meet.
        d = _dxyz(n)
        opening = almond(x, z, sx)
        cover = blob(x, z, sx * (EYE_X + 0.025), EYE_Z, 0.14, 0.08)
        d[:, 1] -= 0.09 * opening + 0.085 * cover
        d[:, 1] += 0.006 * blob(x, z, sx * EYE_X, EYE_Z - 0.012, 0.09, 0.008)
        d[:, 2] -= 0.02 * blob(x, z, sx * EYE_X, EYE_Z + 0.05, 0.12, 0.035)
        out[f"{side}_eye_blink"] = d
    for k in out:
        out[k] *= front[:, None]
    return out


def arkit_names(spelling: str) -> dict[str, str]:
    base = {"browInnerUp": "", "browDown": "LR", "browOuterUp": "LR", "mouthSmile": "LR", "mouthFrown": "LR",
            "noseSneer": "LR", "jawOpen": "", "eyeBlink": "LR", "cheekPuff": "", "mouthPucker": ""}
    names = {}
    for b, sides in base.items():
        for s in sides or " ":
            key = b if s == " " else f"{b}_{s}"
            if s == " ":
                name = b
            elif spelling == "underscore":
                name = f"{b}_{s}"
            else:
                name = b + ("Left" if s == "L" else "Right")
            if spelling == "pascal":
                name = name[0].upper() + name[1:]
            names[key] = name
    return names


def arkit_displacements(fm: dict[str, np.ndarray], x: np.ndarray, z: np.ndarray,
                         front: np.ndarray, spelling: str) -> dict[str, np.ndarray]:
    """ARKit-style targets: per-side splits of FaceMap's (ten and extended), plus a few unrelated shapes.

    ARKit's Left / Right are the face's own sides, as FaceMap's are: ``eyeBlinkLeft`` is ``left_eye_blink``.
    """
    names = arkit_names(spelling)
    left = smoothstep(-0.06, 0.06, x)[:, None]
    right = 1.0 - left
    n = len(x)
    out = {
        names["browInnerUp"]: fm["sad_forehead"],
        names["browDown_L"]: fm["left_brow_lower"],
        names["browDown_R"]: fm["right_brow_lower"],
        names["browOuterUp_L"]: fm["left_brow_raise"],
        names["browOuterUp_R"]: fm["right_brow_raise"],
        names["mouthSmile_L"]: fm["smile"] * left,
        names["mouthSmile_R"]: fm["smile"] * right,
        names["mouthFrown_L"]: fm["frown"] * left,
        names["mouthFrown_R"]: fm["frown"] * right,
        names["noseSneer_L"]: fm["nose_wrinkle"] * left,
        names["noseSneer_R"]: fm["nose_wrinkle"] * right,
    }
    out[names["jawOpen"]] = fm["jaw_open"]
    out[names["eyeBlink_L"]] = fm["left_eye_blink"]
    out[names["eyeBlink_R"]] = fm["right_eye_blink"]
    puff = _dxyz(n)
    for sx in (-1.0, 1.0):
        puff[:, 1] -= 0.05 * blob(x, z, sx * 0.32, -0.42, 0.16, 0.16)
    out[names["cheekPuff"]] = puff * front[:, None]
    pucker = _dxyz(n)
    m = blob(x, z, 0.0, MOUTH_Z, 0.3, 0.12)
    pucker[:, 0] -= 0.35 * x * m
    pucker[:, 1] -= 0.04 * m
    out[names["mouthPucker"]] = pucker * front[:, None]
    return out

