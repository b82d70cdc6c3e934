"""Drawing Fig. 9's panels: titled side-by-side frames, placeholders and the contact sheet (§3.2, Fig. 9)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

_BG = (24, 24, 24)
_FG = (235, 235, 235)
_GAP = 4


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float, colour: tuple[int, ...] = _FG, thick: int = 1) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, colour, thick, cv2.LINE_AA)


def _fit_text(text: str, width: int, scale: float) -> tuple[str, float]:
    """Shrink the font (down to 60 %) then truncate so ``text`` fits ``width`` pixels."""
    s = scale
    while s > 0.6 * scale and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, s, 1)[0][0] > width:
        s *= 0.93
    while len(text) > 3 and cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, s, 1)[0][0] > width:
        text = text[:-4] + "..."
    return text, s


def _to_height(img: np.ndarray, h: int) -> np.ndarray:
    if img.ndim == 2:
        img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2BGR)
    if img.shape[0] == h:
        return img
    w = max(1, int(round(img.shape[1] * h / img.shape[0])))
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA if img.shape[0] > h else cv2.INTER_LINEAR)


def placeholder(h: int, w: int, text: str = "no render") -> np.ndarray:
    img = np.full((h, w, 3), 60, np.uint8)
    t, s = _fit_text(text, w - 8, 0.5 * h / 256)
    tw = cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, s, 1)[0][0]
    _text(img, t, ((w - tw) // 2, h // 2), s, (200, 200, 200))
    return img


def compose(panels: Sequence[np.ndarray], titles: Sequence[str], footer: str = "",
            height: int | None = None) -> np.ndarray:
    """One montage frame: ``panels`` side by side at a common height, each under its title."""
    h = int(height or panels[0].shape[0])
    ims = [_to_height(p, h) for p in panels]
    bar = max(16, int(round(22 * h / 256)))
    fs = 0.45 * bar / 22
    width = sum(im.shape[1] for im in ims) + _GAP * (len(ims) + 1)
    total_h = bar + h + (bar if footer else 0) + _GAP
    width += width % 2
    total_h += total_h % 2
    out = np.full((total_h, width, 3), _BG, np.uint8)
    x = _GAP
    for im, title in zip(ims, titles):
        w = im.shape[1]
        out[bar:bar + h, x:x + w] = im
        t, s = _fit_text(title, w - 6, fs)
        _text(out, t, (x + 3, int(bar * 0.72)), s)
        x += w + _GAP
    if footer:
        _text(out, footer, (_GAP + 3, bar + h + int(bar * 0.72)), fs, (190, 190, 190))
    return out


def sheet(columns: Sequence[Sequence[np.ndarray]], row_titles: Sequence[str], col_titles: Sequence[str],
          height: int = 160) -> np.ndarray:
    """Fig. 9's layout: one row per face, one column per frame; ``columns[j][r]`` is frame j's face r."""
    n_rows = len(row_titles)
    label_w = int(round(height * 0.75))
    bar = max(16, int(round(22 * height / 256)))
    fs = 0.45 * max(bar, 18) / 22
    cells = [[_to_height(col[r], height) for r in range(n_rows)] for col in columns]
    col_w = [max(c.shape[1] for c in col) for col in cells]
    width = label_w + sum(col_w) + _GAP * (len(cells) + 1)
    total_h = bar + n_rows * (height + _GAP) + _GAP
    out = np.full((total_h + total_h % 2, width + width % 2, 3), 255, np.uint8)
    x = label_w + _GAP
    for j, col in enumerate(cells):
        t, s = _fit_text(col_titles[j], col_w[j], fs)
        _text(out, t, (x + 2, int(bar * 0.75)), s, (20, 20, 20))
        for r, im in enumerate(col):
            y = bar + r * (height + _GAP)
            out[y:y + height, x:x + im.shape[1]] = im
        x += col_w[j] + _GAP
    for r, title in enumerate(row_titles):
        words, lines, cur = title.split(), [], ""
        for wd in words:
            trial = f"{cur} {wd}".strip()
            if cur and cv2.getTextSize(trial, cv2.FONT_HERSHEY_SIMPLEX, fs, 1)[0][0] > label_w - 8:
                lines.append(cur)
                cur = wd
            else:
                cur = trial
        lines.append(cur)
        y0 = bar + r * (height + _GAP) + height // 2 - (len(lines) - 1) * int(bar * 0.5)
        for k, ln in enumerate(lines):
            _text(out, ln, (4, y0 + k * int(bar * 1.0)), fs, (20, 20, 20))
    return out


# ----------------------------------------------------------------------------- the montage
