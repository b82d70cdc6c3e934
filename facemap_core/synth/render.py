"""The synthetic actor: one identity at one image size, posed and rendered frame by frame.

Each frame adds the action texture overlays, weighted by their intensities, to
the neutral canonical texture, then piecewise-affine warps it (§2) from the
canonical points to the posed points: expression displacements, then a small
rigid head motion. An open jaw's inner mouth (dark, with teeth) is drawn in the
image between the posed inner lips. A later ``session.Session`` adds glasses, its
light and its room in the image. Lighting drift and Gaussian sensor noise are
applied in the image. The landmarks returned are exactly the posed points.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from ..actions import ACTIONS
from ..model.warp import triangulate
from .drawing import fast_warp
from .geometry import (
    BASE,
    action_displacements,
    actor_actions,
    border_points,
    midline_points,
    neutral_points,
    ring_displacements,
    ring_points,
)
from .identity import synth_identity
from .mouth import inner_mouth
from .session import (
    Glasses,
    Light,
    Session,
    draw_glasses,
    glasses_geometry,
    height_map,
    room_backdrop,
    session_look,
    shading,
)
from .texture import action_overlay, crop_overlay, neutral_texture

__all__ = ["NOISE_SIGMA", "SynthActor", "get_actor", "render_expression"]

NOISE_SIGMA = 2.0


class SynthActor:
    """One identity rendered at one image size.

    ``names`` are the actions it performs (``geometry.actor_actions``: ``DEFAULT_ACTIONS``,
    Table 1's ten then the jaw and the blinks). Intensities are given for all ``names``,
    or for Table 1's ten alone (``ACTIONS``; the others are then 0).
    ``points`` are the neutral landmarks (77, 2) in output pixels; ``displacements``
    (len(names), 77, 2) the landmark motion of each action at intensity 1; ``base`` the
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
        neutral = neutral_points(idn)
        ring, n_hair = ring_points(idn, neutral)
        self.points = self._to_image(neutral)
        self.ring = self._to_image(ring)
        self.border = border_points(self.size, self.scale)
        self.names = actor_actions()
        self.displacements = action_displacements(neutral, self.names) * self.scale
        hidden, hidden_disp = midline_points(neutral, self.displacements / self.scale, self.names)
        self.hidden = self._to_image(hidden)
        self.hidden_displacements = hidden_disp * self.scale
        self.ring_displacements = ring_displacements(len(ring), n_hair, self.displacements, self.names)
        self._jaw = self.names.index("jaw_open")
        self.all_points = np.concatenate([self.points, self.hidden, self.ring, self.border])
        self.triangles = triangulate(self.all_points)
        self.centre = 0.5 * (self.points[[36, 45]].mean(axis=0) + self.points[[48, 54]].mean(axis=0))
        self._hair = self.ring[:n_hair]
        self.base, face_mask = neutral_texture(idn, self.points, self._hair, self.size, self.scale)
        self.overlays = [crop_overlay(action_overlay(a, idn, self.points, self.size, self.scale, face_mask,
                                                         self.base))
                         for a in self.names]
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        self._grid = (xx, yy)
        self._gx = (xx - w / 2) / (w / 2)
        self._gy = (yy - h / 2) / (h / 2)
        self._person: tuple[np.ndarray, np.ndarray] | None = None
        self._layers: dict[Light | None, np.ndarray] = {}
        self._glasses: Glasses | None = None

    # -- geometry ---------------------------------------------------------------------------
    def _to_image(self, p: np.ndarray) -> np.ndarray:
        w, h = self.size
        return (np.asarray(p, np.float64) - BASE / 2) * self.scale + np.array([w / 2, h / 2])

    def weights(self, intensities: np.ndarray | Sequence[float]) -> np.ndarray:
        """Intensities in ``ACTIONS`` order (or for all ``names``) as a vector over ``names``."""
        wv = np.asarray(intensities, np.float64).ravel()
        if len(wv) == len(self.names):
            return wv
        if len(wv) != len(ACTIONS):
            raise ValueError(f"expected {len(ACTIONS)} intensities (ACTIONS) or {len(self.names)}, got {len(wv)}")
        return np.concatenate([wv, np.zeros(len(self.names) - len(wv))])

    def shape(self, intensities: np.ndarray | Sequence[float]) -> np.ndarray:
        """Landmarks (77, 2) with these action intensities (see ``weights``), no head motion."""
        wv = self.weights(intensities)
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
        wv = self.weights(intensities)
        hidden = self.hidden + np.tensordot(wv, self.hidden_displacements, axes=1)
        ring = self.ring + np.tensordot(wv, self.ring_displacements, axes=1)
        return np.concatenate([self.rigid(self.shape(wv), pose), self.rigid(hidden, pose), self.rigid(ring, pose),
                               self.border])

    # -- rendering --------------------------------------------------------------------------
    def texture(self, intensities: np.ndarray | Sequence[float], base: np.ndarray | None = None) -> np.ndarray:
        """The canonical texture (h, w, 3) float32 with the action overlays added (to ``base``, default the
        neutral texture)."""
        wv = self.weights(intensities)
        tex = (self.base if base is None else base).copy()
        for wgt, ov in zip(wv, self.overlays):
            if abs(wgt) > 1e-4:
                tex[ov.y0:ov.y1, ov.x0:ov.x1] += np.float32(wgt) * ov.delta
        return tex

    def render(self, intensities: np.ndarray | Sequence[float], pose: Sequence[float] | np.ndarray | None = None,
               lighting: Sequence[float] | np.ndarray | None = None, noise_seed: Sequence[int] | None = None,
               noise_sigma: float = NOISE_SIGMA, session: Session | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Render one BGR uint8 frame; returns (frame, landmarks (77, 2)).

        ``lighting`` is (gain, offset, x-gradient, y-gradient); ``noise_seed`` seeds the
        sensor noise (no noise when None); ``session`` adds a later session's glasses,
        light and room (None or the first session's: nothing).
        """
        wv = self.weights(intensities)
        lm = self.posed(wv, pose)
        dst = self.mesh_points(wv, pose)
        if session is None or session.is_first:
            out = fast_warp(self.texture(wv), self.all_points, dst, self.triangles, self.size, self._grid)
            if wv[self._jaw] > 1e-4:
                inner_mouth(out, lm, self.identity, self.scale, float(wv[self._jaw]))
        else:
            out = self._render_session(wv, lm, dst, pose, session)
        if lighting is not None:
            gain, offset, gx, gy = (np.float32(v) for v in lighting)
            out *= (gain * (1.0 + gx * self._gx + gy * self._gy))[..., None]
            out += offset
        if noise_seed is not None and noise_sigma > 0:
            rng = np.random.default_rng(list(noise_seed))
            out += rng.standard_normal(out.shape, dtype=np.float32) * np.float32(noise_sigma)
        np.clip(out, 0, 255, out=out)
        return (out + 0.5).astype(np.uint8), lm

    # -- a later session --------------------------------------------------------------------
    def session_layers(self, light: Light | None) -> tuple[np.ndarray, np.ndarray]:
        """The canonical person without a backdrop (h, w, 3), and beside it (h, w, 2) what the backdrop shows
        through (1 off the person) and the gain of ``light`` on the person's relief (``session.shading``; 1 off
        the person, and everywhere without a light). Shaded in the canonical frame, so that the warp moves the
        shading with the face (its relief turns with the head's small roll)."""
        if self._person is None:
            idn = self.identity
            zero, _ = neutral_texture(idn, self.points, self._hair, self.size, self.scale, backdrop=0.0)
            one, _ = neutral_texture(idn, self.points, self._hair, self.size, self.scale, backdrop=1.0)
            self._person = (zero, np.clip((one - zero).mean(axis=2), 0.0, 1.0).astype(np.float32))
        zero, cover = self._person
        if light not in self._layers:
            gain = np.ones_like(cover)
            if light is not None:
                on = 1.0 - cover
                gain = 1.0 + (shading(height_map(self.identity, self.points, on, self.scale), light) - 1.0) * on
            self._layers[light] = np.dstack([cover, gain]).astype(np.float32)
        return zero, self._layers[light]

    def _render_session(self, wv: np.ndarray, lm: np.ndarray, dst: np.ndarray,
                        pose: Sequence[float] | np.ndarray | None, session: Session) -> np.ndarray:
        """The warped frame of a later session before lighting drift and noise: the person (with the open mouth
        and the glasses) under the session's light, over its room."""
        light = session.light
        person, extra = self.session_layers(light)
        room = session.backdrop == "room"
        tex = np.dstack([self.texture(wv, person if room else None), extra])
        warped = fast_warp(tex, self.all_points, dst, self.triangles, self.size, self._grid)
        out = np.ascontiguousarray(warped[..., :3])
        cover, shade = warped[..., 3], warped[..., 4]
        if wv[self._jaw] > 1e-4:
            inner_mouth(out, lm, self.identity, self.scale, float(wv[self._jaw]))
        reflection = None
        if session.glasses:
            if self._glasses is None:
                self._glasses = glasses_geometry(self.identity, self.points, self.scale)
            reflection = draw_glasses(out, self._glasses, lambda q: self.rigid(q, pose),
                                      lambda x, y: self.unrigid(x, y, pose), self.scale, session.light)
        if light is not None:
            out *= shade[..., None] * (np.asarray(light.colour, np.float32) * np.float32(light.intensity))
        if room:
            backdrop = room_backdrop(self.identity, self.size, self.scale, light)
            if light is not None:
                backdrop = backdrop * np.asarray(light.colour, np.float32) * np.float32(light.intensity)
            out += cover[..., None] * backdrop
        if reflection is not None:
            box, shine = reflection
            out[box] += shine
        return out

    def unrigid(self, x: np.ndarray, y: np.ndarray, pose: Sequence[float] | np.ndarray | None
                ) -> tuple[np.ndarray, np.ndarray]:
        """The inverse of ``rigid`` on pixel coordinate arrays: where each pixel lies on the unmoved face."""
        if pose is None:
            return x, y
        tx, ty, ls, rot = (float(v) for v in pose)
        s = math.exp(-ls)
        c, sn = math.cos(rot), math.sin(rot)
        dx, dy = x - np.float32(self.centre[0] + tx), y - np.float32(self.centre[1] + ty)
        return (np.float32(s * c) * dx + np.float32(s * sn) * dy + np.float32(self.centre[0]),
                np.float32(-s * sn) * dx + np.float32(s * c) * dy + np.float32(self.centre[1]))


@lru_cache(maxsize=16)
def get_actor(identity: int, size: tuple[int, int] = (256, 256)) -> SynthActor:
    """The (cached) actor of ``identity`` at ``size`` (w, h)."""
    return SynthActor(int(identity), (int(size[0]), int(size[1])))


def render_expression(identity: int, intensities: dict[str, float] | Sequence[float] | np.ndarray,
                      size: tuple[int, int] = (256, 256), pose: Sequence[float] | None = None,
                      session: int | Session = 1) -> tuple[np.ndarray, np.ndarray]:
    """One clean frame (no lighting drift, no noise) and its landmarks, for docs and tests.

    ``intensities`` is a dict ``{action: w}`` (any of the actor's ``names``) or values in ACTIONS order;
    ``session`` a session number or ``Session`` (``session.SESSIONS``).
    """
    actor = get_actor(identity, tuple(size))
    if isinstance(intensities, dict):
        unknown = [a for a in intensities if a not in actor.names]
        if unknown:
            raise ValueError(f"unknown action(s) {unknown}")
        wv = np.array([float(intensities.get(a, 0.0)) for a in actor.names])
    else:
        wv = actor.weights(intensities)
    return actor.render(wv, pose, session=session_look(session))
