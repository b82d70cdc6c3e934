"""Evaluation of §4: the orthogonality of action modes (Eq. 2, Table 2) and isolation maps (Fig. 10)."""

from __future__ import annotations

import numpy as np

from ..actions import ACTIONS, DEFAULT_ACTIONS
from ..model.appearance import AppearanceModel


class ActionMatrix(np.ndarray):
    """An (A, A) matrix over named actions (``names``): Eq. 2's Table 2."""

    names: tuple[str, ...] = ()

    def __array_finalize__(self, obj: object) -> None:
        self.names = getattr(obj, "names", ())


def matrix_names(vectors: dict[str, np.ndarray]) -> tuple[str, ...]:
    """Table 2's rows: Table 1's ten (blank where absent), then every other action that has a vector."""
    return tuple(ACTIONS) + tuple(a for a in vectors if a not in ACTIONS)


def orthogonality_matrix(vectors: dict[str, np.ndarray], names: tuple[str, ...] | None = None) -> ActionMatrix:
    """Eq. 2, M(c_i, c_j) = (c_i . c_j)^2 / ((c_i . c_i)(c_j . c_j)), over all actions (NaN where absent).

    ``names``: the rows (default ``matrix_names``: Table 1's ten, then the extended and user actions present).
    """
    names = matrix_names(vectors) if names is None else tuple(names)
    m = np.full((len(names), len(names)), np.nan).view(ActionMatrix)
    m.names = names
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            if a in vectors and b in vectors:
                ci, cj = vectors[a], vectors[b]
                den = float(ci @ ci) * float(cj @ cj)
                m[i, j] = float(ci @ cj) ** 2 / den if den > 0 else np.nan
    return m


def mean_off_diagonal(m: np.ndarray) -> float:
    off = m[~np.eye(len(m), dtype=bool)]
    off = off[np.isfinite(off)]
    return float(off.mean()) if len(off) else float("nan")


def isolation(model: AppearanceModel, action: str) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 10: (shape offsets (n, 2), texture difference (P,)) with the action's mode at its limit.

    The mode is set to its training-set extreme in the action's direction; the
    mean shape and texture are subtracted.
    """
    assert model.actions is not None  # a model with action modes
    e = model.actions.modes[action]
    c = np.zeros(model.n_modes)
    c[e.mode] = e.sign * e.max
    shape = model.shape_from_params(c) - model.shape_from_params(np.zeros(model.n_modes))
    tex = model.texture_from_params(c) - model.mean_texture
    tex = np.abs(tex.reshape(model.frame.n_pixels, model.channels)).sum(axis=1)
    return shape, tex


def region_isolation(model: AppearanceModel, action: str) -> float:
    """Share of an action mode's texture change that falls inside the action's own region (0..1)."""
    _, tex = isolation(model, action)
    assert model.actions is not None  # a model with action modes
    mask = model.region_masks[model.actions.action_regions[action]]
    return float((tex * mask).sum() / max(tex.sum(), 1e-12))


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def _named(x: object, names: tuple[str, ...] | list[str] | None) -> dict[str, np.ndarray]:
    """Columns by name of a ``Trajectories`` or an (F, A) array (names default: the built-in actions in order)."""
    if hasattr(x, "actions") and hasattr(x, "values"):
        return {a: x.values[:, i] for i, a in enumerate(x.actions)}
    arr = np.asarray(x, dtype=np.float64)
    names = tuple(names) if names is not None else DEFAULT_ACTIONS[:arr.shape[1]]
    if len(names) != arr.shape[1]:
        raise ValueError(f"{arr.shape[1]} columns but {len(names)} action names")
    return {a: arr[:, i] for i, a in enumerate(names)}


def trajectory_correlations(values: object, truth: object, actions: tuple[str, ...] | list[str] | None = None,
                            truth_actions: tuple[str, ...] | list[str] | None = None) -> dict[str, float]:
    """Pearson r per action, matched by name, between recovered values and truth.

    Each is a ``Trajectories`` or an (F, A) array with its ``actions`` names (default: the
    built-in actions in order, Table 1's ten first). Actions in only one of them are left out.
    """
    v, t = _named(values, actions), _named(truth, truth_actions)
    return {a: pearson(v[a], t[a]) for a in v if a in t}
