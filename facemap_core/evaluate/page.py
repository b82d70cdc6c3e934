"""One self-contained HTML page of figures, captions and tables (the demo's report).

``write_html_report(out_dir, sections)`` writes ``out_dir/index.html``: no
scripts, no external style sheets or fonts, only relative links to the PNG
figures and the videos (files outside ``out_dir`` are copied into
``out_dir/figures/`` so the folder can be moved or zipped as a whole;
``embed=True`` puts them in the page itself as data URIs instead).

A section is a ``Section`` or a plain dict with the same keys::

    {"title": "Fig. 9: expression mapping",
     "text": "Paragraphs, separated by blank lines.",
     "figures": ["fig9.png", ("traj.png", "caption"), {"path": "x.png", "caption": "..."}],
     "numbers": {"mean off-diagonal (action-specific)": 0.041, ...},   # a two-column table
     "tables": [{"caption": "...", "columns": ["action", "r"], "rows": [["smile", 0.99], ...]}],
     "videos": [("montage.webm", "caption")],   # <video> players: WebM (VP8), see below
     "links": [("retargeted video", "B.mp4")]}

Numbers are shown with 3 decimals (``float_format``), NaN and None as an
en dash. Every figure and video must exist: a missing one is an error, before
anything is written. Browsers play WebM (``VideoWriter`` writes VP8 for a
``.webm`` name) but not FaceMap's mp4v ``.mp4``: a video in that codec is an
error too (give the page a WebM copy, ``io.video.copy_video``).
"""

from __future__ import annotations

import base64
import html
import math
import numbers
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

from ..errors import FaceMapError
from ..io.files import ensure_dir, write_text_atomic

_CSS = """
body{font-family:-apple-system,"Segoe UI",Helvetica,Arial,sans-serif;margin:0 auto;max-width:1100px;
padding:1.5em 2em 4em;color:#222;background:#fafafa;line-height:1.45}
h1{font-size:1.7em;margin-bottom:.2em}h2{font-size:1.3em;margin-top:2.2em;border-bottom:1px solid #ddd;
padding-bottom:.2em}.meta{color:#777;font-size:.9em}nav ol{columns:2;font-size:.95em}
figure{margin:1.2em 0;background:#fff;border:1px solid #e4e4e4;padding:.8em;border-radius:4px}
figure img,figure video{max-width:100%;height:auto;display:block;margin:0 auto;image-rendering:auto}
figcaption{font-size:.92em;color:#444;margin-top:.5em}
table{border-collapse:collapse;margin:1em 0;background:#fff;font-size:.93em}
caption{caption-side:top;text-align:left;font-weight:600;padding:.3em 0}
th,td{border:1px solid #ddd;padding:.3em .7em;text-align:left}th{background:#f0f0f0}
td.num{text-align:right;font-variant-numeric:tabular-nums}ul.links{padding-left:1.2em}
"""


@dataclass
class Figure:
    path: str | Path
    caption: str = ""


@dataclass
class Video:
    path: str | Path
    caption: str = ""


@dataclass
class Table:
    columns: list[str]
    rows: list[list[Any]]
    caption: str = ""


@dataclass
class Section:
    title: str
    text: str = ""
    figures: list[Figure] = field(default_factory=list)
    tables: list[Table] = field(default_factory=list)
    links: list[tuple[str, str | Path]] = field(default_factory=list)
    videos: list[Video] = field(default_factory=list)


# ----------------------------------------------------------------------------- coercion
def _figure(f: Any) -> Figure:
    if isinstance(f, Figure):
        return f
    if isinstance(f, (str, Path)):
        return Figure(f)
    if isinstance(f, Mapping):
        return Figure(f["path"], str(f.get("caption", "")))
    if isinstance(f, Sequence) and len(f) == 2:
        return Figure(f[0], str(f[1]))
    raise TypeError(f"not a figure: {f!r}")


def _video(v: Any) -> Video:
    if isinstance(v, Video):
        return v
    f = _figure(v)
    return Video(f.path, f.caption)


