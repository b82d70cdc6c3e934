"""How well a model explains a tracked take (§3.2, beyond the paper), and whether a take lies outside what it spans.

A take's fit quality is the tracker's texture residual (``FitResult.residual``, 1 - quality) and, per region of the
action-specific model, the mean square of the refined fit's residual inside the region's mask (``fit.refine``):
both in units of the normalised texture's variance. The build measures the training take's own (its tracking pass,
``fit.calibrate``); ``outside_span`` compares a new take's with it and says which part of the face the model fails to
explain and what its training takes lacked there. Design notes: docs/notes/readout.md, "When the model cannot
represent the face".
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING

import numpy as np

from ..actions import DEFAULT_SET

if TYPE_CHECKING:
    from .appearance import AppearanceModel

#: A take lies outside what the model spans where a residual's median is at least this multiple of the training
#: take's (the tracker's over the face, or one region's).
OUTSIDE_RATIO = 3.0
#: ... and the residual itself is at least this (a take fitted almost perfectly is not outside, whatever the ratio).
OUTSIDE_FLOOR = 0.02
#: Names of the regions in messages (an actions file's own regions are named by their key).
REGION_NAMES = {"forehead": "forehead", "lower_face": "lower face", "left_brow": "left brow",
                "right_brow": "right brow", "mouth": "mouth", "left_eye": "left eye", "right_eye": "right eye"}


def _median(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(np.median(x)) if len(x) else float("nan")


@dataclass(frozen=True)
class FitQuality:
    """A tracked take's fit: ``frames`` tracked, the tracker's median ``residual`` (1 - quality), per region of the
    model the median residual of the refined fit (``regions``), and, for the training take, the tracked landmarks'
    median error against its annotated ones in inter-ocular distances (``landmark_error``; None: not measured)."""

    frames: int
    residual: float
    regions: Mapping[str, float] = field(default_factory=dict)
    landmark_error: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "regions", MappingProxyType({str(k): float(v) for k, v in self.regions.items()}))

    @property
    def quality(self) -> float:
        """The median quality, 1 - residual (as ``facemap fit`` writes per frame)."""
        return 1.0 - self.residual

    @classmethod
    def measure(cls, residual: np.ndarray, regions: np.ndarray | None = None, region_names: Sequence[str] = (),
                landmark_error: float | None = None) -> FitQuality:
        """From per-frame tracker residuals (F,) (NaN: lost) and per-frame region residuals (F, R) in ``region_names``'
        order (None: the model has no refinement)."""
        residual = np.asarray(residual, dtype=np.float64)
        ok = np.isfinite(residual)
        regs: dict[str, float] = {}
        if regions is not None and len(region_names):
            r = np.asarray(regions, dtype=np.float64).reshape(len(residual), len(region_names))
            regs = {n: _median(r[ok, j]) for j, n in enumerate(region_names)}
        return cls(int(ok.sum()), _median(residual[ok]), {k: v for k, v in regs.items() if np.isfinite(v)},
                   landmark_error)

    def to_json(self) -> dict:
        d: dict = {"frames": self.frames, "residual": self.residual, "regions": dict(self.regions)}
        if self.landmark_error is not None:
            d["landmark_error"] = self.landmark_error
        return d

    @classmethod
    def from_json(cls, d: object) -> FitQuality:
        if not isinstance(d, dict) or not {"frames", "residual", "regions"} <= set(d) or \
                set(d) - {"frames", "residual", "regions", "landmark_error"}:
            raise ValueError("the action table's fit_quality needs frames, residual and regions (and optionally "
                             "landmark_error)")
        le = d.get("landmark_error")
        return cls(int(d["frames"]), float(d["residual"]), {str(k): float(v) for k, v in d["regions"].items()},
                   None if le is None else float(le))


@dataclass(frozen=True)
class OutsideSpan:
    """A take the model does not span: the figures against the training take's, the part of the face the model
    explains worst (``region``: a region key, or None for the face as a whole) and what its training lacked there."""

    take: FitQuality
    training: FitQuality
    region: str | None
    ratio: float
    lacking: tuple[str, ...]  # actions of the region the model has no mode for
    present: tuple[str, ...]  # actions of the region it has
    expressions: tuple[str, ...]  # expressions none of whose actions the model has

    def message(self) -> str:
        """One line: what was measured, where, and what to record."""
        t, tr = self.take, self.training
        where = "over the whole face" if self.region is None else \
            f"in the {REGION_NAMES.get(self.region, self.region)}"
        figures = f"fit quality {t.quality:.3f} (median; {tr.quality:.3f} on the training take)"
        if self.region is not None:
            figures += (f", texture residual {self.ratio:.1f}x the training take's {where} "
                        f"({t.regions[self.region]:.3f} against {tr.regions[self.region]:.3f})")
        else:
            figures += f", {self.ratio:.1f}x the training take's residual"
        if self.lacking and not self.present:
            lack = f"the training takes show no action of the {REGION_NAMES.get(self.region or '', 'face')} " \
                   f"({', '.join(self.lacking)})"
        elif self.lacking:
            lack = (f"the training takes show only {', '.join(self.present)} there, not "
                    f"{', '.join(self.lacking)}")
        else:
            lack = "the clip looks unlike the training takes there (another light, glasses, another person?)"
        if self.expressions:
            lack += f", and none of the expression(s) {', '.join(self.expressions)}"
        return (f"the clip lies outside what the model spans: {figures}; {lack}. Its actions may read wrongly: "
                "add a take that shows them to the model (`facemap build` with another --video group)")


def outside_span(model: AppearanceModel, take: FitQuality, ratio: float = OUTSIDE_RATIO,
                 floor: float = OUTSIDE_FLOOR) -> OutsideSpan | None:
    """``take`` against ``model``'s training take: an ``OutsideSpan`` where a region's median residual is ``ratio``
    times the training take's and at least ``floor``, else None (also where the model has no training measurement).

    The regions decide where both takes have them (an action-specific model, refined: its residual in a region is
    what its modes fail to explain there); else the tracker's residual over the face does.
    """
    from .action_modes import model_regions  # here: the action table imports this module

    table = model.actions
    training = None if table is None else table.fit_quality
    if table is None or training is None or take.frames == 0 or not np.isfinite(take.residual):
        return None
    ratios: dict[str | None, float] = {}
    for r, v in take.regions.items():
        if r in training.regions and v >= floor:
            ratios[r] = v / max(training.regions[r], 1e-9)
    if not take.regions and take.residual >= floor:
        ratios[None] = take.residual / max(training.residual, 1e-9)
    if not ratios or max(ratios.values()) < ratio:
        return None
    region = max(ratios, key=lambda r: ratios[r])
    points = set(range(model.scheme.n_model_points)) if region is None else set(model_regions(model)[region])
    have = set(table.modes)
    mine = [a for a, p in _action_points(model).items() if points & p]
    expressions = tuple(dict.fromkeys(
        a.expression for a in DEFAULT_SET.actions if a.expression and not any(
            b.expression == a.expression and b.name in have for b in DEFAULT_SET.actions)))
    return OutsideSpan(take, training, region, ratios[region], tuple(a for a in mine if a not in have),
                       tuple(a for a in mine if a in have), expressions)


def _action_points(model: AppearanceModel) -> dict[str, set[int]]:
    """Each action's region points: the model's columns, then the built-in actions it left out (or never had)."""
    table = model.actions
    out = {d.name: set(d.points) for d in table.definitions} if table is not None else {}
    for a in DEFAULT_SET.actions:
        region = a.region
        if a.name not in out and isinstance(region, str) and region in model.scheme.regions:
            out[a.name] = set(model.scheme.regions[region])
    return out


__all__ = ["OUTSIDE_FLOOR", "OUTSIDE_RATIO", "REGION_NAMES", "FitQuality", "OutsideSpan", "outside_span"]
