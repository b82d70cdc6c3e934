#!/usr/bin/env python
"""Accuracy on synthetic actors: orthogonality (Eq. 2), projection and tracking against the truth.

Usage: .venv/bin/python scripts/evaluate_synthetic.py [--identities 21,22] [--seed-offset 0] [--workdir DIR]
                                                     [--extended] [--action-only]

For each identity: the training take builds the action-specific and the
standard model; the performance take is projected with its true landmarks
(the read-out alone, §3.2) and tracked from detection alone (the whole of ``facemap fit``). Prints one table row
per identity and model, and the lowest Pearson r over the 10 actions. ``--extended`` uses takes in
which the actor also opens its jaw and blinks (``make_take(..., extended=True)``), so the models
gain ``jaw_open`` and the blinks; with ``--extended`` a third model per identity is built from the
same take with Table 1's ten labels only, so that the ten's accuracy with and without the extended
actions is compared on the same frames. The tracked take's ``head_roll`` (``fit.headpose``) is compared
with the actor's true in-plane roll.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from facemap_core.actions import ACTIONS, DEFAULT_ACTIONS  # noqa: E402
from facemap_core.evaluate.metrics import mean_off_diagonal, trajectory_correlations  # noqa: E402
from facemap_core.evaluate.report import orthogonality_for  # noqa: E402
from facemap_core.fit.calibrate import build_tracked_model  # noqa: E402
from facemap_core.fit.headpose import HeadPose  # noqa: E402
from facemap_core.fit.projection import project_video  # noqa: E402
from facemap_core.fit.tracking import fit_video  # noqa: E402
from facemap_core.io.labels import read_labels  # noqa: E402
from facemap_core.io.landmarks import read_landmarks_csv  # noqa: E402
from facemap_core.io.trajectories import read_trajectories  # noqa: E402
from facemap_core.model.build import load_training_data  # noqa: E402
from facemap_core.model.schemes import inter_ocular_distance  # noqa: E402
from facemap_core.synth import make_take, write_take  # noqa: E402


def _r(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--identities", default="21,22,23")
    ap.add_argument("--seed-offset", type=int, default=1000, help="performance seed = identity + this")
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--no-tracker", action="store_true",
                    help="action models without their standard-model tracker (as before it existed)")
    ap.add_argument("--extended", action="store_true", help="takes with jaw opening and blinks (the extended set)")
    ap.add_argument("--action-only", action="store_true", help="no standard model (its projection) per identity")
    args = ap.parse_args()
    work = Path(args.workdir or tempfile.mkdtemp(prefix="facemap_eval_"))
    rows = []
    for ident in (int(s) for s in args.identities.split(",")):
        d = work / f"id{ident}"
        write_take(make_take(ident, "training", extended=args.extended), d / "train")
        write_take(make_take(ident, "performance", seed=ident + args.seed_offset, extended=args.extended), d / "perf")
        labels = read_labels(d / "train" / "labels.json")
        data = load_training_data(d / "train" / "video.mp4", d / "train" / "landmarks.csv")
        frames, pts = read_landmarks_csv(d / "perf" / "landmarks.csv")
        truth_take = read_trajectories(d / "perf" / "truth.csv")
        ten_labels = {k: v for k, v in labels.items() if k in ACTIONS or k == "neutral"}
        variants = [(False, labels, "")] + ([] if args.action_only else [(True, labels, "")]) + (
            [(False, ten_labels, "ten-only")] if args.extended else [])
        for standard, labs, tag in variants:
            model = build_tracked_model(data, labels=labs, standard=standard, tracker=not args.no_tracker)
            ortho = mean_off_diagonal(orthogonality_for(model, data.shapes, data.textures, data.frames, labs))
            traj, _ = project_video(model, d / "perf" / "video.mp4", frames, pts)
            r_proj = trajectory_correlations(traj, truth_take)
            row = {"identity": ident, "model": tag or model.kind, "modes": model.n_modes, "ortho": ortho,
                   "r_proj": r_proj}
            if not standard:
                track = fit_video(model, d / "perf" / "video.mp4")
                err = np.linalg.norm(track.landmarks - pts, axis=2).mean(axis=1) / inter_ocular_distance(
                    pts, model.scheme)
                roll = HeadPose.from_model(model, (256, 256)).columns(track.landmarks)["head_roll"]
                row.update(r_fit=trajectory_correlations(track.to_trajectories(), truth_take),
                           err=float(np.nanmedian(err)), lost=track.n_lost,
                           r_roll=_r(roll, truth_take.extra["head_roll"]))
            rows.append(row)
            fit = row.get("r_fit")
            print(f"  identity {ident} {model.kind} done" + (f": lowest r (fit) of the ten "
                  f"{min(fit[a] for a in ACTIONS if a in fit):.3f}" if fit else ""), file=sys.stderr, flush=True)
    print(f"\nsynthetic evaluation (performance seed = identity + {args.seed_offset}, 300 frames)")
    print(f"{'id':>3} {'model':<16} {'modes':>5} {'Eq.2 mean':>9} {'min r proj':>10} {'min r fit':>9} "
          f"{'med err IOD':>11} {'lost':>4}  weakest action (fit)")
    for r in rows:
        fit = r.get("r_fit")
        weakest = min(fit, key=fit.get) if fit else ""
        print(f"{r['identity']:>3} {r['model']:<16} {r['modes']:>5} {r['ortho']:>9.3f} "
              f"{min(r['r_proj'].values()):>10.3f} "
              f"{(min(fit.values()) if fit else float('nan')):>9.3f} {r.get('err', float('nan')):>11.4f} "
              f"{r.get('lost', 0):>4}  {weakest}")
    names = [a for a in DEFAULT_ACTIONS if any(a in r.get("r_fit", {}) for r in rows)]
    print("\nper-action r (action-specific model, tracked; Table 1's ten, then the extended actions):")
    print("   " + " ".join(f"{a[:9]:>9}" for a in names))
    ten_min: dict[str, list[float]] = {}
    for r in rows:
        if "r_fit" in r:
            print(f"{r['identity']:>3}{'*' if r['model'] == 'ten-only' else ''}" + " ".join(f"{r['r_fit'].get(a, float('nan')):>9.3f}" for a in names))
            ten_min.setdefault(r["model"], []).append(min(r["r_fit"][a] for a in ACTIONS if a in r["r_fit"]))
    rolls = [r["r_roll"] for r in rows if "r_roll" in r and r["model"] != "ten-only"]
    if rolls:
        print(f"\nhead_roll r against the true roll per identity: {' '.join(f'{v:.3f}' for v in rolls)}")
    for kind, vals in ten_min.items():
        what = "a model of the ten labels alone (* above)" if kind == "ten-only" else f"the {kind} model"
        print(f"lowest r of Table 1's ten per identity, {what}: {' '.join(f'{v:.3f}' for v in vals)}; "
              f"median {float(np.median(vals)):.3f}")


if __name__ == "__main__":
    main()
