"""Atomic file writing (a failure never leaves a half-written file behind) and checked reading."""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import FaceMapError

#: errno values that mean "this place cannot be written", whatever the code that met them.
_UNWRITABLE = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.ENOENT, errno.ENOTDIR,
               errno.EISDIR}


def _reason(e: OSError, parent: Path) -> str:
    if e.errno == errno.ENOENT and parent.is_dir():
        return "the folder does not accept new files"
    if e.errno in (errno.EACCES, errno.EPERM):
        return "permission denied"
    return (e.strerror or type(e).__name__).lower()


def _unwritable(p: Path, reason: str) -> FaceMapError:
    return FaceMapError(f"cannot write {p}: {reason}")


def _check_place(p: Path) -> Path:
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise _unwritable(p, "the folder does not exist" if not parent.exists() else f"{parent} is not a folder")
    if p.is_dir():
        raise _unwritable(p, "it is a folder")
    if not os.access(parent, os.W_OK):
        raise _unwritable(p, "the folder is not writable")
    return parent


def check_writable(path: str | Path) -> Path:
    """Fail early, naming the path, if a file cannot be written at ``path`` (``cannot write X: <reason>``).

    The folder must exist, ``path`` must not be a folder, and a file must be creatable there (tried).
    """
    p = Path(path)
    parent = _check_place(p)
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=parent)
    except OSError as e:
        raise _unwritable(p, _reason(e, parent)) from None
    os.close(fd)
    os.unlink(probe)
    return p


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` only on success."""
    p = Path(path)
    parent = _check_place(p)  # creating the temporary file below is the rest of check_writable
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=suffix if suffix is not None else p.suffix,
                                   dir=parent)
    except OSError as e:
        raise _unwritable(p, _reason(e, parent)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp makes 0600; give the file the usual permissions
    try:
        yield tmp_path
        os.replace(tmp_path, p)
    except OSError as e:
        ours = getattr(e, "filename", None) in (str(tmp_path), str(p))
        if (ours and e.errno in _UNWRITABLE) or e.errno in (errno.ENOSPC, errno.EDQUOT, errno.EROFS):
            raise _unwritable(p, _reason(e, parent)) from None
        raise
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def _noun(what: str) -> str:
    return what if what.endswith(("file", "preset")) else f"{what} file"


def read_text(path: str | Path, what: str, allow_empty: bool = False) -> str:
    """The text of a file that must exist and (unless ``allow_empty``) not be empty; errors name the file.

    ``what`` names the kind of file expected (``"landmarks file"``), for the messages.
    """
    p = Path(path)
    if not p.exists():
        raise FaceMapError(f"no such {_noun(what)}", p)
    if p.is_dir():
        raise FaceMapError(f"is a folder, not a {_noun(what)}", p)
    try:
        text = p.read_text()
    except UnicodeDecodeError:
        raise FaceMapError(f"not a text file (binary data); expected a {_noun(what)}", p) from None
    except OSError as e:
        raise FaceMapError(f"cannot read {_noun(what)}: {(e.strerror or type(e).__name__).lower()}", p) from None
    if "\0" in text[:8192]:
        raise FaceMapError(f"not a text file (binary data); expected a {_noun(what)}", p)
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
        raise FaceMapError(f"cannot create the {what} {p}: {_reason(e, p.parent)}") from None
    return p


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
