"""The live filter: One Euro smoothing of the action values, head angles and landmarks, and the lost-face policy.

The tracker's raw output (the same as ``facemap fit``'s) goes through a One Euro filter (Casiez,
Roussel & Vogel 2012; ``fit.tracking.OneEuroFilter``) per signal, with settings measured for live use
(docs/live.md, "The filter"). When the face is lost the last values are held for ``hold_s`` seconds,
then eased to neutral (0: the model's rest) over ``ease_s``; when the face is found again, the filter
starts from what was last shown, so the rig never jumps.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..fit.tracking import OneEuroFilter

#: The states of a live sample: tracked, lost and held, lost and easing to neutral, lost at neutral.
STATES: tuple[str, ...] = ("tracking", "holding", "easing", "neutral")


@dataclass(frozen=True)
class OneEuro:
    """One Euro settings: ``min_cutoff`` (Hz) at rest, raised by ``beta`` per unit of the signal's speed."""

    min_cutoff: float
    beta: float
    d_cutoff: float = 1.0

    def make(self) -> OneEuroFilter:
        return OneEuroFilter(self.min_cutoff, self.beta, self.d_cutoff)


@dataclass(frozen=True)
class LiveFilterSettings:
    """The live filter's settings (docs/live.md says how they were measured).

    ``values``: the action values (their unit, -1..1, per second for ``beta``); ``head``: the head
    angles (degrees); ``points``: the landmarks, in inter-ocular distances. ``smooth=False`` passes
    the tracker's values through (the hold and ease still apply).
    """

    values: OneEuro = field(default_factory=lambda: OneEuro(1.0, 2.0))
    head: OneEuro = field(default_factory=lambda: OneEuro(0.5, 0.3))
    points: OneEuro = field(default_factory=lambda: OneEuro(0.5, 32.0))
    hold_s: float = 0.3
    ease_s: float = 0.5
    smooth: bool = True


def ease_factor(lost_for: float, hold_s: float, ease_s: float) -> tuple[float, str]:
    """How much of the last shown values remain ``lost_for`` seconds after the face was lost, and the state:
    1 while holding, then a smoothstep down to 0 over ``ease_s``."""
    if lost_for <= hold_s:
        return 1.0, "holding"
    if ease_s <= 0 or lost_for >= hold_s + ease_s:
        return 0.0, "neutral"
    u = (lost_for - hold_s) / ease_s
    return 1.0 - u * u * (3.0 - 2.0 * u), "easing"


class _Channel:
    """One smoothed signal. Elements that are not finite (an action the model lacks) stay NaN and are left
    out; a change in which elements are finite restarts the filter."""

    def __init__(self, settings: OneEuro, on: bool):
        self.filter = settings.make()
        self.on = on
        self._finite: np.ndarray | None = None

    def __call__(self, x: np.ndarray, t: float) -> np.ndarray:
        x = np.asarray(x, dtype=np.float64)
        if not self.on:
            return x.copy()
        finite = np.isfinite(x)
        if self._finite is None or not np.array_equal(finite, self._finite):
            self.filter.reset()
            self._finite = finite
        return np.where(finite, self.filter(np.where(finite, x, 0.0), t), np.nan)

    def start_from(self, x: np.ndarray | None, t: float) -> None:
        """Restart the filter at ``x`` (what was shown at time ``t``), or afresh if it is None."""
        self.filter.reset()
        self._finite = None
        if x is not None:
            self(x, t)


class LiveFilter:
    """The live filter of one take: ``update`` per frame, tracked (arrays) or lost (None)."""

    def __init__(self, n_values: int, n_points: int, settings: LiveFilterSettings | None = None):
        self.settings = s = settings or LiveFilterSettings()
        self._values = _Channel(s.values, s.smooth)
        self._head = _Channel(s.head, s.smooth)
        self._points = _Channel(s.points, s.smooth)
        self._neutral = (np.zeros(n_values), np.zeros(3), np.full((n_points, 2), np.nan))
        self._shown: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._shown_t = 0.0
        self._lost_at: float | None = None
        self._lost_from: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._scale = 1.0

    def update(self, t: float, values: np.ndarray | None, head: np.ndarray | None = None,
               points: np.ndarray | None = None, scale: float | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        """``(values, head, points, state)`` to show at time ``t`` (seconds of the take).

        ``values`` None means the face is lost on this frame. ``head``: (roll, yaw, pitch) in degrees;
        ``points``: (n, 2) pixels; ``scale``: the face's inter-ocular distance in pixels, which makes
        the landmark filter's settings independent of the face's size.
        """
        if values is None:
            return self._lost(t)
        v = np.asarray(values, dtype=np.float64)
        h = np.zeros(3) if head is None else np.asarray(head, dtype=np.float64)[:3]
        p = self._neutral[2] if points is None else np.asarray(points, dtype=np.float64)
        if self._lost_at is not None or self._shown is None:  # (re)acquired
            # values and head angles go on from what was shown (no jump); the landmarks start afresh where
            # the face now is
            seed = self._shown
            self._values.start_from(None if seed is None else seed[0], self._shown_t)
            self._head.start_from(None if seed is None else seed[1], self._shown_t)
            self._points.start_from(None, t)
            self._scale = float(scale) if scale and np.isfinite(scale) and scale > 0 else 1.0
            self._lost_at = self._lost_from = None
        out = (self._values(v, t), self._head(h, t), self._points(p / self._scale, t) * self._scale)
        self._shown, self._shown_t = out, t
        return out[0].copy(), out[1].copy(), out[2].copy(), "tracking"

    def _lost(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
        if self._shown is None:
            v, h, p = self._neutral
            return v.copy(), h.copy(), p.copy(), "neutral"
        if self._lost_at is None:
            self._lost_at, self._lost_from = t, self._shown
        assert self._lost_from is not None
        k, state = ease_factor(t - self._lost_at, self.settings.hold_s, self.settings.ease_s)
        v0, h0, p0 = self._lost_from
        points = p0 if state == "holding" else self._neutral[2]
        self._shown, self._shown_t = (k * v0, k * h0, points), t
        return k * v0, k * h0, points.copy(), state


__all__ = ["OneEuro", "LiveFilterSettings", "LiveFilter", "ease_factor", "STATES"]
