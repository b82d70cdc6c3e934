"""Hand segments of the shared real clips, and labels made three ways from them: by hand, by ``facemap label``'s
proposals (§2), and by naming each segment's window as a user naming a clip would (what ``facemap build --labels
NAME`` finds: ``annotate.training_labels.build_labels``, the apex and neutral by appearance); with the frame-level
agreement of proposed or named labels with the hand labels. Used by scripts/evaluate_people.py;
docs/notes/people.md describes the measures, scripts/hand_labels/README.md the segments.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from facemap_core.actions import DEFAULT_ACTIONS, DEFAULT_SET, EXPRESSIONS
from facemap_core.annotate.labelling import propose_labels
from facemap_core.annotate.rules import DEFAULT, Thresholds
from facemap_core.annotate.training_labels import LabelSource, build_labels, named_actions
from facemap_core.errors import FaceMapError
from facemap_core.io.landmark_formats import write_landmarks
from facemap_core.io.landmark_set import LandmarkSet
from facemap_core.model.build import load_training_takes

HAND = Path(__file__).resolve().parent / "hand_labels"
CORE = Path(__file__).resolve().parents[1] / "facemap_core"
Labels = dict[str, list[tuple[int, int]]]

#: A named window reaches this many seconds beyond its segment on each side (a user's recording of one prompt
#: starts before the face moves and ends after it has relaxed).
WINDOW_MARGIN_S = 0.5
#: A hand segment counts as found when a method labels its action on at least this share of its apex frames.
HIT_SHARE = 0.5


@dataclass(frozen=True)
class Segment:
    """One hand-labelled stretch: its frames (onset to offset), the FaceMap actions it shows and their apex frames,
    the names a user would record it under (``say``), whether it is scored."""

    frames: tuple[int, int]
    name: str
    actions: tuple[str, ...]
    apex: dict[str, tuple[int, int]] = field(default_factory=dict)
    say: tuple[str, ...] = ()
    performance: int | None = None
    sure: bool = True
    unscored: str | None = None
    not_actions: tuple[str, ...] = ()  # actions the segment is known not to show (a look down is no blink)

    @property
    def scored(self) -> bool:
        return self.sure and not self.unscored and bool(self.actions)

    @property
    def is_neutral(self) -> bool:
        return self.actions == ("neutral",)

    def apex_of(self, action: str) -> tuple[int, int]:
        return self.apex.get(action, self.frames)

    def label(self) -> str:
        a, b = self.frames
        return f"{a}-{b} {self.name}"


@dataclass(frozen=True)
class Clip:
    """A clip's hand segments and where its training part ends (``train_end``: frames before it build the model)."""

    name: str
    fps: float
    frame_count: int
    train_end: int
    segments: tuple[Segment, ...]
    coverage: str
    exhaustive: bool  # every frame is labelled, and a segment lists every action it shows
    absent: tuple[str, ...] = ()  # actions the person never shows in the clip: judged on every frame

    def scored(self, action: str | None = None, lo: int = 0, hi: int | None = None) -> list[Segment]:
        """Scored segments (of ``action``) lying wholly in frames [lo, hi)."""
        hi = self.frame_count if hi is None else hi
        return [s for s in self.segments if s.scored and (action is None or action in s.actions)
                and s.frames[0] >= lo and s.frames[1] < hi]


