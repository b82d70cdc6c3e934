"""Geometric measures of expression (§2, Table 1) from landmarks: each frame similarity-aligned to a neutral frame
on the scheme's rigid points, distances in the neutral face's axes and inter-ocular units, 0 at the neutral frame;
and the choice of that frame, and what is not neutral about one.

The points come from the scheme's landmark roles (``face_roles``), so 68- and 77-point landmarks and a scheme of
one's own all work; "left" and "right" are the subject's own; frames without landmarks get NaN
(docs/notes/annotation.md).
"""

from __future__ import annotations

import numpy as np

from ..errors import FaceMapError
from ..model.schemes import Scheme
from .face_roles import FaceRoles, check_points, face_roles, inter_ocular, pair_gap, similarity_align

#: Documentation of every measure: what it is, and its sign. All are in the neutral frame's inter-ocular
#: distances, 0 at the neutral frame; the points are the scheme's roles (``model.schemes.ROLES``).
MEASURES: dict[str, str] = {
    "left_brow_height": "height of the left brow over the left eye's corners; positive = raised",
    "right_brow_height": "height of the right brow over the right eye's corners; positive = raised",
    "brow_height": "mean of left_brow_height and right_brow_height; positive = raised",
    "inner_brow_height": "height of the brows' inner ends over the eye line; positive = raised",
    "outer_brow_height": "height of the brows' outer ends over the eye line; positive = raised",
    "brow_obliqueness": "inner_brow_height - outer_brow_height; positive = inner ends raised (sad forehead)",
    "brow_distance": "distance across the face between the brows' innermost points; positive = further apart, "
                     "negative = drawn together (annoyed)",
    "mouth_corner_spread": "distance between the mouth corners; positive = wider (smile)",
    "mouth_corner_height": "height of the mouth corners over the mouth's vertical centre (the lips' middles); "
                           "positive = raised (smile), negative = lowered (frown)",
    "mouth_open": "gap between the inner lips' middle points; positive = more open",
    "nose_lip_distance": "height of the nose bottom over the top of the upper lip (its highest point: a lip "
                         "raised on one side counts); positive = longer, negative = shorter (nose wrinkle / "
                         "upper lip raise)",
    "nostril_height": "height of the nostril wings over the eye line; positive = raised (nose wrinkle)",
    "mouth_corner_asymmetry": "height of the left mouth corner over the right one; positive = the left one "
                              "raised more (a one-sided lip pull)",
    "mouth_corner_lift": "height of the mouth corners over the nose bottom; positive = raised, negative = lowered "
                         "(a frown that lowers the whole mouth, or a jaw drop)",
    "inner_lip_gap": "mean distance between the inner lips' facing points; positive = more open (a jaw drop, "
                     "speech)",
    "left_eye_opening": "mean lid gap of the left eye (its facing lid points): its eye aspect ratio times its "
                        "width; negative = closing (a blink)",
    "right_eye_opening": "mean lid gap of the right eye; negative = closing",
    "lower_lip_drop": "depth of the lower lip's middle below the nose bottom; positive = lower (the jaw opening; a "
                      "sneer raises the upper lip instead)",
}


#: The measures a neutral frame and a rest level are found on: the face's shape, not how open its eyes and mouth
#: are (``_looks_neutral`` checks those: a blink or speech does not move the rest).
REST_MEASURES: tuple[str, ...] = tuple(k for k in MEASURES if k not in (
    "inner_lip_gap", "left_eye_opening", "right_eye_opening", "lower_lip_drop"))


def median_shape_frame(points: np.ndarray, scheme: Scheme | str | FaceRoles | None = None) -> int:
    """The frame nearest (after alignment) to the per-point median shape; frames with NaN are never picked."""
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)[:, :r.n_points]
    ok = np.isfinite(p).all(axis=(1, 2))
    if not ok.any():
        raise FaceMapError("no frame has landmarks, so there is no neutral frame")
    ref = p[int(np.argmax(ok))]
    for _ in range(2):
        al = similarity_align(p, ref, r.rigid)
        med = np.nanmedian(al[ok], axis=0)
        d = np.sqrt(np.sum((al - med[None]) ** 2, axis=2)).mean(axis=1)
        d[~ok] = np.inf
        best = int(np.argmin(d))
        ref = p[best]
    return best


