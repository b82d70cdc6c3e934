#!/usr/bin/env python
"""Cross-talk between regions on the shared real clips, with and without the read-out's region gate (§3.2).

Usage: .venv/bin/python scripts/evaluate_crosstalk.py [--clips posed_man,person_c_take1] [--workdir DIR]
                                                      [--gates 0.25,0.5,1] [--slacks 0.05,0.3] [--json FILE]

Per clip of ../shared/data (each a different person; hand labels and the training part in
scripts/hand_labels/<clip>.segments.json): an action-specific model of the training part with the hand labels,
tracked over the whole clip from detection (``fit_video``); and person C's walkthrough model (proposed labels of
person_c_take1's first half, every 2nd frame, as tests/conftest.py's person_c_model), tracked over the second half.
The tracks' c are cached in --workdir, so each read-out is recomputed from them (``action_values``, the tracked
metric) without tracking again. For each gate (``model.region_gate``: 0 is off) on the test part: r of smile
against mouth-corner spread and of the surprised forehead against brow height (where the test part has a hand
segment of the action), and the cross-talk
(``people_measures.crosstalk``: the 95th percentile of an action where its region is at rest and another region
is active, and its median where its region is active). The gate is chosen leave-one-person-out: for each clip,
the gate with the smallest mean worst cross-talk on the other clips, without any one's mean r dropping by more than
``R_LOSS``; its figures on the held-out clip are printed.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from people_labels import hand_labels, load_clip, proposed_labels, restrict  # noqa: E402
from people_measures import GROUPS, correlations, crosstalk, geometry  # noqa: E402

from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.labels import write_labels  # noqa: E402
from facemap_core.io.landmark_formats import write_landmarks  # noqa: E402
from facemap_core.io.landmark_set import LandmarkSet  # noqa: E402
from facemap_core.model import region_gate  # noqa: E402
from facemap_core.model.action_modes import action_values  # noqa: E402
from facemap_core.model.build import load_training_data, read_any_landmarks  # noqa: E402
from facemap_core.model.storage import load_model, save_model  # noqa: E402

DATA = REPO.parent / "shared" / "data"
CLIPS = ("posed_man", "posed_woman", "person_c_take1", "grimaces_woman", "sad_to_happy_woman", "talking_face")
#: Person C's walkthrough: the first half of person_c_take1 builds the model (proposed labels, every 2nd frame).
PERSON_C_HALF = 382
#: A gate may cost no other clip more than this in its mean r (smile and brow).
R_LOSS = 0.02
#: Cross-talk cells count when they have at least this many frames.
MIN_FRAMES = 20


def tracked(case: str, work: Path, max_train: int) -> dict:
    """The case's model and its track's c, landmarks and lost flags (cached in ``work``)."""
    clip = load_clip("person_c_take1" if case == "person_c_walkthrough" else case)
    frames, points = read_any_landmarks(DATA / f"{clip.name}.landmarks68.csv")
    if case == "person_c_walkthrough":
        end, labels, every = PERSON_C_HALF, proposed_labels(points, 0, PERSON_C_HALF), 2
    else:
        end, labels = clip.train_end, restrict(hand_labels(clip), 0, clip.train_end)
        every = max(1, math.ceil(end / max_train))
    key = hashlib.sha1(json.dumps([case, sorted(labels.items()), end, every]).encode()).hexdigest()[:10]
    part = work / f"{case}-{key}"
    if not (part / "track.npz").exists():
        part.mkdir(parents=True, exist_ok=True)
        write_landmarks(part / "train.csv", LandmarkSet(frames[:end], points[:end]))
        write_labels(part / "labels.json", labels)
        video = DATA / f"{clip.name}.mp4"
        model = build_tracked_model(load_training_data(video, part / "train.csv", "ibug68", every=every,
                                                       skip_missing=True), labels=labels)
        save_model(part / "model.npz", model)
        tr = fit_video(model, str(video), threads=1)
        np.savez(part / "track.npz", c=tr.params, landmarks=tr.landmarks, lost=tr.lost, frames=tr.frames)
    z = np.load(part / "track.npz", allow_pickle=False)
    return {"clip": clip, "points": points, "test_from": end, "model": load_model(part / "model.npz"),
            "c": z["c"], "landmarks": z["landmarks"], "lost": z["lost"].astype(bool)}


def read(case: dict, setting: tuple[float, float]) -> dict:
    """The track's action values with the gate and slack of ``setting`` (a ``people_measures`` track)."""
    model = case["model"]
    region_gate.GATE_SLACK = setting[1]
    values = action_values(model, case["c"], tracked=True, points=case["landmarks"], gate=setting[0])
    return {"values": values, "lost": case["lost"], "names": list(model.action_names)}


