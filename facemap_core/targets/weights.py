"""Per-frame shape-key weights from trajectories (§3.3) and Eq. 1, ``E = N + Σ w_i (m_i − N)``.

numpy + stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from ..errors import FaceMapError
from ..io.trajectories import Trajectories
from .gaps import LONG_GAP_S, apply_lost_policy, drop_in_gaps, empty_actions, lost_rows
from .table import NEUTRAL_MODES, Mapping, MappingEntry, Timing


def signed_input(values: np.ndarray, sign_mode: str, side: str) -> np.ndarray | None:
    """The value ``x`` an entry sees (module docstring), or None if the entry is unused in this mode."""
    if sign_mode == "positive":
        return None if side == "negative" else np.abs(values)
    if sign_mode == "signed":
        return np.maximum(values, 0.0) if side == "positive" else np.maximum(-values, 0.0)
    raise ValueError(f"unknown sign mode {sign_mode!r}")


def entry_weights(values: np.ndarray, entry: MappingEntry, sign_mode: str) -> np.ndarray | None:
    """``clip(gain * x + offset, clamp_min, clamp_max)`` for one entry; None if unused in this mode."""
    x = signed_input(np.asarray(values, dtype=np.float64), sign_mode, entry.side)
    if x is None:
        return None
    return np.clip(entry.gain * x + entry.offset, entry.clamp_min, entry.clamp_max)


def neutral_values(traj: Trajectories, timing: Timing) -> np.ndarray:
    """Per-action values to subtract for neutral calibration, shape (A,)."""
    n_act = traj.values.shape[1]
    if timing.neutral == "none":
        return np.zeros(n_act)
    if timing.neutral == "frame":
        hit = np.nonzero(traj.frames == int(timing.neutral_frame))[0]
        if len(hit) == 0:
            raise FaceMapError(f"neutral frame {timing.neutral_frame} is not in the trajectories "
                               f"(frames {int(traj.frames[0])}..{int(traj.frames[-1])})")
        return traj.values[hit[0]].astype(np.float64)
    if timing.neutral == "range":
        a, b = int(timing.neutral_range[0]), int(timing.neutral_range[1])
        sel = (traj.frames >= a) & (traj.frames <= b)
        if not sel.any():
            raise FaceMapError(f"neutral range {a}..{b} holds no trajectory frame "
                               f"(frames {int(traj.frames[0])}..{int(traj.frames[-1])})")
        return traj.values[sel].mean(axis=0)
    raise FaceMapError(f"unknown neutral mode {timing.neutral!r}; use one of {list(NEUTRAL_MODES)}")


def trajectory_times(traj: Trajectories) -> np.ndarray:
    """Seconds from the first sample: ``time_s`` if it increases, else frames / fps."""
    t = np.asarray(traj.time_s, dtype=np.float64)
    if len(t) == len(traj) and len(t) > 0 and np.all(np.isfinite(t)) and (len(t) < 2 or np.all(np.diff(t) > 0)):
        return t - t[0]
    return (traj.frames - traj.frames[0]) / float(traj.fps)


def retime(times: np.ndarray, values: np.ndarray, dst_fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample ``values`` (N, A) sampled at ``times`` (s from the take's start) onto a ``dst_fps`` grid, linearly.

    Returns (grid frame offsets from the take's start, as float; values (M, A)): every multiple of
    ``1 / dst_fps`` from the first sample's time to the last's (0..M-1 when the first sample is at 0).
    """
    if dst_fps <= 0 or not math.isfinite(dst_fps):
        raise FaceMapError(f"scene frame rate must be positive, not {dst_fps}")
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    grid = np.arange(math.ceil(times[0] * dst_fps - 1e-6), math.floor(times[-1] * dst_fps + 1e-6) + 1,
                     dtype=np.float64)
    out = np.stack([np.interp(grid / dst_fps, times, values[:, j]) for j in range(values.shape[1])], axis=1)
    return grid, out.reshape(len(grid), values.shape[1])


@dataclass
class WeightPlan:
    """What a bake will key: scene frames, weights per shape key, and what was done to get them."""

    frames: np.ndarray
    weights: dict[str, np.ndarray]
    empty_actions: list[str] = field(default_factory=list)  # all-NaN columns: no channel
    unmapped: list[str] = field(default_factory=list)  # actions with values that no entry maps to a shape key
    lost_frames: int = 0
    gaps: int = 0  # stretches with no key
    retimed: tuple[float, float] | None = None  # (from fps, to fps)
    notes: list[str] = field(default_factory=list)


