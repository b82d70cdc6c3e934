"""Side-by-side montage of a performance and the faces it drives (Fig. 9).

Each montage frame puts, left to right, the source video (the performer), the
target appearance model's retargeted video (§3.2) and, when given, the 3D head
rendered by the Blender add-on (§3.3), each panel under a title bar, with the
frame number and time in a footer. Panels are scaled to a common height.

The Fig. 9 sheet (``fig9_montage.png`` in the PNG folder) is the paper's own
layout: one row per face (performer, target model, 3D head) and one column per
chosen frame.

Head frames. A video is matched to the source by time (its own frame rate).
A folder of PNGs (``facemap keyframe --render DIR`` writes ``frame_0001.png``..)
is matched by the number at the end of each file name: source frame ``i``
shows head frame ``head_start + i`` (``head_start`` defaults to 1, Blender's
first frame, or 0 if there is a frame numbered 0). If the head frames were
retimed to another frame rate (the add-on resamples to the scene's rate,
24 fps by default, unless told not to), pass ``head_fps``: source frame ``i``
then shows head frame ``head_start + round(i / source_fps * head_fps)``.
A source frame with no head frame shows a "no render" panel. Without a head
the montage has two columns.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from ..io.video import VideoReader, VideoWriter
from ..progress import Progress
from .head_frames import HeadSource
from .outputs import PngStage, check_png_dir, check_video_output
from .panels import compose, placeholder, sheet

DEFAULT_TITLES = ("performer (source video)", "target appearance model", "3D head (Blender)")
SHEET_NAME = "fig9_montage.png"
SHEET_COLUMNS = 6
MAX_SHEET_COLUMNS = 8



@dataclass
class MontageSummary:
    output: Path | None
    n_frames: int
    fps: float
    size: tuple[int, int]
    columns: int
    head_frames_missing: int = 0
    png_files: list[Path] = field(default_factory=list)
    sheet: Path | None = None
    notes: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        w, h = self.size
        what = f"montage of {self.n_frames} frames, {self.columns} columns ({w}x{h}, {self.fps:g} fps)"
        out = [f"{what} -> {self.output}" if self.output else what]
        if self.png_files:
            out.append(f"  PNG frames: {len([p for p in self.png_files if p != self.sheet])} in "
                       f"{self.png_files[0].parent}/")
        if self.sheet is not None:
            out.append(f"  Fig. 9 sheet: {self.sheet}")
        if self.head_frames_missing:
            out.append(f"  note: {self.head_frames_missing} frame(s) had no head render ('no render' panel)")
        out += [f"  note: {n}" for n in self.notes]
        return out


# ----------------------------------------------------------------------------- frame lists
def parse_frames(text: str) -> list[int]:
    """``"0,50,100"``, ranges ``"10-20"`` / ``"10:20"`` (inclusive) and steps ``"0:299:30"``, comma-separated."""
    out: list[int] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        m = re.fullmatch(r"(\d+)(?:[-:](\d+)(?::(\d+))?)?", part)
        if not m:
            raise FaceMapError(f"bad frame list item {part!r}: use N, A-B, A:B or A:B:STEP, comma-separated")
        a = int(m.group(1))
        if m.group(2) is None:
            out.append(a)
            continue
        b, step = int(m.group(2)), int(m.group(3) or 1)
        if b < a or step < 1:
            raise FaceMapError(f"bad frame range {part!r}")
        out.extend(range(a, b + 1, step))
    if not out:
        raise FaceMapError(f"empty frame list {text!r}")
    return sorted(set(out))


# ----------------------------------------------------------------------------- head frames
def expressive_frames(values: np.ndarray, n: int = SHEET_COLUMNS, min_gap: int = 5) -> list[int]:
    """Frame indices for a Fig. 9 sheet: the most neutral frame, then the peaks of the strongest actions.

    ``values`` (F, A) are action trajectories (NaN allowed). Each pick is at least ``min_gap`` frames from
    the others; returned in time order.
    """
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0)
    if v.ndim != 2 or not len(v):
        raise FaceMapError("no trajectory values to pick frames from")
    picks = [int(np.argmin(np.abs(v).sum(axis=1)))]
    order = np.argsort(-v.max(axis=0), kind="stable")
    for a in order:
        if len(picks) >= n:
            break
        for f in np.argsort(-v[:, a], kind="stable"):
            if v[f, a] <= 0.2:
                break
            if all(abs(int(f) - p) >= min_gap for p in picks):
                picks.append(int(f))
                break
    return sorted(picks)


def _pick(frames: Sequence[int], n: int) -> list[int]:
    if len(frames) <= n:
        return list(frames)
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    return [frames[i] for i in idx]


def montage(source_video: str | Path, target_video: str | Path, head: str | Path | None = None,
            out_video: str | Path | None = None, out_png_dir: str | Path | None = None, *,
            frames: Sequence[int] | None = None, titles: Sequence[str] | None = None,
            head_start: int | None = None, head_fps: float | None = None, height: int | None = None,
            progress: bool = True) -> MontageSummary:
    """Write the montage video and/or PNGs (see the module notes).

    ``head``: a folder of head render PNGs or a head video (None: two columns). ``frames``: the frames to
    write as PNG (``montage_0000.png``..) and to show in the Fig. 9 sheet (at most 8 of them, evenly
    picked); default: 6 frames evenly spaced over the take. The video has every frame. ``titles``: panel
    titles (source, target, head). ``height``: panel height (default: the source video's).
    Inputs and outputs are checked first; a failure leaves no partial output.
    """
    if out_video is None and out_png_dir is None:
        raise FaceMapError("nothing to write: give an output video and/or a PNG folder")
    out = check_video_output(out_video, "montage video") if out_video is not None else None
    png = check_png_dir(out_png_dir) if out_png_dir is not None else None
    for p in (source_video, target_video, head):
        if p is not None and out is not None and Path(p).resolve() == out.resolve():
            raise FaceMapError("the montage would overwrite one of its input videos", out)
    src = VideoReader(source_video)
    tgt = VideoReader(target_video)
    hd = HeadSource(head, src.fps, head_start, head_fps) if head is not None else None
    notes: list[str] = []
    names = list(titles) if titles else list(DEFAULT_TITLES)
    if len(names) < 2 + (hd is not None):
        names += list(DEFAULT_TITLES[len(names):])
    names = names[: 2 + (hd is not None)]
    n_known = min(c for c in (src.frame_count, tgt.frame_count) if c > 0) if src.frame_count > 0 and \
        tgt.frame_count > 0 else 0
    if src.frame_count > 0 and tgt.frame_count > 0 and src.frame_count != tgt.frame_count:
        notes.append(f"the source has {src.frame_count} frames and the target {tgt.frame_count}: "
                     f"the montage stops at the shorter")
    if abs(src.fps - tgt.fps) > 1e-3:
        notes.append(f"the source is {src.fps:g} fps and the target {tgt.fps:g} fps: frames are paired by number")
    if frames is not None:
        frames = sorted({int(f) for f in frames})
        if frames and frames[0] < 0:
            raise FaceMapError(f"frame {frames[0]} is negative")
        if n_known and frames and frames[-1] >= n_known:
            raise FaceMapError(f"frame {frames[-1]} is past the end of the videos ({n_known} frames, 0..{n_known - 1})")
        png_frames = frames
    else:
        n_guess = max(n_known, 1)
        png_frames = sorted({int(v) for v in np.linspace(0, n_guess - 1, SHEET_COLUMNS).round()})
        if hd is not None and hd.kind == "folder":  # show frames that have a head render
            rendered = [i for i in range(n_guess) if hd._index(i) in hd.files]
            if rendered and not set(png_frames) <= set(rendered):
                png_frames = _pick(rendered, SHEET_COLUMNS)
    sheet_frames = set(_pick(png_frames, MAX_SHEET_COLUMNS))
    wanted_png = set(png_frames) if png is not None else set()

    writer: VideoWriter | None = None
    stage = PngStage(png, prefix="montage_") if png is not None else None
    sheet_cols: dict[int, list[np.ndarray]] = {}
    missing = 0
    n = 0
    size = (0, 0)
    bar = Progress(n_known or None, "montage") if progress else None
    h = int(height) if height else src.height
    try:
        for i, (a, b) in enumerate(zip(src, tgt)):
            panels = [a, b]
            if hd is not None:
                img = hd.get(i)
                if img is None:
                    missing += 1
                    img = placeholder(h, h, f"no render for frame {i}")
                panels.append(img)
            frame = compose(panels, names, f"frame {i}   t = {i / src.fps:.2f} s", h)
            if writer is None and out is not None:
                writer = VideoWriter(out, src.fps, (frame.shape[1], frame.shape[0]))
            size = (frame.shape[1], frame.shape[0])
            if writer is not None:
                writer.write(frame)
            if i in wanted_png and stage is not None:
                stage.write(i, frame)
            if i in sheet_frames:
                sheet_cols[i] = [p.copy() for p in panels]
            n += 1
            if bar is not None:
                bar.update()
        if n == 0:
            raise FaceMapError("no frames could be read", source_video)
        late = [f for f in png_frames if f >= n] if frames is not None else []
        if late:
            raise FaceMapError(f"frame {late[0]} is past the end of the videos ({n} frames, 0..{n - 1})")
        sheet_path = None
        if stage is not None and sheet_cols:
            keys = sorted(sheet_cols)
            img = sheet([sheet_cols[k] for k in keys], names, [f"frame {k} ({k / src.fps:.2f} s)" for k in keys],
                        height=min(h, 200))
            stage.write_named(SHEET_NAME, img)
            sheet_path = stage.dest / SHEET_NAME  # the PNG folder
        if writer is not None:
            writer.close()
            writer = None
        files = stage.commit() if stage is not None else []
    except BaseException:
        if writer is not None:
            writer.abort()
        if stage is not None:
            stage.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
        src.close()
        tgt.close()
        if hd is not None:
            hd.close()
    if hd is not None and missing == n:
        notes.append(f"no head frame matched any source frame (head frames start at {hd.start}; "
                     f"check head_start / head_fps)")
    return MontageSummary(output=out, n_frames=n, fps=src.fps, size=size, columns=len(names),
                          head_frames_missing=missing, png_files=files, sheet=sheet_path, notes=notes)


__all__ = ["montage", "MontageSummary", "parse_frames", "expressive_frames", "compose", "sheet", "HeadSource",
           "DEFAULT_TITLES"]
