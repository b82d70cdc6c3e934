"""The printable sheet of a recording protocol: an HTML page and a PNG of the same (``facemap protocol``).

Both show the protocol's length and prompts, how to record, the timeline (a block per window, coloured by
kind, numbered prompts, ticks every 10 s) and every window's time, prompt, instruction and take. The HTML
page is self-contained (inline SVG, print styles for A4); the PNG is A4 at 150 dpi, taller if needed.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import TYPE_CHECKING

from ..io.files import atomic_path, write_text_atomic
from ..io.protocol import Protocol
from .prompt_video import KIND_COLOURS, clock, font, wrap
from .protocol import prompt_title

if TYPE_CHECKING:
    from PIL.Image import Image

HOW_TO = (
    "Sit facing the light (a window or a lamp in front of you), your whole face in the camera's view, "
    "without glasses.",
    "Put the prompt video beside the camera, start recording, then play the video.",
    "When a prompt turns green (NOW), make the face and hold it until the bar runs out; then relax, "
    "and read the next prompt.",
    "Keep your head still and facing the camera; blinking in the rests is fine.",
)
LEGEND = ("Orange: several actions at once (an expression); teal: one action; grey: rest. "
          "Left and right are your own.")
PAGE_WIDTH = 1240  # A4 at 150 dpi
SHEET_BG, INK, GREY, RULE = (255, 255, 255), (20, 24, 32), (110, 116, 128), (220, 224, 230)


def stamp(t: float) -> str:
    """``m:ss.s`` of ``t`` seconds."""
    return f"{int(t // 60)}:{t % 60:04.1f}"


def summary(protocol: Protocol) -> str:
    """One line: the length, the prompts and their takes, the window and rest lengths."""
    prompts = protocol.prompts
    names = list(dict.fromkeys(s.prompt for s in prompts))
    holds = sorted({round(s.duration_s, 2) for s in prompts})
    rests = sorted({round(s.duration_s, 2) for s in protocol.segments[1:] if s.is_neutral})

    def span(v: list[float]) -> str:
        return f"{v[0]:g} s" if len(v) == 1 else f"{v[0]:g}-{v[-1]:g} s"

    takes = f"{len(prompts)} windows of {len(names)} prompts"
    return (f"{clock(protocol.duration_s)} long; {takes}; each held {span(holds)}"
            + (f", with {span(rests)} rests" if rests else ""))


def _hex(c: tuple[int, ...]) -> str:
    return "#" + "".join(f"{v:02x}" for v in c[:3])


def _timeline_svg(protocol: Protocol, width: int = 1000, height: int = 70, margin: int = 20) -> str:
    total = protocol.duration_s

    def x(t: float) -> float:
        return margin + width * t / total

    parts = [f'<svg viewBox="0 0 {width + 2 * margin} {height}" width="100%" role="img" aria-label="timeline">']
    k = 0
    for s in protocol.segments:
        x0, x1 = x(s.start_s), x(s.end_s)
        colour = _hex(KIND_COLOURS.get(s.kind, KIND_COLOURS["action"]))
        if s.is_neutral:
            parts.append(f'<rect x="{x0:.1f}" y="30" width="{max(x1 - x0, 0.5):.1f}" height="10" fill="#d5d9e0"/>')
        else:
            k += 1
            parts.append(f'<rect x="{x0:.1f}" y="20" width="{max(x1 - x0 - 0.5, 0.5):.1f}" height="30" '
                         f'fill="{colour}"><title>{html.escape(prompt_title(s.prompt))}</title></rect>')
            parts.append(f'<text x="{(x0 + x1) / 2:.1f}" y="15" font-size="11" text-anchor="middle">{k}</text>')
    for t in range(0, int(total) + 1, 10):
        parts.append(f'<line x1="{x(t):.1f}" y1="52" x2="{x(t):.1f}" y2="58" stroke="#6e7480"/><text x="{x(t):.1f}" '
                     f'y="69" font-size="10" text-anchor="middle" fill="#6e7480">{clock(t)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def sheet_html(protocol: Protocol, video_name: str | None = "prompts.webm") -> str:
    """The sheet as a self-contained HTML page."""
    rows = []
    k = 0
    for s in protocol.segments:
        if s.is_neutral:
            rows.append(f'<tr class="rest"><td></td><td>{stamp(s.start_s)}-{stamp(s.end_s)}</td><td>Relax</td>'
                        f"<td>{html.escape(s.text)}</td><td></td></tr>")
        else:
            k += 1
            colour = _hex(KIND_COLOURS.get(s.kind, KIND_COLOURS["action"]))
            rows.append(f'<tr><td><span class="dot" style="background:{colour}"></span>{k}</td>'
                        f"<td>{stamp(s.start_s)}-{stamp(s.end_s)}</td><td><b>{html.escape(prompt_title(s.prompt))}"
                        f"</b></td><td>{html.escape(s.text)}</td><td>{s.take or ''}</td></tr>")
    video = (f"<p>Play <a href=\"{html.escape(video_name)}\">{html.escape(video_name)}</a> beside the camera: "
             "it shows each prompt, its countdown and what comes next.</p>") if video_name else ""
    how = "".join(f"<li>{html.escape(h)}</li>" for h in HOW_TO)
    name = html.escape(protocol.name)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>FaceMap recording protocol: {name}</title>
<style>
body {{ font-family: "DejaVu Sans", Arial, sans-serif; color: #141820; max-width: 60rem; margin: 2rem auto;
  padding: 0 1rem; }}
h1 {{ font-size: 1.6rem; margin-bottom: 0.2rem; }}
.summary {{ color: #555b66; margin-top: 0; }}
table {{ border-collapse: collapse; width: 100%; font-size: 0.95rem; }}
td, th {{ text-align: left; padding: 0.25rem 0.5rem; border-bottom: 1px solid #dcdfe5; vertical-align: top; }}
tr.rest td {{ color: #8a909b; font-size: 0.85rem; }}
.dot {{ display: inline-block; width: 0.7rem; height: 0.7rem; border-radius: 50%; margin-right: 0.3rem; }}
@media print {{ body {{ margin: 0; max-width: none; }} @page {{ size: A4; margin: 12mm; }}
  a {{ color: inherit; text-decoration: none; }} }}
</style></head><body>
<h1>FaceMap recording protocol: {name}</h1>
<p class="summary">{html.escape(summary(protocol))}</p>
{video}<ol>{how}</ol>
{_timeline_svg(protocol)}
<table><tr><th>#</th><th>time</th><th>prompt</th><th>what to do</th><th>take</th></tr>
{"".join(rows)}
</table>
<p class="summary">{html.escape(LEGEND)}</p>
</body></html>
"""