def figures(case: dict, setting: tuple[float, float], scope_all: bool = False) -> dict:
    """r on the test part and cross-talk (on the test part, or every tracked frame) for one gate and slack."""
    clip, n = case["clip"], len(case["c"])
    tr = read(case, setting)
    geo = case.setdefault("geometry", geometry(case["points"], clip))
    scope = np.ones(n, dtype=bool) if scope_all else np.arange(n) >= case["test_from"]
    r = {a: v for a, v in correlations(tr, geo, case["test_from"], n).items()
         if clip.scored(a, lo=case["test_from"])}  # r where the test part shows the action (not of noise)
    xt = crosstalk(tr, geo, clip, scope)
    cells = [(v[0], a, k[5:]) for a, row in xt.items() for k, v in row.items()
             if k.startswith("rest_") and k != "rest_any" and v[1] >= MIN_FRAMES and np.isfinite(v[0])]
    worst = max(cells, default=(float("nan"), "-", "-"))
    return {"r": r, "crosstalk": xt, "worst": worst, "smile_c": smile_on_lowered_brows(case, tr, geo)}


def smile_on_lowered_brows(case: dict, tr: dict, geo: dict) -> tuple[float, int]:
    """The smile's largest value on test frames where the brows lower and the mouth is below its median width."""
    if "smile" not in tr["names"]:
        return float("nan"), 0
    m = geo["measures"]
    n = len(tr["values"])
    brows = 0.5 * (m["left_brow_height"] + m["right_brow_height"])
    spread = m["mouth_corner_spread"]
    with np.errstate(invalid="ignore"):
        sel = (np.arange(n) >= case["test_from"]) & (brows < -0.02) & (spread < np.nanmedian(spread))
    v = tr["values"][:, tr["names"].index("smile")].copy()
    v[tr["lost"]] = np.nan
    sel &= np.isfinite(v)
    return (float(np.max(v[sel])) if sel.any() else float("nan")), int(sel.sum())


def mean_r(f: dict) -> float:
    vals = [f["r"][a] for a in ("smile", "surprised_forehead") if np.isfinite(f["r"].get(a, float("nan")))]
    return float(np.mean(vals)) if vals else float("nan")


def choose(res: dict, held: str, gates: list[tuple[float, float]]) -> tuple[float, float]:
    """The setting with the smallest mean worst cross-talk on the clips other than ``held``, within ``R_LOSS`` of r
    (the first setting is no gate)."""
    others = [c for c in res if c != held]

    def score(g: tuple[float, float]) -> tuple[float, float]:
        xt = [res[c][g]["worst"][0] for c in others if np.isfinite(res[c][g]["worst"][0])]
        r = [mean_r(res[c][g]) - mean_r(res[c][gates[0]]) for c in others if np.isfinite(mean_r(res[c][g]))]
        return (float(np.mean(xt)) if xt else 0.0), (float(np.min(r)) if r else 0.0)

    ok = [g for g in gates if score(g)[1] >= -R_LOSS] or [gates[0]]
    return min(ok, key=lambda g: score(g)[0])