def load_clip(name: str, folder: Path = HAND) -> Clip:
    """``<folder>/<name>.segments.json`` (format ``facemap-hand-segments``)."""
    path = folder / f"{name}.segments.json"
    d = json.loads(path.read_text(encoding="utf-8"))
    if d.get("format") != "facemap-hand-segments" or d.get("version") != 1:
        raise FaceMapError("not a hand segments file (format facemap-hand-segments, version 1)", path)
    segs = []
    for s in d["segments"]:
        acts = tuple(s["actions"])
        apex = s.get("apex")
        if isinstance(apex, list):
            apex = {a: tuple(apex) for a in acts}
        for a in acts:
            if a != "neutral" and a not in DEFAULT_ACTIONS:
                raise FaceMapError(f"segment {s['frames']}: unknown action {a!r}", path)
        segs.append(Segment(tuple(s["frames"]), s["name"], acts, {k: tuple(v) for k, v in (apex or {}).items()},
                            tuple(s.get("say", ())), s.get("performance"), bool(s.get("sure", True)),
                            s.get("unscored"), tuple(s.get("not", ()))))
    for a in d.get("absent", []):
        if a not in DEFAULT_ACTIONS:
            raise FaceMapError(f"absent: unknown action {a!r}", path)
    return Clip(d["clip"], float(d["fps"]), int(d["frame_count"]), int(d["train_end"]), tuple(segs),
                d.get("coverage", ""), bool(d.get("exhaustive", False)), tuple(d.get("absent", [])))


