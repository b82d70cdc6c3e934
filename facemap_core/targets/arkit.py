"""Trajectories as ARKit's 52 blendshape curves (a Live Link Face CSV), and such curves onto a rig (§3.3).

ARKit's "Left"/"Right" are the face's own sides (Apple's ``ARFaceAnchor.h``: "the ``eyeBlinkRight``
coefficient refers to the face's right eye"), as FaceMap's ``left_eye_blink`` is the subject's own
left eye: ``eyeBlinkLeft`` takes ``left_eye_blink``. The head angles (``HeadYaw``, ``HeadPitch``,
``HeadRoll``) are FaceMap's head pose (``fit.headpose``) in the app's unit, degrees / 180.

numpy + stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from collections.abc import Mapping as MappingABC
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from ..io.livelinkface import ARKIT_SHAPES, LiveLinkFaceTake, livelinkface_head, write_livelinkface
from ..io.trajectories import Trajectories
from .automap import auto_match, normalize_name
from .head_rotation import ANGLE_COLUMNS, plan_head_rotation
from .table import Mapping, Timing
from .weights import WeightPlan, plan_weights, trajectory_times

#: ARKit's own spelling of its 52 blendshapes (``eyeBlinkLeft``), in the Live Link Face column order.
ARKIT_NAMES: tuple[str, ...] = tuple(n[0].lower() + n[1:] for n in ARKIT_SHAPES)


@dataclass
class ArkitCurves:
    """ARKit weights at every take frame: ``weights`` holds all 52 Live Link Face columns (unmapped ones 0)."""

    time_s: np.ndarray
    weights: dict[str, np.ndarray]
    mapped: list[str]
    plan: WeightPlan
    head: dict[str, np.ndarray] = field(default_factory=dict)  # HeadYaw/HeadPitch/HeadRoll, degrees / 180


def arkit_mapping(sign_mode: str = "signed", timing: Timing | None = None) -> Mapping:
    """The name-matched mapping from Table 1's actions onto ARKit's 52 blendshapes."""
    return auto_match(ARKIT_NAMES, sign_mode, timing)


def match_columns(names: Iterable[str], targets: Iterable[str]) -> dict[str, str]:
    """``{name: target}`` for each of ``names`` whose :func:`normalize_name` equals a target's."""
    index: dict[tuple[str, str], str] = {}
    for t in targets:
        index.setdefault(normalize_name(t), t)
    return {n: index[normalize_name(n)] for n in names if normalize_name(n) in index}


def take_times(traj: Trajectories) -> np.ndarray:
    """The take's ``time_s`` when it is finite, increasing and not negative; else seconds from frame 0."""
    t = np.asarray(traj.time_s, dtype=np.float64)
    rel = trajectory_times(traj)
    if len(t) == len(traj) and len(t) and np.all(np.isfinite(t)) and t[0] >= 0 and np.allclose(t - t[0], rel):
        return t
    return rel


def arkit_curves(traj: Trajectories, mapping: Mapping | None = None, timing: Timing | None = None,
                 sign_mode: str | None = None) -> ArkitCurves:
    """ARKit weights of a take at each of its frames (the mapping's lost-frame policy, no retiming).

    ``mapping`` (default :func:`arkit_mapping`) must name ARKit shapes (any spelling ``normalize_name``
    matches). Lost frames the policy leaves unkeyed get the value the baked curve would show there
    (linear between keys, the nearest key beyond the ends).
    """
    m = arkit_mapping(sign_mode or "signed") if mapping is None else mapping
    if sign_mode is not None and mapping is not None:
        m = Mapping(list(m.entries), sign_mode, m.timing)
    cols = match_columns(m.shape_keys(), ARKIT_SHAPES)
    unknown = [k for k in m.shape_keys() if k not in cols]
    if unknown:
        raise FaceMapError(f"shape key(s) {unknown} of the mapping are not ARKit blendshapes "
                           f"(a Live Link Face CSV has {list(ARKIT_NAMES)})")
    timing = m.timing if timing is None else timing
    plan = plan_weights(traj, m, timing, float(traj.fps))
    offs = (traj.frames - traj.frames[0]).astype(np.float64)
    keyed = plan.frames - float(timing.start_frame)
    n = len(traj)
    weights = {c: np.zeros(n) for c in ARKIT_SHAPES}
    for key, w in plan.weights.items():
        weights[cols[key]] = weights[cols[key]] + np.interp(offs, keyed, w)
    for c in set(cols.values()):
        weights[c] = np.clip(weights[c], 0.0, 1.0)
    driven = {cols[k] for k in plan.weights}  # shapes whose actions the take has
    mapped = [c for c in ARKIT_SHAPES if c in driven]
    head: dict[str, np.ndarray] = {}
    keys = plan_head_rotation(traj, timing, float(traj.fps))
    if keys is not None and len(keys.frames):  # the head's curve at every take frame, as the bake shows it
        at = keys.frames - float(timing.start_frame)
        head = livelinkface_head({c: np.interp(offs, at, keys.angles[:, j]) for j, c in enumerate(ANGLE_COLUMNS)})
    return ArkitCurves(take_times(traj), weights, mapped, plan, head)