def mouth_gap(points: np.ndarray, scheme: Scheme | str | FaceRoles | None = None) -> np.ndarray:
    """(F,) gap between the inner lips (their facing points) in each frame's own inter-ocular distances."""
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)
    with np.errstate(invalid="ignore", divide="ignore"):
        return pair_gap(p, r.inner_lips) / inter_ocular(p, r)


def eye_openings(points: np.ndarray, scheme: Scheme | str | FaceRoles | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (F,): the subject's eye's mean lid gap in each frame's own inter-ocular distances
    (the eye aspect ratio times the eye's width over the inter-ocular distance)."""
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)
    with np.errstate(invalid="ignore", divide="ignore"):
        iod = inter_ocular(p, r)
        return pair_gap(p, r.left_lids) / iod, pair_gap(p, r.right_lids) / iod


def eye_aspect_ratio(points: np.ndarray, scheme: Scheme | str | FaceRoles | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (F,): the eye aspect ratio, the lids' mean gap over the eye's corner-to-corner width."""
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)
    out = []
    for lids, (a, b) in ((r.left_lids, r.left_eye_corners), (r.right_lids, r.right_eye_corners)):
        with np.errstate(invalid="ignore", divide="ignore"):
            out.append(pair_gap(p, lids) / np.linalg.norm(p[:, a] - p[:, b], axis=1))
    return out[0], out[1]


#: Measures a neutral frame's brows are checked on, and the words for being above / below the take's rest.
BROW_CHECKS: dict[str, tuple[str, str, str]] = {"left_brow_height": ("left brow", "raised", "lowered"),
                                                "right_brow_height": ("right brow", "raised", "lowered"),
                                                "brow_distance": ("brows", "drawn apart", "drawn together")}


#: A neutral frame's eyes are open: each at least this fraction of the take's median opening.
EYE_OPEN_FRACTION = 0.5


def _looks_neutral(p: np.ndarray, r: FaceRoles, m: dict[str, np.ndarray], mouth_tol: float,
                   brow_tol: float) -> np.ndarray:
    """(F,) frames whose mouth is within ``mouth_tol`` of the take's closed mouth (20th percentile of the
    inner-lip gap), whose eyes are open (``EYE_OPEN_FRACTION``) and whose brows are within ``brow_tol`` of
    the take's median (``BROW_CHECKS``)."""
    gap = mouth_gap(p, r)
    with np.errstate(invalid="ignore"):
        ok = gap <= np.nanpercentile(gap, 20) + mouth_tol
        for eye in eye_openings(p, r):
            ok &= eye >= EYE_OPEN_FRACTION * np.nanmedian(eye)
        for k in BROW_CHECKS:
            ok &= np.abs(m[k] - np.nanmedian(m[k])) <= brow_tol
    return ok


def pick_neutral_frame(points: np.ndarray, scheme: Scheme | str | FaceRoles | None = None, tol: float = 0.02,
                       mouth_tol: float = 0.04, brow_tol: float = 0.03, among: np.ndarray | None = None) -> int:
    """The neutral frame: among the frames that look neutral (mouth about as closed as the take's most
    closed, brows near the take's median: ``neutral_problems`` has nothing to say), the shape the face
    keeps returning to (``baseline.recurrence``, ``tol`` per measure: the most separate visits, then the
    most frames near it); then, twice, the frame nearest the median of the frames near it (so a frame at
    the edge of the rest is not kept). ``among``: an (F,) mask of the frames it may be, instead of the
    brows' check (say, where a clip's one action is weakest). The median-shape frame where none
    qualifies; never a NaN frame.
    """
    from .baseline import candidate_frames, measure_matrix, recurrence, tolerances

    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)
    first = median_shape_frame(p, r)
    m = geometric_measures(p, r, first)
    x = measure_matrix({k: m[k] for k in REST_MEASURES})
    if among is None:
        ok = np.isfinite(x).all(axis=1) & _looks_neutral(p, r, m, mouth_tol, brow_tol)
    else:
        ok = np.isfinite(x).all(axis=1) & _looks_neutral(p, r, m, mouth_tol, np.inf) & np.asarray(among, dtype=bool)
    tols = tolerances(x, tol)
    frames = np.arange(len(p))
    best, visits, near = recurrence(x, tols, frames, candidate_frames(frames, ok))
    if best < 0 or visits < 1:
        return first
    for _ in range(2):
        d = np.max(np.abs(x - np.nanmedian(x[near], axis=0)) / tols, axis=1)
        d[~(ok & near)] = np.inf
        best = int(np.argmin(d))
        with np.errstate(invalid="ignore"):
            near = np.all(np.abs(x - x[best]) <= tols, axis=1)
    return best