def merge_ranges(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Sorted inclusive ranges with overlapping or touching ones joined."""
    out: list[list[int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1] + 1:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def mask(ranges: list[tuple[int, int]], n: int) -> np.ndarray:
    m = np.zeros(n, dtype=bool)
    for a, b in ranges:
        m[max(a, 0):min(b, n - 1) + 1] = True
    return m


def runs(m: np.ndarray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(m)
    if not len(idx):
        return []
    cut = np.flatnonzero(np.diff(idx) > 1)
    return [(int(a), int(b)) for a, b in zip(np.r_[idx[0], idx[cut + 1]], np.r_[idx[cut], idx[-1]])]


def restrict(labels: Labels, lo: int, hi: int) -> Labels:
    """``labels`` cut to frames [lo, hi) (ranges left empty dropped)."""
    out: Labels = {}
    for a, rs in labels.items():
        kept = [(max(s, lo), min(e, hi - 1)) for s, e in rs if s < hi and e >= lo]
        if kept:
            out[a] = kept
    return out


def tidy(labels: Labels, n: int) -> Labels:
    """Ranges merged per action; neutral frames that any action also labels are taken out of neutral."""
    out = {a: merge_ranges(rs) for a, rs in labels.items() if rs}
    if "neutral" in out:
        busy = np.zeros(n, dtype=bool)
        for a, rs in out.items():
            if a != "neutral":
                busy |= mask(rs, n)
        out["neutral"] = runs(mask(out["neutral"], n) & ~busy)
    return {a: rs for a, rs in out.items() if rs}


def hand_labels(clip: Clip) -> Labels:
    """The hand labels: each sure, scored segment's actions at their apex frames, neutral segments whole."""
    out: Labels = {}
    for s in clip.segments:
        if s.scored:
            for a in s.actions:
                out.setdefault(a, []).append(s.frames if a == "neutral" else s.apex_of(a))
    return tidy(out, clip.frame_count)


def hand_meta(clip: Clip) -> dict:
    """What a hand labels file says beside its ranges: how it was made, and the segments left out."""
    left_out = [{"frames": list(s.frames), "name": s.name, "why": s.unscored or "unsure"}
                for s in clip.segments if not s.scored and (s.unscored or not s.sure)]
    return {"made_by": "hand, from contact sheets of the video (scripts/hand_labels/README.md)",
            "video": f"{clip.name}.mp4", "segments": f"{clip.name}.segments.json", "coverage": clip.coverage,
            "not_labelled": left_out}


def proposed_labels(points: np.ndarray, lo: int, hi: int, thresholds: Thresholds = DEFAULT,
                    neutral: list[int] | None = None) -> Labels:
    """``facemap label``'s proposals on frames [lo, hi) of the clip's landmarks, in the clip's numbering (with
    other ``thresholds``, or given ``neutral`` frames of [lo, hi)'s pieces, for the rules' search)."""
    prop = propose_labels(points[lo:hi], "ibug68", neutral, thresholds=thresholds)
    return tidy({a: [(s + lo, e + lo) for s, e in rs] for a, rs in prop.labels.items()}, len(points))


def core_digest() -> str:
    """A digest of every facemap_core source, so that labels found by name are cached only for the code that
    found them."""
    h = hashlib.sha1()
    for f in sorted(CORE.rglob("*")):
        if f.suffix in (".py", ".json"):
            h.update(f.read_bytes())
    return h.hexdigest()[:10]


def name_window(video: Path, points: np.ndarray, w0: int, w1: int, names: tuple[str, ...], work: Path
                ) -> dict[str, tuple[Labels, list[str], list[str]]]:
    """Per name: frames ``w0..w1`` of ``video`` (``points``: the clip's landmarks, row i being frame i) as a clip
    named with it, labelled as ``facemap build --video WINDOW --labels NAME`` labels it: the build's loader with its
    defaults, then ``training_labels.build_labels`` of one clip whose frame f is the clip's frame ``w0 + f``.
    Returns (labels in the clip's numbering, the build's notes, its warnings); ``names`` are names the build takes
    (``training_labels.named_actions``)."""
    work.mkdir(parents=True, exist_ok=True)
    lm = work / f"window-{w0}-{w1}.landmarks.csv"
    write_landmarks(lm, LandmarkSet(np.arange(w0, w1 + 1), points[w0:w1 + 1]))
    data = replace(load_training_takes([(video, lm)], skip_missing=True), takes=[(str(video), w0)])
    out = {}
    for name in names:
        acts = named_actions(name, DEFAULT_SET)
        assert acts is not None, f"{name}: no name the build takes"
        src = LabelSource("name", name=name, actions=acts, points=points[w0:w1 + 1])
        found = build_labels(data, [src], DEFAULT_SET)
        out[name] = (found.labels or {}, found.clips[0].notes, found.clips[0].warnings)
    return out


def named_labels(points: np.ndarray, clip: Clip, lo: int, hi: int, video: Path, work: Path
                 ) -> tuple[Labels, list[dict]]:
    """Labels from naming each scored segment's window (the segment +- ``WINDOW_MARGIN_S``, inside [lo, hi)) with
    each of its ``say`` names (an expression as such), as ``facemap build --labels NAME`` labels a clip of the
    window (``name_window``; cached in ``work`` by window, name and ``core_digest``). Returns the labels and one
    event per (segment, name): ``{"segment", "name", "window", "result"}`` (``ok``, ``warning`` or ``refused:
    ...``), with the build's ``notes`` and ``warnings``."""
    margin = int(round(WINDOW_MARGIN_S * clip.fps))
    digest = core_digest()
    out: Labels = {}
    events = []
    for s in clip.scored(lo=lo, hi=hi):
        if not s.say:
            continue
        w0, w1 = max(s.frames[0] - margin, lo), min(s.frames[1] + margin, hi - 1)
        cached = {n: work / f"{w0}-{w1}-{n}-{digest}.json" for n in s.say}
        got: dict[str, dict] = {n: json.loads(f.read_text()) for n, f in cached.items() if f.exists()}
        todo = tuple(n for n in s.say if n not in got)
        got.update({n: {"refused": f"{n}: not a labels file, an action, an expression or 'neutral'"} for n in todo
                    if named_actions(n, DEFAULT_SET) is None})  # as facemap build refuses it
        todo = tuple(n for n in todo if n not in got)
        if todo:
            try:
                found = name_window(video, points, w0, w1, todo, work)
            except FaceMapError as e:
                found = {}
                got.update({n: {"refused": str(e)} for n in todo})
            for n, (labels, notes, warns) in found.items():
                got[n] = {"labels": {a: [list(r) for r in rs] for a, rs in labels.items()}, "notes": notes,
                          "warnings": warns}
                tmp = cached[n].with_suffix(".tmp")
                tmp.write_text(json.dumps(got[n]))
                tmp.replace(cached[n])
        for n in s.say:
            g = got[n]
            ev = {"segment": s.label(), "name": n, "window": [w0, w1], "notes": g.get("notes", []),
                  "warnings": g.get("warnings", [])}
            ev["result"] = f"refused: {g['refused']}" if "refused" in g else "warning" if ev["warnings"] else "ok"
            for a, rs in g.get("labels", {}).items():
                out.setdefault(a, []).extend((int(x), int(y)) for x, y in rs)
            events.append(ev)
    return tidy(out, len(points)), events


def said(s: Segment) -> tuple[str, ...]:
    """The segment's actions a user names when naming its window (an expression name stands for its actions)."""
    names = set(s.say) | {a for x in s.say for a in EXPRESSIONS.get(x, ())}
    return tuple(a for a in s.actions if a in names)


def agreement(labels: Labels, clip: Clip, named_only: bool = False) -> dict:
    """How ``labels`` (over the whole clip) agree with the hand segments, per action and per segment.

    Per action: recall = share of the hand apex frames that ``labels`` gives the action; precision = share of the
    frames it gives the action, among the frames the hand labels judge for it, that lie inside a hand segment of
    that action (onset to offset). Judged: in a clip labelled exhaustively, every frame of a sure segment; for an
    action the clip's ``absent`` lists, every frame; else the neutral segments' and the action's own; never an
    unscored segment's or an unsure one's of that action, but always a segment's that is known ``not`` to show it
    (a look down is no blink).
    Per segment: the share of each of its actions' apex frames labelled with it (found at ``HIT_SHARE``), and the
    other actions labelled on half or more of its apex (actions of segments overlapping it excepted).
    ``named_only``: recall and segments only over the actions a user names (``said``), for labels made by naming
    windows."""
    n = clip.frame_count
    sure = mask([s.frames for s in clip.segments if s.scored], n)
    unscored = mask([s.frames for s in clip.segments if s.unscored], n)
    neutral = mask([s.frames for s in clip.scored("neutral")], n)

    def wanted(s: Segment) -> tuple[str, ...]:
        return s.actions if s.is_neutral or not named_only else said(s)

    acts = sorted({a for s in clip.segments if s.scored for a in s.actions} | {a for a in labels if labels[a]},
                  key=lambda a: (a != "neutral", DEFAULT_ACTIONS.index(a) if a in DEFAULT_ACTIONS else 99))
    per_action = {}
    for a in acts:
        mine = mask(labels.get(a, []), n)
        inside = mask([s.frames for s in clip.scored(a)], n)
        apex = mask([s.frames if a == "neutral" else s.apex_of(a) for s in clip.scored(a) if a in wanted(s)], n)
        unsure = mask([s.frames for s in clip.segments if not s.sure and a in s.actions], n)
        everywhere = clip.exhaustive or a in clip.absent
        judged = mine & (sure if clip.exhaustive else np.ones(n, bool) if everywhere else neutral | inside)
        judged &= ~unscored & ~unsure
        judged |= mine & mask([s.frames for s in clip.segments if a in s.not_actions], n)
        per_action[a] = {"hand_frames": int(apex.sum()), "labelled_frames": int(judged.sum()),
                         "recall": float((mine & apex).sum() / apex.sum()) if apex.any() else float("nan"),
                         "precision": float((judged & inside).sum() / judged.sum()) if judged.any() else float("nan")}
    segments = []
    for s in clip.scored():
        if s.is_neutral or not wanted(s):
            continue
        ap = {a: mask([s.apex_of(a)], n) for a in wanted(s)}
        span = np.logical_or.reduce(list(ap.values()))
        share = {a: float((mask(labels.get(a, []), n) & m).sum() / m.sum()) for a, m in ap.items()}
        near = {a for t in clip.segments if t.scored and t.frames[0] <= s.frames[1] and s.frames[0] <= t.frames[1]
                for a in t.actions}
        other = {a: float((mask(rs, n) & span).sum() / span.sum()) for a, rs in labels.items()
                 if a not in near and a != "neutral"}
        segments.append({"segment": s.label(), "test": s.frames[0] >= clip.train_end, "share": share,
                         "found": all(v >= HIT_SHARE for v in share.values()),
                         "other": {a: v for a, v in other.items() if v >= HIT_SHARE}})
    return {"actions": per_action, "segments": segments}
