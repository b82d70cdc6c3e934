"""``make demo``: the whole pipeline on two built-in synthetic actors (issue 6).

1. Generate synthetic actors A and B (training takes; a performance take of A).
2. Build both action-specific models (§2, §3.1).
3. Fit A's performance by tracking from detection alone (no landmarks given).
4. Retarget the trajectories to B's appearance model (§3.2), and to the default
   3D head through the add-on's headless bake and a Workbench render (§3.3).
5. Write one HTML report with Table 2, Fig. 7, Fig. 9 and Fig. 10 as PNGs.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from .actions import ACTIONS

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
    from . import report as rp
    from .labels import read_labels
    from .landmarks_io import read_landmarks_csv
    from .metrics import mean_off_diagonal, trajectory_correlations
    from .model_build import build_model, load_training_data
    from .model_io import save_model
    from .schemes import inter_ocular_distance
    from .synth import make_take, write_take
    from .trajectories import read_trajectories, write_trajectories

    out.mkdir(parents=True, exist_ok=True)
    steps = _Steps(7)
    n_perf = 120 if fast else 300
    results: dict = {}
    figures: list[tuple[str, str, str]] = []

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
        models[who] = build_model(data[who], labels=read_labels(d / "labels.json"))
        save_model(out / f"model_{who}.npz", models[who])
    labels_a = read_labels(dirs["A_training"] / "labels.json")
    standard_a = build_model(data["A"], labels=labels_a, standard=True)
    ortho = rp.orthogonality_for(models["A"], data["A"].shapes, data["A"].textures, data["A"].frames, labels_a)
    ortho_std = rp.orthogonality_for(standard_a, data["A"].shapes, data["A"].textures, data["A"].frames, labels_a)
    results["orthogonality_mean_off_diagonal"] = mean_off_diagonal(ortho)
    results["orthogonality_mean_off_diagonal_standard"] = mean_off_diagonal(ortho_std)
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    rp.plot_orthogonality({"standard model": ortho_std, "action-specific model": ortho}, figs / "table2.png")
    figures.append(("Table 2: orthogonality of the action modes (Eq. 2)", "figures/table2.png",
                    f"Mean off-diagonal: {mean_off_diagonal(ortho):.3f} action-specific, "
                    f"{mean_off_diagonal(ortho_std):.3f} standard (the paper reports 0.13)."))
    results["isolation_in_region"] = rp.plot_isolation(models["A"], figs / "fig10_isolation.png")
    figures.append(("Fig. 10: isolation of each action mode", "figures/fig10_isolation.png",
                    "Texture change (heat) and shape offsets (arrows) with each action mode at its training limit."))
    rp.plot_modes(standard_a, figs / "fig3_modes_standard.png", title="Fig. 3: standard model, first modes")
    rp.plot_modes(models["A"], figs / "fig6_modes_action.png", title="Fig. 6: action-specific model, first modes")
    figures.append(("Fig. 3: first modes of the standard model", "figures/fig3_modes_standard.png",
                    "Modes mix actions (the expressions' forehead and mouth move together)."))
    figures.append(("Fig. 6: first modes of the action-specific model", "figures/fig6_modes_action.png",
                    "Modes are local to one region."))
    steps.done(f"orthogonality {mean_off_diagonal(ortho):.3f} vs standard {mean_off_diagonal(ortho_std):.3f}")

    steps.start("fitting A's performance by tracking (detection only, no landmarks given)")
    from .tracking import fit_video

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
    figures.append(("Fig. 7: action trajectories of A's performance", "figures/fig7_trajectories.png",
                    "Recovered by tracking with A's model, beside the synthetic ground truth. Pearson r per action: "
                    + ", ".join(f"{a} {v:.2f}" for a, v in r_fit.items())))
    steps.done(f"median landmark error {np.nanmedian(err):.3f} IOD, min r {min(r_fit.values()):.2f}, "
               f"{track.n_lost} lost")

    steps.start("retargeting A's performance onto B's appearance model")
    from .retarget import retarget_video

    target_video = out / "retarget_B.mp4"
    retarget_video(traj_a, models["B"], target_video, landmarks_out=out / "retarget_B_landmarks.csv")
    b_frames, b_pts = read_landmarks_csv(out / "retarget_B_landmarks.csv")
    from .projection import project_video

    traj_b, _ = project_video(models["B"], target_video, b_frames, b_pts)
    r_b = trajectory_correlations(traj_b.values, traj_a.values)
    results["retarget_fidelity_r"] = r_b
    steps.done(f"B's model recovers A's trajectories with min r {np.nanmin(list(r_b.values())):.2f} -> {target_video}")

    steps.start("baking the trajectories onto the default 3D head and rendering it (Blender, Workbench)")
    head_dir = out / "head_frames"
    every = 4 if not fast else 10
    render_list = list(range(0, len(traj_a), every))
    try:
        _bake_and_render_head(traj_path, out / "head.blend", head_dir, render_list)
        steps.done(f"{len(render_list)} frames -> {head_dir}")
    except Exception as e:  # Blender problems must not hide the rest of the demo
        print(f"      warning: head render skipped ({type(e).__name__}: {e})", file=sys.stderr)
        head_dir = None

    steps.start("montage (Fig. 9) and the HTML report")
    from .html_report import write_html_report
    from .montage import montage

    mont_dir = figs / "fig9"
    peaks = _peak_frames(truth, render_list)
    montage(perf / "video.mp4", target_video, head_dir, out / "montage.mp4", mont_dir, frames=peaks)
    for f in peaks:
        p = next(iter(sorted(mont_dir.glob(f"*{f:04d}*.png"))), None)
        if p is not None:
            figures.append((f"Fig. 9: frame {f}", str(p.relative_to(out)),
                            "Source (A) | B's appearance model | 3D head."))
    numbers = {
        "orthogonality, mean off-diagonal (action-specific)": f"{results['orthogonality_mean_off_diagonal']:.3f}",
        "orthogonality, mean off-diagonal (standard)": f"{results['orthogonality_mean_off_diagonal_standard']:.3f}",
        "tracking: median landmark error (IOD)": f"{results['fit']['median_landmark_error_iod']:.4f}",
        "tracking: lost frames": f"{results['fit']['lost_frames']} of {results['fit']['frames']}",
        "tracking: min Pearson r vs truth": f"{min(r_fit.values()):.3f}",
        "retarget to B: min Pearson r (B's model vs A's trajectories)": f"{np.nanmin(list(r_b.values())):.3f}",
    }
    for a in ACTIONS:
        numbers[f"r vs truth: {a}"] = f"{r_fit[a]:.3f}"
    html = write_html_report(out, {"title": "FaceMap demo: synthetic actors A and B", "figures": figures,
                                   "numbers": numbers, "times": steps.times})
    rp.write_report_json(out / "demo.json", results)
    steps.done(str(html))

    print(f"\nFaceMap demo finished in {time.perf_counter() - steps.t0:.0f} s. Results:")
    for label, path in [("report (open in a browser)", html), ("A's trajectories", traj_path),
                        ("A's model / B's model", f"{out / 'model_A.npz'}, {out / 'model_B.npz'}"),
                        ("retargeted video (B)", target_video), ("montage video (Fig. 9)", out / "montage.mp4"),
                        ("3D head .blend", out / "head.blend"), ("numbers", out / "demo.json")]:
        print(f"  {label:<28} {path}")
    return 0


def _peak_frames(truth: np.ndarray, allowed: list[int], n: int = 5) -> list[int]:
    """Frames (from ``allowed``) where different actions peak, for the Fig. 9 montage."""
    allowed_arr = np.asarray(allowed)
    picks: list[int] = []
    for i in np.argsort(-truth.max(axis=0)):
        col = truth[allowed_arr, i]
        f = int(allowed_arr[int(np.argmax(col))])
        if f not in picks:
            picks.append(f)
        if len(picks) >= n:
            break
    return sorted(picks)


def _bake_and_render_head(traj_path: Path, blend_out: Path, out_dir: Path, frames: list[int]) -> None:
    from blender_addon import headless

    with headless.quiet_blender():
        import bpy

        bpy.ops.wm.read_factory_settings(use_empty=True)
        head = headless.make_default_head()
        headless.bake_trajectories(head, traj_path)
        if blend_out.exists():
            blend_out.unlink()
        headless.save_blend(blend_out, force=True)
        headless.render_frames(out_dir, frames, obj=head, engine="WORKBENCH", resolution=(256, 256))