def neutral_problems(points: np.ndarray, frame: int, mouth_tol: float = 0.04, brow_tol: float = 0.03,
                     scheme: Scheme | str | FaceRoles | None = None) -> list[str]:
    """What is not neutral about ``frame``, one phrase each: its mouth open beyond the take's closed mouth
    (the 20th percentile of the inner-lip gap) by more than ``mouth_tol`` inter-ocular distances, or a
    brow's height or the brows' spacing more than ``brow_tol`` from the take's rest (their median over
    the take). Empty when it looks neutral."""
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)
    out = []
    gap = mouth_gap(p, r)
    closed = float(np.nanpercentile(gap, 20))
    if gap[frame] > closed + mouth_tol:
        out.append(f"mouth open (inner lips {gap[frame]:.3f} inter-ocular distances apart; the take's closed "
                   f"mouth is {closed:.3f})")
    for name, eye in zip(("left", "right"), eye_openings(p, r)):
        rest = float(np.nanmedian(eye))
        if eye[frame] < EYE_OPEN_FRACTION * rest:
            out.append(f"{name} eye closing (lids {eye[frame]:.3f} inter-ocular distances apart; the take's median "
                       f"is {rest:.3f})")
    m = geometric_measures(p, r, int(frame))
    for k, (what, above, below) in BROW_CHECKS.items():
        d = -float(np.nanmedian(m[k]))  # measures are 0 at ``frame``: the rest at -d puts it d above the rest
        if abs(d) > brow_tol:
            out.append(f"{what} {above if d > 0 else below} by {abs(d):.3f} inter-ocular distances from the "
                       "take's rest")
    return out


def _neutral_shape(p: np.ndarray, neutral: int | np.ndarray, r: FaceRoles) -> np.ndarray:
    if isinstance(neutral, int | np.integer):
        i = int(neutral)
        if not 0 <= i < len(p):
            raise FaceMapError(f"neutral frame {i} is outside the landmarks' frames 0..{len(p) - 1}")
        n = p[i, :r.n_points]
    else:
        n = np.asarray(neutral, dtype=np.float64)
        if n.ndim != 2 or n.shape[1] != 2 or n.shape[0] < r.n_points:
            raise ValueError(f"neutral shape must be ({r.n_points} or more, 2), got {np.shape(neutral)}")
        n = n[:r.n_points]
    if not np.isfinite(n).all():
        raise FaceMapError("the neutral frame has no landmarks: choose another (--neutral FRAME)")
    return n


