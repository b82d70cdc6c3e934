"""The synthetic actor's identities: one person per integer seed.

Each identity has its own face outline and proportions, feature sizes, skin, lip,
hair and iris colours and background, so that the appearance models of §2 have
real differences between people to find.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Identity", "seed_words", "synth_identity"]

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


def seed_words(*parts: int | str) -> list[int]:
    out: list[int] = []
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
    rng = np.random.default_rng(seed_words(int(identity), "identity"))
    u = rng.uniform
    tone = u(0.0, 1.0)
    light, dark = np.array([168.0, 194.0, 236.0]), np.array([56.0, 80.0, 122.0])
    skin = light * (1 - tone) + dark * tone + rng.normal(0, 3, 3)
    skin[2] += u(-4, 8)  # warmth
    lip = skin * np.array([0.72, 0.66, 0.98]) + np.array([10.0, 5.0, 12.0]) + rng.normal(0, 4, 3)
    hair = np.array(_HAIR_PALETTE[int(rng.integers(len(_HAIR_PALETTE)))], float) + rng.normal(0, 6, 3)
    iris = np.array(_IRIS_PALETTE[int(rng.integers(len(_IRIS_PALETTE)))], float) + rng.normal(0, 6, 3)
    hsv = np.array([[[int(u(0, 180)), int(u(40, 130)), int(u(120, 215))]]], np.uint8)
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