def _table(t: Any) -> Table:
    if isinstance(t, Table):
        return t
    if isinstance(t, Mapping):
        return Table(list(t["columns"]), [list(r) for r in t["rows"]], str(t.get("caption", "")))
    raise TypeError(f"not a table: {t!r}")


def as_section(s: Section | Mapping[str, Any]) -> Section:
    """A ``Section`` from a ``Section`` or a dict (see the module notes)."""
    if isinstance(s, Section):
        return s
    if not isinstance(s, Mapping) or "title" not in s:
        raise TypeError(f"a section needs a title: {s!r}")
    tables = [_table(t) for t in s.get("tables", [])]
    if "table" in s:
        tables.append(_table(s["table"]))
    numbers = s.get("numbers")
    if numbers:
        tables.insert(0, Table(["quantity", "value"], [[k, v] for k, v in numbers.items()],
                               str(s.get("numbers_caption", ""))))
    return Section(title=str(s["title"]), text=str(s.get("text", "")),
                   figures=[_figure(f) for f in s.get("figures", [])], tables=tables,
                   links=[(str(a), b) for a, b in s.get("links", [])],
                   videos=[_video(v) for v in s.get("videos", [])])


# ----------------------------------------------------------------------------- formatting
def format_value(v: Any, float_format: str = "{:.3f}") -> tuple[str, bool]:
    """(text, is_number) for a table cell."""
    if v is None:
        return "\u2013", True
    if isinstance(v, bool):
        return ("yes" if v else "no"), False
    if isinstance(v, numbers.Integral):
        return str(int(v)), True
    if isinstance(v, numbers.Real):
        try:
            x = float(v)
        except (TypeError, ValueError):
            return str(v), False
        if math.isnan(x):
            return "\u2013", True
        return float_format.format(x), True
    return str(v), False


def _paragraphs(text: str) -> str:
    parts = [p.strip() for p in text.replace("\r\n", "\n").split("\n\n") if p.strip()]
    return "".join(f"<p>{html.escape(p)}</p>\n" for p in parts)


def _slug(text: str, used: set[str]) -> str:
    base = "".join(ch.lower() if ch.isalnum() else "-" for ch in text).strip("-") or "section"
    while "--" in base:
        base = base.replace("--", "-")
    slug, k = base, 2
    while slug in used:
        slug, k = f"{base}-{k}", k + 1
    used.add(slug)
    return slug


def _rel(path: Path, out_dir: Path) -> str:
    return Path(os.path.relpath(path.resolve(), out_dir.resolve())).as_posix()


def _is_inside(path: Path, folder: Path) -> bool:
    try:
        path.resolve().relative_to(folder.resolve())
        return True
    except ValueError:
        return False


_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".webm": "video/webm",
         ".mp4": "video/mp4", ".m4v": "video/mp4", ".ogv": "video/ogg"}
_UNPLAYABLE = {"mp4v", "FMP4", "XVID", "DIVX", "DX50", "MJPG"}  # codecs browsers do not decode


def _check_videos(secs: Sequence[Section]) -> None:
    from ..io.video import video_fourcc

    for v in (v for s in secs for v in s.videos):
        code = video_fourcc(v.path)
        if code in _UNPLAYABLE or Path(v.path).suffix.lower() not in _MIME:
            raise FaceMapError(f"browsers cannot play this video ({code or 'unknown codec'}): give the page a "
                               ".webm copy (VP8)", v.path)


