"""``facemap batch``: the take list (TAKES.csv) and the per-take job, fit (§3.2) then bake (§3.3, Eq. 1) and export.

A job writes into a hidden folder beside ``OUTDIR/<take>`` and renames it into place when complete
(``take.json``, written last, marks it so). Blender is imported inside the worker only.
"""

from __future__ import annotations

import csv
import glob
import importlib
import json
import os
import shutil
import sys
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

from .errors import FaceMapError

#: The take list's columns: the first two are required.
COLUMNS = ("video", "model", "blend", "object", "map", "take")
#: Written last into a take's folder: the take is complete when it is there.
MARKER = "take.json"


@dataclass(frozen=True)
class BatchOptions:
    """What a batch passes to every take's bake: the default head for rows without a .blend, and the
    overrides of ``facemap export``'s ``--sign-mode`` and ``--lost`` (None: the mapping's)."""

    head: str = "default"
    sign_mode: str | None = None
    lost: str | None = None


@dataclass(frozen=True)
class Take:
    """One valid row of the take list (absolute paths)."""

    row: int  # line of TAKES.csv
    name: str  # the output folder's name, unique in the list
    video: str
    model: str
    blend: str | None = None
    object: str | None = None
    map: str | None = None


@dataclass(frozen=True)
class Problem:
    """A row that cannot be run, and why."""

    row: int
    name: str
    message: str


def _resolve(base: Path, text: str) -> str:
    p = Path(text).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def _names(rows: list[dict[str, str]]) -> list[str]:
    """A unique name per row: the ``take`` column, else the video's stem (``<folder>_<stem>`` where stems repeat),
    then ``_2``, ``_3``.. by order."""
    stems = [Path(r["video"]).stem or f"row{i + 1}" for i, r in enumerate(rows)]
    out: list[str] = []
    seen: dict[str, int] = {}
    for r, stem in zip(rows, stems):
        name = r.get("take") or (f"{Path(r['video']).parent.name}_{stem}" if stems.count(stem) > 1
                                 and Path(r["video"]).parent.name else stem)
        seen[name] = seen.get(name, 0) + 1
        out.append(name if seen[name] == 1 else f"{name}_{seen[name]}")
    return out


