"""A performance's action trajectories to a target model's appearance parameters c (§3.2): the inverse read-out.

``c = c_neutral + sum_a value_a * direction_max_a * d_a`` (or the paper's one mode per action), each mode
clipped to the target's training limits; NaN values hold the last tracked value. Design notes:
docs/notes/readout.md.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from ..io.trajectories import Trajectories
from ..model.appearance import AppearanceModel

#: Per-mode limit on synthesised parameters, in training standard deviations.
PARAM_LIMIT_SD = 3.0

READOUTS = ("directions", "mode")


# ----------------------------------------------------------------------------- checks
def check_target_model(model: AppearanceModel, path: str | Path = "target model") -> None:
    """The target must have an action table (it was built with labels)."""
    if not model.has_action_modes:
        raise FaceMapError("the target model has no action modes (it was built without labels): rebuild it "
                           "with `facemap build --labels`", path)


def check_schemes(source: AppearanceModel, target: AppearanceModel, source_path: str | Path = "source model",
                  target_path: str | Path = "target model") -> None:
    """Source and target must share a landmark scheme (the same points and regions, so the same actions)."""
    s, t = source.scheme, target.scheme
    shared = set(s.regions) & set(t.regions)  # a model from before the extended regions has only R1-R4
    if s.name != t.name or s.n_points != t.n_points or any(s.regions[r] != t.regions[r] for r in shared):
        raise FaceMapError(f"the target model uses landmark scheme {t.name} ({t.n_points} points) but the source "
                           f"model {source_path} uses {s.name} ({s.n_points} points): build both models with "
                           f"the same scheme", target_path)


def check_actions(traj: Trajectories, model: AppearanceModel, readout: str, traj_path: str | Path = "trajectories",
                  model_path: str | Path = "target model") -> None:
    """Every action in the trajectories must have a mode (and, for directions, a direction) in the target."""
    table = model.actions
    have = set(table.modes) if table is not None else set()
    if readout == "directions" and table is not None:
        have &= set(table.directions) & set(table.metric.direction_max if table.metric is not None else ())
    lacking = [a for a in traj.actions if a not in have and np.isfinite(traj.column(a)).any()]  # all-NaN: no action
    if lacking:
        raise FaceMapError(f"the target model {model_path} has no action mode for {', '.join(lacking)} (no labelled "
                           f"frames of {'it' if len(lacking) == 1 else 'them'} when it was built): drop "
                           f"{'that column' if len(lacking) == 1 else 'those columns'} or rebuild the target with "
                           f"labels for {'it' if len(lacking) == 1 else 'them'}", traj_path)


def resolve_readout(model: AppearanceModel, readout: str | None) -> str:
    table = model.actions
    r = readout or (table.readout if table is not None else "mode")
    if r not in READOUTS:
        raise FaceMapError(f"unknown read-out {r!r}; use one of {', '.join(READOUTS)}")
    if r == "directions" and (table is None or not table.directions):
        raise FaceMapError("the target model has no action directions (it has only the paper's one-mode read-out): "
                           "use --readout mode")
    return r


# ----------------------------------------------------------------------------- values -> c
def action_matrix(traj: Trajectories, names: tuple[str, ...] | None = None) -> tuple[np.ndarray, int]:
    """(F, A) values by name in ``names`` order (default: the trajectories' own; NaN for absent columns),
    NaNs of present columns held; and their count. Columns not in ``names`` are left out."""
    names = tuple(traj.actions) if names is None else tuple(names)
    out = np.full((len(traj), len(names)), np.nan)
    n_nan = 0
    for j, a in enumerate(traj.actions):
        if a not in names:
            continue
        v = np.array(traj.values[:, j], dtype=np.float64)
        bad = ~np.isfinite(v)
        if bad.all():  # an action the performer's model lacks: absent, like a missing column
            continue
        n_nan += int(bad.sum())
        if bad.any():
            idx = np.where(~bad, np.arange(len(v)), -1)
            np.maximum.accumulate(idx, out=idx)
            v = np.where(idx >= 0, v[np.maximum(idx, 0)], 0.0)
        out[:, names.index(a)] = v
    return out, n_nan


def params_from_values(values: np.ndarray, model: AppearanceModel, readout: str,
                       names: tuple[str, ...] | None = None) -> tuple[np.ndarray, int]:
    """c (F, k) from values (F, A) whose columns are ``names`` (default: the model's actions)."""
    table = model.actions
    assert table is not None  # a target model (check_target_model)
    names = model.action_names if names is None else tuple(names)
    k = model.n_modes
    c = np.zeros((len(values), k))
    clipped = 0
    if readout == "directions":
        assert table.metric is not None  # a table with directions has a metric
        if table.neutral_c is not None:  # no action = the target's neutral face, not its mean sample
            c += table.neutral_c[None, :]
        for j, a in enumerate(names):
            v = values[:, j]
            if a not in table.directions or np.isnan(v).all():
                continue
            lo_hi = np.clip(v, 0.0, 1.0)
            clipped += int(np.sum(v > 1.0 + 1e-9))  # negative values are "absent", not an error
            c += np.outer(lo_hi * table.metric.direction_max[a], table.directions[a])
        return c, clipped
    for j, a in enumerate(names):
        e = table.modes.get(a)
        v = values[:, j]
        if e is None or np.isnan(v).all():
            continue
        clipped += int(np.sum(np.abs(v) > 1.0 + 1e-9))
        n = np.clip(v, -1.0, 1.0)
        if e.shared_with:
            n = np.maximum(n, 0.0)  # each of a shared pair drives its own side of the mode
        raw = np.where(n >= 0, n * e.max, n * abs(e.min))
        c[:, e.mode] += e.sign * raw
    return c, clipped


def param_limits(model: AppearanceModel) -> np.ndarray:
    """Per-mode limits (k, 2) on synthesised parameters (see the module notes).

    The union of: +-PARAM_LIMIT_SD training standard deviations; for each action mode, the range the mode
    took over the training set (the action table's max / min); and, where the model has directions, the
    range reachable from the neutral face (``neutral_c``) by a lower-face action plus either a forehead action
    or a left- and a right-brow action, each at its trained maximum ``direction_max_a * d_a``.
    """
    sd = np.sqrt(np.asarray(model.combined_pca.variances, dtype=np.float64))
    lo, hi = -PARAM_LIMIT_SD * sd, PARAM_LIMIT_SD * sd
    table = model.actions
    if table is None:
        return np.stack([lo, hi], axis=1)
    for e in table.modes.values():
        a, b = sorted((e.sign * e.max, e.sign * e.min))
        lo[e.mode], hi[e.mode] = min(lo[e.mode], a), max(hi[e.mode], b)
    dirs = table.directions
    if dirs and table.metric is not None:  # a table with directions has a metric
        dmax = table.metric.direction_max
        region_of = table.action_regions

        def reach(region: str) -> tuple[np.ndarray, np.ndarray]:
            peaks = [float(dmax.get(a, 0.0)) * d for a, d in dirs.items() if region_of.get(a) == region]
            if not peaks:
                return np.zeros_like(sd), np.zeros_like(sd)
            return np.minimum(np.min(peaks, axis=0), 0.0), np.maximum(np.max(peaks, axis=0), 0.0)

        fore, left, right, lower = (reach(r) for r in ("forehead", "left_brow", "right_brow", "lower_face"))
        # the forehead region holds both brows: a forehead action, or a left- and a right-brow action
        up_lo = np.minimum(fore[0], left[0] + right[0])
        up_hi = np.maximum(fore[1], left[1] + right[1])
        base = table.neutral_c if table.neutral_c is not None else np.zeros_like(sd)  # actions start from neutral
        lo, hi = np.minimum(lo, base + up_lo + lower[0]), np.maximum(hi, base + up_hi + lower[1])
    return np.stack([lo, hi], axis=1)


def trajectories_to_params(traj: Trajectories, target_model: AppearanceModel, readout: str | None = None,
                           stats: dict | None = None) -> np.ndarray:
    """Appearance parameters c (F, k) of the target model for a performance's trajectories (see the module notes).

    ``readout``: "directions" or "mode" (default: the target model's own). Raises
    ``FaceMapError`` if the trajectories have actions the target lacks. ``stats``
    (a dict) receives counters: nan_values, clipped_values, clipped_params,
    readout, actions, absent.
    """
    check_target_model(target_model)
    r = resolve_readout(target_model, readout)
    check_actions(traj, target_model, r)
    names = target_model.action_names
    values, n_nan = action_matrix(traj, names)
    c, clipped = params_from_values(values, target_model, r, names)
    lim = param_limits(target_model)
    c_clipped = np.clip(c, lim[:, 0], lim[:, 1])
    if stats is not None:
        have = target_model.actions.modes if target_model.actions is not None else {}
        stats.update(nan_values=n_nan, clipped_values=clipped,
                     clipped_params=int(np.sum(np.abs(c_clipped - c) > 1e-12)), readout=r,
                     actions=[a for a in names if a in traj.actions],
                     absent=[a for a in names if a in have and a not in traj.actions])
    return c_clipped

