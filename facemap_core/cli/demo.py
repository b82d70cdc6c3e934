"""``make demo``: the whole pipeline on two built-in synthetic actors, with nothing to download or label.

1. Generate synthetic actors A and B (training takes; a performance take of A).
2. Build both action-specific models (§2, §3.1).
3. Fit A's performance by tracking from detection alone (no landmarks given).
4. Retarget the trajectories to B's appearance model (§3.2), and to the default
   3D head through the add-on's headless bake and a Workbench render (§3.3).
5. Write one HTML report with Table 2, Fig. 7, Fig. 9 and Fig. 10 as PNGs, and
   the montage as a WebM copy that browsers play (the .mp4 files are mp4v).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..actions import ACTIONS

IDENTITY_A = 1
IDENTITY_B = 2


class _Steps:
    def __init__(self, total: int):
        self.total, self.n, self.t0 = total, 0, time.perf_counter()
        self.times: dict[str, float] = {}
        self._t = self.t0

    def start(self, what: str) -> None:
        self.n += 1
        self._what = what
        self._t = time.perf_counter()
        print(f"[{self.n}/{self.total}] {what} ...", flush=True)

    def done(self, detail: str = "") -> None:
        dt = time.perf_counter() - self._t
        self.times[self._what] = dt
        print(f"      done in {dt:.1f} s{(': ' + detail) if detail else ''}", flush=True)


def run_demo(out: Path, fast: bool = False) -> int:
    from ..evaluate import report as rp
    from ..evaluate.metrics import mean_off_diagonal, trajectory_correlations
    from ..fit.calibrate import build_tracked_model
    from ..io.labels import read_labels
    from ..io.landmarks import read_landmarks_csv
    from ..io.trajectories import read_trajectories, write_trajectories
    from ..model.build import load_training_data
    from ..model.schemes import inter_ocular_distance
    from ..model.storage import save_model
    from ..synth import make_take, write_take

    out.mkdir(parents=True, exist_ok=True)
    steps = _Steps(6)
    n_perf = 120 if fast else 300
    results: dict = {}

    steps.start(f"generating synthetic actors A (identity {IDENTITY_A}) and B (identity {IDENTITY_B})")
    dirs = {"A_training": out / "actor_A" / "training", "A_performance": out / "actor_A" / "performance",
            "B_training": out / "actor_B" / "training"}
    write_take(make_take(IDENTITY_A, "training"), dirs["A_training"])
    write_take(make_take(IDENTITY_A, "performance", n_frames=n_perf), dirs["A_performance"])
    write_take(make_take(IDENTITY_B, "training"), dirs["B_training"])
    steps.done(", ".join(str(p) for p in dirs.values()))

    steps.start("building the action-specific models of A and B (and A's standard model, for comparison)")
    models, data = {}, {}
    for who in ("A", "B"):
        d = dirs[f"{who}_training"]
        data[who] = load_training_data(d / "video.mp4", d / "landmarks.csv")
        models[who] = build_tracked_model(data[who], labels=read_labels(d / "labels.json"))
        save_model(out / f"model_{who}.npz", models[who])
    labels_a = read_labels(dirs["A_training"] / "labels.json")
    standard_a = build_tracked_model(data["A"], labels=labels_a, standard=True)
    ortho = rp.orthogonality_for(models["A"], data["A"].shapes, data["A"].textures, data["A"].frames, labels_a)
    ortho_std = rp.orthogonality_for(standard_a, data["A"].shapes, data["A"].textures, data["A"].frames, labels_a)
    results["orthogonality_mean_off_diagonal"] = mean_off_diagonal(ortho)
    results["orthogonality_mean_off_diagonal_standard"] = mean_off_diagonal(ortho_std)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    rp.plot_orthogonality({"standard model": ortho_std, "action-specific model": ortho}, figs / "table2.png")
    results["isolation_in_region"] = rp.plot_isolation(models["A"], figs / "fig10_isolation.png")
    rp.plot_modes(standard_a, figs / "fig3_modes_standard.png", title="Fig. 3: standard model, first modes")
    rp.plot_modes(models["A"], figs / "fig6_modes_action.png", title="Fig. 6: action-specific model, first modes")
    steps.done(f"orthogonality {mean_off_diagonal(ortho):.3f} vs standard {mean_off_diagonal(ortho_std):.3f}")

    steps.start("fitting A's performance by tracking (detection only, no landmarks given)")
    from ..fit.tracking import fit_video

    perf = dirs["A_performance"]
    track = fit_video(models["A"], perf / "video.mp4")
    traj_a = track.to_trajectories()
    traj_path = out / "trajectories_A.csv"
    write_trajectories(traj_path, traj_a)
    truth = read_trajectories(perf / "truth.csv").values
    r_fit = trajectory_correlations(traj_a.values, truth)
    _, true_pts = read_landmarks_csv(perf / "landmarks.csv")
    err = np.linalg.norm(track.landmarks - true_pts, axis=2).mean(axis=1) / inter_ocular_distance(
        true_pts, models["A"].scheme)
    results["fit"] = {"median_landmark_error_iod": float(np.nanmedian(err)), "lost_frames": track.n_lost,
                      "frames": len(track), "r_vs_truth": r_fit}
    rp.plot_trajectories(traj_a.values, traj_a.time_s, figs / "fig7_trajectories.png", truth,
                         "Fig. 7: A's performance, tracked (red) and the truth (grey)")
    steps.done(f"median landmark error {np.nanmedian(err):.3f} IOD, min r {min(r_fit.values()):.2f}, "
               f"{track.n_lost} lost")

    steps.start("retargeting A's performance onto B's appearance model, then tracking it with B's model")
    from ..targets.retarget import retarget_video

    target_video = out / "retarget_B.mp4"
    b_train = dirs["B_training"]
    retarget_video(traj_a, models["B"], target_video, landmarks_out=out / "retarget_B_landmarks.csv",
                   background=b_train / "video.mp4", background_frame=0,
                   background_landmarks=b_train / "landmarks.csv")
    # fidelity: B's own model, tracking B's retargeted video, should read A's performance back
    traj_b = fit_video(models["B"], target_video).to_trajectories()
    r_b = trajectory_correlations(traj_b.values, traj_a.values)
    results["retarget_fidelity_r"] = r_b
    steps.done(f"B's model recovers A's trajectories with min r {np.nanmin(list(r_b.values())):.2f} -> {target_video}")

    steps.start("baking the trajectories onto the default 3D head and rendering it (Blender, Workbench)")
    head_dir: Path | None = out / "head_frames"
    try:
        _bake_and_render_head(traj_path, out / "head.blend", out / "head_frames", len(traj_a))
        steps.done(f"{len(traj_a)} frames -> {head_dir}")
    except Exception as e:  # a Blender problem must not hide the rest of the demo
        print(f"      warning: head render skipped ({type(e).__name__}: {e})", file=sys.stderr)
        head_dir = None

    steps.start("montage (Fig. 9) and the HTML report")
    from ..evaluate.page import write_html_report
    from ..io.video import copy_video
    from ..targets.montage import expressive_frames, montage

    mont_dir = figs / "fig9"
    picks = expressive_frames(traj_a.values)
    montage(perf / "video.mp4", target_video, head_dir, out / "montage.mp4", mont_dir, frames=picks,
            titles=["performer (A)", "A -> B's appearance model", "A -> 3D head"], progress=False)
    page_video = copy_video(out / "montage.mp4", out / "montage.webm")  # VP8: the page's <video> player
    fit = results["fit"]
    sections: list[dict[str, Any]] = [
        {"title": "The pipeline",
         "text": "Synthetic actor A performs; FaceMap builds A's action-specific appearance model from A's "
                 "labelled training take (§2, §3.1), tracks A's performance video from face detection alone, reads "
                 "off the 10 action trajectories of Table 1 (§3.2), and drives B's appearance model (§3.2) and "
                 "a 3D head's shape keys in Blender (§3.3, Eq. 1).",
         "numbers": {
             "orthogonality, mean off-diagonal, action-specific model (Eq. 2)":
                 results["orthogonality_mean_off_diagonal"],
             "orthogonality, mean off-diagonal, standard model": results["orthogonality_mean_off_diagonal_standard"],
             "tracking: median landmark error (fraction of inter-ocular distance)": fit["median_landmark_error_iod"],
             "tracking: frames lost": f"{fit['lost_frames']} of {fit['frames']}",
             "tracking: lowest Pearson r with the truth over the 10 actions": min(r_fit.values()),
             "retargeting: lowest r, B's model reading B's video vs A's trajectories": np.nanmin(list(r_b.values())),
         },
         "tables": [{"caption": "Pearson r per action", "columns": ["action", "A tracked vs truth",
                                                                     "B's video vs A's trajectories"],
                     "rows": [[a, r_fit[a], r_b[a]] for a in ACTIONS]},
                    {"caption": "Time per step (s)", "columns": ["step", "seconds"],
                     "rows": [[k, v] for k, v in steps.times.items()]}],
         "links": [("A's performance (source video)", str(perf / "video.mp4")),
                   ("B's retargeted video", str(target_video)), ("montage video", str(out / "montage.mp4")),
                   ("A's trajectories (CSV)", str(traj_path))]},
        {"title": "Fig. 9: one performance, three faces", "figures": [(mont_dir / "fig9_montage.png",
         "Columns are frames; rows are the performer A, B's appearance model and the 3D head.")],
         "videos": [(page_video, "The whole performance: A, B's appearance model and the 3D head, side by side "
                                 "(montage.mp4, re-encoded as WebM for the browser).")]},
        {"title": "Fig. 7: action trajectories", "figures": [(figs / "fig7_trajectories.png",
         "A's performance tracked with A's model (red), beside the synthetic ground truth (grey).")]},
        {"title": "Table 2: orthogonality of the action modes (Eq. 2)", "figures": [(figs / "table2.png",
         "M(c_i, c_j) between the appearance parameters of the 10 action-specific images; 0 is orthogonal. "
         "The paper's Table 2 averages 0.13 off the diagonal.")]},
        {"title": "Fig. 10: isolation of the action modes", "figures": [(figs / "fig10_isolation.png",
         "Texture change (heat) and shape offsets (arrows) from the mean with each action mode at its limit.")]},
        {"title": "Figs. 3 and 6: modes of variation", "figures": [
            (figs / "fig3_modes_standard.png", "Standard model: the first modes mix actions."),
            (figs / "fig6_modes_action.png", "Action-specific model: the first modes are local to a region.")]},
    ]
    html = write_html_report(out, sections, title="FaceMap demo: synthetic actors A and B")
    rp.write_report_json(out / "demo.json", results)
    steps.done(str(html))

    print(f"\nFaceMap demo finished in {time.perf_counter() - steps.t0:.0f} s. Results:")
    for label, path in [("report (open in a browser)", html), ("A's trajectories", traj_path),
                        ("A's model / B's model", f"{out / 'model_A.npz'}, {out / 'model_B.npz'}"),
                        ("retargeted video (B)", target_video), ("montage video (Fig. 9)", out / "montage.mp4"),
                        ("3D head .blend", out / "head.blend"), ("numbers", out / "demo.json")]:
        print(f"  {label:<28} {path}")
    return 0


def _bake_and_render_head(traj_path: Path, blend_out: Path, out_dir: Path, n_frames: int) -> None:
    """Bake onto the default head in a scene at the take's rate (frame i -> scene frame i + 1); render every frame."""
    from blender_addon import headless
    from blender_addon.scene import open_scene

    from ..io.trajectories import read_trajectories

    with headless.quiet_blender():
        open_scene(None, fps=read_trajectories(traj_path).fps)  # a fresh scene with the default head
        head = headless.find_object(headless.DEFAULT_HEAD_NAME)
        headless.bake_trajectories(head, traj_path)
        headless.save_blend(blend_out, force=True)
        headless.render_frames(out_dir, range(1, n_frames + 1), obj=head, engine="WORKBENCH",
                               resolution=(256, 256))