def read_takes(path: str | Path) -> tuple[list[Take], list[Problem]]:
    """The take list's valid rows and the problems of the others (each against its line).

    Checks every row before anything runs: the video and model exist, the model loads, the .blend and
    mapping preset (if given) exist and the preset loads. A rig object is checked only in the bake.
    """
    from .model.storage import load_model
    from .targets.mapping import load_mapping

    p = Path(path)
    if not p.is_file():
        raise FaceMapError("no such take list", p)
    base = p.resolve().parent
    with open(p, newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = [h.strip().lower() for h in next(reader, [])]
        if "video" not in header or "model" not in header:
            raise FaceMapError("the take list needs a header with at least the columns video,model", p, 1)
        unknown = [h for h in header if h not in COLUMNS]
        if unknown:
            raise FaceMapError(f"unknown column(s) {', '.join(unknown)} (the columns are {','.join(COLUMNS)})", p, 1)
        rows, lines = [], []
        for cells in reader:
            if not any(c.strip() for c in cells) or cells[0].strip().startswith("#"):
                continue
            rows.append({h: (cells[i].strip() if i < len(cells) else "") for i, h in enumerate(header)})
            lines.append(reader.line_num)
    if not rows:
        raise FaceMapError("the take list has no takes", p)
    loaded: dict[str, str | None] = {}  # file -> problem (None: loads)

    def check(kind: str, file: str, load: Any) -> str | None:
        if file not in loaded:
            try:
                load(file)
                loaded[file] = None
            except FaceMapError as e:
                loaded[file] = f"{kind} {file}: {e.message}"
        return loaded[file]

    takes, problems = [], []
    for line, row, name in zip(lines, rows, _names(rows)):
        v = _resolve(base, row["video"]) if row["video"] else ""
        m = _resolve(base, row["model"]) if row["model"] else ""
        blend = _resolve(base, row["blend"]) if row.get("blend") else None
        mp = _resolve(base, row["map"]) if row.get("map") else None
        why = None
        if not v:
            why = "no video given"
        elif not Path(v).is_file():
            why = f"no such video: {v}"
        elif not m:
            why = "no model given"
        elif not Path(m).is_file():
            why = f"no such model: {m}"
        elif blend and not Path(blend).is_file():
            why = f"no such .blend: {blend}"
        elif mp and not Path(mp).is_file():
            why = f"no such mapping preset: {mp}"
        else:
            why = check("model", m, load_model) or (check("mapping preset", mp, load_mapping) if mp else None)
        if why:
            problems.append(Problem(line, name, why))
        else:
            takes.append(Take(line, name, v, m, blend, row.get("object") or None, mp))
    return takes, problems


# --- outputs -----------------------------------------------------------------
def is_complete(outdir: str | Path, name: str) -> bool:
    """Whether ``OUTDIR/<name>`` holds a finished take: its marker and every file the marker lists."""
    d = Path(outdir) / name
    try:
        info = json.loads((d / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return all((d / f).is_file() for f in info.get("files", []))


def sweep_partials(outdir: str | Path, names: list[str]) -> list[Path]:
    """Remove the hidden work folders left by killed jobs of these takes; returns what was removed."""
    gone = []
    for name in names:
        for pattern in (f".{glob.escape(name)}.*.partial", f".{glob.escape(name)}.*.old"):
            for d in Path(outdir).glob(pattern):
                shutil.rmtree(d, ignore_errors=True)
                gone.append(d)
    return gone


def _publish(work: Path, final: Path) -> None:
    """Rename the finished work folder into place (an older complete take is moved aside first)."""
    if final.exists():
        old = final.with_name(f".{final.name}.{uuid.uuid4().hex[:8]}.old")
        os.replace(final, old)
        os.replace(work, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(work, final)


# --- the job (runs in a worker process) ------------------------------------------
_BLENDER: ModuleType | None = None
_BLENDER_LOCK = threading.Lock()  # bpy is not thread-safe: one bake at a time in a worker


def _blender() -> ModuleType:
    """``blender_addon.commands``, imported (with bpy) once per worker process, on its first bake."""
    global _BLENDER
    if _BLENDER is None:
        if "bpy" not in sys.modules:  # a worker spawned by a process that had imported bpy inherits its
            # script folders on sys.path, where bpy/scripts/modules/bpy would shadow the real module
            sys.path[:] = [p for p in sys.path if not ("scripts" in Path(p).parts
                                                        and {"bpy", "blender"} & set(Path(p).parts))]
        try:
            _BLENDER = importlib.import_module("blender_addon.commands")
        except ModuleNotFoundError as e:
            if e.name != "bpy":
                raise
            raise FaceMapError("the worker has no Blender Python module: pip install bpy==5.0.1 (Python 3.11)") \
                from None
    return _BLENDER


def _fit(take: Take, work: Path, threads: int | None) -> tuple[int, int]:
    """``facemap fit``'s tracking and writer: ``work/trajectories.csv``; returns (frames, lost)."""
    from .fit.threads import limited_threads
    from .fit.track import TrackWriter
    from .fit.tracking import fit_video
    from .io.video import VideoReader
    from .model.storage import load_model

    model = load_model(take.model)
    reader = VideoReader(take.video)
    writer = TrackWriter.for_model(work / "trajectories.csv", model, reader.size)
    try:
        with limited_threads(threads):
            track = fit_video(model, reader, keep=False, sink=writer, progress=False, threads=threads)
    except BaseException:
        writer.abort()
        raise
    writer.close()
    n = track.frames_read
    if track.truncated:
        raise FaceMapError(f"the video is corrupt or truncated: decoding stopped after {n} frames", take.video)
    return n, int(track.stats.get("lost", 0))


def _bake(take: Take, work: Path, options: BatchOptions) -> tuple[int, list[str]]:
    """``facemap export``'s per-take bake and exports into ``work``; returns (keys, file names)."""
    commands = _blender()
    bake = commands.BakeOptions(mapping=take.map, sign_mode=options.sign_mode, lost=options.lost, take_name=take.name)
    with _BLENDER_LOCK:
        try:
            result, files = commands.export_take(work / "trajectories.csv", work, take.name, bake, blend=take.blend,
                                                 object_name=take.object, head=options.head)
        except RuntimeError as e:  # a Blender exporter failed
            text = str(e).strip()
            raise FaceMapError(f"Blender: {text.splitlines()[-1] if text else e}") from None
    return len(result.shape_keys), [f.name for f in files]


def run_take(take: Take, outdir: str, options: BatchOptions = BatchOptions(), threads: int | None = 1) -> dict:
    """Fit, bake and export one take into ``OUTDIR/<take>/``; the summary row (failures are rows, not raises)."""
    t0 = time.perf_counter()
    row = {"take": take.name, "row": take.row, "status": "ok", "frames": "", "lost": "", "seconds": "", "detail": ""}
    final = Path(outdir) / take.name
    work = Path(outdir) / f".{take.name}.{uuid.uuid4().hex[:8]}.partial"
    work.mkdir(parents=True)
    try:
        frames, lost = _fit(take, work, threads)
        row.update(frames=frames, lost=lost)
        keys, files = _bake(take, work, options)
        info: dict[str, Any] = {"take": asdict(take), "frames": frames, "lost": lost, "keys": keys,
                "files": ["trajectories.csv", *files], "seconds": round(time.perf_counter() - t0, 3)}
        (work / f".{MARKER}.tmp").write_text(json.dumps(info, indent=1) + "\n")
        os.replace(work / f".{MARKER}.tmp", work / MARKER)
        _publish(work, final)
        row["detail"] = " ".join(info["files"])
    except FaceMapError as e:
        row.update(status="FAILED", detail=str(e))
    finally:
        shutil.rmtree(work, ignore_errors=True)
    row["seconds"] = f"{time.perf_counter() - t0:.1f}"
    return row


__all__ = ["COLUMNS", "MARKER", "BatchOptions", "Problem", "Take", "is_complete", "read_takes", "run_take",
           "sweep_partials"]
