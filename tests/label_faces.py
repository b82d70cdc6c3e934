"""Generated iBUG-68 faces for the labelling tests: a neutral face in face units, takes with actions' points moved
in their frames under head motion and landmark jitter, range helpers, and their video and ``facemap label``'s
parser for the command's tests."""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from facemap_core.cli import landmarks as cli_landmarks
from facemap_core.io.video import VideoWriter

IOD_UNITS = 1.14  # inter-ocular distance (36 to 45) of base_face, in its own units
UP = np.array([0.0, -1.0])  # face "up" in base_face's units (image y grows downwards)


def base_face() -> np.ndarray:
    """A plausible iBUG 68-point neutral face in face units (x to the image right, y down)."""
    p = np.zeros((68, 2))
    t = np.linspace(np.pi, 0, 17)
    p[0:17] = np.stack([0.95 * np.cos(t), -0.3 + 1.1 * np.sin(t)], axis=1)
    p[17:22] = np.stack([np.linspace(-0.78, -0.15, 5), -0.62 - 0.08 * np.sin(np.linspace(0.3, 2.8, 5))], axis=1)
    ang = np.radians([180, 120, 60, 0, -60, -120])
    p[36:42] = np.stack([-0.42 + 0.15 * np.cos(ang), -0.3 - 0.06 * np.sin(ang)], axis=1)
    mirror = {22: 21, 23: 20, 24: 19, 25: 18, 26: 17, 42: 39, 43: 38, 44: 37, 45: 36, 46: 41, 47: 40}
    for a, b in mirror.items():
        p[a] = (-p[b, 0], p[b, 1])
    p[27:31] = np.stack([np.zeros(4), np.linspace(-0.35, 0.1, 4)], axis=1)
    p[31:36] = np.stack([np.linspace(-0.17, 0.17, 5), [0.2, 0.23, 0.25, 0.23, 0.2]], axis=1)
    ang = np.linspace(np.pi, -np.pi, 13)[:-1]
    p[48:60] = np.stack([0.33 * np.cos(ang), 0.5 - 0.1 * np.sin(ang)], axis=1)
    ang = np.radians([180, 120, 90, 60, 0, -60, -90, -120])
    p[60:68] = np.stack([0.25 * np.cos(ang), 0.5 - 0.03 * np.sin(ang)], axis=1)
    return p


#: (action, first frame, last frame, {points: displacement in IODs as (across, up)})
EVENTS: list[tuple[str, int, int, dict[tuple[int, ...], tuple[float, float]]]] = [
    ("left_brow_raise", 10, 30, {(22, 23, 24, 25, 26): (0.0, 0.1)}),
    ("right_brow_raise", 50, 70, {(17, 18, 19, 20, 21): (0.0, 0.1)}),
    ("surprised_forehead", 90, 110, {tuple(range(17, 27)): (0.0, 0.1)}),
    ("smile", 130, 150, {(48,): (-0.08, 0.04), (54,): (0.08, 0.04), (49, 59, 60): (-0.04, 0.02),
                         (53, 55, 64): (0.04, 0.02)}),
    ("left_brow_lower", 170, 190, {(22, 23, 24, 25, 26): (0.0, -0.08)}),
    ("sad_forehead", 210, 230, {(20, 23): (0.0, 0.06), (21, 22): (0.0, 0.1)}),
    ("frown", 250, 270, {(48, 54): (0.0, -0.07), (49, 53, 59, 55, 60, 64): (0.0, -0.03)}),
    ("nose_wrinkle", 290, 310, {(49, 50, 51, 52, 53, 61, 62, 63): (0.0, 0.08), (31, 32, 33, 34, 35): (0.0, 0.03)}),
    ("annoyed_forehead", 330, 350, {(20, 21): (0.06, -0.02), (22, 23): (-0.06, -0.02)}),
]
N_FRAMES = 380


def synthetic_take(seed: int = 0, events: list = EVENTS, n_frames: int = N_FRAMES, jitter_px: float = 0.4,
                   pose: bool = True) -> np.ndarray:
    """(F, 68, 2) pixel landmarks: a neutral face with the EVENTS' points moved during their frames,
    under slow rigid head motion (rotation, scale, translation) and landmark jitter."""
    rng = np.random.default_rng(seed)
    face = base_face()
    out = np.empty((n_frames, 68, 2))
    for f in range(n_frames):
        p = face.copy()
        for _, a, b, moves in events:
            if a <= f <= b:
                for idx, (across, up) in moves.items():
                    p[list(idx)] += IOD_UNITS * (across * np.array([1.0, 0.0]) + up * UP)
        if pose:
            ang = 0.12 * np.sin(f / 37.0)
            s = 60.0 * (1 + 0.08 * np.sin(f / 53.0))
            t = np.array([200 + 25 * np.sin(f / 41.0), 150 + 15 * np.cos(f / 29.0)])
        else:
            ang, s, t = 0.0, 60.0, np.array([200.0, 150.0])
        r = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        out[f] = s * p @ r.T + t + rng.normal(0, jitter_px, size=(68, 2))
    return out


def overlaps(ranges: list[tuple[int, int]], a: int, b: int, slack: int = 3) -> bool:
    """One proposed range covers [a, b] to within ``slack`` frames at each end."""
    return any(abs(x - a) <= slack and abs(y - b) <= slack for x, y in ranges)


def moved(pts: np.ndarray, frames: slice, idx: tuple[int, ...], up: float, across: float = 0.0) -> np.ndarray:
    """``pts`` with points ``idx`` moved by (across, up) inter-ocular distances in ``frames`` (no head motion)."""
    out = pts.copy()
    s = 60.0 * IOD_UNITS
    out[frames, list(idx)] += s * (across * np.array([1.0, 0.0]) + up * UP)
    return out


BROWS = tuple(range(17, 27))


def write_video(path: Path, pts: np.ndarray, size: tuple[int, int] = (400, 300)) -> None:
    """A video of ``pts`` drawn as a face-coloured hull with dots (for ``facemap label``'s contact sheets)."""
    with VideoWriter(path, 25, size) as w:
        for p in pts:
            img = np.full((size[1], size[0], 3), 90, np.uint8)
            if np.isfinite(p).all():
                cv2.fillConvexPoly(img, cv2.convexHull(p.astype(np.int32)), (150, 170, 200))
                for x, y in p:
                    cv2.circle(img, (int(x), int(y)), 2, (40, 40, 40), -1)
            w.write(img)


def label_parser() -> argparse.ArgumentParser:
    """``facemap``'s parser with the landmark and label commands."""
    ap = argparse.ArgumentParser(prog="facemap")
    sub = ap.add_subparsers(dest="command", required=True)
    cli_landmarks.register(sub)
    return ap
