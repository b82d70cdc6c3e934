"""Head rotation keys for a 3-D head: a take's head pose (``fit.headpose``) as Blender Euler rotations (§5).

The paper drives only the face (§3.3) and leaves head pose to future work (§5); FaceMap's fit writes
``head_roll``, ``head_yaw`` and ``head_pitch`` (degrees, the subject's own sides), and a Live Link
Face CSV has ``HeadYaw``, ``HeadPitch`` and ``HeadRoll``. Both become one rotation per scene frame,
in the axes of FaceMap's default head and Blender's Front view (the face looks along -Y, Z up, the
subject's left is +X):

* yaw about +Z (positive: the face turns to the subject's left),
* roll about +Y (positive: the top of the head tilts to the subject's left shoulder),
* pitch about -X (positive: the chin lifts),

composed as Blender's ``XYZ`` Euler order, ``R = Rz(yaw) Ry(roll) Rx(-pitch)``, then expressed in
the target's own axes (an object's parent, or a bone's rest orientation) on top of its rest rotation.
Lost frames and retiming follow the shape keys' policy (``gaps``, ``weights.retime``).

numpy + stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..io.livelinkface import LiveLinkFaceTake, head_pose_columns
from ..io.trajectories import Trajectories
from .gaps import apply_lost_policy, drop_in_gaps
from .table import Timing
from .weights import retime, trajectory_times

#: FaceMap's head angle columns, in the order of the angles here: (roll, yaw, pitch).
ANGLE_COLUMNS: tuple[str, ...] = ("head_roll", "head_yaw", "head_pitch")


@dataclass
class HeadKeys:
    """What a head bake keys: scene frames and (roll, yaw, pitch) in degrees at each."""

    frames: np.ndarray
    angles: np.ndarray  # (M, 3)
    notes: list[str] = field(default_factory=list)


def head_angles(take: Trajectories | LiveLinkFaceTake) -> np.ndarray | None:
    """(F, 3) roll, yaw, pitch in degrees; None if the take has no head rotation (no columns, or all 0)."""
    if isinstance(take, LiveLinkFaceTake):  # the app writes 0 when its head rotation is off
        cols = head_pose_columns(take)
        if not all(c in cols for c in ANGLE_COLUMNS):
            return None
        a = np.stack([cols[c] for c in ANGLE_COLUMNS], axis=1)
        return a if np.any(a != 0) else None
    if not all(c in take.extra for c in ANGLE_COLUMNS):
        return None
    try:
        a = np.stack([np.asarray(take.extra[c], dtype=np.float64) for c in ANGLE_COLUMNS], axis=1)
    except (TypeError, ValueError):
        return None
    return a if np.isfinite(a).any() else None


def plan_head_rotation(take: Trajectories | LiveLinkFaceTake, timing: Timing | None = None,
                       scene_fps: float | None = None) -> HeadKeys | None:
    """The head's keys at the frames the shape-key bake uses (``weights.plan_weights``), or None.

    Lost frames (NaN angles) follow ``timing.lost`` (``neutral`` keys the rest, 0); ``timing.neutral``
    ``frame``/``range`` subtract the angles there, as for the actions; ``timing.start_frame`` and
    ``timing.retime`` place the keys.
    """
    angles = head_angles(take)
    if angles is None:
        return None
    timing = timing or Timing()
    if isinstance(take, LiveLinkFaceTake):
        t = np.asarray(take.time_s, dtype=np.float64) - float(take.time_s[0])
        fps = float(scene_fps or take.fps)
        offs = np.arange(0, math.floor(t[-1] * fps + 1e-6) + 1, dtype=np.float64) if timing.retime else t * fps
        vals = np.stack([np.interp(offs / fps, t, angles[:, j]) for j in range(3)], axis=1)
        return HeadKeys(float(timing.start_frame) + offs, vals)
    times = trajectory_times(take)
    keep, filled, gaps = apply_lost_policy(times, angles, timing.lost)
    ok = np.isfinite(angles).all(axis=1)
    rest = np.zeros(3)
    if timing.neutral == "frame":
        sel = ok & (take.frames == int(timing.neutral_frame))
        rest = angles[sel][0] if sel.any() else rest
    elif timing.neutral == "range":
        sel = ok & (take.frames >= int(timing.neutral_range[0])) & (take.frames <= int(timing.neutral_range[1]))
        rest = angles[sel].mean(axis=0) if sel.any() else rest
    vals = filled[keep] - rest[None]
    if scene_fps is not None and timing.retime and abs(float(scene_fps) - float(take.fps)) > 1e-6:
        offs, vals = retime(times[keep], vals, float(scene_fps))
        inside = drop_in_gaps(offs / float(scene_fps), gaps)
        offs, vals = offs[inside], vals[inside]
    else:
        offs = (take.frames - take.frames[0]).astype(np.float64)[keep]
    notes = [f"{int((~ok).sum())} frame(s) without a head pose (--lost {timing.lost})"] if (~ok).any() else []
    return HeadKeys(float(timing.start_frame) + offs, vals, notes)


def _rx(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _rz(a: np.ndarray) -> np.ndarray:
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def head_matrices(angles: np.ndarray) -> np.ndarray:
    """(M, 3, 3) rotations in the head's axes of (roll, yaw, pitch) degrees: ``Rz(yaw) Ry(roll) Rx(-pitch)``."""
    r = np.radians(np.asarray(angles, dtype=np.float64).reshape(-1, 3))
    return _rz(r[:, 1]) @ _ry(r[:, 0]) @ _rx(-r[:, 2])


def matrices_to_euler(m: np.ndarray) -> np.ndarray:
    """Blender ``XYZ`` Euler angles (M, 3), radians, of rotations (M, 3, 3), unwrapped along M."""
    m = np.asarray(m, dtype=np.float64).reshape(-1, 3, 3)
    x = np.arctan2(m[:, 2, 1], m[:, 2, 2])
    y = -np.arcsin(np.clip(m[:, 2, 0], -1.0, 1.0))
    z = np.arctan2(m[:, 1, 0], m[:, 0, 0])
    e = np.stack([x, y, z], axis=1)
    return np.unwrap(e, axis=0) if len(e) > 1 else e


def rotation_keys(angles: np.ndarray, basis: np.ndarray | None = None, rest: np.ndarray | None = None) -> np.ndarray:
    """Euler ``XYZ`` keys (M, 3), radians, for a target whose axes are ``basis`` in the head's, at rest ``rest``.

    ``basis`` (3, 3): the target's frame in world (head) axes (an object's parent rotation, or a bone's
    rest orientation; identity for an unparented object). ``rest`` (3, 3): its rotation before the
    bake (the object's ``rotation_euler``, a pose bone's ``matrix_basis``). The head rotation turns the
    target about its own origin in world axes: ``basis^T R basis rest``.
    """
    b = np.eye(3) if basis is None else np.asarray(basis, dtype=np.float64)
    r0 = np.eye(3) if rest is None else np.asarray(rest, dtype=np.float64)
    return matrices_to_euler(b.T @ head_matrices(angles) @ b @ r0)


__all__ = ["ANGLE_COLUMNS", "HeadKeys", "head_angles", "head_matrices",
           "matrices_to_euler", "plan_head_rotation", "rotation_keys"]
