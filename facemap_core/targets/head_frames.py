"""The 3D head's rendered frames for a montage, looked up by the take's frame (and time, via ``render.json``)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.video import VideoReader
from .outputs import VIDEO_SUFFIXES

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def _render_info(folder: Path) -> dict | None:
    """The ``render.json`` that the Blender renders leave beside their PNGs (scene rate, first frame), if any."""
    p = folder / "render.json"
    if not p.is_file():
        return None
    try:
        info = json.loads(p.read_text())
        float(info["fps"]), int(info["frame_start"])
    except (ValueError, KeyError, TypeError):
        raise FaceMapError("not a FaceMap render description (needs fps and frame_start)", p) from None
    return info


class HeadSource:
    """Head render frames looked up by source frame index (see the module notes)."""

    def __init__(self, path: str | Path, source_fps: float, head_start: int | None = None,
                 head_fps: float | None = None):
        self.path = Path(path)
        self.source_fps = source_fps
        self.head_fps = head_fps
        self._reader: Iterator[np.ndarray] | None = None
        self._pos = -1
        self._last: np.ndarray | None = None
        if self.path.is_dir():
            files: dict[int, Path] = {}
            for p in sorted(self.path.iterdir()):
                m = re.search(r"(\d+)$", p.stem)
                if p.suffix.lower() in IMAGE_SUFFIXES and m:
                    files.setdefault(int(m.group(1)), p)
            if not files:
                raise FaceMapError("no numbered PNG frames (such as frame_0001.png) in this folder", self.path)
            self.files = files
            info = _render_info(self.path)
            if info and head_fps is None:
                self.head_fps = float(info["fps"])  # frames rendered by `facemap keyframe --render`: pair by time
            if head_start is None and info:
                head_start = int(info["frame_start"])
            self.start = head_start if head_start is not None else (0 if 0 in files else 1)
            self.kind = "folder"
        elif self.path.is_file() and self.path.suffix.lower() in VIDEO_SUFFIXES:
            reader = VideoReader(self.path)
            self.head_fps = head_fps or reader.fps
            self._video = reader
            self.start = head_start or 0
            self.kind = "video"
        elif not self.path.exists():
            raise FaceMapError("no such head frames folder or video", self.path)
        else:
            raise FaceMapError(f"head frames must be a folder of PNGs or a video ({', '.join(VIDEO_SUFFIXES)})",
                               self.path)

    def _index(self, i: int) -> int:
        if self.head_fps:
            return self.start + int(round(i / self.source_fps * self.head_fps))
        return self.start + i

    def get(self, i: int) -> np.ndarray | None:
        n = self._index(i)
        if self.kind == "folder":
            p = self.files.get(n)
            if p is None:
                return None
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is None:
                raise FaceMapError("cannot read this head frame", p)
            return img
        if self._reader is None:
            self._reader = iter(self._video)
        while self._pos < n:
            try:
                self._last = next(self._reader)
            except StopIteration:
                return None
            self._pos += 1
        return self._last if self._pos == n else None

    def close(self) -> None:
        if self.kind == "video":
            self._video.close()


# ----------------------------------------------------------------------------- drawing
