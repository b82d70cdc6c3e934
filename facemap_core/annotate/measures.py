"""Geometric measures of expression (§2, Table 1) from iBUG-68 landmarks: each frame similarity-aligned to a
neutral frame on rigid points, distances in the neutral face's axes and inter-ocular units, 0 at the neutral frame;
and the choice of that frame, and what is not neutral about one.

Only the first 68 points are used (68- and 77-point landmarks both work); "left" and "right" are the subject's own;
frames without landmarks get NaN (docs/notes/annotation.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import FaceMapError
from ..model.lids import aspect_ratio
from ..model.schemes import Scheme, load_scheme

#: Points that facial actions hardly move: eye corners (36, 39, 42, 45) and the nose bridge (27-30).
RIGID_POINTS: tuple[int, ...] = (27, 28, 29, 30, 36, 39, 42, 45)

RIGHT_BROW = (17, 18, 19, 20, 21)
LEFT_BROW = (22, 23, 24, 25, 26)
RIGHT_EYE_CORNERS = (36, 39)
LEFT_EYE_CORNERS = (42, 45)
RIGHT_EYE = (36, 37, 38, 39, 40, 41)
LEFT_EYE = (42, 43, 44, 45, 46, 47)
#: Upper-lower lid point pairs of each eye (the eye aspect ratio's two heights).
RIGHT_LIDS = ((37, 41), (38, 40))
LEFT_LIDS = ((43, 47), (44, 46))
INNER_LIPS = ((61, 67), (62, 66), (63, 65))
INNER_BROW = (20, 21, 22, 23)
OUTER_BROW = (17, 18, 25, 26)

#: Documentation of every measure: (what, sign). All are in neutral-IOD units, 0 at the neutral frame.
MEASURES: dict[str, str] = {
    "left_brow_height": "height of the subject's left brow (22-26) over the left eye corners (42, 45); "
                        "positive = raised",
    "right_brow_height": "height of the subject's right brow (17-21) over the right eye corners (36, 39); "
                         "positive = raised",
    "brow_height": "mean of left_brow_height and right_brow_height; positive = raised",
    "inner_brow_height": "height of the inner brow ends (20-23) over the eye line; positive = raised",
    "outer_brow_height": "height of the outer brow ends (17, 18, 25, 26) over the eye line; positive = raised",
    "brow_obliqueness": "inner_brow_height - outer_brow_height; positive = inner ends raised (sad forehead)",
    "brow_distance": "distance between the inner brow ends (21, 22) across the face; positive = further apart, "
                     "negative = drawn together (annoyed)",
    "mouth_corner_spread": "distance between the mouth corners (48, 54); positive = wider (smile)",
    "mouth_corner_height": "height of the mouth corners (48, 54) over the mouth's vertical centre (51, 57, 62, 66); "
                           "positive = raised (smile), negative = lowered (frown)",
    "mouth_open": "gap between the inner lips (62, 66); positive = more open",
    "nose_lip_distance": "height of the nose bottom (33) over the top of the upper lip (the highest of 50, 51, 52: "
                         "a lip raised on one side counts); positive = longer, "
                         "negative = shorter (nose wrinkle / upper lip raise)",
    "nostril_height": "height of the nostril wings (31, 35) over the eye line; positive = raised (nose wrinkle)",
    "mouth_corner_asymmetry": "height of the left mouth corner (54) over the right one (48); positive = the left "
                              "one raised more (a one-sided lip pull)",
    "mouth_corner_lift": "height of the mouth corners (48, 54) over the nose bottom (33); positive = raised, "
                         "negative = lowered (a frown that lowers the whole mouth, or a jaw drop)",
    "inner_lip_gap": "mean distance between the inner lips (61-67, 62-66, 63-65); positive = more open "
                     "(a jaw drop, speech)",
    "left_eye_opening": "mean lid gap of the subject's left eye (43-47, 44-46): its eye aspect ratio times its "
                        "width; negative = closing (a blink)",
    "right_eye_opening": "mean lid gap of the subject's right eye (37-41, 38-40); negative = closing",
}


#: The measures a neutral frame and a rest level are found on: the face's shape, not how open its eyes and mouth
#: are (``_looks_neutral`` checks those: a blink or speech does not move the rest).
REST_MEASURES: tuple[str, ...] = tuple(k for k in MEASURES if k not in ("inner_lip_gap", "left_eye_opening",
                                                                        "right_eye_opening"))


def _as_scheme(scheme: Scheme | str | None, n_points: int) -> Scheme:
    if isinstance(scheme, Scheme):
        return scheme
    if scheme is None:
        scheme = "ibug68" if n_points == 68 else "facemap77"
    return load_scheme(scheme)


def check_points(points: np.ndarray) -> np.ndarray:
    """The first 68 points of (F, 68 or more, 2) landmarks, as float64 (a ValueError otherwise)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 2 or p.shape[1] < 68:
        raise ValueError(f"points must be (F, 68 or more, 2) in iBUG 68 order, got {p.shape}")
    return p[:, :68]


