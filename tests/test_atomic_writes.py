"""Atomic writes (``io.files.atomic_path``): the target is whole at every moment, and no temporary file stays."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from facemap_core.errors import FaceMapError
from facemap_core.io.files import atomic_path, write_bytes_atomic, write_text_atomic

OLD = "the old, complete content\n"


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_target_keeps_its_old_content_until_the_write_succeeds(tmp_path: Path):
    target = tmp_path / "out.csv"
    target.write_text(OLD)
    with atomic_path(target) as tmp:
        assert tmp != target and tmp.parent == target.parent  # beside it, so the rename is atomic
        assert tmp.suffix == ".csv"  # writers that choose a format by suffix see the target's
        tmp.write_text("new content, half written")
        assert target.read_text() == OLD  # in progress: the target is untouched
        tmp.write_text("new content, complete\n")
        assert target.read_text() == OLD
    assert target.read_text() == "new content, complete\n"
    assert _listing(tmp_path) == ["out.csv"]  # no temporary file left


def test_failure_inside_the_block_leaves_the_old_file_and_no_temporary(tmp_path: Path):
    target = tmp_path / "model.npz"
    target.write_text(OLD)
    with pytest.raises(RuntimeError, match="disk on fire"), atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, a=np.arange(10))
        raise RuntimeError("disk on fire")
    assert target.read_text() == OLD
    assert _listing(tmp_path) == ["model.npz"]


def test_a_new_file_is_absent_while_written_and_after_a_failure(tmp_path: Path):
    target = tmp_path / "new.json"
    with pytest.raises(ValueError), atomic_path(target) as tmp:
        tmp.write_text("{")
        assert not target.exists()
        raise ValueError("bad value")
    assert not target.exists() and _listing(tmp_path) == []
    with atomic_path(target, suffix=".tmp") as tmp:
        assert tmp.suffix == ".tmp" and not target.exists()
        tmp.write_text("{}")
        assert not target.exists()
    assert target.read_text() == "{}" and _listing(tmp_path) == ["new.json"]


def test_written_file_has_the_usual_permissions(tmp_path: Path):
    umask = os.umask(0o022)
    try:
        write_bytes_atomic(tmp_path / "b.bin", b"\x00\x01")
    finally:
        os.umask(umask)
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "b.bin").stat().st_mode & 0o777 == 0o644  # not mkstemp's 0600


def test_write_helpers_fail_without_touching_the_target(tmp_path: Path):
    target = tmp_path / "t.txt"
    target.write_text(OLD)
    with pytest.raises(TypeError):
        write_text_atomic(target, b"bytes are not text")  # type: ignore[arg-type]  # the wrong type on purpose
    with pytest.raises(TypeError):
        write_bytes_atomic(target, "text is not bytes")  # type: ignore[arg-type]  # the wrong type on purpose
    assert target.read_text() == OLD and _listing(tmp_path) == ["t.txt"]
    write_text_atomic(target, "replaced\n")
    assert target.read_text() == "replaced\n" and _listing(tmp_path) == ["t.txt"]


def test_unwritable_places_are_refused_before_anything_is_created(tmp_path: Path):
    with pytest.raises(FaceMapError, match="folder does not exist"), atomic_path(tmp_path / "no" / "x.csv"):
        pass
    (tmp_path / "d").mkdir()
    with pytest.raises(FaceMapError, match="it is a folder"), atomic_path(tmp_path / "d"):
        pass
    assert _listing(tmp_path) == ["d"] and _listing(tmp_path / "d") == []
