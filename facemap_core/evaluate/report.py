"""Figures and numbers of §4: Table 2 (Eq. 2), Fig. 10 isolation maps, Figs. 3/6 modes, Fig. 7 trajectories."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..actions import ACTIONS, DEFAULT_ACTIONS  # noqa: E402
from ..io.files import atomic_path, write_text_atomic  # noqa: E402
from ..model.action_modes import action_directions  # noqa: E402
from ..model.appearance import AppearanceModel  # noqa: E402
from ..targets.render import synthesise_in_frame  # noqa: E402
from .metrics import isolation, mean_off_diagonal, orthogonality_matrix, region_isolation  # noqa: E402

SHORT = ["1 surp. fh", "2 smile", "3 sad fh", "4 frown", "5 ann. fh", "6 nose wr.", "7 L raise", "8 L lower",
         "9 R raise", "10 R lower"]
#: Short labels of the extended actions (L and R are the subject's own).
SHORT_EXTENDED = {"jaw_open": "jaw open", "left_eye_blink": "L blink", "right_eye_blink": "R blink"}


def short_label(action: str) -> str:
    """A figure label: Table 1's number and abbreviation, else the action's name."""
    if action in ACTIONS:
        return SHORT[ACTIONS.index(action)]
    return SHORT_EXTENDED.get(action, action.replace("_", " "))


def _names(n: int, names: tuple[str, ...] | list[str] | None, m: object = None) -> list[str]:
    """Row names of a figure: given, carried by an ``ActionMatrix``, else the built-in actions in order."""
    got = names or getattr(m, "names", None) or DEFAULT_ACTIONS[:n]
    if len(got) != n:
        raise ValueError(f"{n} rows but {len(got)} action names")
    return list(got)
#: The abbreviations' legend (Table 1's actions; L and R are the subject's own left and right).
LEGEND = ("fh = forehead (surprised, sad, annoyed), nose wr. = nose wrinkle, L/R raise, lower = the subject's own "
          "left/right brow raised or lowered")


def _missing_note(present: int, total: int = len(ACTIONS)) -> str:
    return "" if present >= total else (f" — {total - present} of {total} actions are not in "
                                       "this model (no labelled frames): blank")


def _save(fig: plt.Figure, path: Path) -> None:
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)


def orthogonality_for(model: AppearanceModel, shapes: np.ndarray, textures: np.ndarray, frames: np.ndarray,
                      labels: dict) -> np.ndarray:
    """Table 2 for a model: Eq. 2 between the c of its action-specific images (§4), over all its actions.

    Rows: the model's actions (Table 1's ten first; ``.names``), NaN where unlabelled.
    """
    dirs, _ = action_directions(model, shapes, textures, frames, labels, region_specific=True)
    cols = model.action_names
    return orthogonality_matrix(dirs, cols + tuple(a for a in dirs if a not in cols))


def plot_orthogonality(matrices: dict[str, np.ndarray], path: Path, names: list[str] | None = None) -> None:
    size = max(len(m) for m in matrices.values())
    grow = max(1.0, size / 10)
    fig, axes = plt.subplots(1, len(matrices), figsize=(6.2 * grow * len(matrices), 5.4 * grow))
    axes = np.atleast_1d(axes)
    for ax, (title, m) in zip(axes, matrices.items()):
        labels = [short_label(a) for a in _names(len(m), names, m)]
        present = int(np.isfinite(np.diag(m)).sum())
        ax.set_facecolor("0.88")
        im = ax.imshow(m, vmin=0, vmax=1, cmap="magma_r")
        for i in np.nonzero(~np.isfinite(np.diag(m)))[0]:
            ax.text(i, i, "n/a", ha="center", va="center", fontsize=6, color="0.4")
        for i in range(len(m)):
            for j in range(len(m)):
                if np.isfinite(m[i, j]):
                    ax.text(j, i, f"{m[i, j]:.2f}", ha="center", va="center", fontsize=6.5,
                            color="white" if m[i, j] > 0.55 else "black")
        ax.set_xticks(range(len(m)), labels, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(m)), labels, fontsize=7)
        note = "" if present == len(m) else f"\n{len(m) - present} of {len(m)} actions not in this model (grey, n/a)"
        ax.set_title(f"{title}\nmean off-diagonal {mean_off_diagonal(m):.3f}{note}", fontsize=10)
    fig.colorbar(im, ax=axes.tolist(), shrink=0.8, label="M(c_i, c_j), Eq. 2")
    fig.text(0.01, -0.02, LEGEND, fontsize=7, color="0.3")
    _save(fig, path)


def plot_isolation(model: AppearanceModel, path: Path) -> dict[str, float]:
    """Fig. 10: texture change (heat) and shape offsets (arrows) per action mode at its limit, for every action."""
    names = model.action_names
    rows = int(np.ceil(len(names) / 5))
    fig, axes = plt.subplots(rows, 5, figsize=(13, 3.2 * rows))
    for ax in axes.ravel()[len(names):]:
        ax.set_axis_off()
    shares = {}
    mean_pts = model.to_frame_points(model.shape_from_params(np.zeros(model.n_modes)))
    scale = model.frame.shape_to_frame[0]
    modes = model.actions.modes if model.actions is not None else {}
    texs = {a: isolation(model, a) for a in names if a in modes}
    vmax = max((t.max() for _, t in texs.values()), default=1.0)
    im = None
    for ax, a in zip(axes.ravel(), names):
        label = short_label(a)
        ax.set_axis_off()
        ax.set_title(label, fontsize=9)
        if a not in texs:
            ax.text(0.5, 0.5, "not in this model\n(no labelled frames)", ha="center", va="center", fontsize=8,
                    color="0.4", transform=ax.transAxes)
            continue
        d_shape, d_tex = texs[a]
        im = ax.imshow(model.frame.to_image(d_tex.astype(np.float32), fill=np.nan), cmap="inferno", vmin=0,
                       vmax=vmax)
        ax.quiver(mean_pts[:, 0], mean_pts[:, 1], d_shape[:, 0] * scale, d_shape[:, 1] * scale, color="cyan",
                  angles="xy", scale_units="xy", scale=1, width=0.006)
        shares[a] = region_isolation(model, a)
        ax.text(0.02, 0.02, f"in region: {shares[a]:.0%}", color="white", fontsize=7, transform=ax.transAxes)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.7, label="|texture change| from the mean face")
    fig.suptitle("Fig. 10: change from the mean with each action mode at its limit (texture heat, shape arrows "
                 "in cyan)" + _missing_note(len(texs), len(names)), fontsize=10)
    fig.text(0.01, 0.01, LEGEND, fontsize=7, color="0.3")
    _save(fig, path)
    return shares


def plot_modes(model: AppearanceModel, path: Path, n_modes: int = 4, sds: float = 2.0, title: str = "") -> None:
    """Figs. 3 / 6: the first modes of appearance variation at -sds, 0, +sds standard deviations."""
    n = min(n_modes, model.n_modes)
    fig, axes = plt.subplots(n, 3, figsize=(5.4, 2.3 * n))
    axes = np.atleast_2d(axes)
    sd = np.sqrt(model.combined_pca.variances)
    for k in range(n):
        for j, s in enumerate((-sds, 0.0, sds)):
            c = np.zeros(model.n_modes)
            c[k] = s * sd[k]
            img = synthesise_in_frame(model, c)
            ax = axes[k, j]
            ax.imshow(img[..., ::-1] if img.ndim == 3 else img, cmap="gray")
            ax.set_axis_off()
            if k == 0:
                ax.set_title(f"{s:+.0f} sd" if s else "mean", fontsize=9)
        axes[k, 0].text(-0.1, 0.5, f"mode {k + 1}", transform=axes[k, 0].transAxes, rotation=90, va="center",
                        ha="right", fontsize=9)
    fig.suptitle(title or f"first modes, {model.kind.replace('_', '-')} model", fontsize=10)
    _save(fig, path)


def plot_trajectories(values: np.ndarray, time_s: np.ndarray, path: Path, truth: np.ndarray | None = None,
                      title: str = "Fig. 7: action trajectories", actions: list[str] | None = None,
                      truth_actions: list[str] | None = None) -> None:
    """Fig. 7: one row per action column (``actions``: their names, default the built-in ones in order).

    ``truth`` is matched by name (``truth_actions``, default the built-in ones in order).
    """
    names = _names(values.shape[1], actions)
    t_names = _names(truth.shape[1], truth_actions) if truth is not None else []
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 11 * max(1.0, len(names) / 10)), sharex=True)
    axes = np.atleast_1d(axes)
    present = np.isfinite(values).any(axis=0)
    lost = ~np.isfinite(values[:, present]).all(axis=1) if present.any() else np.ones(len(values), dtype=bool)
    for i, (ax, a) in enumerate(zip(axes, names)):
        label = short_label(a)
        if truth is not None and a in t_names:
            ax.plot(time_s, truth[:, t_names.index(a)], color="0.6", lw=2.2, label="truth")
        if not present[i]:
            ax.text(0.5, 0.5, "not in this model (no labelled frames)", ha="center", va="center", fontsize=7,
                    color="0.45", transform=ax.transAxes)
        elif lost.any():
            ax.fill_between(time_s, -1.1, 1.1, where=lost, color="0.9", step="mid", lw=0,
                            label="lost (no fit)" if i == int(np.argmax(present)) else None)
        ax.plot(time_s, values[:, i], color="C3", lw=1.0, label="recovered")
        ax.set_ylim(-1.1, 1.1)
        ax.axhline(0, color="0.85", lw=0.6)
        ax.set_ylabel(label, rotation=0, ha="right", va="center", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0].legend(loc="upper right", fontsize=7, ncol=2)
    axes[-1].set_xlabel("time (s)")
    fig.suptitle(title + _missing_note(int(present.sum())), fontsize=10)
    fig.text(0.01, 0.005, LEGEND, fontsize=7, color="0.3")
    _save(fig, path)


def write_report_json(path: Path, data: dict) -> None:
    def clean(o: object) -> object:
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        if isinstance(o, float) and not np.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, (np.floating, np.integer)):
            return clean(o.item())
        return o

    write_text_atomic(path, json.dumps(clean(data), indent=1))