def plan_weights(traj: Trajectories, mapping: Mapping, timing: Timing | None = None,
                 scene_fps: float | None = None) -> WeightPlan:
    """Per-frame weights of every mapped shape key, with the lost-frame policy (``targets.gaps``).

    ``timing`` overrides ``mapping.timing``; ``scene_fps`` is the target frame rate (retiming
    happens only when it is given, ``timing.retime`` is on and it differs from the take's).
    Entries whose action is not a column, or is an all-NaN column, are skipped with a note.
    """
    mapping.validate()
    timing = mapping.timing if timing is None else timing
    if len(traj) == 0:
        raise FaceMapError("the trajectory has no frames")
    if not mapping.entries:
        raise FaceMapError("the mapping table is empty")
    values_all = np.asarray(traj.values, dtype=np.float64)
    empty = [a for a in empty_actions(values_all, traj.actions) if a in mapping.actions()]
    used = [e for e in mapping.entries if e.action in traj.actions and e.action not in empty]
    if not used:
        have = [a for a in traj.actions if a not in empty]
        raise FaceMapError(f"none of the mapped actions {mapping.actions()} has values in the trajectory "
                           f"(it has {have})")
    cols = list(dict.fromkeys(traj.actions.index(e.action) for e in used))
    sub = values_all[:, cols]
    lost = lost_rows(sub)
    times = trajectory_times(traj)
    keep, filled, gaps = apply_lost_policy(times, sub, timing.lost)
    neutral = neutral_values(Trajectories(traj.frames[~lost], traj.time_s[~lost], values_all[~lost], traj.actions,
                                          traj.fps), timing)
    full = np.zeros((int(keep.sum()), values_all.shape[1]))
    full[:, cols] = filled[keep] - neutral[None, cols]
    no_values = empty_actions(values_all, traj.actions)
    unmapped = [a for j, a in enumerate(traj.actions) if a not in mapping.actions() and a not in no_values
                and np.nanmax(np.abs(values_all[:, j])) > 0]
    plan = WeightPlan(np.zeros(0), {}, empty_actions=empty, unmapped=unmapped, lost_frames=int(lost.sum()),
                      gaps=len(gaps))
    if scene_fps is not None and timing.retime and abs(float(scene_fps) - float(traj.fps)) > 1e-6:
        offs, vals = retime(times[keep], full, float(scene_fps))
        inside = drop_in_gaps(offs / float(scene_fps), gaps)
        offs, vals = offs[inside], vals[inside]
        plan.retimed = (float(traj.fps), float(scene_fps))
    else:
        offs, vals = (traj.frames - traj.frames[0]).astype(np.float64)[keep], full
    plan.frames = float(timing.start_frame) + offs
    limits: dict[str, tuple[float, float]] = {}
    for e in used:
        w = entry_weights(vals[:, traj.actions.index(e.action)], e, mapping.sign_mode)
        if w is None:
            continue
        plan.weights[e.shape_key] = plan.weights[e.shape_key] + w if e.shape_key in plan.weights else w
        lo, hi = limits.get(e.shape_key, (e.clamp_min, e.clamp_max))
        limits[e.shape_key] = (min(lo, e.clamp_min), max(hi, e.clamp_max))
    for k, (lo, hi) in limits.items():
        plan.weights[k] = np.clip(plan.weights[k], lo, hi)
    if not plan.weights:
        raise FaceMapError(f"no mapping entry is active in sign mode {mapping.sign_mode!r} "
                           "(in 'positive' mode entries with side 'negative' are unused)")
    plan.notes = _notes(plan, traj, timing)
    return plan


def _notes(plan: WeightPlan, traj: Trajectories, timing: Timing) -> list[str]:
    notes = []
    if plan.empty_actions:
        notes.append(f"no values for {', '.join(plan.empty_actions)} (the model has no such action): "
                     "no channel for them")
    if plan.unmapped:
        notes.append(f"the take's {', '.join(plan.unmapped)} move but map to no shape key: not baked (add such shape keys, "
                     "or map them with --map)")
    if plan.lost_frames:
        what = {"auto": f"no key there; gaps up to {LONG_GAP_S:g} s are bridged, longer ones hold the last value",
                "gap": "no key there; the curves interpolate across every gap",
                "hold": "keyed with the last tracked value", "neutral": "keyed at 0 (neutral)"}[timing.lost]
        notes.append(f"{plan.lost_frames} of {len(traj)} frames are lost (--lost {timing.lost}: {what})")
    if plan.retimed:
        notes.append(f"retimed the take from {plan.retimed[0]:g} fps to the scene's {plan.retimed[1]:g} fps "
                     f"({len(traj)} take frames -> {len(plan.frames)} keys)")
    return notes


def compute_weights(traj: Trajectories, mapping: Mapping, timing: Timing | None = None,
                    scene_fps: float | None = None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(frames, weights)`` of :func:`plan_weights`: scene frames (float) and weights per shape key."""
    plan = plan_weights(traj, mapping, timing, scene_fps)
    return plan.frames, plan.weights


def missing_actions(traj: Trajectories, mapping: Mapping) -> list[str]:
    """Mapped actions that are not columns of ``traj`` (their entries are skipped)."""
    return [a for a in mapping.actions() if a not in traj.actions]


def check_shape_keys(mapping: Mapping, available: Iterable[str], what: str = "the mesh") -> None:
    """Raise :class:`FaceMapError` listing every mapped shape key not in ``available``."""
    have = set(available)
    missing = [k for k in mapping.shape_keys() if k not in have]
    if missing:
        raise FaceMapError(f"shape key(s) {missing} named in the mapping are not on {what} "
                           f"(it has {sorted(have)})")


def eq1_blend(neutral: np.ndarray, targets: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Eq. 1 as meant: ``E = N + Σ_i w_i (m_i − N)``.

    ``neutral`` (V, 3), ``targets`` (K, V, 3), ``weights`` (K,) -> (V, 3).
    (The printed ``N + Σ((w_i m_i) − N)`` is a typo; see the module docstring.)
    """
    n = np.asarray(neutral, dtype=np.float64)
    m = np.asarray(targets, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    if m.ndim != 3 or m.shape[1:] != n.shape or m.shape[0] != w.shape[0]:
        raise ValueError(f"eq1_blend: shapes neutral {n.shape}, targets {m.shape}, weights {w.shape} do not agree")
    return n + np.tensordot(w, m - n[None], axes=1)


def weights_csv(frames: np.ndarray, weights: dict[str, np.ndarray], decimals: int = 6) -> str:
    """A CSV ``frame,<key>,...`` of baked weights (one row per key frame)."""
    names = list(weights)
    lines = [",".join(["frame", *names])]
    for i, f in enumerate(frames):
        fs = str(int(f)) if float(f).is_integer() else f"{float(f):.4f}"
        lines.append(",".join([fs, *(f"{float(weights[k][i]):.{decimals}f}" for k in names)]))
    return "\n".join(lines) + "\n"
