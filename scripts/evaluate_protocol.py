#!/usr/bin/env python
"""A recording aligned to its protocol (``annotate/alignment.py``): generated performances and two posed clips.

Usage: .venv/bin/python scripts/evaluate_protocol.py [--seeds N]

Generated: the default protocol performed (``tests/protocol_landmarks.py``: reaction lags of 0.5 +- 0.15 s,
uneven holds, blinks in the rests, a drifting head, 0.8 px noise, 3 % of frames without landmarks) at random
offsets (-15..15 s) and rates (0.93..1.07), 25 or 30 fps, the recording starting first with 10 s of fidgeting
on every third seed; each row prints the offset error in frames and the rate error against the line through
the performed windows' edges, and the fit's quality. Real: the posed woman and the posed man of
../shared/data against protocols of what they perform (rough timings read by eye from the clips), with the
rate fixed and free, and where each prompt window lands.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the generated performances are the tests' own

from protocol_landmarks import perform  # noqa: E402

from facemap_core.annotate.alignment import align_recording  # noqa: E402
from facemap_core.annotate.protocol import default_protocol  # noqa: E402
from facemap_core.io.landmark_formats import read_landmarks  # noqa: E402
from facemap_core.io.protocol import parse_protocol  # noqa: E402
from facemap_core.model.schemes import load_scheme  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
COMBINED = {"eyes_closed": ["left_eye_blink", "right_eye_blink"], "surprise": ["surprised_forehead", "jaw_open"],
            "open_smile": ["smile", "jaw_open"]}
#: (seconds, prompt) in order; the tests use the posed woman's (tests/test_protocol_alignment.py).
POSED = {
    "posed_woman": [(1.5, "neutral"), (2.0, "eyes_closed"), (0.5, "neutral"), (2.0, "annoyed_forehead"),
                    (1.5, "neutral"), (1.0, "eyes_closed"), (1.5, "annoyed_forehead"), (0.5, "neutral"),
                    (2.0, "surprise")],
    # lips pressed with the corners down (frown), a jaw drop, a wide open smile, the corners down again
    "posed_man": [(0.5, "neutral"), (1.0, "frown"), (0.5, "neutral"), (1.2, "jaw_open"), (0.6, "neutral"),
                  (1.4, "open_smile"), (0.2, "neutral"), (1.8, "frown")],
}


def posed_protocol(name: str):
    segs, t = [], 0.0
    for d, prompt in POSED[name]:
        seg = {"start_s": t, "end_s": t + d, "prompt": prompt}
        if prompt in COMBINED:
            seg |= {"kind": "expression", "actions": COMBINED[prompt]}
        segs.append(seg)
        t += d
    return parse_protocol({"format": "facemap-protocol", "version": 1, "name": name, "segments": segs})


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12, help="generated performances (default 12)")
    args = ap.parse_args()
    scheme = load_scheme("ibug68")
    protocol = default_protocol()
    print("generated performances of the default protocol")
    print(f"{'seed':>4} {'fps':>4} {'offset':>7} {'rate':>6}  {'error (frames)':>14} {'rate error':>10}  "
          f"{'r':>5} {'margin':>6}  verdict")
    errors, rate_errors = [], []
    for seed in range(args.seeds):
        rng = np.random.default_rng(100 + seed)
        fps = 25.0 if seed % 2 else 30.0
        offset = rng.uniform(-15, 15)
        fidget = seed % 3 == 2
        if fidget:
            offset = abs(offset) + 10.0
        perf = perform(protocol, fps=fps, offset_s=offset, rate=rng.uniform(0.93, 1.07), seed=seed,
                       fidget_s=10.0 if fidget else 0.0)
        points = perf.points.copy()
        points[rng.random(len(points)) < 0.03] = np.nan
        al = align_recording(points, fps, scheme, protocol)
        want_offset, want_rate = perf.expected
        err, rerr = (al.offset_s - want_offset) * fps, 100 * (al.rate / want_rate - 1)
        errors.append(abs(err))
        rate_errors.append(abs(rerr))
        q = al.quality
        print(f"{seed:>4} {fps:>4.0f} {offset:>+7.2f} {perf.rate:>6.4f}  {err:>+14.2f} {rerr:>+9.3f}%  "
              f"{q.r:>5.2f} {q.margin:>6.2f}  {q.verdict}{' (fidgeting first)' if fidget else ''}")
    print(f"median |offset error| {np.median(errors):.2f} frames (max {max(errors):.2f}); "
          f"median |rate error| {np.median(rate_errors):.3f} % (max {max(rate_errors):.3f} %)")
    for name in POSED:
        path = SHARED / f"{name}.landmarks68.csv"
        if not path.exists():
            print(f"{name}: {path} absent, skipped")
            continue
        points = read_landmarks(path).reindex().points
        for rates in ((1.0, 1.0), (0.9, 1.1)):
            al = align_recording(points, 30.0, scheme, posed_protocol(name), rate_range=rates)
            wins = ", ".join(f"{w.segment.prompt} {w.first}-{w.last}" if not w.outside else f"{w.segment.prompt} "
                             "outside" for w in al.windows() if not w.segment.is_neutral)
            print(f"{name}, rate {'fixed' if rates[0] == rates[1] else 'free'}: {al.summary()}\n    {wins}")


if __name__ == "__main__":
    main()
