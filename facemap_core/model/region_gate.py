"""The read-out's region gate (beyond the paper, §3.2): an action reads only as far as its own region's landmarks move.

The mix of directions (``action_modes.unmix_directions``) reads c, whose combined modes couple texture and shape:
on a new face a texture the model never saw, or a change elsewhere (brows lowered), can load an action whose
region is at rest, a smile on a closed, narrow mouth, and c's own shape then smiles too. The fitted landmarks do
not: the gate measures each action's geometry in them, how far its region's points (less their mean shift) have
moved from the model's neutral shape along the shape change of the action's direction, in the units of the mix
(``region_geometry``). An action's raw value is then at most ``geometry / gate + GATE_SLACK`` (of its training
maximum): the landmarks must support a share ``gate`` of the reading. Design notes: docs/notes/readout.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .action_table import ActionTable, ReadoutMetric
from .shapes import fit_similarity

if TYPE_CHECKING:
    from .appearance import AppearanceModel

#: Share of an action's reading its region's landmarks must support (0: no gate). Chosen leave-one-person-out
#: on the shared real clips (scripts/evaluate_crosstalk.py, docs/figures.md).
REGION_GATE = 0.25
#: What an action may read with its region at rest, as a share of its training maximum.
GATE_SLACK = 0.15


#: Another direction takes part in an action's geometry where its shape change in the action's region is at least
#: this share (in norm) of the action's own there (a jaw opening moves the smile's points).
PART = 0.1
#: ... unless the two changes there are near parallel (|cos| above this): then the landmarks cannot tell them apart
#: (both brows raised and one brow raised, on that brow), and the mix of c decides between them, not the gate;
PARALLEL = 0.5
#: ... and only while the action stays apart from those taking part: the non-negative mix of their shape changes
#: leaves at least this share of the action's own.
APART = 0.5


@dataclass(frozen=True)
class GateShapes:
    """The model's neutral shape (n, 2) and, per direction (``direction_names``; None: no landmarks in its region):
    the points it is measured over (its region's, and those of the directions taking part) and the shape changes
    there (less each one's mean), (2 * points, 1 + parts), its own first."""

    neutral: np.ndarray
    per_action: tuple[tuple[np.ndarray, np.ndarray] | None, ...]


_cache: dict[int, tuple[object, object, GateShapes]] = {}


def _centred(changes: np.ndarray, idx: np.ndarray) -> np.ndarray:
    ch = changes[:, idx]
    return (ch - ch.mean(axis=1, keepdims=True)).reshape(len(changes), -1)


def gate_shapes(model: AppearanceModel, table: ActionTable, metric: ReadoutMetric) -> GateShapes:
    """The shapes the gate measures against (cached per model and metric)."""
    hit = _cache.get(id(metric))
    if hit is not None and hit[0] is metric and hit[1] is model:
        return hit[2]
    from scipy.optimize import nnls

    from .action_modes import model_regions

    n = model.scheme.n_points
    c0 = metric.neutral_c if metric.neutral_c is not None else np.zeros(model.n_modes)
    neutral = model.shape_from_params(c0)[:n]
    changes = np.stack([model.shape_from_params(c0 + table.directions[a])[:n] - neutral
                        for a in table.direction_names])  # (A, n, 2)
    points = model_regions(model)
    region_idx = [np.array([i for i in points.get(table.action_regions[a], []) if i < n], dtype=np.intp)
                  for a in table.direction_names]
    per_action: list[tuple[np.ndarray, np.ndarray] | None] = []
    for j, idx in enumerate(region_idx):
        own = _centred(changes, idx) if len(idx) >= 2 else None
        norms = np.linalg.norm(own, axis=1) if own is not None else None
        if own is None or norms is None or norms[j] <= 1e-10:
            per_action.append(None)
            continue
        parts: list[int] = []
        for b in np.argsort(-norms):
            if b == j or norms[b] < PART * norms[j] or abs(own[b] @ own[j]) > PARALLEL * norms[b] * norms[j]:
                continue
            trial = [*parts, int(b)]
            union = np.union1d(idx, np.concatenate([region_idx[k] for k in trial]))
            ch = _centred(changes[[j, *trial]], union)
            if nnls(ch[1:].T, ch[0])[1] >= APART * np.linalg.norm(ch[0]):
                parts = trial
        union = np.union1d(idx, np.concatenate([region_idx[k] for k in parts])) if parts else idx
        per_action.append((union, _centred(changes[[j, *parts]], union).T))
    out = GateShapes(neutral, tuple(per_action))
    _cache.clear()
    _cache[id(metric)] = (metric, model, out)
    return out


def region_geometry(model: AppearanceModel, points: np.ndarray, tracked: bool = False) -> np.ndarray:
    """Each direction's geometry in the landmarks ``points`` (F, n or more, 2) -> (F, A), in the mix's units (d_a's
    shape change is 1): its coefficient in the non-negative mix of its own and the taking-part directions' shape
    changes that best explains the landmarks' motion from neutral there (less its mean shift). NaN on frames
    without landmarks and for directions whose region has no landmarks or no motion."""
    from scipy.optimize import nnls

    table = model.actions
    assert table is not None and table.reads_directions()
    metric = table.metric_for(tracked)
    assert metric is not None
    gs = gate_shapes(model, table, metric)
    n = len(gs.neutral)
    pts = np.asarray(points, dtype=np.float64)
    pts = (pts[None] if pts.ndim == 2 else pts)[:, :n]
    out = np.full((len(pts), len(gs.per_action)), np.nan)
    for f, p in enumerate(pts):
        if not np.isfinite(p).all():
            continue
        moved = fit_similarity(p, gs.neutral).apply(p) - gs.neutral
        for j, entry in enumerate(gs.per_action):
            if entry is not None:
                idx, mat = entry
                d = moved[idx] - moved[idx].mean(axis=0)
                out[f, j] = nnls(mat, d.reshape(-1))[0][0]
    return out


def gated(model: AppearanceModel, raw: np.ndarray, points: np.ndarray, gate: float, tracked: bool = False
          ) -> np.ndarray:
    """``raw`` values (F, columns) with each direction's positive value at most its region's geometry / ``gate``
    plus the slack; directions whose geometry cannot be measured are left as they are."""
    table = model.actions
    if gate <= 0 or table is None or not table.reads_directions():
        return raw
    metric = table.metric_for(tracked)
    assert metric is not None
    slack = GATE_SLACK * np.array([metric.direction_max[a] for a in table.direction_names])
    cap = region_geometry(model, points, tracked) / gate + slack[None]
    cols = table.direction_columns
    out = np.array(raw, dtype=np.float64, copy=True)
    v = out[:, cols]
    out[:, cols] = np.where(np.isfinite(cap) & (v > 0), np.minimum(v, np.maximum(cap, 0.0)), v)
    return out


__all__ = ["GATE_SLACK", "REGION_GATE", "APART", "PARALLEL", "PART", "GateShapes", "gate_shapes", "gated", "region_geometry"]