def fmt(x: float, spec: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0].replace("\n", " "))
    ap.add_argument("--clips", default=",".join((*CLIPS, "person_c_walkthrough")))
    ap.add_argument("--workdir", default="/tmp/facemap_crosstalk", help="cache of the models and tracks' c")
    ap.add_argument("--gates", default="0.25,0.5,1", help="comma-separated gates (no gate is always measured)")
    ap.add_argument("--slacks", default="0.05,0.15,0.3", help="comma-separated slacks (``GATE_SLACK``)")
    ap.add_argument("--max-train-frames", type=int, default=400)
    ap.add_argument("--crosstalk", choices=("test", "all"), default="test", help="frames the cross-talk is "
                    "measured on: the test part (held out) or every tracked frame")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    warnings.filterwarnings("ignore", "Mean of empty slice")
    gates = [(0.0, 0.0)] + [(float(g), float(s)) for g in args.gates.split(",") for s in args.slacks.split(",")]
    work = Path(args.workdir)
    cases = {c: tracked(c, work, args.max_train_frames) for c in args.clips.split(",")}
    res = {c: {g: figures(case, g, args.crosstalk == "all") for g in gates} for c, case in cases.items()}
    print("scripts/evaluate_crosstalk.py " + " ".join(sys.argv[1:]))
    print("per clip and gate (test part): r smile~spread, r surprised~brow, worst cross-talk (p95 where its region "
          f"rests and another is active, {MIN_FRAMES}+ frames), smile max where brows lower and mouth narrow")
    for c in res:
        for g in gates:
            f = res[c][g]
            w = f["worst"]
            print(f"  {c:<21} gate/slack {g[0]:g}/{g[1]:g}  smile r {fmt(f['r'].get('smile', float('nan'))):>5}  brow r "
                  f"{fmt(f['r'].get('surprised_forehead', float('nan'))):>5}  worst {fmt(w[0]):>5} {w[1]} "
                  f"({w[2]} active)  smile|brows low {fmt(f['smile_c'][0])} ({f['smile_c'][1]})")
    print("cross-talk per action (gate off -> gate chosen leaving the clip out): p95 rest&" + "/".join(GROUPS)
          + ", median active")
    out = {}
    for c in res:
        g = choose(res, c, gates)
        out[c] = {"gate": g, "off": res[c][gates[0]], "on": res[c][g]}
        print(f"  {c} (gate/slack {g[0]:g}/{g[1]:g} from the other clips)")
        for a, row in res[c][g]["crosstalk"].items():
            before = res[c][gates[0]]["crosstalk"][a]
            cells = "  ".join(f"{k[5:]} {fmt(before[k][0])}->{fmt(row[k][0])} ({row[k][1]})" for k in row
                              if k.startswith("rest_") and k != "rest_any")
            print(f"    {a:<20} {cells}  active {fmt(before['active'][0])}->{fmt(row['active'][0])}")
    print("held-out summary: clip, gate and slack chosen on the others, smile r, brow r, worst cross-talk (off -> on)")
    for c, o in out.items():
        a, b = o["off"], o["on"]
        print(f"  {c:<21} gate/slack {o['gate'][0]:g}/{o['gate'][1]:g}  smile r {fmt(a['r'].get('smile', float('nan')))} -> "
              f"{fmt(b['r'].get('smile', float('nan')))}  brow r {fmt(a['r'].get('surprised_forehead', float('nan')))}"
              f" -> {fmt(b['r'].get('surprised_forehead', float('nan')))}  worst {fmt(a['worst'][0])} "
              f"{a['worst'][1]} -> {fmt(b['worst'][0])} {b['worst'][1]}  smile|brows low "
              f"{fmt(a['smile_c'][0])} -> {fmt(b['smile_c'][0])}")
    if args.json:
        Path(args.json).write_text(json.dumps({c: {f"{g[0]:g}/{g[1]:g}": res[c][g] for g in gates} for c in res},
                                              default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
