"""What every ``facemap`` command shares: the overwrite policy, the global options, progress and notes.

Overwrite policy: a command never replaces an output silently. Before any work it checks every
file it would write (and, in an output folder, the files of the kinds it writes there); if one
exists the command stops with ``facemap: error: <path>: exists; pass --force to replace it``,
exit status 2, and writes nothing. With ``--force`` it replaces them, saying
``note: replacing <path>`` on stderr for each. ``facemap demo`` replaces its own outputs.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from .. import progress as core_progress
from ..errors import FaceMapError
from ..io.files import check_writable

PathLike = str | Path

_USER_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT}

FORCE_HELP = "replace output files that already exist (default: refuse, and write nothing)"


# --- options -------------------------------------------------------------------------------------
def add_force(p: argparse.ArgumentParser) -> None:
    """The ``--force`` option of a command that writes outputs."""
    p.add_argument("--force", action="store_true", help=FORCE_HELP)


def add_global_options(p: argparse.ArgumentParser, top: bool = False) -> None:
    """``--quiet`` and ``--debug``: on the top-level parser (``top``) and again on every command, so that
    they work before or after it (a command's copy has no default, so it never undoes the top-level one)."""
    default: Any = False if top else argparse.SUPPRESS
    p.add_argument("--debug", action="store_true", default=default, help="show tracebacks on errors")
    p.add_argument("--quiet", action="store_true", default=default, help="no progress bars")


# --- the overwrite policy ------------------------------------------------------------------------
def note(msg: str) -> None:
    print(f"note: {msg}", file=sys.stderr, flush=True)


def refuse_or_replace(existing: Sequence[Path], force: bool) -> None:
    """The policy itself, for outputs found to exist: refuse (the first named), or note each."""
    if existing and not force:
        raise FaceMapError("exists; pass --force to replace it", existing[0])
    for p in existing:
        note(f"replacing {p}")


def check_outputs(force: bool, *files: PathLike | None,
                  folders: Mapping[PathLike, Sequence[str]] | None = None) -> None:
    """Apply the overwrite policy before any work.

    ``files``: output files (None: not asked for); each must be writable (``cannot write X: <reason>``).
    ``folders``: output folder -> glob patterns of the files the command writes in it (exact names or
    e.g. ``frame_*.png``); a folder need not exist yet, but must not be a file.
    """
    existing: list[Path] = []
    for f in files:
        if f is None:
            continue
        p = check_writable(f)
        if p.exists():
            existing.append(p)
    for folder, patterns in (folders or {}).items():
        d = Path(folder)
        if d.exists() and not d.is_dir():
            raise FaceMapError("output folder path exists and is not a folder", d)
        if d.is_dir():
            for pat in patterns:
                existing += [q for q in sorted(d.glob(pat)) if q.is_file() and q not in existing]
    refuse_or_replace(existing, force)


def check_output_path(force: bool, path: PathLike, folder_patterns: Sequence[str]) -> None:
    """An output that is a file (with a suffix) or, without one, a folder of files matching ``folder_patterns``."""
    if Path(path).suffix:
        check_outputs(force, path)
    else:
        check_outputs(force, folders={path: folder_patterns})


def check_suffix(path: PathLike, suffixes: tuple[str, ...], what: str) -> Path:
    p = Path(path)
    if p.suffix.lower() not in suffixes:
        raise FaceMapError(f"{what} must end in {' or '.join(suffixes)}", p)
    return p


def parse_size(text: str, option: str, example: str, smallest: tuple[int, int],
               largest: tuple[int, int] | None = None) -> tuple[int, int]:
    """``WxH`` (e.g. ``example``) as (width, height), from ``smallest`` up to ``largest``; else a FaceMapError
    naming ``option``."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise FaceMapError(f"{option} must look like {example}, got {text!r}") from None
    if largest is not None and not (smallest[0] <= w <= largest[0] and smallest[1] <= h <= largest[1]):
        raise FaceMapError(f"{option} {text} is out of range ({smallest[0]}x{smallest[1]} to "
                           f"{largest[0]}x{largest[1]})")
    if w < smallest[0] or h < smallest[1]:
        raise FaceMapError(f"{option} {text} is too small (at least {smallest[0]}x{smallest[1]})")
    return w, h


def check_distinct(*paths: PathLike | None) -> None:
    names = [Path(p).resolve() for p in paths if p is not None]
    if len(set(names)) != len(names):
        raise FaceMapError("the output files must be different files")


# --- the appearance parameters c (fit and project write them with fit.track.write_params) ----------
PARAMS_HELP = "also write the appearance parameters c per frame (.npz: arrays frames, c; .csv: rows)"


# --- progress bars and notes from library code ---------------------------------------------------
class TqdmBar:
    """A tqdm bar on stderr for ``facemap_core.progress.Progress``; ``close_all`` ends the ones still open."""

    live: set[TqdmBar] = set()

    def __init__(self, total: int | None, label: str):
        from tqdm import tqdm

        self._bar = tqdm(total=total, desc=label, unit="frame", file=sys.stderr, dynamic_ncols=True,
                         mininterval=0.2, leave=True)
        TqdmBar.live.add(self)

    def update(self, n: int = 1) -> None:
        self._bar.update(n)

    def close(self) -> None:
        self._bar.close()
        TqdmBar.live.discard(self)

    @classmethod
    def close_all(cls) -> None:
        for bar in list(cls.live):
            bar.close()


def bars_wanted(quiet: bool) -> bool:
    return not quiet and os.environ.get("FACEMAP_PROGRESS") != "0" and sys.stderr.isatty()


@contextlib.contextmanager
def front_end(quiet: bool) -> Iterator[None]:
    """Show library progress as tqdm bars (unless quiet, or stderr is not a terminal) and library notes on
    stderr, for the duration of a command; restores what was installed before."""
    old_bar = core_progress.set_bar_factory(TqdmBar if bars_wanted(quiet) else None)
    old_note = core_progress.set_note_handler(note)
    try:
        yield
    finally:
        TqdmBar.close_all()
        core_progress.set_bar_factory(old_bar)
        core_progress.set_note_handler(old_note)


def commands(parser: argparse.ArgumentParser) -> Iterable[tuple[str, argparse.ArgumentParser]]:
    """(name, parser) of each command of the ``facemap`` parser."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def os_error_line(e: BaseException) -> str | None:
    """``<file>: <reason>`` for an OSError the system raised on a user's file (permission, full disk), else None."""
    if isinstance(e, OSError) and e.errno in _USER_ERRNOS and e.filename:
        return f"{e.filename}: {(e.strerror or type(e).__name__).lower()}"
    return None
