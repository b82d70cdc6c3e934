"""The ``facemap keyframe`` and ``facemap export`` commands (Blender, through the ``bpy`` module).

``register(subparsers)`` adds the subcommands; the handlers import
``blender_addon.commands`` (and so ``bpy``) only when they run, so importing
``facemap_core`` never imports bpy.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from types import ModuleType

from ..errors import FaceMapError
from ..io.files import ensure_dir
from ..io.trajectories import read_trajectories
from ..targets import arkit
from ..targets.mapping import LOST_POLICIES, SIGN_MODES, Timing, load_mapping
from . import common

_HEADS = ("default", "dense", "arkit", "dense-arkit")
_FORMATS = ("blender", "livelinkface")


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--blend", metavar="IN.blend",
                   help="scene to bake into (read only; never modified). Omit it to use a fresh scene with "
                        "FaceMap's procedural default head")
    p.add_argument("--object", metavar="NAME",
                   help="mesh object with shape keys (default: the active one, or the only one; "
                        "FaceMapHead for the default head)")
    p.add_argument("--map", metavar="mapping.json",
                   help="mapping preset (JSON); without it shape keys are matched to actions by name "
                        "(FaceMap action names or ARKit names such as mouthSmile_L, browDownLeft)")
    p.add_argument("--sign-mode", choices=SIGN_MODES, default=None,
                   help="'signed' (default) = positive part to one key, negative part to its pair; 'positive' = "
                        "the paper's |value|, so an action's opposite drives its key too")
    p.add_argument("--head", choices=_HEADS, default="default",
                   help="which default head to build when --blend is omitted (dense ~25k vertices; arkit = "
                        "ARKit-named shape keys)")
    p.add_argument("--start-frame", type=int, default=None, help="scene frame of the take's first frame (default 1)")
    p.add_argument("--neutral-frame", type=int, default=None,
                   help="neutral calibration: subtract each action's value at this trajectory frame")
    p.add_argument("--neutral-range", metavar="A:B", default=None,
                   help="neutral calibration: subtract each action's mean over trajectory frames A..B")
    p.add_argument("--no-retime", action="store_true",
                   help="keep one key per trajectory frame instead of resampling to the scene's frame rate")
    p.add_argument("--lost", choices=LOST_POLICIES, default=None,
                   help="lost frames (NaN rows of `facemap fit`): 'auto' (default) keys none of them, so short gaps "
                        "(up to 0.5 s) interpolate and longer ones hold the last tracked value; 'gap' interpolates "
                        "across every gap; 'hold' keys the last tracked value; 'neutral' keys 0")
    p.add_argument("--head-bone", metavar="NAME", default="",
                   help="key the head rotation (head_yaw/pitch/roll columns, or a Live Link Face CSV's HeadYaw..) "
                        "onto this bone of the mesh's armature instead of onto the mesh object")
    p.add_argument("--no-head", action="store_true",
                   help="do not key the head rotation (shape keys only, as for trajectories without head columns)")
    common.add_force(p)


def register(subparsers: argparse._SubParsersAction) -> None:
    k = subparsers.add_parser(
        "keyframe", help="bake a trajectories file onto a mesh's shape keys in Blender (Eq. 1)",
        description="Bake action trajectories onto shape keys as one Action on the mesh's Key datablock, "
                    "and save a copy of the scene atomically. IN.blend is never modified. Without --blend a fresh "
                    "scene with FaceMap's default head is used. Without --map shape keys are matched by name.")
    k.add_argument("traj", metavar="TRAJ.csv", help="trajectories file (CSV or JSON)")
    _common(k)
    k.add_argument("-o", "--output", required=True, metavar="OUT.blend", help="the .blend to write")
    k.add_argument("--take", default=None, help="take name (the action is FaceMap_<take>; default: file stem)")
    k.add_argument("--render", metavar="DIR", default=None, help="also render frames to DIR as PNG")
    k.add_argument("--frames", metavar="A:B", default=None,
                   help="scene frames to render, A:B or A:B:STEP (default: every frame of the bake; frames past "
                        "the bake, e.g. of a take retimed to a slower scene, are left out with a note)")
    k.add_argument("--engine", choices=["WORKBENCH", "CYCLES"], default=None, type=str.upper,
                   help="render engine (default: the --blend's own, Workbench or Cycles; Workbench for the "
                        "default head, or where the .blend uses EEVEE, which needs a GPU)")
    k.add_argument("--resolution", metavar="WxH", default="256x256", help="render size (default 256x256)")
    k.add_argument("--samples", type=int, default=4, help="Cycles samples (default 4)")
    k.set_defaults(func=cmd_keyframe)

    e = subparsers.add_parser(
        "export", help="bake many takes; save .blend, .glb, .fbx and a weights CSV for each",
        description="For each trajectories file: bake it (as `facemap keyframe`), then save OUTDIR/<take>.blend, "
                    "OUTDIR/<take>.glb (glTF with morph-target animation), OUTDIR/<take>.fbx and "
                    "OUTDIR/<take>_weights.csv, with Blender's own exporters. A failing take does not stop the "
                    "others; the exit code is 1 if any failed. Prints a summary table.")
    e.add_argument("trajs", nargs="+", metavar="TRAJ.csv", help="trajectories files (CSV or JSON)")
    _common(e)
    e.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder (created if needed)")
    e.add_argument("--format", choices=_FORMATS, default="blender",
                   help="'blender' (default): the files above; 'livelinkface': only OUTDIR/<take>_livelinkface.csv, "
                        "ARKit's 52 blendshapes as an iPhone Live Link Face CSV, computed without Blender")
    e.set_defaults(func=cmd_export)


def _commands() -> ModuleType:
    try:
        from blender_addon import commands  # lazy: imports bpy
    except ModuleNotFoundError as e:
        if e.name != "bpy":
            raise
        raise FaceMapError("these commands need Blender's Python module: pip install bpy==5.0.1 "
                           "(Python 3.11)") from None
    return commands


def export_files(outdir: str | Path, trajs: list[str], fmt: str = "blender") -> list[Path]:
    """The files ``facemap export`` writes: OUTDIR/<take>.blend, .glb, .fbx and <take>_weights.csv per take
    (a repeated take name gets _2, _3.., as in ``blender_addon.commands.cmd_export``);
    OUTDIR/<take>_livelinkface.csv with ``fmt="livelinkface"``."""
    exts = ("_livelinkface.csv",) if fmt == "livelinkface" else (".blend", ".glb", ".fbx", "_weights.csv")
    seen: dict[str, int] = {}
    out = []
    for t in trajs:
        stem = Path(t).stem
        seen[stem] = seen.get(stem, 0) + 1
        if seen[stem] > 1:
            stem = f"{stem}_{seen[stem]}"
        out += [Path(outdir) / f"{stem}{ext}" for ext in exts]
    return out


def cmd_keyframe(args: argparse.Namespace) -> int:
    common.check_outputs(args.force, args.output, folders={args.render: ["frame_*.png", "render.json"]} if args.render else None)
    return _commands().cmd_keyframe(args)


def cmd_export(args: argparse.Namespace) -> int:
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise FaceMapError("the output must be a folder", outdir)
    fmt = args.format
    names = [p.name for p in export_files(outdir, args.trajs, fmt)]
    common.check_outputs(args.force, folders={outdir: names})
    if fmt == "livelinkface":
        return _export_livelinkface(args, export_files(outdir, args.trajs, fmt))
    return _commands().cmd_export(args)


def _export_livelinkface(args: argparse.Namespace, outputs: list[Path]) -> int:
    """``facemap export --format livelinkface``: each take as a Live Link Face CSV, without Blender."""
    if args.blend or args.object:
        raise FaceMapError("--format livelinkface writes ARKit's 52 blendshapes without Blender; "
                           "--blend and --object do not apply")
    m = load_mapping(args.map) if args.map else arkit.arkit_mapping(args.sign_mode or "signed")
    t = m.timing
    timing = Timing(t.neutral, t.neutral_frame, t.neutral_range, t.start_frame, t.retime, args.lost or t.lost)
    if args.neutral_frame is not None:
        timing.neutral, timing.neutral_frame = "frame", args.neutral_frame
    if args.neutral_range:
        a, _, b = args.neutral_range.partition(":")
        try:
            timing.neutral, timing.neutral_range = "range", (int(a), int(b or a))
        except ValueError:
            raise FaceMapError(f"--neutral-range must look like A:B, not {args.neutral_range!r}") from None
    ensure_dir(args.output)
    failed = 0
    for traj_path, out in zip(args.trajs, outputs, strict=True):
        try:
            curves = arkit.write_take_livelinkface(out, read_trajectories(traj_path), m, timing, args.sign_mode,
                                                   head=not args.no_head)
        except FaceMapError as e:
            failed += 1
            print(f"{Path(traj_path).stem}: FAILED - {e}", flush=True)
            continue
        notes = "".join(f"; {n}" for n in curves.plan.notes) + ("; head rotation" if curves.head else "")
        print(f"{out.stem}: ok - {len(curves.time_s)} rows, {len(curves.mapped)} of 52 ARKit shapes driven "
              f"({', '.join(curves.mapped)}){notes}", flush=True)
    print(f"\n{len(outputs) - failed} of {len(outputs)} take(s) exported to {args.output}"
          + (f"; {failed} failed" if failed else ""))
    return 1 if failed else 0
