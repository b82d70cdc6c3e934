"""Atomic file writing: a failure never leaves a half-written file behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import FaceMapError


def check_writable(path: str | Path) -> Path:
    """Fail early, naming the path, if ``path``'s folder does not exist or cannot be written."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.exists():
        raise FaceMapError("cannot write here: the folder does not exist", p)
    if not os.access(parent, os.W_OK):
        raise FaceMapError("cannot write here: the folder is not writable", p)
    if p.exists() and p.is_dir():
        raise FaceMapError("cannot write here: it is a folder", p)
    return p


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success."""
    p = check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix if suffix is not None else p.suffix, dir=p.parent or ".")
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, p)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def read_text(path: str | Path, what: str, allow_empty: bool = False) -> str:
    """The text of a file that must exist and (unless ``allow_empty``) not be empty; errors name the file."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise FaceMapError(f"cannot read {what}: {e}", p) from None
    if not allow_empty and not text.strip():
        raise FaceMapError(f"{what} is empty", p)
    return text


def ensure_dir(path: str | Path, what: str = "output folder") -> Path:
    """Create folder ``path`` (and parents) or fail with a message naming it."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise FaceMapError(f"{what} path exists and is not a folder", p)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise FaceMapError(f"cannot create the {what}: {e.strerror}", p) from None
    return p


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
