"""Whether a take has a neutral face at all (§2: the labels' neutral frames are the model's rest): the face must
come back to its neutral frame's shape, with the eyes open and the mouth closed, and the brows must part as far
as a relaxed face's do on some frame. A take of someone crying or speaking angrily has neither, and its
proposals are then measured from a face that is not at rest (docs/notes/annotation.md).
"""

from __future__ import annotations

import numpy as np

from .baseline import measure_matrix, tolerances
from .face_roles import FaceRoles, inter_ocular
from .measures import REST_MEASURES, _looks_neutral, geometric_measures

#: Frames that must look neutral (eyes open, mouth closed) and lie within the measures' tolerance of the neutral
#: frame's shape for a take to have a neutral face (on the shared clips: 9 or more on the five clips with a
#: neutral or near-neutral face and on each of their halves, at most 1 on the crying and laughing one).
MIN_NEUTRAL_FRAMES = 5

#: Inter-ocular distances: a relaxed face's brows' innermost points lie this far apart or more (0.23 to 0.30 on
#: the shared clips' neutral frames and 0.28 to 0.39 on the synthetic actors', 0.18 in a strong frown); a take
#: whose brows are closer on nine frames in ten never relaxes them.
KNIT_BROW_DISTANCE = 0.21

#: What to record instead, said with every warning about it.
RECORD_NEUTRAL = ("record a few seconds of a relaxed face (eyes open, mouth closed) in the take, or follow a "
                  "recording protocol (facemap protocol)")


def neutral_support(points: np.ndarray, roles: FaceRoles, frame: int, tol: float = 0.02) -> int:
    """How many frames look neutral (``measures._looks_neutral``: eyes open, mouth about as closed as the take's
    most closed, brows near the take's median) and lie within ``tol`` per shape measure (``baseline.tolerances``)
    of ``frame``'s shape."""
    m = geometric_measures(points, roles, frame)
    x = measure_matrix({k: m[k] for k in REST_MEASURES})
    tols = tolerances(x, tol)
    with np.errstate(invalid="ignore"):
        near = np.max(np.abs(x - x[frame]) / tols, axis=1) <= 1.0
    return int((near & _looks_neutral(points, roles, m, 0.04, 0.03)).sum())


def knit_brows(points: np.ndarray, roles: FaceRoles) -> float:
    """The 90th percentile over the take of the distance between the brows' innermost points, in each frame's
    inter-ocular distances."""
    p = np.asarray(points, dtype=np.float64)
    a, b = roles.brow_inner_ends
    with np.errstate(invalid="ignore", divide="ignore"):
        d = np.linalg.norm(p[:, b] - p[:, a], axis=1) / inter_ocular(p, roles)
    return float(np.nanpercentile(d, 90)) if np.isfinite(d).any() else float("nan")


def no_neutral(points: np.ndarray, roles: FaceRoles, frame: int) -> str:
    """Why the take ``points`` has no neutral face, one phrase, or '' when it has one: the face never rests near
    its neutral ``frame`` (``MIN_NEUTRAL_FRAMES``), or the brows never relax (``KNIT_BROW_DISTANCE``)."""
    n = neutral_support(points, roles, frame)
    if n < MIN_NEUTRAL_FRAMES:
        return (f"the face never rests: {n} frame(s) look like its neutral frame with the eyes open and the mouth "
                "closed")
    apart = knit_brows(points, roles)
    if apart < KNIT_BROW_DISTANCE:
        return (f"the brows never relax: they are drawn together on nine frames in ten (at most {apart:.2f} "
                f"inter-ocular distances apart; a relaxed face's are {KNIT_BROW_DISTANCE} or more)")
    return ""


__all__ = ["KNIT_BROW_DISTANCE", "MIN_NEUTRAL_FRAMES", "RECORD_NEUTRAL", "knit_brows", "neutral_support",
           "no_neutral"]
