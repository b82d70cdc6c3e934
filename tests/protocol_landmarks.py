"""Landmark sequences of a person performing a protocol, with a known offset and rate (for the alignment tests).

A generic 68-point face (FaceMap's generic face, projected) moves the points of each prompted action's
region while the window lasts, late by a reaction lag that varies per window, with an uneven hold (the
amplitude differs per take and wobbles), blinks in the neutral windows, a drifting head (rotation, scale,
position) and detector noise. Recording time = offset_s + rate * prompt time.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from facemap_core.actions import ActionSet
from facemap_core.io.protocol import Protocol
from facemap_core.model.regions import resolve_action_regions
from facemap_core.model.schemes import Scheme, load_scheme

GENERIC = "facemap_core/data/generic_face_3d.json"


@dataclass
class Performance:
    points: np.ndarray  # (F, 68, 2) pixels
    fps: float
    offset_s: float  # the true offset of the prompt timeline
    rate: float
    edges: np.ndarray  # (k, 2): each prompt window's start and end in prompt time, and when it was performed

    @property
    def expected(self) -> tuple[float, float]:
        """(offset_s, rate) of the performed windows: the least-squares line through their edges in the
        recording, performed against prompted (the prompt timeline's offset plus the reaction lag)."""
        e = self.edges[(self.edges[:, 1] >= 0) & (self.edges[:, 1] <= len(self.points) / self.fps)]
        rate, offset = np.polyfit(e[:, 0], e[:, 1], 1)
        return float(offset), float(rate)


def neutral_face(scheme: Scheme, iod_px: float = 80.0, centre: tuple[float, float] = (320.0, 240.0)) -> np.ndarray:
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    p = np.array(json.loads((root / GENERIC).read_text())["points"])[:, :2]
    a, b = scheme.inter_ocular
    p = (p - p.mean(axis=0)) * (iod_px / np.linalg.norm(p[b] - p[a]))
    return p + np.array(centre)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def perform(protocol: Protocol, *, fps: float = 30.0, offset_s: float = 2.0, rate: float = 1.0,
            n_frames: int | None = None, lag_s: float = 0.5, lag_jitter_s: float = 0.15, release_jitter_s: float = 0.1,
            amp_iod: float = 0.09,
            noise_px: float = 0.8, blink_every_s: float | None = 3.0, head_motion: bool = True,
            fidget_s: float = 0.0, action_set: ActionSet | None = None, seed: int = 0) -> Performance:
    """The landmark sequence of a person following ``protocol`` (see the module docstring); ``fidget_s``: the
    person moves their whole face at random for that long before the prompts start (setting up)."""
    rng = np.random.default_rng(seed)
    scheme = load_scheme("ibug68")
    acts = action_set or protocol.action_set
    neutral = neutral_face(scheme)
    iod = 80.0
    names = sorted({a for s in protocol.prompts for a in s.actions})
    regions = resolve_action_regions(ActionSet(tuple(acts.get(a) for a in names)), scheme)
    fields = {}
    for a in names:
        idx = [i for i in regions[acts.get(a).region_key] if i < scheme.n_points]
        ang = rng.uniform(0, 2 * np.pi) + rng.normal(0, 0.4, len(idx))
        d = np.zeros((scheme.n_points, 2))
        d[idx] = np.stack([np.cos(ang), np.sin(ang)], axis=1) * amp_iod * iod
        fields[a] = d
    if n_frames is None:
        n_frames = int(round((offset_s + rate * protocol.duration_s + 1.0) * fps))
    t_rec = np.arange(n_frames) / fps
    disp = np.zeros((n_frames, scheme.n_points, 2))
    edges = []
    for s in protocol.prompts:
        lag_on = max(0.15, rng.normal(lag_s, lag_jitter_s))
        lag_off = max(0.15 - s.duration_s / 2, lag_on + rng.normal(0, release_jitter_s))
        on = offset_s + rate * s.start_s + lag_on
        off = offset_s + rate * s.end_s + lag_off
        edges += [(s.start_s, on), (s.end_s, off)]
        level = _smoothstep((t_rec - on) / 0.35 + 0.5) * (1 - _smoothstep((t_rec - off) / 0.35 + 0.5))
        amp = rng.uniform(0.6, 1.2) * (1 + 0.15 * np.sin(2 * np.pi * (t_rec - on) / rng.uniform(1.5, 3.0)))
        for a in s.actions:
            disp += (level * amp)[:, None, None] * fields[a][None]
    if blink_every_s:
        eyes = [i for r in ("left_eye", "right_eye") for i in scheme.regions[r]]
        lids = np.zeros((scheme.n_points, 2))
        lids[eyes, 1] = 0.08 * iod
        for s in protocol.segments:
            if not s.is_neutral:
                continue
            t = s.start_s + rng.uniform(0.3, blink_every_s)
            while t < s.end_s - 0.3:
                c = offset_s + rate * t
                disp += np.exp(-0.5 * ((t_rec - c) / 0.05) ** 2)[:, None, None] * lids[None]
                t += rng.uniform(0.6, 1.4) * blink_every_s
    if fidget_s > 0:
        busy = t_rec < min(fidget_s, offset_s)
        wander = np.cumsum(rng.normal(0, 1, (n_frames, scheme.n_points, 2)), axis=0)
        wander = wander - np.mean(wander[busy], axis=0) if busy.any() else wander
        disp[busy] += 0.12 * iod * wander[busy] / max(float(np.abs(wander[busy]).max()), 1e-9)
    pts = neutral[None] + disp
    if head_motion:
        walk = np.cumsum(rng.normal(0, 1, (n_frames, 4)), axis=0)
        walk = np.apply_along_axis(lambda x: np.convolve(x, np.ones(31) / 31, mode="same"), 0, walk)
        walk = (walk - walk.mean(0)) / np.maximum(walk.std(0), 1e-9)
        ang = np.deg2rad(4.0) * walk[:, 0]
        sc = 1 + 0.05 * walk[:, 1]
        c, s_ = np.cos(ang) * sc, np.sin(ang) * sc
        centre = neutral.mean(axis=0)
        q = pts - centre
        pts = np.stack([c[:, None] * q[..., 0] - s_[:, None] * q[..., 1],
                        s_[:, None] * q[..., 0] + c[:, None] * q[..., 1]], axis=-1) + centre
        pts += 15.0 * walk[:, None, 2:4]
    pts = pts + rng.normal(0, noise_px, pts.shape)
    return Performance(pts, fps, offset_s, rate, np.array(edges))