def sheet_image(protocol: Protocol) -> Image:
    """The sheet as a Pillow image (white, A4 width at 150 dpi)."""
    from PIL import Image, ImageDraw

    w, pad = PAGE_WIDTH, 70
    probe = ImageDraw.Draw(Image.new("RGB", (8, 8)))
    cols = (pad, pad + 60, pad + 260, pad + 520, w - pad - 56)
    text_font, how_font = font(19, False), font(20, False)
    how = [wrap(probe, line, how_font, w - 2 * pad - 34) for line in HOW_TO]
    rows = [wrap(probe, s.text, text_font, cols[4] - cols[3] - 20) if not s.is_neutral else [s.text]
            for s in protocol.segments]
    heights = [30 if s.is_neutral else 16 + 24 * len(r) for s, r in zip(protocol.segments, rows)]
    h = max(int(w * 1.414), 400 + 30 * sum(len(x) for x in how) + sum(heights) + 80)
    img = Image.new("RGB", (w, h), SHEET_BG)
    d = ImageDraw.Draw(img)
    y = pad
    d.text((pad, y), f"FaceMap recording protocol: {protocol.name}", font=font(40), fill=INK)
    y += 60
    d.text((pad, y), summary(protocol), font=font(22, False), fill=GREY)
    y += 50
    for k, lines in enumerate(how):
        d.text((pad, y), f"{k + 1}.", font=font(20), fill=INK)
        for line in lines:
            d.text((pad + 34, y), line, font=how_font, fill=INK)
            y += 30
        y += 4
    y += 20
    total = protocol.duration_s
    x0, x1 = pad, w - pad
    k = 0
    for s in protocol.segments:
        a, b = x0 + (x1 - x0) * s.start_s / total, x0 + (x1 - x0) * s.end_s / total
        colour = KIND_COLOURS.get(s.kind, KIND_COLOURS["action"])
        if s.is_neutral:
            d.rectangle((a, y + 34, max(a + 1, b), y + 46), fill=(213, 217, 224))
        else:
            k += 1
            d.rectangle((a, y + 22, max(a + 1, b - 1), y + 58), fill=colour)
            d.text(((a + b) / 2, y + 16), str(k), font=font(15), fill=INK, anchor="md")
    for t in range(0, int(total) + 1, 10):
        x = x0 + (x1 - x0) * t / total
        d.line((x, y + 62, x, y + 70), fill=GREY, width=2)
        d.text((x, y + 74), clock(t), font=font(15, False), fill=GREY, anchor="ma")
    y += 110
    for x, label in zip(cols, ("#", "time", "prompt", "what to do", "take")):
        d.text((x, y), label, font=font(19), fill=GREY)
    y += 34
    k = 0
    for s, lines, rh in zip(protocol.segments, rows, heights):
        d.line((pad, y - 6, w - pad, y - 6), fill=RULE, width=1)
        if s.is_neutral:
            f = font(17, False)
            d.text((cols[1], y), f"{stamp(s.start_s)}-{stamp(s.end_s)}", font=f, fill=GREY)
            d.text((cols[2], y), "Relax", font=f, fill=GREY)
            d.text((cols[3], y), s.text, font=f, fill=GREY)
        else:
            k += 1
            colour = KIND_COLOURS.get(s.kind, KIND_COLOURS["action"])
            d.ellipse((cols[0], y + 4, cols[0] + 16, y + 20), fill=colour)
            d.text((cols[0] + 24, y), str(k), font=font(20), fill=INK)
            d.text((cols[1], y), f"{stamp(s.start_s)}-{stamp(s.end_s)}", font=font(20, False), fill=INK)
            d.text((cols[2], y), prompt_title(s.prompt), font=font(20), fill=INK)
            for j, line in enumerate(lines):
                d.text((cols[3], y + 24 * j), line, font=text_font, fill=INK)
            d.text((cols[4], y), str(s.take or ""), font=font(20, False), fill=INK)
        y += rh
    d.text((pad, y + 16), LEGEND,
           font=font(17, False), fill=GREY)
    return img


def write_sheet(protocol: Protocol, html_path: str | Path, png_path: str | Path,
                video_name: str | None = "prompts.webm") -> tuple[Path, Path]:
    """Write the sheet's HTML page and PNG atomically."""
    write_text_atomic(html_path, sheet_html(protocol, video_name))
    with atomic_path(png_path) as tmp:
        sheet_image(protocol).save(tmp, format="PNG")
    return Path(html_path), Path(png_path)
