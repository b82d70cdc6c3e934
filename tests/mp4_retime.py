"""Make a variable-frame-rate MP4 from a constant-rate one, for tests (no ffmpeg binary needed).

An MP4 stores each frame's duration in the ``stts`` box (runs of equal
durations in the track's time scale). OpenCV's writer makes one run;
``retime`` rewrites the box with the runs asked for, then fixes the sizes of
the boxes that hold it and the track, media and movie durations. The
``moov`` box must come after the frame data (as OpenCV writes it), so no
chunk offset moves.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator, Sequence
from pathlib import Path


def _boxes(buf: bytes | bytearray, start: int, end: int) -> Iterator[tuple[int, int, str, int]]:
    i = start
    while i + 8 <= end:
        size, kind = struct.unpack(">I4s", buf[i:i + 8])
        header = 8
        if size == 1:
            size, header = struct.unpack(">Q", buf[i + 8:i + 16])[0], 16
        if size < header:
            raise ValueError(f"malformed MP4 box at byte {i}")
        yield i, size, kind.decode("latin-1"), header
        i += size


def _find(buf: bytes | bytearray, path: Sequence[str], start: int = 0, end: int | None = None
          ) -> list[tuple[int, int, int]] | None:
    """[(offset, size, header)] of each box along ``path`` (first match), or None."""
    end = len(buf) if end is None else end
    for i, size, kind, header in _boxes(buf, start, end):
        if kind == path[0]:
            if len(path) == 1:
                return [(i, size, header)]
            inner = _find(buf, path[1:], i + header, i + size)
            if inner:
                return [(i, size, header), *inner]
    return None


def timescale(path: str | Path) -> int:
    """The video track's media time scale (ticks per second)."""
    buf = Path(path).read_bytes()
    mdhd = _find(buf, ["moov", "trak", "mdia", "mdhd"])
    if mdhd is None:
        raise ValueError(f"{path}: no mdhd box")
    return struct.unpack(">I", buf[mdhd[-1][0] + 20:mdhd[-1][0] + 24])[0]


def retime(src: str | Path, dst: str | Path, runs: Sequence[tuple[int, int]]) -> None:
    """Copy ``src`` to ``dst`` with frame durations ``runs`` = [(frame count, duration in ticks), ...]."""
    buf = bytearray(Path(src).read_bytes())
    moov = _find(buf, ["moov"])
    mdat = _find(buf, ["mdat"])
    if moov is None or mdat is None or moov[0][0] < mdat[0][0]:
        raise ValueError(f"{src}: needs an MP4 whose moov box follows its mdat box")
    chain = _find(buf, ["moov", "trak", "mdia", "minf", "stbl", "stts"])
    if chain is None:
        raise ValueError(f"{src}: no stts box")
    stsz = _find(buf, ["moov", "trak", "mdia", "minf", "stbl", "stsz"])
    n_frames = struct.unpack(">I", buf[stsz[-1][0] + 16:stsz[-1][0] + 20])[0] if stsz else None
    if n_frames is not None and sum(n for n, _ in runs) != n_frames:
        raise ValueError(f"{src}: the runs cover {sum(n for n, _ in runs)} frames, the video has {n_frames}")
    i, size, _ = chain[-1]
    version_flags = struct.unpack(">I", buf[i + 8:i + 12])[0]
    payload = struct.pack(">II", version_flags, len(runs)) + b"".join(struct.pack(">II", n, d) for n, d in runs)
    grow = len(payload) + 8 - size
    buf[i:i + size] = struct.pack(">I4s", len(payload) + 8, b"stts") + payload
    for j, s, _h in chain[:-1]:
        struct.pack_into(">I", buf, j, s + grow)
    total = sum(n * d for n, d in runs)
    mdhd = _find(buf, ["moov", "trak", "mdia", "mdhd"])[-1][0]
    if buf[mdhd + 8] != 0:
        raise ValueError(f"{src}: only version-0 mdhd boxes are supported")
    media_scale = struct.unpack(">I", buf[mdhd + 20:mdhd + 24])[0]
    struct.pack_into(">I", buf, mdhd + 24, total)
    mvhd = _find(buf, ["moov", "mvhd"])[-1][0]
    movie_scale = struct.unpack(">I", buf[mvhd + 20:mvhd + 24])[0]
    duration = int(round(total * movie_scale / media_scale))
    struct.pack_into(">I", buf, mvhd + 24, duration)
    tkhd = _find(buf, ["moov", "trak", "tkhd"])[-1][0]
    struct.pack_into(">I", buf, tkhd + 28, duration)
    elst = _find(buf, ["moov", "trak", "edts", "elst"])
    if elst and struct.unpack(">I", buf[elst[-1][0] + 12:elst[-1][0] + 16])[0] == 1:
        struct.pack_into(">I", buf, elst[-1][0] + 16, duration)
    Path(dst).write_bytes(bytes(buf))