def write_html_report(out_dir: str | Path, sections: Sequence[Section | Mapping[str, Any]],
                      title: str = "FaceMap report", intro: str = "", filename: str = "index.html",
                      embed: bool = False, float_format: str = "{:.3f}", footer: str = "") -> Path:
    """Write the page and return its path (see the module notes)."""
    out = Path(out_dir)
    secs = [as_section(s) for s in sections]
    paths = [p for s in secs for p in [*(f.path for f in s.figures), *(v.path for v in s.videos)]]
    missing = [str(p) for p in paths if not Path(p).is_file()]
    if missing:
        raise FaceMapError(f"report figure(s) or video(s) not found: {', '.join(missing)}")
    _check_videos(secs)
    ensure_dir(out, "report folder")
    copied: dict[str, Path] = {}

    def figure_src(p: Path) -> str:
        if embed:
            data = base64.b64encode(p.read_bytes()).decode("ascii")
            mime = _MIME.get(p.suffix.lower(), "image/jpeg")
            return f"data:{mime};base64,{data}"
        if _is_inside(p, out):
            return _rel(p, out)
        key = str(p.resolve())
        if key not in copied:
            fig_dir = out / "figures"
            fig_dir.mkdir(exist_ok=True)
            dest = fig_dir / p.name
            k = 2
            while dest.exists() and dest.resolve() != p.resolve() and dest.read_bytes() != p.read_bytes():
                dest = fig_dir / f"{p.stem}_{k}{p.suffix}"
                k += 1
            shutil.copyfile(p, dest)
            copied[key] = dest
        return _rel(copied[key], out)

    used: set[str] = set()
    slugs = [_slug(s.title, used) for s in secs]
    body = [f"<h1>{html.escape(title)}</h1>",
            f'<p class="meta">Written {datetime.now().strftime("%Y-%m-%d %H:%M")} by FaceMap.</p>']
    if intro:
        body.append(_paragraphs(intro))
    if len(secs) > 1:
        body.append("<nav><ol>" + "".join(f'<li><a href="#{sl}">{html.escape(s.title)}</a></li>'
                                          for s, sl in zip(secs, slugs)) + "</ol></nav>")
    for s, sl in zip(secs, slugs):
        body.append(f'<section id="{sl}"><h2>{html.escape(s.title)}</h2>')
        if s.text:
            body.append(_paragraphs(s.text))
        for t in s.tables:
            rows = []
            for r in t.rows:
                cells = []
                for v in r:
                    txt, num = format_value(v, float_format)
                    cells.append(f'<td class="num">{html.escape(txt)}</td>' if num else f"<td>{html.escape(txt)}</td>")
                rows.append("<tr>" + "".join(cells) + "</tr>")
            cap = f"<caption>{html.escape(t.caption)}</caption>" if t.caption else ""
            head = "<tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in t.columns) + "</tr>"
            body.append(f"<table>{cap}<thead>{head}</thead><tbody>{''.join(rows)}</tbody></table>")
        for f in s.figures:
            p = Path(f.path)
            alt = html.escape(f.caption or p.stem, quote=True)
            cap = f"<figcaption>{html.escape(f.caption)}</figcaption>" if f.caption else ""
            body.append(f'<figure><img src="{html.escape(figure_src(p), quote=True)}" alt="{alt}">{cap}</figure>')
        for v in s.videos:
            p = Path(v.path)
            label = html.escape(v.caption or p.stem, quote=True)
            cap = f"<figcaption>{html.escape(v.caption)}</figcaption>" if v.caption else ""
            body.append(f'<figure><video src="{html.escape(figure_src(p), quote=True)}" controls loop muted '
                        f'playsinline preload="metadata" aria-label="{label}"></video>{cap}</figure>')
        if s.links:
            items = []
            for label, target in s.links:
                tp = Path(target)
                href = _rel(tp, out) if tp.is_absolute() or tp.exists() else tp.as_posix()
                items.append(f'<li><a href="{html.escape(href, quote=True)}">{html.escape(label)}</a></li>')
            body.append('<ul class="links">' + "".join(items) + "</ul>")
        body.append("</section>")
    if footer:
        body.append(f'<p class="meta">{html.escape(footer)}</p>')
    page = ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")
    path = out / filename
    write_text_atomic(path, page)
    return path


__all__ = ["Figure", "Video", "Table", "Section", "as_section", "write_html_report", "format_value"]