def write_take_livelinkface(path: str | Path, traj: Trajectories, mapping: Mapping | None = None,
                            timing: Timing | None = None, sign_mode: str | None = None,
                            head: bool = True) -> ArkitCurves:
    """A take as a Live Link Face CSV (atomic): ARKit weights and the head angles (0 without head columns
    or with ``head=False``), eye angles 0, at the take's rate."""
    curves = arkit_curves(traj, mapping, timing, sign_mode)
    if not head:
        curves.head = {}
    write_livelinkface(path, curves.time_s, curves.weights, head=curves.head, fps=float(traj.fps))
    return curves


def plan_livelinkface(take: LiveLinkFaceTake, shape_keys: Iterable[str], scene_fps: float,
                      start_frame: int = 1, retime: bool = True) -> WeightPlan:
    """Keys for a bake of a Live Link Face take: each ARKit column drives the shape key of the same name.

    Names match through :func:`normalize_name` (``EyeBlinkLeft``, ``eyeBlinkLeft``, ``eyeBlink_L``).
    With ``retime`` the curves are resampled onto whole scene frames at ``scene_fps``; without it,
    one key per row at the row's time. Eye angles are not baked (a note says so); the head's rotation is
    ``head_rotation.plan_head_rotation``'s.
    """
    keys = list(shape_keys)
    cols = match_columns(list(take.shapes), keys)
    if not cols:
        raise FaceMapError(f"no shape key matches a Live Link Face column (the mesh has {keys}); "
                           "ARKit-named shape keys such as eyeBlinkLeft or mouthSmile_L are needed", take.source or None)
    if scene_fps <= 0 or not math.isfinite(scene_fps):
        raise FaceMapError(f"scene frame rate must be positive, not {scene_fps}")
    t = take.time_s - take.time_s[0]
    if retime:
        offs = np.arange(0, math.floor(t[-1] * scene_fps + 1e-6) + 1, dtype=np.float64)
    else:
        offs = t * scene_fps
    weights: dict[str, np.ndarray] = {}
    for col, key in cols.items():
        w = np.interp(offs / scene_fps, t, take.shapes[col])
        weights[key] = np.clip(weights[key] + w if key in weights else w, 0.0, 1.0)
    plan = WeightPlan(float(start_frame) + offs, weights)
    unmatched = [c for c in take.shapes if c not in cols and np.any(take.shapes[c] != 0)]
    if unmatched:
        plan.notes.append(f"{len(unmatched)} moving Live Link Face column(s) match no shape key: "
                          f"{', '.join(unmatched)}")
    eyes = [k for k, v in take.head.items() if not k.lower().startswith("head") and np.any(v != 0)]
    if eyes:
        plan.notes.append("eye angles are not baked (shape keys and head rotation only)")
    if retime:
        plan.retimed = (float(take.fps), float(scene_fps))
    return plan


def curves_by_name(weights: MappingABC[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``weights`` keyed by ARKit's own spelling (``mouthSmileLeft``) instead of the app's."""
    return {ARKIT_NAMES[ARKIT_SHAPES.index(k)] if k in ARKIT_SHAPES else k: v for k, v in weights.items()}