def geometric_measures(points: np.ndarray, scheme: Scheme | str | FaceRoles | None,
                       neutral: int | np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame geometric measures of expression (see ``MEASURES`` for each one's sign).

    ``points``: (F, n, 2) in the scheme's order (``scheme`` None: ``ibug68`` for fewer than 77 points, else
    ``facemap77``). ``neutral``: an index into ``points`` or a neutral shape (n, 2). Each measure is an (F,)
    array in units of the neutral frame's inter-ocular distance, after similarity-aligning each frame to the
    neutral frame on the ``rigid`` points, minus its value at the neutral frame. NaN for frames without
    landmarks.

    ``brow_height`` (positive = brows raised) and ``mouth_corner_spread``
    (positive = mouth wider) are meant as independent checks of the brow-raise
    and smile trajectories.
    """
    r = face_roles(scheme, np.shape(points)[1])
    p = check_points(points, r)[:, :r.n_points]
    n = _neutral_shape(p, neutral, r)
    al = similarity_align(p, n, r.rigid)
    a, b = r.inter_ocular
    iod = float(np.linalg.norm(n[b] - n[a]))
    if not iod > 0:
        raise FaceMapError("the neutral frame's inter-ocular distance is zero")
    right_c = n[list(r.right_eye_corners)].mean(axis=0)
    left_c = n[list(r.left_eye_corners)].mean(axis=0)
    ex = (left_c - right_c) / max(float(np.linalg.norm(left_c - right_c)), 1e-9)
    up = np.array([ex[1], -ex[0]])  # image y grows downwards
    origin = 0.5 * (right_c + left_c)
    raw = _raw_measures(al, r, origin, ex, up, iod)
    at_neutral = _raw_measures(n[None], r, origin, ex, up, iod)
    out = {k: raw[k] - at_neutral[k][0] for k in raw}
    out["brow_height"] = 0.5 * (out["left_brow_height"] + out["right_brow_height"])
    out["brow_obliqueness"] = out["inner_brow_height"] - out["outer_brow_height"]
    return {k: out[k] for k in MEASURES}


def _raw_measures(al: np.ndarray, r: FaceRoles, origin: np.ndarray, ex: np.ndarray, up: np.ndarray,
                  iod: float) -> dict[str, np.ndarray]:
    """Measures of aligned shapes (F, n, 2) in the neutral face's axes, before subtracting the neutral's."""
    q = al - origin
    u = (q @ ex) / iod  # across the face, towards the subject's left
    v = (q @ up) / iod  # up the face

    def mv(idx: tuple[int, ...]) -> np.ndarray:
        return v[:, list(idx)].mean(axis=1)

    def gap(pairs: tuple[tuple[int, int], ...]) -> np.ndarray:
        a, b = [i for i, _ in pairs], [j for _, j in pairs]
        return np.hypot(u[:, a] - u[:, b], v[:, a] - v[:, b]).mean(axis=1)

    eye_line = mv(r.eye_corners)
    right, left = r.mouth_corners
    upper, lower = r.inner_lip_middle
    inner_r, inner_l = r.brow_inner_ends
    return {
        "left_brow_height": mv(r.left_brow) - mv(r.left_eye_corners),
        "right_brow_height": mv(r.right_brow) - mv(r.right_eye_corners),
        "inner_brow_height": mv(r.inner_brow) - eye_line,
        "outer_brow_height": mv(r.outer_brow) - eye_line,
        "brow_distance": u[:, inner_l] - u[:, inner_r],
        "mouth_corner_spread": np.hypot(u[:, left] - u[:, right], v[:, left] - v[:, right]),
        "mouth_corner_height": mv(r.mouth_corners) - mv(r.mouth_centre),
        "mouth_open": v[:, upper] - v[:, lower],
        "nose_lip_distance": mv(r.nose_bottom) - v[:, list(r.upper_lip_top)].max(axis=1),
        "nostril_height": mv(r.nostril_wings) - eye_line,
        "mouth_corner_asymmetry": v[:, left] - v[:, right],
        "mouth_corner_lift": mv(r.mouth_corners) - mv(r.nose_bottom),
        "inner_lip_gap": gap(r.inner_lips),
        "left_eye_opening": gap(r.left_lids),
        "right_eye_opening": gap(r.right_lids),
        "lower_lip_drop": mv(r.nose_bottom) - mv(r.lower_lip),
    }


__all__ = ["EYE_OPEN_FRACTION", "MEASURES", "REST_MEASURES", "check_points", "eye_aspect_ratio", "eye_openings",
           "geometric_measures", "median_shape_frame", "mouth_gap", "neutral_problems", "pick_neutral_frame",
           "similarity_align"]
