"""What a fitted track is measured by in scripts/evaluate_people.py: each test segment's rise per action (§3.2's
read-out, as scripts/evaluate_posed.py), the actions' r against the reference landmarks' geometry, and the
cross-talk between regions: each action's value where its own region's geometry is at rest and another region
moves, against where its own region is active (docs/notes/people.md).
"""

from __future__ import annotations

import numpy as np
from people_labels import Clip, mask

from facemap_core.actions import ACTION_REGION
from facemap_core.annotate.baseline import smooth_series
from facemap_core.annotate.measures import eye_openings, geometric_measures, pick_neutral_frame

#: Geometry regions, and the region of each action (the paper's R1-R4 and the extended regions, coarsened: the
#: brows' three actions share the forehead's landmarks, the lower face's share the mouth's).
REGION_GROUP = {"forehead": "brows", "left_brow": "brows", "right_brow": "brows", "lower_face": "mouth",
                "mouth": "mouth", "left_eye": "eyes", "right_eye": "eyes"}
GROUPS = ("brows", "mouth", "eyes")
#: Measures (``geometric_measures``, inter-ocular distances from the reference neutral) each region's deviation
#: from rest is the largest absolute value of; the eyes' is each eye's closing as a share of its open level.
REGION_MEASURES = {"brows": ("left_brow_height", "right_brow_height", "brow_distance"),
                   "mouth": ("mouth_corner_spread", "mouth_corner_height", "mouth_corner_lift", "nose_lip_distance",
                             "inner_lip_gap")}
#: A region is at rest where its deviation is at most REST and active where it is at least ACTIVE (inter-ocular
#: distances for the brows and mouth, share of the eye's opening for the eyes), after a 3-frame median: REST above
#: the hand-neutral frames' 90th percentile, ACTIVE below the hand apex frames' median, on most clips
#: (docs/notes/people.md).
REST = {"brows": 0.025, "mouth": 0.03, "eyes": 0.2}
ACTIVE = {"brows": 0.045, "mouth": 0.05, "eyes": 0.35}
#: Pairs (action, measure, sign) whose r over the test part is reported.
PAIRS = (("smile", "mouth_corner_spread", 1.0), ("surprised_forehead", "brow_height", 1.0),
         ("annoyed_forehead", "brow_distance", -1.0), ("jaw_open", "inner_lip_gap", 1.0))


def region_of(action: str) -> str:
    return REGION_GROUP.get(ACTION_REGION.get(action, ""), "other")


def reference_frame(points: np.ndarray, clip: Clip) -> tuple[int, str]:
    """The neutral frame the geometry is measured from: the hand neutral frame nearest (in the rest measures) to
    the median of all hand-neutral frames, sure or not; ``pick_neutral_frame`` where the clip has none."""
    neutral = [s.frames for s in clip.segments if s.is_neutral]
    if not neutral:
        return pick_neutral_frame(points, "ibug68"), "picked by FaceMap (no hand-neutral frame)"
    idx = np.flatnonzero(mask(neutral, len(points)) & np.isfinite(points).all(axis=(1, 2)))
    m = geometric_measures(points, "ibug68", int(idx[0]))
    x = np.stack([m[k][idx] for k in REGION_MEASURES["brows"] + REGION_MEASURES["mouth"]], axis=1)
    best = idx[int(np.argmin(np.abs(x - np.median(x, axis=0)).sum(axis=1)))]
    return int(best), "hand-neutral"


def geometry(points: np.ndarray, clip: Clip) -> dict:
    """Measures from the reference neutral, each region's deviation from rest, and its rest / active masks."""
    ref, how = reference_frame(points, clip)
    m = geometric_measures(points, "ibug68", ref)
    dev = {g: np.max([np.abs(smooth_series(m[k], 3)) for k in ks], axis=0) for g, ks in REGION_MEASURES.items()}
    closing = []
    for eye in eye_openings(points):
        open_level = max(float(eye[ref]), float(np.nanmedian(eye)))
        closing.append(np.abs(smooth_series(1.0 - eye / open_level, 3)))
    dev["eyes"] = np.max(closing, axis=0)
    with np.errstate(invalid="ignore"):
        rest = {g: dev[g] <= REST[g] for g in GROUPS}
        active = {g: dev[g] >= ACTIVE[g] for g in GROUPS}
    return {"measures": m, "ref": ref, "ref_how": how, "dev": dev, "rest": rest, "active": active}


