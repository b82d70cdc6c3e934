"""``facemap batch``: fit, bake and export many takes at once on dask.distributed workers."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import os
import sys
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import FaceMapError
from ..targets.mapping import LOST_POLICIES, SIGN_MODES
from . import common

if TYPE_CHECKING:
    from ..batch import BatchOptions

BATCH_HELP = """\
Run every take of TAKES.csv through `facemap fit` and `facemap export` on a
dask.distributed cluster: a local cluster of worker processes (one per core,
or --workers N), or an existing one (--scheduler tcp://HOST:PORT).

TAKES.csv has a header and one row per take: video,model[,blend,object,map]
(and optionally take, the output folder's name; by default the video's stem).
Relative paths are relative to the CSV's folder. Every row is checked first;
a bad row is reported against its line and the other takes still run.

Each take writes OUTDIR/<take>/: trajectories.csv, <take>.blend, <take>.glb,
<take>.fbx, <take>_weights.csv and take.json. The folder appears only when the
take is complete; a re-run skips complete takes (--force redoes them). A take
whose worker dies is run again on another worker. Exit status 1 if any take
failed or was invalid.
"""

COLUMNS = ["take", "status", "frames", "lost", "seconds", "detail"]


@contextlib.contextmanager
def _client(args: argparse.Namespace) -> Iterator[Any]:
    from distributed import Client, LocalCluster

    if args.scheduler:
        with Client(args.scheduler) as client:
            yield client
        return
    n = args.workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=logging.CRITICAL) as cluster, Client(cluster) as client:
        yield client


def _failed(name: str, row: int, detail: str) -> dict:
    return {"take": name, "row": row, "status": "FAILED", "frames": "", "lost": "", "seconds": "", "detail": detail}


def _run(args: argparse.Namespace, todo: list, outdir: Path, options: BatchOptions) -> list[dict]:
    from distributed import KilledWorker, as_completed
    from tqdm import tqdm

    from ..batch import run_take

    rows = []
    with _client(args) as client:
        tag = uuid.uuid4().hex[:8]
        futures = {client.submit(run_take, t, str(outdir.resolve()), options, key=f"facemap-take-{t.name}-{tag}",
                                 retries=args.retries, pure=False): t for t in todo}
        bar = tqdm(as_completed(futures), total=len(futures), desc="takes", unit="take", file=sys.stderr,
                   disable=not common.bars_wanted(args.quiet))
        for fut in bar:
            t = futures[fut]
            try:
                row = fut.result()
            except KilledWorker:
                row = _failed(t.name, t.row, "its worker died each time it ran it")
            except Exception as e:  # an unexpected error, after the retries
                row = _failed(t.name, t.row, f"{type(e).__name__}: {e}")
            rows.append(row)
            where = f"{args.takes}:{t.row}: " if row["status"] != "ok" else ""
            bar.write(f"{where}{row['take']}: {row['status']}" + (f" - {row['detail']}" if row["status"] != "ok"
                                                                   else f" ({row['frames']} frames)"))
    return rows


def cmd_batch(args: argparse.Namespace) -> int:
    from ..batch import MARKER, BatchOptions, is_complete, read_takes, sweep_partials

    if args.workers is not None and args.workers < 1:
        raise FaceMapError(f"--workers must be at least 1, got {args.workers}")
    if args.workers is not None and args.scheduler:
        raise FaceMapError("--workers starts a local cluster; it cannot go with --scheduler")
    outdir = Path(args.output)
    if outdir.exists() and not outdir.is_dir():
        raise FaceMapError("the output must be a folder", outdir)
    takes, problems = read_takes(args.takes)
    rows = []
    for p in problems:
        print(f"{args.takes}:{p.row}: {p.message}", file=sys.stderr)
        rows.append({**_failed(p.name, p.row, f"{args.takes}:{p.row}: {p.message}"), "status": "invalid"})
    todo = []
    for t in takes:
        final = outdir / t.name
        if not args.force and is_complete(outdir, t.name):
            info = json.loads((final / MARKER).read_text())
            rows.append({"take": t.name, "row": t.row, "status": "skipped", "frames": info.get("frames", ""),
                         "lost": info.get("lost", ""), "seconds": "", "detail": "complete from an earlier run"})
        elif final.exists() and not args.force:
            rows.append(_failed(t.name, t.row, f"{final} exists but is not a complete take; pass --force to redo it"))
        else:
            todo.append(t)
    options = BatchOptions(head=args.head, sign_mode=args.sign_mode, lost=args.lost)
    if todo:
        outdir.mkdir(parents=True, exist_ok=True)
        sweep_partials(outdir, [t.name for t in todo])
        try:
            rows += _run(args, todo, outdir, options)
        finally:
            sweep_partials(outdir, [t.name for t in todo])
    rows.sort(key=lambda r: r["row"])
    print()
    print(common_table(rows))
    bad = sum(r["status"] not in ("ok", "skipped") for r in rows)
    done = sum(r["status"] == "ok" for r in rows)
    skipped = sum(r["status"] == "skipped" for r in rows)
    print(f"\n{done} take(s) done, {skipped} skipped (complete), {bad} failed or invalid -> {outdir}")
    return 1 if bad else 0


def common_table(rows: list[dict]) -> str:
    """The summary table (the layout of ``facemap export``'s)."""
    widths = {c: max(len(c), *(len(str(r[c])) for r in rows)) if rows else len(c) for c in COLUMNS}
    head = "  ".join(c.ljust(widths[c]) for c in COLUMNS).rstrip()
    sep = "  ".join("-" * widths[c] for c in COLUMNS)
    body = ["  ".join(str(r[c]).ljust(widths[c]) for c in COLUMNS).rstrip() for r in rows]
    return "\n".join([head, sep, *body])


def register(subparsers: Any) -> None:
    """Add the ``batch`` command to an argparse subparsers object."""
    from .blender import _HEADS

    p = subparsers.add_parser("batch", help="fit, bake and export many takes at once (dask.distributed)",
                              description=BATCH_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("takes", metavar="TAKES.csv", help="the take list: video,model[,blend,object,map]")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="output folder (a folder per take)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="run on this existing dask scheduler's workers instead of a local cluster")
    p.add_argument("--retries", type=int, default=1,
                   help="times a take that raised an unexpected error is run again (default 1); a take whose "
                        "worker died is rerun by the scheduler in any case")
    p.add_argument("--head", choices=_HEADS, default="default", help="default head for rows without a blend")
    p.add_argument("--sign-mode", choices=SIGN_MODES, default=None, help="as `facemap export --sign-mode`")
    p.add_argument("--lost", choices=LOST_POLICIES, default=None, help="as `facemap export --lost`")
    common.add_force(p)
    p.set_defaults(func=cmd_batch)


__all__ = ["register", "cmd_batch"]
