"""Checked, all-or-nothing outputs of the retargeting and montage commands: video paths and staged PNG folders."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.files import check_writable

#: Video files the retargeting writes, and reads backgrounds from.
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".avi")


def check_video_output(path: str | Path, what: str = "output video") -> Path:
    p = check_writable(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise FaceMapError(f"the {what} must be a video file ({', '.join(VIDEO_SUFFIXES)}), got {p.suffix or 'no suffix'!r}",
                           p)
    return p


def check_png_dir(path: str | Path) -> Path:
    """A folder for PNG frames: existing and writable, or creatable."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise FaceMapError("PNG output path exists and is not a folder", p)
        if not os.access(p, os.W_OK):
            raise FaceMapError("cannot write PNG frames here: the folder is not writable", p)
        return p
    parent = p.parent if str(p.parent) else Path(".")
    anc = parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK):
        raise FaceMapError("cannot create the PNG folder here (its parent is missing or not writable)", p)
    return p


def distinct_outputs(paths: Sequence[Path | None]) -> None:
    seen: dict[str, Path] = {}
    for p in paths:
        if p is None:
            continue
        key = os.path.abspath(p)
        if key in seen:
            raise FaceMapError("the same path is given for two outputs", p)
        seen[key] = p


class PngStage:
    """PNGs written into a hidden folder beside the destination, moved in only on ``commit``."""

    def __init__(self, dest: str | Path, prefix: str = "frame_"):
        self.dest = check_png_dir(dest)
        self.prefix = prefix
        anchor = self.dest.parent if str(self.dest.parent) else Path(".")
        while not anchor.exists():
            anchor = anchor.parent
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.partial-", dir=anchor))
        self.names: list[str] = []

    def write(self, index: int, image: np.ndarray) -> None:
        name = f"{self.prefix}{index:04d}.png"
        if not cv2.imwrite(str(self.tmp / name), image):
            raise FaceMapError("cannot write PNG frame", self.dest / name)
        self.names.append(name)

    def write_named(self, name: str, image: np.ndarray) -> None:
        if not cv2.imwrite(str(self.tmp / name), image):
            raise FaceMapError("cannot write PNG", self.dest / name)
        self.names.append(name)

    def commit(self) -> list[Path]:
        self.dest.mkdir(parents=True, exist_ok=True)
        out = []
        for name in self.names:
            os.replace(self.tmp / name, self.dest / name)
            out.append(self.dest / name)
        shutil.rmtree(self.tmp, ignore_errors=True)
        return out

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)

