#!/usr/bin/env python
"""New people: each real clip of ../shared/data is a held-out person; labels three ways, and a model of the clip's
first part fitted to the rest (§2, §3.2).

Usage: .venv/bin/python scripts/evaluate_people.py [--clips posed_man,person_c_take1] [--methods hand,proposed,named]
                                                   [--workdir DIR] [--json FILE] [--max-train-frames 600]
                                                   [--crosstalk test|all] [--no-fit] [--show-labels] [--lopo]

Per clip (hand segments and its split in scripts/hand_labels/<clip>.segments.json):
  1. labels three ways over the whole clip: by hand; ``facemap label``'s proposals (``propose_labels``); and
     "named", each hand segment's window named as a user would, labelled as ``facemap build --labels NAME``
     labels a clip (``training_labels.build_labels``: apex and neutral by the region's appearance; warnings
     listed);
     the proposals' and named labels' recall and precision per action against the hand labels, and which hand
     segments each found;
  2. per method, an action-specific model of the training part (``build_tracked_model``, every n-th frame so at
     most --max-train-frames), tracked over the whole clip from detection alone (``fit_video``, no landmarks); on
     the test part: each scored segment's rise per action (does an expected action rise most, and by how much),
     r of smile, brows and jaw against the reference landmarks' geometry, and the cross-talk between regions.
Tracks are cached in --workdir per clip, method, training labels, frames and facemap_core's source; named labels
per clip, window, name and facemap_core's source.
docs/notes/people.md says what each figure means.

With --lopo, the label proposals chosen across people: each candidate of the rules' thresholds
(``people_rules.GRID``) is scored per person against the hand labels, and each person's figure is that of the
thresholds chosen on the other five (leave-one-person-out), beside the start's and the defaults'; then (unless
--no-fit) each held-out person's model, built from its training part's proposals with those thresholds, and on its
test part the right action rising most over each posed segment. The scores are cached in --workdir
(docs/notes/people.md, "Choosing the rules across people").
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import time
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from people_labels import (  # noqa: E402
    Clip,
    Labels,
    agreement,
    hand_labels,
    load_clip,
    named_labels,
    proposed_labels,
    restrict,
)
from people_measures import GROUPS, correlations, crosstalk, geometry, rises  # noqa: E402

from facemap_core.errors import FaceMapError  # noqa: E402
from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.labels import write_labels  # noqa: E402
from facemap_core.io.landmark_formats import write_landmarks  # noqa: E402
from facemap_core.io.landmark_set import LandmarkSet  # noqa: E402
from facemap_core.model.build import load_training_data, read_any_landmarks  # noqa: E402

DATA = REPO.parent / "shared" / "data"
CLIPS = ("posed_woman", "posed_man", "grimaces_woman", "sad_to_happy_woman", "person_c_take1", "talking_face")
METHODS = ("hand", "proposed", "named")


def source_hash() -> str:
    """A digest of the sources a model is built and tracked with (facemap_core but its label proposals and
    command line, which nothing in the build or the fit imports: the labels are in each track's key), so a
    cached track is reused only on the code that made it."""
    h = hashlib.sha1()
    for p in sorted((REPO / "facemap_core").rglob("*")):
        rel = p.relative_to(REPO / "facemap_core").parts
        if p.suffix in (".py", ".json") and rel[0] not in ("annotate", "cli"):
            h.update(p.read_bytes())
    return h.hexdigest()[:10]


def fmt(x: float, spec: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def short(labels: Labels) -> str:
    return ", ".join(f"{a} {sum(e - s + 1 for s, e in r)}" for a, r in labels.items() if a != "neutral") or "none"


def model_track(clip: Clip, method: str, labels: Labels, frames: np.ndarray, points: np.ndarray, every: int,
                work: Path, code: str) -> dict:
    """The model of the training part with ``labels``, tracked over the whole clip (cached)."""
    key = hashlib.sha1(json.dumps([clip.name, method, sorted(labels.items()), clip.train_end, every, code])
                       .encode()).hexdigest()[:12]
    part = work / clip.name / f"{method}-{key}"
    cached = part / "track.npz"
    if cached.exists():
        z = np.load(cached, allow_pickle=False)
        info = json.loads((part / "info.json").read_text())
        return {"values": z["values"], "lost": z["lost"], "names": [str(x) for x in z["names"]], **info}
    part.mkdir(parents=True, exist_ok=True)
    end = clip.train_end
    write_landmarks(part / "train.csv", LandmarkSet(frames[:end], points[:end]))
    write_labels(part / "labels.json", labels)
    video = DATA / f"{clip.name}.mp4"
    t0 = time.perf_counter()
    model = build_tracked_model(load_training_data(video, part / "train.csv", "ibug68", every=every,
                                                   skip_missing=True), labels=labels)
    t1 = time.perf_counter()
    track = fit_video(model, str(video))
    info = {"build_s": round(t1 - t0, 1), "fit_s": round(time.perf_counter() - t1, 1), "every": every}
    names = list(model.action_names)
    np.savez(cached, values=track.values, lost=track.lost, names=np.array(names))
    (part / "info.json").write_text(json.dumps(info))
    return {"values": track.values, "lost": track.lost, "names": names, **info}


def label_methods(clip: Clip, points: np.ndarray, methods: list[str], lo: int, hi: int, work: Path) -> dict:
    """Each method's labels over frames [lo, hi), and the named method's events (cached in ``work``)."""
    out: dict = {}
    if "hand" in methods:
        out["hand"] = restrict(hand_labels(clip), lo, hi)
    if "proposed" in methods:
        out["proposed"] = proposed_labels(points, lo, hi)
    if "named" in methods:
        out["named"], out["named_events"] = named_labels(points, clip, lo, hi, DATA / f"{clip.name}.mp4",
                                                         work / clip.name / "named")
    return out


def print_agreement(clip: Clip, full: dict, methods: list[str]) -> dict:
    others = [m for m in methods if m != "hand"]
    res = {m: agreement(full[m], clip, named_only=m == "named") for m in others}
    if not res:
        return res
    print("labels over the whole clip against the hand labels: recall / precision (frames)")
    acts = list(dict.fromkeys(a for m in others for a in res[m]["actions"]))
    print(f"  {'action':<20} {'hand':>5}  " + "  ".join(f"{m:>22}" for m in others))
    for a in acts:
        hand_n = next((res[m]["actions"][a]["hand_frames"] for m in others if a in res[m]["actions"]), 0)
        cells = []
        for m in others:
            r = res[m]["actions"].get(a)
            cells.append(f"{fmt(r['recall']):>5} / {fmt(r['precision']):>5} ({r['labelled_frames']:>4})" if r else "")
        print(f"  {a:<20} {hand_n:>5}  " + "  ".join(f"{c:>22}" for c in cells))
    print("hand segments found (share of each action's apex frames labelled with it; other actions on half or more)")
    for seg in res[others[0]]["segments"] if "proposed" in others else res["named"]["segments"]:
        cells = []
        for m in others:
            s = next((x for x in res[m]["segments"] if x["segment"] == seg["segment"]), None)
            if s is None:
                cells.append(f"{m}: not named")
                continue
            got = " ".join(f"{a} {v:.2f}" for a, v in s["share"].items())
            oth = (" +" + ",".join(f"{a} {v:.2f}" for a, v in s["other"].items())) if s["other"] else ""
            cells.append(f"{m}: {'yes' if s['found'] else 'NO '} {got}{oth}")
        print(f"  {'T' if seg['test'] else ' '} {seg['segment'][:46]:<46} " + " | ".join(cells))
    if "named" in methods:
        ev = full["named_events"]
        refused = [e for e in ev if e["result"].startswith("refused")]
        warned = [e for e in ev if e["result"] == "warning"]
        print(f"named windows: {len(ev)} labelled as facemap build --labels NAME does, {len(warned)} with a warning, "
              f"{len(refused)} refused")
        for e in ev:
            for line in e["warnings"] + ([e["result"]] if e in refused else []):
                print(f"  {e['segment'][:40]:<40} --labels {e['name']:<20} {line[:140]}")
    return res


def print_model(clip: Clip, method: str, tr: dict, geo: dict, scope: np.ndarray) -> dict:
    n = len(tr["values"])
    test = slice(clip.train_end, n)
    r = correlations(tr, geo, clip.train_end, n)
    rows, how = rises(tr, clip)
    xt = crosstalk(tr, geo, clip, scope)
    lost = int(tr["lost"][test].sum())
    print(f"  {method:<9} lost {lost:>4}/{n - clip.train_end:<5} r: " + "  ".join(
        f"{a}~{m} {fmt(r.get(a, float('nan')))}" for a, m in (("smile", "spread"), ("surprised_forehead", "brow"),
                                                              ("annoyed_forehead", "-brow_distance"),
                                                              ("jaw_open", "lip_gap")))
          + f"   (build {tr['build_s']} s, fit {tr['fit_s']} s, every {tr['every']})")
    for row in rows:
        if row["result"] in ("lost", "not in model"):
            print(f"      {row['segment'][:52]:<52} {'/'.join(row['expected']):<28} {row['result']}")
            continue
        top = ", ".join(f"{a} {v:+.2f}" for a, v in sorted(row["rises"].items(), key=lambda kv: -kv[1])[:3])
        print(f"      {row['segment'][:52]:<52} {'/'.join(row['expected']):<28} {row['result']:<3} "
              f"margin {row['margin']:+.2f}  [{top}]")
    return {"lost": lost, "r": r, "rises": rows, "baseline": how, "crosstalk": xt,
            "build_s": tr["build_s"], "fit_s": tr["fit_s"]}


def print_crosstalk(results: dict, methods: list[str]) -> None:
    print("cross-talk: p95 of the action where its region is at rest and <region> is active (frames); "
          "median where its region is active; median on its hand apex")
    head = "  ".join(f"{'rest&' + g:>14}" for g in GROUPS)
    print(f"  {'method':<9} {'action':<19} {'region':<6} {head}  {'rest any':>14}  {'active':>12}  {'apex':>10}")
    for m in methods:
        for a, row in results.get(m, {}).get("crosstalk", {}).items():
            cells = "  ".join(f"{fmt(row[f'rest_{g}'][0]):>6} ({row[f'rest_{g}'][1]:>5})" if f"rest_{g}" in row
                              else f"{'':>14}" for g in GROUPS)
            print(f"  {m:<9} {a:<19} {row['region']:<6} {cells}  {fmt(row['rest_any'][0]):>6} "
                  f"({row['rest_any'][1]:>5})  {fmt(row['active'][0]):>5} ({row['active'][1]:>4})  "
                  f"{fmt(row['apex'][0]):>5} ({row['apex'][1]:>3})")


def print_ranges(full: dict, methods: list[str]) -> None:
    for m in methods:
        print(f"{m} labels:")
        for a, rs in full[m].items():
            print(f"  {a:<19} " + ", ".join(f"{x}-{y}" for x, y in rs))


def evaluate(name: str, methods: list[str], work: Path, max_train: int, scope_all: bool, fit: bool,
             code: str, show: bool = False) -> dict:
    clip = load_clip(name)
    frames, points = read_any_landmarks(DATA / f"{name}.landmarks68.csv")
    n = len(points)
    end = clip.train_end
    print(f"\n== {name}: {n} frames at {clip.fps:g} fps; train 0-{end - 1}, test {end}-{n - 1}; hand labels: "
          f"{clip.coverage}", flush=True)
    full = label_methods(clip, points, methods, 0, n, work)
    if show:
        print_ranges(full, methods)
    out: dict = {"frames": n, "train_end": end, "agreement": print_agreement(clip, full, methods),
                 "named_events": full.get("named_events", []), "models": {}}
    if not fit:
        return out
    geo = geometry(points, clip)
    scope = np.ones(n, dtype=bool) if scope_all else np.arange(n) >= end
    print(f"geometry from reference frame {geo['ref']} ({geo['ref_how']}); at rest / active frames "
          f"({'all' if scope_all else 'test'}): " + ", ".join(
              f"{g} {int((geo['rest'][g] & scope).sum())} / {int((geo['active'][g] & scope).sum())}" for g in GROUPS))
    train = label_methods(clip, points, methods, 0, end, work)
    every = max(1, math.ceil(end / max_train))
    print(f"model of the training part (every {every}), tracked over the whole clip; on the test part: "
          f"lost frames, r, then each test segment's rises")
    for m in methods:
        labels = train[m]
        print(f"  {m:<9} training labels: {short(labels)}", flush=True)
        if not any(v for a, v in labels.items() if a != "neutral"):
            print(f"  {m:<9} no action labelled in the training part: no model")
            continue
        try:
            tr = model_track(clip, m, labels, frames, points, every, work, code)
        except FaceMapError as e:
            print(f"  {m:<9} failed: {e}")
            out["models"][m] = {"error": str(e)}
            continue
        out["models"][m] = {"labels": {a: [list(r) for r in v] for a, v in labels.items()},
                            **print_model(clip, m, tr, geo, scope)}
    if out["models"]:
        print(f"rise baseline: {next(iter(v.get('baseline', '') for v in out['models'].values()))}")
        print_crosstalk(out["models"], methods)
    out["geometry"] = {"ref": geo["ref"], "ref_how": geo["ref_how"],
                       "rest": {g: int((geo["rest"][g] & scope).sum()) for g in GROUPS},
                       "active": {g: int((geo["active"][g] & scope).sum()) for g in GROUPS}}
    return out


def summary(results: dict, methods: list[str]) -> None:
    """One line per held-out person and method: labels found, the right action rising most, r, worst cross-talk."""
    print("\nsummary per held-out person (test part; cross-talk: the largest p95 of an action where its region is "
          "at rest and another is active, over 20 frames or more)")
    print(f"  {'clip':<19} {'method':<9} {'segments found':>14} {'warned':>7} {'largest rise':>13} {'min margin':>10} "
          f"{'smile r':>7} {'brow r':>6}  worst cross-talk")
    for clip, res in results.items():
        for m in methods:
            ag = res["agreement"].get(m, {})
            segs = ag.get("segments", [])
            found = f"{sum(s['found'] for s in segs)}/{len(segs)}" if m != "hand" else "-"
            ev = res["named_events"] if m == "named" else []
            refused = sum(e["result"].startswith("refused") for e in ev)
            warned = f"{sum(e['result'] == 'warning' for e in ev)}" + (f"+{refused}r" if refused else "") if ev else ""
            mod = res["models"].get(m)
            if not mod or "error" in mod:
                print(f"  {clip:<19} {m:<9} {found:>14} {warned:>7} {'no model':>13}")
                continue
            scored = [r for r in mod["rises"] if r["result"] in ("yes", "NO")]
            rise = f"{sum(r['result'] == 'yes' for r in scored)}/{len(scored)}"
            absent = sum(r["result"] == "not in model" for r in mod["rises"])
            rise += f" +{absent} absent" if absent else ""
            margin = min((r["margin"] for r in scored), default=float("nan"))
            worst = max(((v[0], a, k[5:]) for a, row in mod["crosstalk"].items() for k, v in row.items()
                         if k.startswith("rest_") and k != "rest_any" and v[1] >= 20 and np.isfinite(v[0])),
                        default=None)
            xt = f"{worst[1]} {worst[0]:.2f} ({worst[2]} active)" if worst else "-"
            print(f"  {clip:<19} {m:<9} {found:>14} {warned:>7} {rise:>13} {fmt(margin, '+.2f'):>10} "
                  f"{fmt(mod['r'].get('smile', float('nan'))):>7} "
                  f"{fmt(mod['r'].get('surprised_forehead', float('nan'))):>6}  {xt}")


def lopo_models(res: dict, names: list[str], work: Path, max_train: int, code: str) -> dict:
    """Per held-out person: the model of its training part built from the proposals with the thresholds chosen
    on the other people (``people_lopo.run_lopo``'s ``res``), tracked over the clip, and on its test part each
    posed segment's rises (does the right action rise most); then one table of every person's figures."""
    from dataclasses import replace

    from people_rules import START

    out = {}
    print("\nmodels of each held-out person's training part, from the proposals with the thresholds chosen on the "
          "other people; on the test part: lost frames, r, then each test segment's rises")
    for name in names:
        clip = load_clip(name)
        frames, points = read_any_landmarks(DATA / f"{name}.landmarks68.csv")
        labels = proposed_labels(points, 0, clip.train_end, replace(START, **res[name]["chosen"]))
        print(f"== {name}: training labels {short(labels)}", flush=True)
        if not any(v for a, v in labels.items() if a != "neutral"):
            out[name] = {"error": "no action labelled in the training part"}
            continue
        tr = model_track(clip, "proposed", labels, frames, points, max(1, math.ceil(clip.train_end / max_train)),
                         work, code)
        scope = np.arange(len(points)) >= clip.train_end
        out[name] = print_model(clip, "held out", tr, geometry(points, clip), scope)
    print("\nleave-one-person-out, per held-out person: the proposals' score against the hand labels (start's -> "
          "held out), hand segments found over the clip, and with the held-out model on the test part: the right "
          "action rising most over each posed segment, the smallest margin, smile and brow r")
    print(f"  {'person':<19} {'score':>13} {'segments':>8} {'right action':>12} {'min margin':>10} {'smile r':>7} "
          f"{'brow r':>6}")
    for name in names:
        r, mod = res[name], out[name]
        found = f"{r['found']}/{r['segments']}"
        if "error" in mod:
            print(f"  {name:<19} {r['start']:.3f} -> {r['held_out']:.3f} {found:>8} {mod['error']}")
            continue
        scored = [x for x in mod["rises"] if x["result"] in ("yes", "NO")]
        absent = sum(x["result"] == "not in model" for x in mod["rises"])
        right = f"{sum(x['result'] == 'yes' for x in scored)}/{len(scored)}" + (f" +{absent}" if absent else "")
        margin = min((x["margin"] for x in scored), default=float("nan"))
        print(f"  {name:<19} {r['start']:.3f} -> {r['held_out']:.3f} {found:>8} {right:>12} {fmt(margin, '+.2f'):>10} "
              f"{fmt(mod['r'].get('smile', float('nan'))):>7} {fmt(mod['r'].get('surprised_forehead', float('nan'))):>6}")
    print("  (right action: segments where an expected action rose most / scored; +N: segments whose actions the "
          "model lacks)")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    ap.add_argument("--clips", default=",".join(CLIPS), help="comma-separated clip stems (default: all six)")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated: hand, proposed, named")
    ap.add_argument("--workdir", default=str(Path("/tmp") / "facemap_people"), help="cache of builds and tracks")
    ap.add_argument("--json", default=None, help="also write every figure to this JSON file")
    ap.add_argument("--max-train-frames", type=int, default=600, help="build from every n-th training frame, "
                    "n chosen so that at most this many are used")
    ap.add_argument("--crosstalk", choices=("test", "all"), default="test", help="frames the cross-talk is "
                    "measured on: the test part (held out) or every tracked frame")
    ap.add_argument("--no-fit", action="store_true", help="labels and their agreement only (no models)")
    ap.add_argument("--show-labels", action="store_true", help="print each method's label ranges")
    ap.add_argument("--lopo", action="store_true", help="choose the proposals' thresholds leaving one person out "
                    "at a time, and print each held-out person's figures (with --no-fit, no models)")
    args = ap.parse_args()
    clips, methods = args.clips.split(","), args.methods.split(",")
    for c in clips:
        if c not in CLIPS:
            print(f"evaluate_people.py: error: unknown clip {c!r} (one of {', '.join(CLIPS)})", file=sys.stderr)
            return 2
    for m in methods:
        if m not in METHODS:
            print(f"evaluate_people.py: error: unknown method {m!r} (one of {', '.join(METHODS)})", file=sys.stderr)
            return 2
    warnings.filterwarnings("ignore", "Mean of empty slice")
    if args.lopo:
        from people_lopo import run_lopo

        res = run_lopo(clips, Path(args.workdir))
        if not args.no_fit:
            res["_models"] = lopo_models(res, clips, Path(args.workdir), args.max_train_frames, source_hash())
        if args.json:
            Path(args.json).write_text(json.dumps(res, indent=1, default=float))
        return 0
    code = source_hash()
    print("scripts/evaluate_people.py " + " ".join(sys.argv[1:]) + f"   (facemap_core {code})")
    results = {c: evaluate(c, methods, Path(args.workdir), args.max_train_frames, args.crosstalk == "all",
                           not args.no_fit, code, args.show_labels) for c in clips}
    if len(clips) > 1 and not args.no_fit:
        summary(results, methods)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
