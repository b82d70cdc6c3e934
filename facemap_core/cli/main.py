"""The ``facemap`` command line.

Every command has ``--help``. User errors print one line,
``facemap: error: <file>: <what is wrong>``, and exit with status 2; a
traceback is shown only with ``--debug``. ``--quiet`` and ``--debug`` go before
or after the command; no command replaces an output without ``--force``
(``cli/common.py``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import FaceMapError
from . import common
from .common import add_force, check_outputs


def _out_dir(path: str | Path) -> Path:
    from ..io.files import ensure_dir

    return ensure_dir(path)


# --- synth -------------------------------------------------------------------
def cmd_synth(args: argparse.Namespace) -> int:
    from ..synth import make_take, write_take

    size = common.parse_size(args.size, "size", "256x256", (64, 64))
    names = ["video.mp4", "landmarks.csv", "truth.csv"] + (["labels.json"] if args.take == "training" else [])
    names += ["keyframes.csv"] if args.keyframes is not None else []
    check_outputs(args.force, folders={args.output: names})
    take = make_take(args.identity, args.take, seed=args.seed, n_frames=args.frames, size=size, extended=args.extended,
                     session=args.session)
    if args.keyframes is not None and not 1 <= args.keyframes <= take.n_frames:
        raise FaceMapError(f"--keyframes must be between 1 and the take's {take.n_frames} frames, got {args.keyframes}")
    out = _out_dir(args.output)
    files = write_take(take, out, keyframes=args.keyframes)
    session = "" if args.session == 1 else f" (session {args.session})"
    print(f"synthetic actor {args.identity}, {args.take} take{session}: {len(take.landmarks)} frames at "
          f"{take.fps:g} fps")
    for name, p in files.items():
        print(f"  {name:<10} {p}")
    return 0


# --- project -----------------------------------------------------------------
def cmd_project(args: argparse.Namespace) -> int:
    from ..fit.projection import check_model_has_actions, project_video
    from ..fit.track import PARAMS_SUFFIXES, write_params
    from ..io.trajectories import write_trajectories
    from ..model.build import read_any_landmarks
    from ..model.storage import load_model

    if args.params_out:
        common.check_suffix(args.params_out, PARAMS_SUFFIXES, "--params-out")
    common.check_distinct(args.output, args.params_out)
    model = load_model(args.model)
    check_model_has_actions(model, args.model)
    check_outputs(args.force, args.output, args.params_out)
    frames, points = read_any_landmarks(args.landmarks, skip_missing=args.skip_missing)
    if points.shape[1] != model.scheme.n_points:
        raise FaceMapError(f"landmark count {points.shape[1]} does not match the model's scheme "
                           f"{model.scheme.name} ({model.scheme.n_points} points)", args.landmarks)
    traj, c = project_video(model, args.video, frames, points, limits=args.limits)
    write_trajectories(args.output, traj)
    if args.params_out:
        write_params(args.params_out, traj.frames, traj.time_s, c)
    print(f"projected {len(traj)} frames -> {args.output}")
    return 0


# --- report ------------------------------------------------------------------
def cmd_report(args: argparse.Namespace) -> int:
    from ..evaluate import report as rp
    from ..evaluate.metrics import mean_off_diagonal, trajectory_correlations
    from ..fit.projection import check_model_has_actions
    from ..io.labels import read_labels
    from ..io.trajectories import read_trajectories
    from ..model.action_modes import action_values
    from ..model.build import build_model, load_training_data, read_any_landmarks, samples_for_model
    from ..model.storage import load_model

    model = load_model(args.model)
    check_model_has_actions(model, args.model)
    assert model.actions is not None  # checked just above
    labels = read_labels(args.labels)
    given = read_trajectories(args.trajectories) if args.trajectories else None  # read before writing anything
    truth_file = read_trajectories(args.truth, require_all=True) if args.truth else None
    figures = ["modes_action_specific.png", "modes_standard.png"] if model.kind != "standard" else ["modes.png"]
    check_outputs(args.force, folders={args.output: ["report.json", "index.html", "orthogonality.png", "isolation.png",
                                                     "trajectories.png", *figures]})
    out = _out_dir(args.output)
    frames, points = read_any_landmarks(args.landmarks)
    if points.shape[1] != model.scheme.n_points:
        raise FaceMapError(f"landmark count {points.shape[1]} does not match the model's scheme "
                           f"{model.scheme.name}", args.landmarks)
    shapes, textures = samples_for_model(model, args.video, frames, points, args.landmarks)
    ortho = rp.orthogonality_for(model, shapes, textures, frames, labels)
    names = list(model.action_names)
    result: dict = {"actions": names, "model_kind": model.kind, "orthogonality": ortho,
                    "mean_off_diagonal": mean_off_diagonal(ortho), "action_modes": model.actions.to_json()}
    matrices = {f"{model.kind.replace('_', '-')} model": ortho}
    other = None
    if model.kind != "standard":
        data = load_training_data(args.video, args.landmarks, model.scheme, texture_width=model.frame.size[0],
                                  channels=model.channels)
        other = build_model(data, labels=labels, standard=True, variance=model.info.get("variance", 0.95))
        o_shapes, o_tex = data.shapes, data.textures
        ortho_std = rp.orthogonality_for(other, o_shapes, o_tex, data.frames, labels)
        result["orthogonality_standard"] = ortho_std
        result["mean_off_diagonal_standard"] = mean_off_diagonal(ortho_std)
        matrices = {"standard model": ortho_std, **matrices}
    rp.plot_orthogonality(matrices, out / "orthogonality.png")
    result["isolation_in_region"] = rp.plot_isolation(model, out / "isolation.png")
    rp.plot_modes(model, out / "modes_action_specific.png" if model.kind != "standard" else out / "modes.png",
                  title=f"Fig. {'6' if model.kind != 'standard' else '3'}: first modes, {model.kind} model")
    if other is not None:
        rp.plot_modes(other, out / "modes_standard.png", title="Fig. 3: first modes, standard model")
    if given is not None:
        traj = given
        values = np.full((len(traj), len(names)), np.nan)
        for i, a in enumerate(names):
            if a in traj.actions:
                values[:, i] = traj.column(a)
        times = traj.time_s
        title = f"Fig. 7: action trajectories of {Path(args.trajectories).name}"
    else:
        c = model.params_from_sample(shapes, textures)
        values = action_values(model, c, points=shapes)
        times = frames / float(model.info.get("fps", 25.0))
        title = "Fig. 7: action trajectories of the training take"
    truth = None
    if truth_file is not None:
        truth = truth_file.values
        if len(truth) != len(values):
            raise FaceMapError(f"truth has {len(truth)} frames but the trajectories have {len(values)}", args.truth)
        result["correlations"] = trajectory_correlations(values, truth, names, list(truth_file.actions))
    rp.plot_trajectories(values, times, out / "trajectories.png", truth, title, actions=names,
                         truth_actions=list(truth_file.actions) if truth_file is not None else None)
    rp.write_report_json(out / "report.json", result)
    from ..evaluate.page import write_html_report
    from ..evaluate.report_page import report_sections

    page = write_html_report(out, report_sections(out, result, title), title=f"FaceMap report: {Path(args.model).name}")
    print(f"orthogonality (Eq. 2), mean off-diagonal: {result['mean_off_diagonal']:.3f} ({model.kind})"
          + (f", {result['mean_off_diagonal_standard']:.3f} (standard)" if other is not None else ""))
    if "correlations" in result:
        r = result["correlations"]
        absent = [a for a, v in r.items() if not np.isfinite(v)]
        print("trajectory r vs truth: " + ", ".join(f"{a} {v:.2f}" for a, v in r.items() if np.isfinite(v))
              + (f"; not in the trajectories: {', '.join(absent)}" if absent else ""))
    print(f"report written to {out}/: open {page} (report.json, orthogonality.png, isolation.png, modes*.png, "
          "trajectories.png)")
    return 0


# --- demo --------------------------------------------------------------------
def cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    out = Path(args.output)
    if out.is_dir() and any(out.iterdir()):
        common.note(f"the demo replaces the files of an earlier demo in {out}")
    return run_demo(out, fast=args.fast)


# --- parser ------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="facemap", description="FaceMap: facial performance -> action trajectories -> "
                                "other faces (Cosker et al.). Run `facemap COMMAND --help` for each command.")
    p.add_argument("--version", action="version", version=f"facemap {__version__}")
    common.add_global_options(p, top=True)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("synth", help="generate a synthetic actor's take (video, landmarks, truth, labels)",
                       description="Render a deterministic synthetic actor performing Table 1's actions.")
    s.add_argument("--identity", type=int, required=True, help="seed picking the person")
    s.add_argument("--take", choices=["training", "performance"], default="training",
                   help="training (every action, with labels.json) or performance (default training)")
    s.add_argument("--seed", type=int, default=None, help="seed of the performance (default: from identity and take)")
    s.add_argument("--frames", type=int, default=None, help="number of frames (default: the take's own length)")
    s.add_argument("--size", default="256x256", help="frame size WxH (default 256x256)")
    s.add_argument("--extended", action="store_true",
                   help="the actor also opens its jaw and blinks (jaw_open, left/right_eye_blink): training segments, "
                        "talking and blinks in a performance, and their truth columns")
    s.add_argument("--session", type=int, choices=[1, 2], default=1,
                   help="the recording session: 1 (default) or 2, the same person later wearing glasses (dark "
                        "frames, tinted lenses), under a warm light from the side, in another room; the same "
                        "--seed gives the same performance and landmarks in both")
    s.add_argument("--keyframes", type=int, default=None, metavar="N",
                   help="also write keyframes.csv: the landmarks of N frames spread evenly over the take, as a "
                        "user annotates a few frames of a new recording (for `facemap build --video V "
                        "--landmarks keyframes.csv` or --keyframes keyframes.csv)")
    s.add_argument("-o", "--output", required=True, help="output folder")
    add_force(s)
    s.set_defaults(func=cmd_synth)

    pr = sub.add_parser("project", help="project an annotated video into a model: action trajectories CSV",
                        description="Project each frame (image + landmarks) to c and read off its actions (§3.2).")
    pr.add_argument("model", metavar="MODEL.npz", help="the person's action-specific model (facemap build)")
    pr.add_argument("--video", required=True, help="the video to project")
    pr.add_argument("--landmarks", required=True,
                    help="its landmarks on every frame (CSV, OpenFace CSV, JSON, .pts folder)")
    pr.add_argument("--limits", choices=["training", "take"], default="training",
                    help="normalise by the training set's mode limits (default) or this take's own max/min")
    pr.add_argument("--params-out", metavar="C.npz|C.csv", help=common.PARAMS_HELP)
    pr.add_argument("--skip-missing", action="store_true",
                    help="leave out frames without landmarks (empty rows, e.g. lost frames of `facemap fit "
                         "--landmarks-out`)")
    pr.add_argument("-o", "--output", required=True, help="trajectories file (.csv or .json)")
    add_force(pr)
    pr.set_defaults(func=cmd_project)

    r = sub.add_parser("report", help="figures and numbers of §4 (Table 2, Figs. 3, 6, 7, 10) for a model",
                       description="Write orthogonality.png, isolation.png, modes*.png, trajectories.png and "
                       "report.json for a model and its labelled training take.")
    r.add_argument("model", metavar="MODEL.npz", help="the model to report on (facemap build)")
    r.add_argument("--video", required=True, help="the model's training video")
    r.add_argument("--landmarks", required=True, help="the training video's landmarks")
    r.add_argument("--labels", required=True, help="the training video's labels JSON")
    r.add_argument("--trajectories", help="plot these trajectories as Fig. 7 (default: the training take's)")
    r.add_argument("--truth", help="truth CSV to plot beside them and correlate")
    r.add_argument("-o", "--output", required=True, help="output folder")
    add_force(r)
    r.set_defaults(func=cmd_report)

    d = sub.add_parser("demo", help="the whole pipeline on built-in synthetic actors (what `make demo` runs)",
                       description="Generate synthetic actors A and B, build their models, track A's performance, "
                       "retarget it to B and to the default 3D head (Blender), and write an HTML report with "
                       "Table 2 and Figs. 3, 6, 7, 9 and 10. Replaces the files of an earlier demo in its folder.")
    d.add_argument("-o", "--output", default="demo_out", help="output folder (default demo_out)")
    d.add_argument("--fast", action="store_true", help="shorter takes (for smoke tests)")
    d.set_defaults(func=cmd_demo)

    from . import annotate, batch, blender, build, fit, landmarks, live, protocol, retarget

    for m in (build, fit, live, landmarks, annotate, protocol, retarget, blender, batch):
        m.register(sub)
    for _, command in common.commands(p):
        common.add_global_options(command)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    with common.front_end(args.quiet):
        try:
            return int(args.func(args) or 0)
        except FaceMapError as e:
            common.TqdmBar.close_all()
            if args.debug:
                raise
            print(f"facemap: error: {e}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            common.TqdmBar.close_all()
            print("facemap: interrupted", file=sys.stderr)
            return 130
        except Exception as e:  # a bug, not bad input (unless the system refused a file)
            common.TqdmBar.close_all()
            if args.debug:
                raise
            line = common.os_error_line(e)
            if line:
                print(f"facemap: error: {line}", file=sys.stderr)
                return 2
            print(f"facemap: internal error: {type(e).__name__}: {e} (run with --debug for the traceback)",
                  file=sys.stderr)
            return 1


if __name__ == "__main__":
    sys.exit(main())
