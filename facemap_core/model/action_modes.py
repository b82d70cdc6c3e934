"""Action modes and the read-out (§3.2): which mode of c carries each action, and its value.

The actions are the model's own (``ActionTable.columns``: Table 1's ten, then any extended or user
actions it was built with); values come in that column order.

Identification finds each action's direction d_a (mean offset of its region samples, §3.1, from the
neutral frames) and its mode; the default read-out is the non-negative mix of the directions that best
explains c - c_neutral in the neutral scatter's metric; ``readout="mode"`` is the paper's one mode per
action. Design notes: docs/notes/readout.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from ..actions import ACTION_REGION, OPPOSITE_ACTION, PAPER_ACTIONS, REGIONS
from ..io.labels import frames_mask
from .action_table import ActionTable, ModeEntry, ReadoutMetric, TrackedReadout, whitener_matrix
from .label_overlap import overlapping_labels, separate_effects
from .lids import with_lids

if TYPE_CHECKING:
    from .appearance import AppearanceModel

#: Regions whose actions' directions are measured over further regions too (docs/method.md, "Extended
#: actions"): R1's forehead actions move both brows and stretch the lids below them, which the eye regions'
#: blinks would otherwise read; the effect is measured where the lids are, not guessed.
SPANS: dict[str, tuple[str, ...]] = {"forehead": ("left_eye", "right_eye")}


def action_directions(model: AppearanceModel, shapes: np.ndarray, textures: np.ndarray, frames: np.ndarray,
                      labels: dict[str, list[tuple[int, int]]], region_specific: bool = True,
                      action_region: dict[str, str] | None = None, regions: dict[str, list[int]] | None = None,
                      realign: bool = True) -> tuple[dict[str, np.ndarray], dict[str, int]]:
    """Mean c offset of each labelled action from neutral, from region samples (§4's action-specific images).

    ``action_region``: {action: region key}, in column order (default: the model's actions);
    ``regions``: {region key: point indices} (default: the model's). Returns ({action: d_a (k,)},
    {action: number of frames}). Unlabelled actions are absent.

    ``realign``: each artificial shape is aligned to the model's mean by a similarity, as a tracked
    face is: an action that moves only its region's points (brows up) shifts the whole aligned shape
    (the eyes down), and d_a then carries that shift, which the actions of other regions (a blink)
    would otherwise absorb (docs/method.md, "Extended actions"). The training shapes are aligned over
    all their points already, so each is first anchored on the points outside the region
    (``anchor_shapes``): else a large action (the jaw) carries that shift twice, and d_a leaks into
    the actions of the rest of the face (the nose wrinkle read low while the jaw is open).
    """
    from .regions import anchor_shapes, expand_mask, point_masks, realign_shapes, region_sample

    if action_region is None:
        action_region = (dict(model.actions.action_regions) if model.actions is not None
                         else {a: ACTION_REGION[a] for a in PAPER_ACTIONS})
    p_masks = point_masks(model.scheme, regions if regions is not None else model_regions(model))
    mean_shape = model.shape_pca.mean.reshape(-1, 2)
    mean_tex = model.texture_pca.mean
    neutral = neutral_frames(labels, frames)
    dirs: dict[str, np.ndarray] = {}
    counts: dict[str, int] = {}
    for a, region in action_region.items():
        sel = frames_mask(labels, a, frames)
        if not sel.any():
            continue
        counts[a] = int(sel.sum())
        if region_specific:
            spans = [r for r in SPANS.get(region, ()) if r in p_masks and r in model.region_masks]
            pm = np.max([p_masks[r] for r in (region, *spans)], axis=0)
            tm = expand_mask(np.max([model.region_masks[r] for r in (region, *spans)], axis=0), model.channels)

            def params(idx: np.ndarray) -> np.ndarray:
                src = anchor_shapes(shapes[idx], mean_shape, pm) if realign else shapes[idx]  # noqa: B023
                s, t = region_sample(src, textures[idx], mean_shape, mean_tex, pm, tm)  # noqa: B023
                return model.params_from_sample(realign_shapes(s, mean_shape) if realign else s, t)
        else:
            def params(idx: np.ndarray) -> np.ndarray:
                return model.params_from_sample(shapes[idx], textures[idx])

        c_neu = params(np.nonzero(neutral)[0]).mean(axis=0) if neutral.any() else 0.0
        others = overlapping_labels(a, labels, frames, action_region, p_masks) if region_specific else []
        if not others:
            dirs[a] = params(np.nonzero(sel)[0]).mean(axis=0) - c_neu
            continue
        x = np.stack([sel, *others], axis=1)  # a's frames and the overlapping actions' (§3.1, in a's region)
        rows = np.nonzero(x.any(axis=1))[0]
        dirs[a] = separate_effects(x[rows], params(rows) - c_neu)
    return dirs, counts


def neutral_frames(labels: dict, frames: np.ndarray) -> np.ndarray:
    """Mask of the neutral frames; where no range is labelled neutral, the frames with no action label."""
    neutral = frames_mask(labels, "neutral", frames)
    if not neutral.any():
        neutral = ~np.any([frames_mask(labels, a, frames) for a in labels if a != "neutral"] or
                          [np.zeros(len(frames), dtype=bool)], axis=0)
    return neutral


def model_regions(model: AppearanceModel) -> dict[str, list[int]]:
    """A model's regions as point indices: R1-R4 from its scheme, plus those its action table stores."""
    out = {r: list(model.scheme.regions[r]) for r in REGIONS}
    if model.actions is not None:
        out.update({k: list(v) for k, v in model.actions.region_points.items()})
    return out


def identify_action_modes(directions: dict[str, np.ndarray], training_c: np.ndarray,
                          opposite: dict[str, str] | None = None) -> dict[str, ModeEntry]:
    """Assign a mode and sign to each action; record the modes' training limits.

    ``training_c`` (M, k) are the parameters of the model's training samples; ``opposite`` the
    model's opposite pairs (default Table 1's brows). Returns {action: its mode entry}.
    """
    opposite = OPPOSITE_ACTION if opposite is None else opposite
    shares = {a: d**2 / max(float(d @ d), 1e-300) for a, d in directions.items()}
    pairs = sorted(((float(s[k]), a, k) for a, s in shares.items() for k in range(len(s))), reverse=True)
    assigned: dict[str, int] = {}
    owner: dict[int, list[str]] = {}
    for _share, a, k in pairs:
        if a in assigned:
            continue
        holders = owner.get(k, [])
        if holders:
            partner = holders[0]
            ok = (len(holders) == 1 and opposite.get(a) == partner
                  and np.sign(directions[a][k]) != np.sign(directions[partner][k]))
            if not ok:
                continue
        assigned[a] = k
        owner.setdefault(k, []).append(a)
    modes: dict[str, ModeEntry] = {}
    for a, k in assigned.items():
        sign = 1.0 if directions[a][k] >= 0 else -1.0
        v = sign * training_c[:, k]
        hi = float(max(v.max(), 1e-9))
        lo = float(min(v.min(), -1e-9))
        modes[a] = ModeEntry(int(k), sign, hi, lo, float(shares[a][k]), next((b for b in owner[k] if b != a), None),
                             float(np.linalg.norm(directions[a])))
    return modes


def noise_whitener(neutral_c: np.ndarray, mode_sd: np.ndarray, shrink: float = 0.03) -> np.ndarray:
    """W with W^T W = inverse of the neutral frames' covariance of c, shrunk towards the mode variances.

    The neutral frames' scatter is what sensor noise, lighting drift and small
    pose changes do to c, so weighting by its inverse is the generalised least
    squares estimate of the action mix.
    """
    var = np.asarray(mode_sd, dtype=np.float64) ** 2
    if len(neutral_c) > 2:
        cov = np.cov(np.asarray(neutral_c, dtype=np.float64).T)
        cov = cov + shrink * np.diag(var) * (np.trace(cov) / var.sum())
    else:
        cov = np.diag(var)
    return np.linalg.cholesky(np.linalg.inv(cov)).T


def unmix_directions(c: np.ndarray, directions: np.ndarray, whitener: np.ndarray) -> np.ndarray:
    """Generalised non-negative least squares: alpha >= 0 minimising |W (c - D^T alpha)|.

    ``c`` (F, k), ``directions`` D (A, k), ``whitener`` W (k, k) or the mode sd (k,)
    (then W = diag(1 / sd)); returns (F, A).
    """
    from scipy.optimize import nnls

    w_mat = whitener_matrix(whitener)
    dw = w_mat @ directions.T  # (k, A)
    cw = np.atleast_2d(c) @ w_mat.T
    out = np.empty((len(cw), len(directions)))
    pinv = None
    for i, ci in enumerate(cw):
        if not np.isfinite(ci).all():  # a lost frame: no value is invented
            out[i] = np.nan
            continue
        try:
            out[i] = nnls(dw, ci, maxiter=50 * dw.shape[1])[0]
        except RuntimeError:  # did not converge: fall back to clipped least squares
            pinv = np.linalg.pinv(dw) if pinv is None else pinv
            out[i] = np.maximum(pinv @ ci, 0.0)
    return out


def opposite_sides(c: np.ndarray, directions: np.ndarray, whitener: np.ndarray, alpha: np.ndarray,
                   two_sided: np.ndarray) -> np.ndarray:
    """Signed values: ``alpha`` where positive; elsewhere how far c lies on the action's opposite side.

    For an action the non-negative mix leaves at 0, the opposite-side value is the
    generalised least-squares coefficient of the mix's residual on the action's
    direction, which the optimality of the mix makes <= 0: a mouth narrower than
    neutral gives a negative smile, as the paper's signed mode parameters do
    (§3.2). Only actions flagged in ``two_sided`` (A,) get one; the others (a brow's
    raise and lowering, whose opposite side is the other action) stay >= 0.
    """
    w_mat = whitener_matrix(whitener)
    dw = directions @ w_mat.T  # (A, k)
    residual = (np.atleast_2d(c) - alpha @ directions) @ w_mat.T
    beta = residual @ dw.T / np.maximum(np.sum(dw**2, axis=1), 1e-300)
    negative = np.minimum(beta, 0.0) * np.asarray(two_sided, dtype=bool)[None, :]
    return np.where(alpha > 0, alpha, negative)


def raw_action_values(c: np.ndarray, table: ActionTable, readout: str | None = None,
                      metric: ReadoutMetric | None = None) -> np.ndarray:
    """Raw action values (F, A), A = the table's columns; NaN for those it has no mode for.

    ``readout``: "directions" (default where the table has them) or "mode" (sign * c[mode]).
    With directions, values are signed (``opposite_sides``) where the table says so
    (``signed``: ``facemap build --signed``), else >= 0; ``metric``: default the table's own.
    """
    c = np.atleast_2d(c)
    out = np.full((len(c), len(table.columns)), np.nan)
    if table.reads_directions(readout):
        metric = metric or table.metric
        assert metric is not None  # a table with directions has a metric
        d, w = table.direction_matrix, metric.weights
        if metric.neutral_c is not None:  # the directions are offsets from neutral: so is c
            c = c - metric.neutral_c[None, :]
        alpha = unmix_directions(c, d, w)
        if table.signed:
            alpha = opposite_sides(c, d, w, alpha, table.two_sided)
        out[:, table.direction_columns] = alpha
        return out
    for i, a in enumerate(table.columns):
        e = table.modes.get(a)
        if e is not None:
            out[:, i] = e.sign * c[:, e.mode]
    return out


def readout_metric(mode_sd: np.ndarray, neutral_c: np.ndarray | None = None) -> ReadoutMetric:
    """The read-out's metric from the neutral training frames' c (N, k): W (``noise_whitener``) and their mean.

    Its action maxima are measured by ``with_training_limits`` once the table has it. Without ``neutral_c``
    the metric is the modes' sd, read from c = 0 (as models from before the neutral offset).
    """
    if neutral_c is None:
        return ReadoutMetric(None, None, {}, mode_sd=mode_sd)
    return ReadoutMetric(noise_whitener(neutral_c, mode_sd), np.asarray(neutral_c).mean(axis=0), {}, mode_sd=mode_sd)


def with_training_limits(table: ActionTable, training_c: np.ndarray) -> ActionTable:
    """``table`` with each direction's largest value over the training frames ``training_c`` (F, k) in its metric."""
    alpha = raw_action_values(training_c, table, "directions")
    limits = _direction_limits(alpha, table.directions, table.columns)
    assert table.metric is not None  # a table with directions has a metric
    return replace(table, metric=replace(table.metric, direction_max=limits))


def _direction_limits(alpha: np.ndarray, names: Iterable[str], columns: tuple[str, ...]) -> dict[str, float]:
    """Each action's largest value over the training frames (the §3.2 normalisation limit, for both sides: a
    signed value is normalised by it too, so the read-out stays linear along d_a)."""
    return {a: float(max(np.nanmax(alpha[:, columns.index(a)]), 1e-9)) for a in names}


#: Weight of the tracker's own errors (measured on the training take) in the tracked read-out's metric.
TRACKING_NOISE_WEIGHT = 0.15


def tracked_readout(table: ActionTable, fitted_c: np.ndarray, true_c: np.ndarray,
                    weight: float = TRACKING_NOISE_WEIGHT, neutral: np.ndarray | None = None,
                    ) -> TrackedReadout | None:
    """A read-out metric for tracked frames: the neutral scatter plus the tracker's own errors (None: too few frames).

    ``fitted_c`` and ``true_c`` (N, k) are c of the same training frames from the
    tracker and from the annotated landmarks. Where the tracker confuses two
    actions (the surprised forehead with both brow raises, say, which differ
    mostly in weakly seen forehead points), its errors lie along that confusion,
    and the generalised least squares then trusts that direction less.
    """
    ok = np.isfinite(fitted_c).all(axis=1) & np.isfinite(true_c).all(axis=1)
    if ok.sum() < 10 or table.metric is None or table.metric.whitener is None:
        return None
    w = table.metric.whitener
    cov = np.linalg.inv(w.T @ w) + weight * np.cov((fitted_c[ok] - true_c[ok]).T)
    whitener = np.linalg.cholesky(np.linalg.inv(cov)).T
    alpha = raw_action_values(true_c, table, metric=replace(table.metric, whitener=whitener))
    neutral_c = None
    if neutral is not None and table.metric.neutral_c is not None:
        sel = ok & np.asarray(neutral, dtype=bool)
        if sel.sum() >= 5:  # the tracker's own reading of the neutral face
            neutral_c = fitted_c[sel].mean(axis=0)
    return TrackedReadout(whitener, _direction_limits(alpha, table.directions, table.columns), int(ok.sum()),
                          neutral_c)


def normalise_values(raw: np.ndarray, table: ActionTable, limits: str = "training", readout: str | None = None,
                     metric: ReadoutMetric | None = None) -> np.ndarray:
    """Normalise raw values to [-1, 1] (§3.2), dividing by the max or |min|.

    ``limits="training"`` uses the mode's limits over the training set, so takes
    are comparable; ``limits="take"`` uses this take's own max and min, as the
    paper's Fig. 7 does. Shared (paired) modes keep only their own side.
    ``metric``: whose action maxima (default the table's own).
    """
    out = np.full_like(raw, np.nan)
    by_directions = table.reads_directions(readout)
    metric = metric or table.metric
    direction_max = metric.direction_max if by_directions and metric is not None else {}
    for i, a in enumerate(table.columns):
        e = table.modes.get(a)
        if e is None:
            continue
        v = raw[:, i]
        if by_directions:
            finite = v[np.isfinite(v)]
            hi = float(max(finite.max(), 1e-9)) if limits == "take" and len(finite) else direction_max[a]
            out[:, i] = np.clip(v / hi, -1.0 if table.signed else 0.0, 1.0)
            continue
        if limits == "take":
            finite = v[np.isfinite(v)]
            hi = float(max(finite.max(), 1e-9)) if len(finite) else 1.0
            lo = float(min(finite.min(), -1e-9)) if len(finite) else -1.0
        else:
            hi, lo = e.max, e.min
        n = np.where(v >= 0, v / hi, v / abs(lo))
        if e.shared_with:
            n = np.maximum(n, 0.0)
        out[:, i] = np.clip(n, -1.0, 1.0)
    return out


def nonnegative_weights(values: np.ndarray) -> np.ndarray:
    """Morph-target weights in [0, 1] for §3.3 (see the module notes on paired actions)."""
    return np.clip(np.nan_to_num(values, nan=0.0), 0.0, 1.0)


def action_values(model: AppearanceModel, c: np.ndarray, limits: str = "training", readout: str | None = None,
                  tracked: bool = False, points: np.ndarray | None = None, gate: float | None = None) -> np.ndarray:
    """The model's normalised action values for parameters c (F, k) -> (F, A), in its column order.

    ``tracked``: c comes from the tracker rather than from annotated landmarks; use the
    metric that also allows for the tracker's errors (``tracked_readout``), if the model has it.
    ``points`` (F, n, 2): the frames' landmarks; the blinks are then read from the lids too (``lids``).
    ``gate``: the region gate (``region_gate``; default ``REGION_GATE``, 0 none): with ``points`` and the
    directions' read-out, an action reads only as far as its own region's landmarks move.
    """
    from .region_gate import REGION_GATE, gated

    table = model.actions
    assert table is not None  # a model with action modes
    metric = table.metric_for(tracked)
    raw = raw_action_values(c, table, readout, metric)
    if points is not None and table.reads_directions(readout):
        raw = gated(model, raw, points, REGION_GATE if gate is None else gate, tracked)
    values = normalise_values(raw, table, limits, readout, metric)
    if points is None:
        return values
    return with_lids(values, points, table.lids, table.columns)


def readout_noise(table: ActionTable, tracked: bool = True) -> dict[str, float]:
    """Per action, the read-out's noise on a neutral frame in units of the action's training maximum (§3.2).

    The standard error of each coefficient of the mix, in the metric of the neutral scatter (with the
    tracker's errors when ``tracked``): above ~0.15 an action reads poorly (too few, or too mixed, labels).
    """
    acts = [a for a in table.directions if a in table.modes]
    if not acts:
        return {}
    metric = table.metric_for(tracked)
    assert metric is not None  # a table with directions has a metric
    d = np.stack([table.directions[a] * float(metric.direction_max[a]) for a in acts], axis=1)
    wd = metric.weights @ d
    cov = np.linalg.pinv(wd.T @ wd)
    return {a: float(np.sqrt(max(cov[i, i], 0.0))) for i, a in enumerate(acts)}


__all__ = ["REGIONS", "SPANS", "TRACKING_NOISE_WEIGHT", "action_directions", "action_values", "identify_action_modes",
           "model_regions", "neutral_frames", "noise_whitener", "nonnegative_weights", "normalise_values",
           "opposite_sides", "raw_action_values", "readout_metric", "readout_noise", "tracked_readout",
           "unmix_directions", "with_training_limits"]
