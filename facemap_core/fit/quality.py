"""The training take's own fit quality, measured in the build's tracking pass (``fit.calibrate``; §3.2).

``facemap fit`` compares a new take's with it (``model.fit_quality.outside_span``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..model.appearance import AppearanceModel
from ..model.fit_quality import FitQuality
from .track import Track


def training_fit_quality(model: AppearanceModel, tracks: Sequence[tuple[Track, int]], frames: np.ndarray,
                         image_points: np.ndarray) -> FitQuality:
    """The fit quality of the training takes ``tracks`` ((track, frame offset) per clip) over the frames the model was
    built from (``frames`` (N,): a take's other frames may show what the model was not built to span), with the
    tracked landmarks' median error against their annotated ``image_points`` (N, n, 2)."""
    used = {int(f) for f in frames}
    rows = [(t, i) for t, off in tracks for i, f in enumerate(t.frames) if off + int(f) in used]
    residual = np.array([math.nan if t.lost[i] else 1.0 - t.quality[i] for t, i in rows])
    names = tracks[0][0].region_names if tracks else ()
    regions = None
    if names and all(t.region_residuals is not None and t.region_names == names for t, _ in tracks):
        regions = np.array([rr[i] for t, i in rows if (rr := t.region_residuals) is not None])  # every one is
    fitted = {off + int(f): t.landmarks[i] for t, off in tracks for i, f in enumerate(t.frames) if not t.lost[i]}
    n = model.scheme.n_points
    i, j = model.scheme.inter_ocular
    errors = []
    for f, ref in zip(frames, image_points, strict=True):
        got = fitted.get(int(f))
        if got is not None and np.isfinite(got).all():
            iod = float(np.linalg.norm(ref[j] - ref[i])) or 1.0
            errors.append(float(np.linalg.norm(got[:n] - ref[:n], axis=1).mean()) / iod)
    return FitQuality.measure(residual, regions, names, float(np.median(errors)) if errors else None)



def region_residual_rows(model: AppearanceModel, rows: Sequence[np.ndarray | None]
                         ) -> tuple[tuple[str, ...], np.ndarray | None]:
    """Per-frame region residuals (``fit.refine``; None: lost, or no refinement) as (the model's region names,
    (F, R) with NaN where lost), or ((), None) where no frame has them."""
    if all(r is None for r in rows):
        return (), None
    names = tuple(model.region_masks)
    out = np.full((len(rows), len(names)), np.nan)
    for i, r in enumerate(rows):
        if r is not None:
            out[i] = r
    return names, out


__all__ = ["region_residual_rows", "training_fit_quality"]