def _values(track: dict, name: str) -> np.ndarray:
    v = track["values"][:, list(track["names"]).index(name)].astype(float).copy()
    v[track["lost"]] = np.nan
    return v


def baseline(track: dict, clip: Clip) -> tuple[np.ndarray, str]:
    """Each action's mean over the hand-neutral frames of the test part (5 or more), else of the whole clip, else
    zero (the model's own neutral)."""
    n = len(track["values"])
    neutral = mask([s.frames for s in clip.scored("neutral")], n)
    for where, m in (("test-part neutral", neutral & (np.arange(n) >= clip.train_end)), ("clip neutral", neutral)):
        ok = m & ~track["lost"]
        if ok.sum() >= 5:
            return np.nanmean(track["values"][ok], axis=0), where
    return np.zeros(track["values"].shape[1]), "zero (no hand-neutral frame)"


def rises(track: dict, clip: Clip) -> tuple[list[dict], str]:
    """Per scored, non-neutral segment of the test part: each model action's rise (mean over the segment's apex
    frames minus the baseline), whether an expected action rises most, and the margin (the best expected rise
    minus the best other; actions of segments overlapping it are neither expected nor other)."""
    base, how = baseline(track, clip)
    names = list(track["names"])
    n = len(track["values"])
    out = []
    for s in clip.scored(lo=clip.train_end):
        if s.is_neutral:
            continue
        m = mask([s.apex_of(a) for a in s.actions], n) & ~track["lost"]
        if not m.any():
            out.append({"segment": s.label(), "expected": list(s.actions), "result": "lost"})
            continue
        rise = np.nanmean(track["values"][m], axis=0) - base
        near = {a for t in clip.segments if t.scored and t.frames[0] <= s.frames[1] and s.frames[0] <= t.frames[1]
                for a in t.actions} - set(s.actions)
        have = {a: float(rise[j]) for j, a in enumerate(names) if np.isfinite(rise[j]) and a not in near}
        mine = {a: v for a, v in have.items() if a in s.actions}
        rest = {a: v for a, v in have.items() if a not in s.actions}
        row = {"segment": s.label(), "expected": list(s.actions), "rises": have}
        if not mine:
            row["result"] = "not in model"
        else:
            best = max(have, key=have.__getitem__)
            row.update(result="yes" if best in mine else "NO", largest=best,
                       margin=max(mine.values()) - (max(rest.values()) if rest else 0.0))
        out.append(row)
    return out, how


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10 or np.std(a[ok]) == 0 or np.std(b[ok]) == 0:
        return float("nan")
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def correlations(track: dict, geo: dict, lo: int, hi: int) -> dict[str, float]:
    """r over the tracked frames of [lo, hi) of each ``PAIRS`` action with its geometric measure."""
    out = {}
    for action, measure, sign in PAIRS:
        if action in track["names"]:
            out[action] = pearson(_values(track, action)[lo:hi], sign * geo["measures"][measure][lo:hi])
    return out


def crosstalk(track: dict, geo: dict, clip: Clip, frames: np.ndarray) -> dict[str, dict]:
    """Per model action (over the ``frames`` mask, tracked frames only): the 95th percentile of its value where its
    region is at rest and another region is active (``rest_<other>``), where its region is at rest at all
    (``rest_any``), its median where its own region is active, and its median on its hand apex frames."""
    n = len(track["values"])
    out = {}
    for a in track["names"]:
        g = region_of(a)
        v = _values(track, a)
        if g not in GROUPS or not np.isfinite(v).any():
            continue
        ok = frames & np.isfinite(v)
        row = {"region": g}
        for other in GROUPS:
            if other != g:
                sel = ok & geo["rest"][g] & geo["active"][other]
                row[f"rest_{other}"] = (float(np.percentile(v[sel], 95)) if sel.sum() >= 5 else float("nan"),
                                        int(sel.sum()))
        sel = ok & geo["rest"][g]
        row["rest_any"] = (float(np.percentile(v[sel], 95)) if sel.sum() >= 5 else float("nan"), int(sel.sum()))
        sel = ok & geo["active"][g]
        row["active"] = (float(np.median(v[sel])) if sel.sum() >= 5 else float("nan"), int(sel.sum()))
        sel = ok & mask([s.apex_of(a) for s in clip.scored(a)], n)
        row["apex"] = (float(np.median(v[sel])) if sel.sum() >= 3 else float("nan"), int(sel.sum()))
        out[a] = row
    return out
