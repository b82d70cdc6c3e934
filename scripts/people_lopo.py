"""``scripts/evaluate_people.py --lopo``: the label proposals' thresholds chosen leaving one person out at a time
(``people_rules.lopo``), and each held-out person's figures with them: the person's score, and recall / precision
per action against the hand labels (docs/notes/people.md, "Choosing the rules across people").
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path

from people_labels import agreement, proposed_labels
from people_rules import GRID, MAX_LOSS, MIN_GAIN, START, Scores, load_people, lopo, source_digest


def _f(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{x:.2f}"


def _actions(ag: dict) -> str:
    """Recall / precision of each action the hand labels show or the labels give on judged frames."""
    cells = []
    for a, r in ag["actions"].items():
        if r["hand_frames"]:
            cells.append(f"{a} {_f(r['recall'])}/{_f(r['precision'])}")
        elif r["labelled_frames"]:
            cells.append(f"{a} false {r['labelled_frames']}")
    return ", ".join(cells)


def run_lopo(names: list[str], work: Path) -> dict:
    t0 = time.perf_counter()
    people = load_people(names)
    scores = Scores(people, work, source_digest())
    res = lopo(scores, names)
    print(f"thresholds searched: {', '.join(GRID)}; a change is taken if it raises the training people's mean "
          f"by {MIN_GAIN} and costs none of them more than {MAX_LOSS} ({len(scores.memo)} candidates scored, "
          f"{time.perf_counter() - t0:.0f} s)")
    print("per held-out person: the score (mean F1 over the actions the hand labels show, a false action "
          "costing up to one) with the start's thresholds, with those chosen on the other people, and with the "
          "defaults (chosen on everyone)")
    print(f"  {'person':<20} {'start':>6} {'held out':>9} {'defaults':>9}  chosen on the others")
    for n in names:
        r = res[n]
        print(f"  {n:<20} {r['start']:>6.3f} {r['held_out']:>9.3f} {r['everyone']:>9.3f}  "
              + ", ".join(f"{k}={v}" for k, v in r["chosen"].items()))
    mean = {k: sum(res[n][k] for n in names) / len(names) for k in ("start", "held_out", "everyone")}
    print(f"  {'mean':<20} {mean['start']:>6.3f} {mean['held_out']:>9.3f} {mean['everyone']:>9.3f}")
    every = res["_everyone"]
    print("chosen on everyone: " + ", ".join(f"{k}={v}" for k, v in every["chosen"].items())
          + f"; rules.DEFAULT is {'that' if every['is_default'] else 'NOT that: ' + json.dumps(every['default'])}")
    print("held-out proposals against the hand labels, recall/precision per action (start -> held out)")
    for n in names:
        p = people[n]
        held = replace(START, **res[n]["chosen"])
        for label, t in (("start", START), ("held out", held)):
            ag = agreement(proposed_labels(p.points, 0, len(p.points), t, p.neutral), p.clip)
            found = sum(s["found"] for s in ag["segments"])
            if label == "held out":
                res[n].update(found=found, segments=len(ag["segments"]))
            print(f"  {n if label == 'start' else '':<20} {label:<8} segments {found}/{len(ag['segments'])}: "
                  f"{_actions(ag)}")
    return res


__all__ = ["run_lopo"]
