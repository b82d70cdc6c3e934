"""The live preview image: the camera frame with the fitted mesh, the action bars and a status line (OpenCV only).

Drawn headless (no window code here): ``live.window`` shows it where a display exists, and the tests
check the drawing itself.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .pipeline import LiveSample, LiveStats

if TYPE_CHECKING:
    from ..model.appearance import AppearanceModel

#: Colours (BGR): the mesh while tracking, while holding a lost face, the bars' positive and negative parts.
MESH = (80, 220, 80)
MESH_HELD = (40, 200, 230)
BAR_POS = (90, 200, 60)
BAR_NEG = (40, 130, 240)
TEXT = (235, 235, 235)
PANEL = (32, 32, 32)
LOST = (60, 60, 230)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def mesh_edges(triangles: np.ndarray) -> np.ndarray:
    """The distinct edges (E, 2) of a triangulation (T, 3)."""
    t = np.asarray(triangles, dtype=np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


class PreviewDrawer:
    """Draws ``LiveSample``s of one model: ``draw(sample, stats) -> BGR image``.

    ``height``: the frame is scaled to this many pixels high; the bars' panel is ``panel_width`` wide.
    Only the actions the model reads (a finite value on a tracked frame) get a bar.
    """

    def __init__(self, model: AppearanceModel, height: int = 360, panel_width: int = 280):
        self.scheme = model.scheme
        self.edges = mesh_edges(model.frame.triangles)
        self.height, self.panel_width = int(height), int(panel_width)
        self._shown: list[int] | None = None

    def _bars(self, sample: LiveSample) -> list[int]:
        if self._shown is None and sample.state == "tracking":
            self._shown = [i for i, v in enumerate(sample.raw) if math.isfinite(v)]
        return self._shown if self._shown is not None else []

    def draw(self, sample: LiveSample, stats: LiveStats | None = None, image: np.ndarray | None = None) -> np.ndarray:
        """The preview of ``sample`` (its own frame, or ``image``; a grey canvas if neither)."""
        frame = image if image is not None else sample.image
        if frame is None:
            frame = np.full((self.height, self.height * 4 // 3, 3), 64, np.uint8)
        scale = self.height / frame.shape[0]
        view = cv2.resize(frame, (max(1, round(frame.shape[1] * scale)), self.height), interpolation=cv2.INTER_AREA)
        if view.ndim == 2:
            view = cv2.cvtColor(view, cv2.COLOR_GRAY2BGR)
        self._mesh(view, sample, scale)
        panel = np.full((self.height, self.panel_width, 3), PANEL, np.uint8)
        self._draw_bars(panel, sample)
        out = np.concatenate([view, panel], axis=1)
        out[self.height - 24:] //= 3  # a dark strip under the status line
        cv2.putText(out, status_text(sample, stats), (6, self.height - 8), FONT, 0.42, TEXT, 1, cv2.LINE_AA)
        return out

    def _mesh(self, view: np.ndarray, sample: LiveSample, scale: float) -> None:
        pts = np.asarray(sample.points, dtype=np.float64)
        if sample.state not in ("tracking", "holding") or not np.isfinite(pts).all():
            cv2.putText(view, "face lost" if sample.state != "tracking" else "", (8, 24), FONT, 0.6, LOST, 2,
                        cv2.LINE_AA)
            return
        full = self.scheme.extend(pts) * scale
        colour = MESH if sample.state == "tracking" else MESH_HELD
        lines = np.round(full[self.edges] * 16).astype(np.int32)  # 4 fractional bits (cv2's shift)
        cv2.polylines(view, list(lines), False, colour, 1, cv2.LINE_8, shift=4)
        for x, y in np.round(pts * scale).astype(np.int32):
            cv2.circle(view, (int(x), int(y)), 1, colour, -1)
        if sample.state == "holding":
            cv2.putText(view, "face lost: holding", (8, 24), FONT, 0.6, MESH_HELD, 2, cv2.LINE_AA)

    def _draw_bars(self, panel: np.ndarray, sample: LiveSample) -> None:
        shown = self._bars(sample)
        if not shown:
            return
        row = max(12, min(26, (self.height - 40) // max(len(shown), 1)))
        left = 138  # the labels' column
        half = (self.panel_width - left - 8) // 2
        mid = left + half
        for k, i in enumerate(shown):
            y = 10 + k * row
            v = float(sample.values[i])
            v = 0.0 if not math.isfinite(v) else max(-1.0, min(1.0, v))
            cv2.putText(panel, sample.actions[i][:18], (4, y + row // 2 + 3), FONT, 0.36, TEXT, 1, cv2.LINE_AA)
            top, bottom = y + 2, y + row - 3
            cv2.rectangle(panel, (mid - half, top), (mid + half, bottom), (70, 70, 70), 1)
            end = mid + round(v * half)
            if end != mid:
                cv2.rectangle(panel, (min(mid, end), top + 1), (max(mid, end), bottom - 1),
                              BAR_POS if v > 0 else BAR_NEG, -1)
            cv2.line(panel, (mid, top), (mid, bottom), TEXT, 1)


def status_text(sample: LiveSample, stats: LiveStats | None = None) -> str:
    """One line: frame, state, rate, latency, drops (also the CLI's status line without a window)."""
    text = f"frame {sample.index}  {sample.time_s:6.1f} s  {sample.state}"
    if stats is not None:
        text += (f"  {stats.rate:4.1f} fps  latency {1000 * sample.latency:3.0f} ms (p95 {stats.latency_ms(95, last=300):3.0f})"
                 f"  dropped {stats.dropped}")
    return text


__all__ = ["PreviewDrawer", "mesh_edges", "status_text"]
