"""The prompt video a person plays beside the camera while recording a protocol (``facemap protocol``).

Each frame shows the current prompt in large letters with its instruction, a bar and the seconds left in
the window, what comes next, and the whole timeline with a playhead. A prompt window opens with a green
flash and "NOW" (a visual go cue: the video is silent); a rest shows "Relax" and the next prompt with its
countdown, so the person reads the instruction before the window opens. The video's time is the prompt
timeline's: t = 0 is the protocol's start. Drawn with Pillow (matplotlib's DejaVu fonts), written as VP8
WebM (``io.video.VideoWriter``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..io.protocol import Protocol, Segment
from ..io.video import VideoWriter
from ..progress import Progress
from .protocol import prompt_title

if TYPE_CHECKING:
    from PIL.ImageDraw import ImageDraw
    from PIL.ImageFont import FreeTypeFont

DEFAULT_SIZE = (1280, 720)
DEFAULT_FPS = 20.0
#: Length of the green "go" flash at the start of a prompt window (seconds).
FLASH_S = 0.6

BACKGROUND = (24, 28, 38)
PANEL = (36, 42, 56)
TEXT = (240, 242, 246)
MUTED = (150, 158, 172)
GO = (46, 170, 96)
#: Accent colours by kind (RGB): the bar, the title's mark, the timeline's blocks.
KIND_COLOURS = {"neutral": (96, 110, 132), "expression": (240, 160, 48), "action": (56, 178, 172)}


@lru_cache(maxsize=64)
def font(size: int, bold: bool = True) -> FreeTypeFont:
    """DejaVu Sans (shipped with matplotlib) at ``size`` pixels."""
    from matplotlib import font_manager
    from PIL import ImageFont

    path = font_manager.findfont(font_manager.FontProperties(family="DejaVu Sans",
                                                             weight="bold" if bold else "normal"))
    return ImageFont.truetype(path, size)


def clock(t: float) -> str:
    """``m:ss`` of ``t`` seconds (rounded down)."""
    t = max(0.0, t)
    return f"{int(t // 60)}:{int(t % 60):02d}"


def fit_font(draw: ImageDraw, text: str, size: int, width: int, bold: bool = True) -> FreeTypeFont:
    """The font of at most ``size`` pixels in which ``text`` fits ``width``."""
    while size > 12 and draw.textlength(text, font=font(size, bold)) > width:
        size = int(size * 0.92)
    return font(size, bold)


def wrap(draw: ImageDraw, text: str, f: FreeTypeFont, width: float) -> list[str]:
    """``text`` broken into lines of at most ``width`` pixels in font ``f``."""
    lines: list[str] = []
    for word in text.split():
        if lines and draw.textlength(f"{lines[-1]} {word}", font=f) <= width:
            lines[-1] += f" {word}"
        else:
            lines.append(word)
    return lines or [""]


def _mix(a: tuple[int, ...], b: tuple[int, ...], w: float) -> tuple[int, ...]:
    return tuple(int(round(x + (y - x) * w)) for x, y in zip(a, b))


@dataclass(frozen=True)
class PromptVideo:
    """The frames of a protocol's prompt video (RGB, ``size`` = (width, height)) at ``fps``."""

    protocol: Protocol
    size: tuple[int, int] = DEFAULT_SIZE
    fps: float = DEFAULT_FPS

    @property
    def n_frames(self) -> int:
        return int(np.ceil(self.protocol.duration_s * self.fps - 1e-9))

    def _counts(self) -> dict[int, tuple[int, int]]:
        """Each prompt segment's (number among the prompts, count)."""
        idx = [i for i, s in enumerate(self.protocol.segments) if not s.is_neutral]
        return {i: (k + 1, len(idx)) for k, i in enumerate(idx)}

    def _takes(self, s: Segment) -> int:
        return sum(1 for p in self.protocol.prompts if p.prompt == s.prompt and p.actions == s.actions)

    def frame(self, t: float) -> np.ndarray:
        """The frame shown at prompt time ``t`` (seconds), (H, W, 3) uint8 RGB."""
        from PIL import Image, ImageDraw

        w, h = self.size
        u = h / 720.0
        segs = self.protocol.segments
        i = self.protocol.segment_at(min(max(t, 0.0), self.protocol.duration_s - 1e-9))
        i = len(segs) - 1 if i is None else i
        s = segs[i]
        into, left = t - s.start_s, s.end_s - t
        accent = KIND_COLOURS.get(s.kind, KIND_COLOURS["action"])
        flash = 0.0 if s.is_neutral else max(0.0, 1.0 - into / FLASH_S)
        bg = _mix(BACKGROUND, GO, 0.85 * flash)
        img = Image.new("RGB", (w, h), bg)
        d = ImageDraw.Draw(img)
        pad = int(56 * u)
        # top line: protocol, prompt number, clock
        small = font(int(26 * u), False)
        d.text((pad, int(24 * u)), f"FaceMap protocol: {self.protocol.name}", font=small, fill=MUTED)
        counts = self._counts()
        if i in counts:
            status = "prompt {} of {}".format(*counts[i])
        else:
            status = "get ready" if i == 0 else ("the end" if i == len(segs) - 1 else "rest")
        d.text((w - pad, int(24 * u)), f"{status}   {clock(t)} / {clock(self.protocol.duration_s)}", font=small,
               fill=MUTED, anchor="ra")
        # the state word, the title and the instruction
        if s.is_neutral:
            word, title, colour = ("GET READY" if i == 0 else "REST"), "Relax", MUTED
        else:
            word, title, colour = "NOW", prompt_title(s.prompt), TEXT
        word_colour = MUTED if s.is_neutral else (TEXT if flash > 0.3 else GO)
        d.text((w / 2, int(98 * u)), word, font=font(int(40 * u)), fill=word_colour, anchor="ma")
        d.text((w / 2, int(148 * u)), title, font=fit_font(d, title, int(118 * u), w - 2 * pad), fill=colour,
               anchor="ma")
        f = font(int(44 * u), False)
        lines = wrap(d, s.text, f, w - 2 * pad)[:2]
        for j, line in enumerate(lines):
            d.text((w / 2, int((298 + 52 * j) * u)), line, font=fit_font(d, line, int(44 * u), w - 2 * pad, False),
                   fill=TEXT, anchor="ma")
        if s.take is not None:
            d.text((w / 2, int((306 + 52 * len(lines)) * u)), f"take {s.take} of {self._takes(s)}",
                   font=font(int(30 * u), False), fill=MUTED, anchor="ma")
        # the window's bar and seconds left
        y0, bh = int(472 * u), int(34 * u)
        x0, x1 = pad, w - pad - int(130 * u)
        d.rounded_rectangle((x0, y0, x1, y0 + bh), radius=bh // 2, fill=PANEL)
        share = min(max(into / s.duration_s, 0.0), 1.0)
        if share > 0:
            d.rounded_rectangle((x0, y0, x0 + max(bh, int((x1 - x0) * (1 - share))), y0 + bh), radius=bh // 2,
                                fill=GO if not s.is_neutral else accent)
        d.text((w - pad, y0 + bh // 2), f"{max(left, 0.0):.1f}", font=font(int(56 * u)), fill=TEXT, anchor="rm")
        # what comes next
        nxt = segs[i + 1] if i + 1 < len(segs) else None
        if nxt is not None and not nxt.is_neutral:
            line = f"Next: {prompt_title(nxt.prompt)} in {int(np.ceil(max(left, 0.0) - 1e-9))} s"
            sub = nxt.text
        elif nxt is not None:
            line, sub = "Then: relax", ""
        else:
            line, sub = ("The end: stop the recording" if s.is_neutral else "Then: the end"), ""
        d.text((w / 2, int(540 * u)), line, font=fit_font(d, line, int(40 * u), w - 2 * pad), fill=TEXT, anchor="ma")
        if sub:
            d.text((w / 2, int(585 * u)), sub, font=fit_font(d, sub, int(30 * u), w - 2 * pad, False), fill=MUTED,
                   anchor="ma")
        self._timeline(d, t, pad, int(650 * u), w - pad, int(680 * u))
        return np.asarray(img)

    def _timeline(self, d: ImageDraw, t: float, x0: int, y0: int, x1: int, y1: int) -> None:
        total = self.protocol.duration_s
        for s in self.protocol.segments:
            a = x0 + (x1 - x0) * s.start_s / total
            b = x0 + (x1 - x0) * s.end_s / total
            colour = KIND_COLOURS.get(s.kind, KIND_COLOURS["action"])
            d.rectangle((a, y0 if not s.is_neutral else y0 + (y1 - y0) // 3, max(a + 1, b - 1),
                         y1 if not s.is_neutral else y1 - (y1 - y0) // 3), fill=colour)
        x = x0 + (x1 - x0) * min(max(t / total, 0.0), 1.0)
        d.rectangle((x - 2, y0 - 8, x + 2, y1 + 8), fill=TEXT)


def write_prompt_video(protocol: Protocol, path: str | Path, size: tuple[int, int] = DEFAULT_SIZE,
                       fps: float = DEFAULT_FPS) -> Path:
    """Write the prompt video (WebM, VP8) atomically, with progress; returns its path."""
    import cv2

    video = PromptVideo(protocol, (int(size[0]), int(size[1])), float(fps))
    bar = Progress(video.n_frames, "prompt video")
    try:
        with VideoWriter(path, fps, video.size) as writer:
            for k in range(video.n_frames):
                writer.write(cv2.cvtColor(video.frame(k / fps), cv2.COLOR_RGB2BGR))
                bar.update()
    finally:
        bar.close()
    return Path(path)
