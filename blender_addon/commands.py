"""The ``facemap keyframe`` and ``facemap export`` handlers (``facemap_core.cli.blender`` parses their arguments)."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import bpy

from ._core import FaceMapError
from ._core import mapping as core_mapping
from .bake import BakeResult
from .export import check_output, export_fbx, export_gltf, export_weights_csv, save_blend
from .render import render_frames
from .scene import DEFAULT_HEAD_NAME, find_object, open_scene, ready_to_render
from .takes import BakeOptions, bake_take, load_trajectories


def parse_frames(text: str) -> range:
    """``A:B`` (inclusive) or ``A:B:STEP`` or a single frame ``A``."""
    try:
        parts = [int(x) for x in text.split(":")]
    except ValueError:
        raise FaceMapError(f"--frames must look like A:B or A:B:STEP, not {text!r}") from None
    if len(parts) == 1:
        parts = [parts[0], parts[0]]
    if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] <= 0) or parts[1] < parts[0]:
        raise FaceMapError(f"--frames must look like A:B or A:B:STEP with A <= B, not {text!r}")
    return range(parts[0], parts[1] + 1, parts[2] if len(parts) == 3 else 1)


def parse_resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise FaceMapError(f"--resolution must look like WxH, e.g. 256x256, not {text!r}") from None
    if w < 8 or h < 8:
        raise FaceMapError(f"--resolution {text!r} is too small")
    return w, h


def bake_options(args: argparse.Namespace, take_name: str) -> BakeOptions:
    """The bake flags of ``facemap keyframe`` / ``facemap export`` (``facemap_core.cli.blender._common``)."""
    fr = parse_frames(args.neutral_range) if args.neutral_range else None
    return BakeOptions(mapping=args.map or None, sign_mode=args.sign_mode, lost=args.lost,
                       start_frame=args.start_frame, neutral_frame=args.neutral_frame,
                       neutral_range=(fr.start, fr.stop - 1) if fr else None, retime=False if args.no_retime else None,
                       head=not args.no_head, head_bone=args.head_bone, take_name=take_name)


def describe_mapping(m: core_mapping.Mapping, title: str = "mapping") -> str:
    """One line: ``title: smile -> mouthSmile_L + mouthSmile_R, ...; unmatched actions: ...``."""
    pos: dict[str, list[str]] = {}
    neg: dict[str, list[str]] = {}
    for e in m.entries:
        pos.setdefault(e.action, [])
        (pos if e.side == "positive" else neg).setdefault(e.action, []).append(e.shape_key)
    parts = []
    for a, keys in pos.items():
        s = f"{a} -> {' + '.join(keys) or '(nothing)'}"
        if a in neg:
            s += f" / negative part -> {' + '.join(neg[a])}"
        parts.append(s)
    un = core_mapping.unmatched_actions(m)
    return f"{title} ({m.sign_mode}): " + ", ".join(parts) + (f"; unmatched actions: {', '.join(un)}" if un else "")


def cmd_keyframe(args: argparse.Namespace) -> int:
    """``facemap keyframe``: bake one take into a copy of a .blend, optionally render frames."""
    out = check_output(args.output, args.force)
    if not out.suffix.lower() == ".blend":
        raise FaceMapError("the output must be a .blend file", out)
    if args.blend and Path(args.blend).resolve() == out.resolve() and not args.force:
        raise FaceMapError("the output would replace the input .blend; choose another -o", out)
    render_frames_arg = parse_frames(args.frames) if args.frames else None
    resolution = parse_resolution(args.resolution)
    traj = load_trajectories(args.traj)  # fail fast, before Blender loads anything
    if args.map:
        core_mapping.load_mapping(args.map)
    open_scene(args.blend, args.head, fps=traj.fps)
    obj = find_object(args.object or (None if args.blend else DEFAULT_HEAD_NAME))
    options = bake_options(args, args.take or Path(args.traj).stem)
    t0 = time.perf_counter()
    result = bake_take(obj, traj, options)
    dt = time.perf_counter() - t0
    print(result.message)
    if result.mapping is not None and not args.map:
        print(describe_mapping(result.mapping, "auto-matched by name"))
    for n in ready_to_render(bpy.context.scene, obj):
        print(f"note: {n}, so that the saved .blend renders with F12")
    save_blend(out, force=args.force)
    print(f"saved {out} (bake {dt:.3f} s{'' if args.blend else ', default head'})")
    if args.render:
        first, last = int(result.frame_range[0]), int(math.ceil(result.frame_range[1]))
        frames = list(render_frames_arg or range(first, last + 1))
        inside = [f for f in frames if first <= f <= last]
        if len(inside) < len(frames):
            span = f"scene frames {first}-{last}" + _retimed(len(traj), traj.fps)
            if not inside:
                raise FaceMapError(f"--frames {args.frames} lies outside the bake ({span}): no frame to render")
            print(f"note: --frames {args.frames} asks for {len(frames) - len(inside)} frame(s) past the bake "
                  f"({span}): rendering the {len(inside)} inside it", file=sys.stderr)
        engine, why = render_engine(args.engine, bpy.context.scene, bool(args.blend))
        if why:
            print(f"note: {why}", file=sys.stderr)
        paths = render_frames(args.render, inside, obj=obj, engine=engine, resolution=resolution,
                              samples=args.samples)
        print(f"rendered {len(paths)} frame(s) with {engine} to {args.render}")
    return 0


def _retimed(n_frames: int, take_fps: float) -> str:
    """``, the take's N frames at X fps retimed to the scene's Y fps`` where the bake retimed it, else ``''``."""
    scene_fps = float(bpy.context.scene.render.fps) / float(bpy.context.scene.render.fps_base)
    if abs(scene_fps - take_fps) < 1e-6:
        return ""
    return f": the take's {n_frames} frames at {take_fps:g} fps, retimed to the scene's {scene_fps:g} fps"


def render_engine(asked: str | None, scene: bpy.types.Scene, users_blend: bool) -> tuple[str, str]:
    """The engine ``--render`` uses, and a note where it is not the one asked for or the scene's own.

    ``--engine`` wins; else a user's .blend renders with its own engine (Workbench or Cycles: EEVEE needs a
    GPU, which headless Blender lacks, so it falls back to Workbench), a fresh scene with Workbench."""
    if asked:
        return asked.upper(), ""
    own = {"BLENDER_WORKBENCH": "WORKBENCH", "CYCLES": "CYCLES"}.get(scene.render.engine)
    if not users_blend:
        return "WORKBENCH", ""
    if own is None:
        return "WORKBENCH", (f"the .blend renders with {scene.render.engine}, which needs a GPU: rendering with "
                             "WORKBENCH (pass --engine CYCLES for a path-traced render)")
    return own, ""


def export_take(traj_path: str | Path, outdir: Path, stem: str, options: BakeOptions, *, blend: str | None = None,
                object_name: str | None = None, head: str = "default", force: bool = False,
                ) -> tuple[BakeResult, list[Path]]:
    """One take of ``facemap export`` (and of ``facemap batch``): bake it into ``blend`` (read only) or a fresh
    scene with the default ``head``, then save ``outdir/<stem>.blend``, ``.glb``, ``.fbx`` and
    ``<stem>_weights.csv``; returns the bake and the files."""
    traj = load_trajectories(traj_path)
    open_scene(blend, head, fps=traj.fps)
    obj = find_object(object_name or (None if blend else DEFAULT_HEAD_NAME))
    result = bake_take(obj, traj, options)
    ready_to_render(bpy.context.scene, obj)
    files = [save_blend(outdir / f"{stem}.blend", force),
             export_gltf(outdir / f"{stem}.glb", take_name=stem, force=force),
             export_fbx(outdir / f"{stem}.fbx", force=force),
             export_weights_csv(outdir / f"{stem}_weights.csv", obj, force=force)]
    return result, files


def cmd_export(args: argparse.Namespace) -> int:
    """``facemap export``: for each take, a .blend, a .glb, an .fbx and a weights CSV; then a summary."""
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise FaceMapError("the output must be a folder", outdir)
    if args.map:
        core_mapping.load_mapping(args.map)
    if args.blend and not Path(args.blend).is_file():
        raise FaceMapError("no such .blend file", args.blend)
    outdir.mkdir(parents=True, exist_ok=True)
    rows = []
    stems: dict[str, int] = {}
    for traj_path in args.trajs:
        stem = Path(traj_path).stem
        stems[stem] = stems.get(stem, 0) + 1
        if stems[stem] > 1:
            stem = f"{stem}_{stems[stem]}"
        t0 = time.perf_counter()
        row = {"take": stem, "status": "ok", "frames": "", "keys": "", "seconds": "", "detail": ""}
        try:
            result, files = export_take(traj_path, outdir, stem, bake_options(args, stem), blend=args.blend,
                                        object_name=args.object, head=args.head, force=args.force)
            row.update(frames=str(result.n_frames), keys=str(len(result.shape_keys)),
                       detail=" ".join(f.name for f in files))
        except FaceMapError as e:
            row.update(status="FAILED", detail=str(e))
        except RuntimeError as e:  # a Blender exporter failed
            row.update(status="FAILED", detail=f"Blender: {str(e).strip().splitlines()[-1] if str(e).strip() else e}")
        row["seconds"] = f"{time.perf_counter() - t0:.1f}"
        rows.append(row)
        print(f"{row['take']}: {row['status']}" + (f" - {row['detail']}" if row["status"] != "ok" else ""),
              flush=True)
    print()
    print(format_table(rows, ["take", "status", "frames", "keys", "seconds", "detail"]))
    failed = sum(r["status"] != "ok" for r in rows)
    print(f"\n{len(rows) - failed} of {len(rows)} take(s) exported to {outdir}"
          + (f"; {failed} failed" if failed else ""))
    return 1 if failed else 0


def format_table(rows: list[dict[str, str]], cols: list[str]) -> str:
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) if rows else len(c) for c in cols}
    line = "  ".join(c.ljust(widths[c]) for c in cols).rstrip()
    sep = "  ".join("-" * widths[c] for c in cols)
    body = ["  ".join(str(r[c]).ljust(widths[c]) for c in cols).rstrip() for r in rows]
    return "\n".join([line, sep, *body])
