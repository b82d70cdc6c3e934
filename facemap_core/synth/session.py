"""A later recording session of the same synthetic person: glasses, another light, another room.

The person (identity geometry, skin, the actions' landmark motion and texture) is the
first session's; what changes is what a camera sees around them. ``Session`` names the
changes: ``glasses`` (dark frames resting on the nose, tinted lenses with a faint
reflection, moving rigidly with the head), ``light`` (a key light from another direction,
colour and intensity, shading the face by its relief) and ``backdrop`` ("room": a wall
with a window and a door instead of the identity's plain backdrop, fixed in the image while
the head moves). The landmarks stay the face's: the glasses cover the eye region, they do
not move its points.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .drawing import bezier, blob, line_mask, poly_mask, smooth_noise
from .identity import Identity, seed_words

__all__ = ["SESSIONS", "WARM_SIDE_LIGHT", "Glasses", "Light", "Session", "draw_glasses", "glasses_geometry", "height_map",
           "room_backdrop", "session_look", "shading"]


@dataclass(frozen=True)
class Light:
    """A key light over an ambient share: ``direction`` (x right, y down, z towards the camera), ``colour``
    the BGR gains of its tint, ``intensity`` the overall gain (1: as bright as the first session's)."""

    direction: tuple[float, float, float]
    colour: tuple[float, float, float]
    intensity: float
    ambient: float


#: The second session's light: a warm lamp by a window to the upper image right (the subject's left), dimmer.
WARM_SIDE_LIGHT = Light(direction=(0.62, -0.38, 0.69), colour=(0.80, 0.94, 1.10), intensity=0.88, ambient=0.42)


@dataclass(frozen=True)
class Session:
    """What a recording session adds to the person: ``glasses``, a ``light`` (None: the first session's) and a
    ``backdrop`` (None: the identity's own; "room": another room)."""

    glasses: bool = False
    light: Light | None = None
    backdrop: str | None = None

    def __post_init__(self) -> None:
        if self.backdrop not in (None, "room"):
            raise ValueError(f"backdrop must be None or 'room', got {self.backdrop!r}")

    @property
    def is_first(self) -> bool:
        """True for the first session's look (nothing added): frames render exactly as without a session."""
        return not self.glasses and self.light is None and self.backdrop is None


#: The numbered sessions: 1 as the takes have always been, 2 with glasses, the warm side light and another room.
SESSIONS: dict[int, Session] = {1: Session(), 2: Session(glasses=True, light=WARM_SIDE_LIGHT, backdrop="room")}


def session_look(session: int | Session) -> Session:
    """A session number (``SESSIONS``) or a ``Session`` as a ``Session``."""
    if isinstance(session, Session):
        return session
    if isinstance(session, bool) or int(session) not in SESSIONS:
        raise ValueError(f"session must be one of {sorted(SESSIONS)} or a Session, got {session!r}")
    return SESSIONS[int(session)]


# -- the light --------------------------------------------------------------------------------------------
def height_map(idn: Identity, points: np.ndarray, person: np.ndarray, scale: float) -> np.ndarray:
    """The person's relief (h, w) in pixels towards the camera, in the canonical frame: a head ellipsoid and a
    neck cylinder inside the silhouette ``person``, a nose ridge, brow ridges over eye sockets, cheekbones."""
    k, p = scale, points
    h, w = person.shape
    hw = (h, w)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    cx = float(p[27, 0])
    top, chin = float(p[72, 1]) - (idn.hairline + idn.hair_volume) * k, float(p[8, 1]) + 6 * k
    a, b = (idn.face_half_width + 0.6 * idn.hair_side) * k, 0.5 * (chin - top)
    cy = 0.5 * (top + chin)
    r2 = ((xx - cx) / a) ** 2 + ((yy - cy) / b) ** 2
    head = 0.8 * a * np.sqrt(np.clip(1.0 - r2, 0.0, 1.0))
    neck_w = (p[12, 0] - p[4, 0]) * 0.5
    neck = 0.35 * neck_w * np.sqrt(np.clip(1.0 - ((xx - cx) / neck_w) ** 2, 0.0, 1.0))  # behind the chin
    body = 0.5 * neck_w * 3.0 * np.sqrt(np.clip(1.0 - ((xx - cx) / (neck_w * 3.4)) ** 2, 0.0, 1.0))
    body *= np.clip((yy - (chin + 24 * k)) / (24 * k), 0.0, 1.0)
    relief = np.maximum(np.maximum(head, neck), body)
    edge = cv2.GaussianBlur(np.clip(person, 0.0, 1.0).astype(np.float32), (0, 0), 2.5 * k)
    relief *= edge
    # the nose: a ridge from the bridge (27) to the tip (30), rising towards the tip
    along = np.clip((yy - float(p[27, 1])) / float(p[30, 1] - p[27, 1]), 0.0, 1.0)
    fade = np.clip((yy - float(p[27, 1]) + 4 * k) / (6 * k), 0.0, 1.0) * np.clip((float(p[33, 1]) - yy) / (3 * k), 0.0, 1.0)
    sx = (3.0 + 2.0 * along) * k
    relief += (2.0 + 5.0 * along) * k * fade * np.exp(-0.5 * ((xx - cx) / sx) ** 2)
    relief += 3.0 * k * blob(hw, (cx, float(p[30, 1])), 5.5 * k, 4.0 * k)
    for side, eye, brow in ((-1, (36, 39), (17, 21)), (1, (42, 45), (22, 26))):
        ec = p[list(eye)].mean(axis=0)
        relief -= 4.0 * k * blob(hw, (float(ec[0]), float(ec[1]) - 1.0 * k), 9.0 * k, 6.0 * k)
        bc = p[list(brow)].mean(axis=0)
        relief += 2.5 * k * blob(hw, (float(bc[0]), float(bc[1]) + 1.0 * k), 13.0 * k, 3.5 * k)
        relief += 3.0 * k * blob(hw, (cx + side * 0.55 * idn.face_half_width * k, float(p[30, 1])), 10 * k, 7 * k)
    return cv2.GaussianBlur(relief.astype(np.float32), (0, 0), 1.2 * k)


def shading(relief: np.ndarray, light: Light) -> np.ndarray:
    """Lambertian gain (h, w) of ``light`` on a surface of this relief (image pixels), 1 where it faces the
    camera; the light's colour and intensity are not in it."""
    gy, gx = np.gradient(relief.astype(np.float32))
    lx, ly, lz = np.asarray(light.direction, np.float32) / np.float32(np.linalg.norm(light.direction))
    norm = np.sqrt(gx * gx + gy * gy + 1.0)
    lambert = np.maximum((-gx * lx - gy * ly + lz) / norm, 0.0)
    amb = np.float32(light.ambient)
    return (amb + (1 - amb) * lambert) / (amb + (1 - amb) * lz)


# -- another room ----------------------------------------------------------------------------------------
@lru_cache(maxsize=8)
def _room(identity: int, detail_seed: int, bg: tuple[float, float, float], size: tuple[int, int],
          scale: float, light_x: float) -> np.ndarray:
    w, h = size
    k = scale
    hw = (h, w)
    rng = np.random.default_rng(seed_words(detail_seed, "second session room"))
    hsv = cv2.cvtColor(np.array([[bg]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0].astype(int)
    # the wall: another hue, greyer and darker than the first session's backdrop
    wall_hsv = np.array([[[(hsv[0] + 60 + int(rng.integers(0, 60))) % 180, int(rng.uniform(25, 70)),
                           int(rng.uniform(120, 170))]]], np.uint8)
    wall = cv2.cvtColor(wall_hsv, cv2.COLOR_HSV2BGR)[0, 0].astype(np.float32)
    xx = np.linspace(-1.0, 1.0, w, dtype=np.float32)[None, :]
    yy = np.linspace(-1.0, 1.0, h, dtype=np.float32)[:, None]
    side = 1.0 if light_x >= 0 else -1.0
    img = wall * (1.0 + 0.22 * side * xx - 0.08 * yy)[..., None]
    img += (6.0 * smooth_noise(rng, hw, 12 * k) + 2.0 * smooth_noise(rng, hw, 2 * k))[..., None]
    # a window on the light's side: bright panes behind a dark frame, with a glow on the wall around it
    x0, x1 = (0.74 * w, 1.04 * w) if side > 0 else (-0.04 * w, 0.26 * w)
    y0, y1 = 0.06 * h, 0.52 * h
    pane = np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1)])
    img += (28.0 * cv2.GaussianBlur(poly_mask(hw, [pane]), (0, 0), 14 * k))[..., None]
    sky = np.array([236.0, 226.0, 214.0], np.float32)
    win = poly_mask(hw, [pane])
    img += win[..., None] * (sky * (1.0 - 0.12 * (yy + 1.0))[..., None] - img)
    xm, ym = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
    bars = [np.array([(x0, y0), (x1, y0), (x1, y1), (x0, y1), (x0, y0)]),
            np.array([(xm, y0), (xm, y1)]), np.array([(x0, ym), (x1, ym)])]
    img += line_mask(hw, bars, 4.0 * k, 0.6 * k)[..., None] * (np.array([70.0, 78.0, 84.0], np.float32) - img)
    # a door on the other side: a darker panel in a light frame
    d0, d1 = (0.02 * w, 0.2 * w) if side > 0 else (0.8 * w, 0.98 * w)
    door = np.array([(d0, 0.12 * h), (d1, 0.12 * h), (d1, 1.1 * h), (d0, 1.1 * h)])
    wood = np.array([52.0, 82.0, 118.0], np.float32) * np.float32(rng.uniform(0.8, 1.1))
    img += poly_mask(hw, [door])[..., None] * (wood - img)
    img += line_mask(hw, [door[[3, 0, 1, 2]]], 5.0 * k, 0.8 * k)[..., None] * (wall * 1.15 - img)
    # a desk edge across the bottom
    desk = np.array([(-10.0, 0.88 * h), (w + 10.0, 0.86 * h), (w + 10.0, h + 10.0), (-10.0, h + 10.0)])
    img += poly_mask(hw, [desk])[..., None] * (np.array([60.0, 70.0, 84.0], np.float32) - img)
    return np.clip(img, 0, 255).astype(np.float32)


