"""Evaluation of §4: the orthogonality of action modes (Eq. 2, Table 2) and isolation maps (Fig. 10)."""

from __future__ import annotations

import numpy as np

from ..actions import ACTIONS
from ..model.appearance import AppearanceModel


def orthogonality_matrix(vectors: dict[str, np.ndarray]) -> np.ndarray:
    """Eq. 2, M(c_i, c_j) = (c_i . c_j)^2 / ((c_i . c_i)(c_j . c_j)), over the 10 actions (NaN where absent)."""
    m = np.full((len(ACTIONS), len(ACTIONS)), np.nan)
    for i, a in enumerate(ACTIONS):
        for j, b in enumerate(ACTIONS):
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
    e = model.actions["actions"][action]
    c = np.zeros(model.n_modes)
    c[e["mode"]] = e["sign"] * e["max"]
    shape = model.shape_from_params(c) - model.shape_from_params(np.zeros(model.n_modes))
    tex = model.texture_from_params(c) - model.mean_texture
    tex = np.abs(tex.reshape(model.frame.n_pixels, model.channels)).sum(axis=1)
    return shape, tex


def region_isolation(model: AppearanceModel, action: str) -> float:
    """Share of an action mode's texture change that falls inside the action's own region (0..1)."""
    from ..actions import ACTION_REGION

    _, tex = isolation(model, action)
    mask = model.region_masks[ACTION_REGION[action]]
    return float((tex * mask).sum() / max(tex.sum(), 1e-12))


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def trajectory_correlations(values: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    """Pearson r per action between recovered values (F, 10) and truth (F, 10)."""
    return {a: pearson(values[:, i], truth[:, i]) for i, a in enumerate(ACTIONS)}