def similarity_align(points: np.ndarray, target: np.ndarray, use: Sequence[int] = RIGID_POINTS) -> np.ndarray:
    """Each frame of ``points`` (F, n, 2) moved by the similarity transform that best maps its
    ``use`` points onto ``target``'s (n, 2) (least squares). NaN frames stay NaN."""
    p = np.asarray(points, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    idx = list(use)
    z = p[:, idx, 0] + 1j * p[:, idx, 1]
    w = t[idx, 0] + 1j * t[idx, 1]
    zc = z - z.mean(axis=1, keepdims=True)
    wc = w - w.mean()
    with np.errstate(invalid="ignore", divide="ignore"):
        a = np.sum(np.conj(zc) * wc[None], axis=1) / np.sum(np.abs(zc) ** 2, axis=1)
    b = w.mean() - a * z.mean(axis=1)
    full = p[..., 0] + 1j * p[..., 1]
    out = a[:, None] * full + b[:, None]
    return np.stack([out.real, out.imag], axis=-1)


def median_shape_frame(points: np.ndarray) -> int:
    """The frame nearest (after alignment) to the per-point median shape; frames with NaN are never picked."""
    p = check_points(points)
    ok = np.isfinite(p).all(axis=(1, 2))
    if not ok.any():
        raise FaceMapError("no frame has landmarks, so there is no neutral frame")
    ref = p[int(np.argmax(ok))]
    for _ in range(2):
        al = similarity_align(p, ref)
        med = np.nanmedian(al[ok], axis=0)
        d = np.sqrt(np.sum((al - med[None]) ** 2, axis=2)).mean(axis=1)
        d[~ok] = np.inf
        best = int(np.argmin(d))
        ref = p[best]
    return best


def _pair_gap(p: np.ndarray, pairs: Sequence[tuple[int, int]]) -> np.ndarray:
    a, b = [i for i, _ in pairs], [j for _, j in pairs]
    return np.linalg.norm(p[:, a] - p[:, b], axis=2).mean(axis=1)


def mouth_gap(points: np.ndarray) -> np.ndarray:
    """(F,) gap between the inner lips (61-67, 62-66, 63-65) in each frame's own inter-ocular distances."""
    p = check_points(points)
    with np.errstate(invalid="ignore", divide="ignore"):
        return _pair_gap(p, INNER_LIPS) / np.linalg.norm(p[:, 45] - p[:, 36], axis=1)


def eye_openings(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (F,): the subject's eye's mean lid gap in each frame's own inter-ocular distances
    (the eye aspect ratio times the eye's width over the inter-ocular distance)."""
    p = check_points(points)
    with np.errstate(invalid="ignore", divide="ignore"):
        iod = np.linalg.norm(p[:, 45] - p[:, 36], axis=1)
        return _pair_gap(p, LEFT_LIDS) / iod, _pair_gap(p, RIGHT_LIDS) / iod


def eye_aspect_ratio(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(left, right), each (F,): the eye aspect ratio, the lids' mean gap over the eye's corner-to-corner width."""
    p = check_points(points)
    return aspect_ratio(p, list(range(42, 48))), aspect_ratio(p, list(range(36, 42)))


#: Measures a neutral frame's brows are checked on, and the words for being above / below the take's rest.
BROW_CHECKS: dict[str, tuple[str, str, str]] = {"left_brow_height": ("left brow", "raised", "lowered"),
                                                "right_brow_height": ("right brow", "raised", "lowered"),
                                                "brow_distance": ("brows", "drawn apart", "drawn together")}


#: A neutral frame's eyes are open: each at least this fraction of the take's median opening.
EYE_OPEN_FRACTION = 0.5


def _looks_neutral(p: np.ndarray, m: dict[str, np.ndarray], mouth_tol: float, brow_tol: float) -> np.ndarray:
    """(F,) frames whose mouth is within ``mouth_tol`` of the take's closed mouth (20th percentile of the
    inner-lip gap), whose eyes are open (``EYE_OPEN_FRACTION``) and whose brows are within ``brow_tol`` of
    the take's median (``BROW_CHECKS``)."""
    gap = mouth_gap(p)
    with np.errstate(invalid="ignore"):
        ok = gap <= np.nanpercentile(gap, 20) + mouth_tol
        for eye in eye_openings(p):
            ok &= eye >= EYE_OPEN_FRACTION * np.nanmedian(eye)
        for k in BROW_CHECKS:
            ok &= np.abs(m[k] - np.nanmedian(m[k])) <= brow_tol
    return ok


def pick_neutral_frame(points: np.ndarray, scheme: Scheme | str | None = None, tol: float = 0.02,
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

    p = check_points(points)
    first = median_shape_frame(p)
    m = geometric_measures(p, scheme, first)
    x = measure_matrix({k: m[k] for k in REST_MEASURES})
    if among is None:
        ok = np.isfinite(x).all(axis=1) & _looks_neutral(p, m, mouth_tol, brow_tol)
    else:
        ok = np.isfinite(x).all(axis=1) & _looks_neutral(p, m, mouth_tol, np.inf) & np.asarray(among, dtype=bool)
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
                     scheme: Scheme | str | None = None) -> list[str]:
    """What is not neutral about ``frame``, one phrase each: its mouth open beyond the take's closed mouth
    (the 20th percentile of the inner-lip gap) by more than ``mouth_tol`` inter-ocular distances, or a
    brow's height or the brows' spacing more than ``brow_tol`` from the take's rest (their median over
    the take). Empty when it looks neutral."""
    p = check_points(points)
    out = []
    gap = mouth_gap(p)
    closed = float(np.nanpercentile(gap, 20))
    if gap[frame] > closed + mouth_tol:
        out.append(f"mouth open (inner lips {gap[frame]:.3f} inter-ocular distances apart; the take's closed "
                   f"mouth is {closed:.3f})")
    for name, eye in zip(("left", "right"), eye_openings(p)):
        rest = float(np.nanmedian(eye))
        if eye[frame] < EYE_OPEN_FRACTION * rest:
            out.append(f"{name} eye closing (lids {eye[frame]:.3f} inter-ocular distances apart; the take's median "
                       f"is {rest:.3f})")
    m = geometric_measures(p, scheme, int(frame))
    for k, (what, above, below) in BROW_CHECKS.items():
        d = -float(np.nanmedian(m[k]))  # measures are 0 at ``frame``: the rest at -d puts it d above the rest
        if abs(d) > brow_tol:
            out.append(f"{what} {above if d > 0 else below} by {abs(d):.3f} inter-ocular distances from the "
                       "take's rest")
    return out


def _neutral_shape(p: np.ndarray, neutral: int | np.ndarray) -> np.ndarray:
    if isinstance(neutral, int | np.integer):
        i = int(neutral)
        if not 0 <= i < len(p):
            raise FaceMapError(f"neutral frame {i} is outside the landmarks' frames 0..{len(p) - 1}")
        n = p[i]
    else:
        n = np.asarray(neutral, dtype=np.float64)[:68]
        if n.shape != (68, 2):
            raise ValueError(f"neutral shape must be (68 or more, 2), got {np.shape(neutral)}")
    if not np.isfinite(n).all():
        raise FaceMapError("the neutral frame has no landmarks: choose another (--neutral FRAME)")
    return n


def geometric_measures(points: np.ndarray, scheme: Scheme | str | None,
                       neutral: int | np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame geometric measures of expression (see ``MEASURES`` for each one's sign).

    ``points``: (F, 68 or 77, 2), iBUG 68 order first. ``neutral``: an index into
    ``points`` or a neutral shape (68+, 2). Each measure is an (F,) array in units
    of the neutral frame's inter-ocular distance, after similarity-aligning each
    frame to the neutral frame on ``RIGID_POINTS``, minus its value at the
    neutral frame. NaN for frames without landmarks.

    ``brow_height`` (positive = brows raised) and ``mouth_corner_spread``
    (positive = mouth wider) are meant as independent checks of the brow-raise
    and smile trajectories.
    """
    p = check_points(points)
    sch = _as_scheme(scheme, np.shape(points)[1])
    n = _neutral_shape(p, neutral)
    al = similarity_align(p, n)
    a, b = sch.inter_ocular
    iod = float(np.linalg.norm(n[b] - n[a]))
    if not iod > 0:
        raise FaceMapError("the neutral frame's inter-ocular distance is zero")
    right_c = n[list(RIGHT_EYE_CORNERS)].mean(axis=0)
    left_c = n[list(LEFT_EYE_CORNERS)].mean(axis=0)
    ex = (left_c - right_c) / max(float(np.linalg.norm(left_c - right_c)), 1e-9)
    up = np.array([ex[1], -ex[0]])  # image y grows downwards
    origin = 0.5 * (right_c + left_c)
    raw = _raw_measures(al, origin, ex, up, iod)
    at_neutral = _raw_measures(n[None], origin, ex, up, iod)
    out = {k: raw[k] - at_neutral[k][0] for k in raw}
    out["brow_height"] = 0.5 * (out["left_brow_height"] + out["right_brow_height"])
    out["brow_obliqueness"] = out["inner_brow_height"] - out["outer_brow_height"]
    return {k: out[k] for k in MEASURES}


def _raw_measures(al: np.ndarray, origin: np.ndarray, ex: np.ndarray, up: np.ndarray,
                  iod: float) -> dict[str, np.ndarray]:
    """Measures of aligned shapes (F, 68, 2) in the neutral face's axes, before subtracting the neutral's."""
    q = al - origin
    u = (q @ ex) / iod  # across the face, towards the subject's left
    v = (q @ up) / iod  # up the face

    def mv(idx: Sequence[int]) -> np.ndarray:
        return v[:, list(idx)].mean(axis=1)

    def gap(pairs: Sequence[tuple[int, int]]) -> np.ndarray:
        a, b = [i for i, _ in pairs], [j for _, j in pairs]
        return np.hypot(u[:, a] - u[:, b], v[:, a] - v[:, b]).mean(axis=1)

    eye_line = mv(RIGHT_EYE_CORNERS + LEFT_EYE_CORNERS)
    return {
        "left_brow_height": mv(LEFT_BROW) - mv(LEFT_EYE_CORNERS),
        "right_brow_height": mv(RIGHT_BROW) - mv(RIGHT_EYE_CORNERS),
        "inner_brow_height": mv(INNER_BROW) - eye_line,
        "outer_brow_height": mv(OUTER_BROW) - eye_line,
        "brow_distance": u[:, 22] - u[:, 21],
        "mouth_corner_spread": np.hypot(u[:, 54] - u[:, 48], v[:, 54] - v[:, 48]),
        "mouth_corner_height": mv((48, 54)) - mv((51, 57, 62, 66)),
        "mouth_open": v[:, 62] - v[:, 66],
        "nose_lip_distance": v[:, 33] - v[:, [50, 51, 52]].max(axis=1),
        "nostril_height": mv((31, 35)) - eye_line,
        "mouth_corner_asymmetry": v[:, 54] - v[:, 48],
        "mouth_corner_lift": mv((48, 54)) - v[:, 33],
        "inner_lip_gap": gap(INNER_LIPS),
        "left_eye_opening": gap(LEFT_LIDS),
        "right_eye_opening": gap(RIGHT_LIDS),
    }


__all__ = ["EYE_OPEN_FRACTION", "LEFT_EYE", "MEASURES", "REST_MEASURES", "RIGHT_EYE", "RIGID_POINTS", "check_points",
           "eye_aspect_ratio", "eye_openings", "geometric_measures", "median_shape_frame", "mouth_gap",
           "neutral_problems", "pick_neutral_frame", "similarity_align"]