def room_backdrop(idn: Identity, size: tuple[int, int], scale: float, light: Light | None) -> np.ndarray:
    """The second session's room (h, w, 3) float32 BGR, in the image (it does not move with the head): a wall
    of another colour than the identity's backdrop, a window on the light's side, a door, a desk edge."""
    lx = 1.0 if light is None else float(light.direction[0])
    return _room(idn.identity, idn.detail_seed, tuple(int(round(c)) for c in idn.background_bgr),
                 (int(size[0]), int(size[1])), float(scale), lx)


# -- glasses ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Glasses:
    """The glasses in the neutral face's image positions; a frame moves them with the head's rigid pose."""

    lenses: tuple[np.ndarray, np.ndarray]  # closed outlines (N, 2)
    centres: np.ndarray  # (2, 2)
    half: np.ndarray  # (2, 2) half width, half height
    thin: tuple[np.ndarray, ...]  # curves drawn at the rim's width: the outlines and the bridge
    thick: tuple[np.ndarray, ...]  # the browline tops and the temples


def _lens(cx: float, cy: float, hw: float, hh: float, inward: float, n: int = 48) -> np.ndarray:
    """A rounded-rectangle lens (superellipse), narrower at the bottom towards the nose (``inward``: -1 / +1)."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / 3.0
    x = np.sign(c) * np.abs(c) ** e
    y = np.sign(s) * np.abs(s) ** e
    x = np.where((y > 0) & (np.sign(x) == inward), x * (1.0 - 0.22 * y), x)
    return np.stack([cx + hw * x, cy + hh * y], axis=1)


def glasses_geometry(idn: Identity, points: np.ndarray, scale: float) -> Glasses:
    """Where the glasses sit on the neutral face (image pixels): a lens round each eye below the brows, a
    bridge over the nose, the temples back to the ears."""
    k, p = scale, points
    lenses, centres, half, tops, temples = [], [], [], [], []
    for side, eye, brow, ear in ((-1, range(36, 42), range(17, 22), 0), (1, range(42, 48), range(22, 27), 16)):
        e = p[list(eye)]
        ec = e.mean(axis=0)
        brow_low = float(p[list(brow), 1].max()) + 0.5 * idn.brow_thickness * k
        top = min(float(ec[1]) - 9.0 * k, brow_low + 1.5 * k)
        bottom = float(ec[1]) + 11.0 * k
        hw = 0.5 * float(e[:, 0].max() - e[:, 0].min()) + 6.5 * k
        lc = np.array([float(ec[0]) + side * 1.5 * k, 0.5 * (top + bottom)])
        hh = 0.5 * (bottom - top)
        outline = _lens(float(lc[0]), float(lc[1]), hw, hh, -side)
        lenses.append(outline)
        centres.append(lc)
        half.append((hw, hh))
        upper = outline[outline[:, 1] < lc[1] - 0.55 * hh]
        tops.append(upper[np.argsort(upper[:, 0])])
        outer = (float(lc[0]) + side * hw, float(lc[1]) - 0.5 * hh)
        temples.append(np.array([outer, (float(p[ear, 0]) - side * 2.0 * k, float(p[ear, 1]) - 7.0 * k)]))
    inner_r = (centres[0][0] + half[0][0], centres[0][1] - 0.35 * half[0][1])
    inner_l = (centres[1][0] - half[1][0], centres[1][1] - 0.35 * half[1][1])
    bridge = bezier(inner_r, (float(p[27, 0]), min(inner_r[1], inner_l[1]) - 3.0 * k), inner_l, 16)
    closed = tuple(np.concatenate([o, o[:1]]) for o in lenses)
    return Glasses(lenses=(lenses[0], lenses[1]), centres=np.array(centres), half=np.array(half),
                   thin=(*closed, bridge), thick=(*tops, *temples))


_FRAME_BGR = np.array([24.0, 22.0, 26.0], np.float32)
_LENS_GAIN = np.array([0.72, 0.70, 0.64], np.float32)  # a grey tint, a little blue


def draw_glasses(img: np.ndarray, g: Glasses, pose_fn: Callable[[np.ndarray], np.ndarray],
                 inverse_fn: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]],
                 scale: float, light: Light | None) -> tuple[tuple[slice, slice], np.ndarray]:
    """Tint the lenses, cast the frame's shadow and draw the frame onto ``img`` (h, w, 3) float32 in place;
    return where the glasses are (a box of rows and columns) and their reflection there (to add once the
    frame is lit). ``pose_fn`` maps neutral image points to this frame's, ``inverse_fn`` this frame's pixels
    (x, y arrays) back to the neutral face's."""
    k = scale
    h, w = img.shape[:2]
    lx, ly = (0.6, -0.4) if light is None else light.direction[:2]
    shift = np.array([-lx * 3.0 * k, -ly * 3.0 * k + 1.5 * k])
    thin, thick = [pose_fn(c) for c in g.thin], [pose_fn(c) for c in g.thick]
    shadows = [pose_fn(c + shift) for c in g.thin + g.thick]
    every = np.concatenate(thin + thick + shadows)
    x0, y0 = (max(0, int(np.floor(v - 8 * k))) for v in every.min(axis=0))
    x1, y1 = min(w, int(np.ceil(every[:, 0].max() + 8 * k))), min(h, int(np.ceil(every[:, 1].max() + 8 * k)))
    box = (slice(y0, max(y0, y1)), slice(x0, max(x0, x1)))
    roi = img[box]
    hw = (roi.shape[0], roi.shape[1])
    if hw[0] == 0 or hw[1] == 0:
        return box, np.zeros(hw + (3,), np.float32)
    off = np.array([x0, y0], np.float64)
    lens_masks = [poly_mask(hw, [pose_fn(o) - off]) for o in g.lenses]
    lens = np.maximum(lens_masks[0], lens_masks[1])
    shadow = line_mask(hw, [c - off for c in shadows], 3.0 * k, 1.6 * k)
    roi *= (1.0 - 0.28 * shadow * (1.0 - lens))[..., None]
    roi *= (1.0 - lens[..., None] * (1.0 - _LENS_GAIN))
    frame = np.maximum(line_mask(hw, [c - off for c in thin], 2.2 * k, 0.45 * k),
                       line_mask(hw, [c - off for c in thick], 3.2 * k, 0.45 * k))
    roi += (0.95 * frame)[..., None] * (_FRAME_BGR - roi)
    # the reflection: a broad and a narrow streak across each lens, fixed on the lens as the head moves
    yy, xx = np.mgrid[y0:y0 + hw[0], x0:x0 + hw[1]].astype(np.float32)
    ux, uy = inverse_fn(xx, yy)
    refl = np.zeros(hw, np.float32)
    for m, c, (a, b) in zip(lens_masks, g.centres, g.half):
        d = 0.75 * (ux - c[0]) / a + 0.66 * (uy - c[1]) / b
        refl += m * (np.exp(-0.5 * ((d + 0.25) / 0.16) ** 2) + 0.6 * np.exp(-0.5 * ((d - 0.35) / 0.06) ** 2))
    refl = (refl * 30.0 + lens * 7.0) * (1.0 - frame)
    colour = np.ones(3, np.float32) if light is None else np.asarray(light.colour, np.float32)
    return box, refl[..., None] * colour
