#!/usr/bin/env python
"""Contact sheets of a clip's frames, each cropped to the face and stamped with its frame number.

Usage: .venv/bin/python scripts/hand_labels/contact_sheet.py CLIP FIRST LAST STEP -o sheet.png [--cols 8] [--size 160]

CLIP is a stem in ../shared/data (``posed_man``) or a video path; the crop is the box of the reference
landmarks over the frames shown (the whole frame where there are none). The hand labels of this folder were
read from such sheets (README.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from facemap_core.io.landmark_formats import read_landmarks  # noqa: E402

DATA = REPO.parent / "shared" / "data"


def sheet(video: Path, frames: list[int], cols: int, size: int, points: np.ndarray | None) -> np.ndarray:
    cap = cv2.VideoCapture(str(video))
    want, got = set(frames), {}
    i = 0
    while len(got) < len(want):
        ok, img = cap.read()
        if not ok:
            break
        if i in want:
            got[i] = img
        i += 1
    cap.release()
    h, w = next(iter(got.values())).shape[:2]
    x0, y0, x1, y1 = 0, 0, w, h
    if points is not None:
        p = points[[f for f in frames if f < len(points)]]
        p = p[np.isfinite(p).all(axis=(1, 2))]
        if len(p):
            lo, hi = p.reshape(-1, 2).min(axis=0), p.reshape(-1, 2).max(axis=0)
            c, r = 0.5 * (lo + hi), 0.5 * max(hi - lo) * 1.35
            c[1] -= 0.2 * r  # leave room for the forehead
            x0, y0 = int(max(c[0] - r, 0)), int(max(c[1] - r, 0))
            x1, y1 = int(min(c[0] + r, w)), int(min(c[1] + r, h))
    tiles = []
    for f in frames:
        img = got.get(f)
        tile = np.zeros((size, size, 3), np.uint8)
        if img is not None:
            tile = cv2.resize(img[y0:y1, x0:x1], (size, size), interpolation=cv2.INTER_AREA)
        cv2.rectangle(tile, (0, 0), (48, 16), (0, 0, 0), -1)
        cv2.putText(tile, str(f), (2, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    while len(tiles) % cols:
        tiles.append(np.zeros((size, size, 3), np.uint8))
    rows = [np.hstack(tiles[k:k + cols]) for k in range(0, len(tiles), cols)]
    return np.vstack(rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("clip")
    ap.add_argument("first", type=int)
    ap.add_argument("last", type=int)
    ap.add_argument("step", type=int)
    ap.add_argument("-o", "--out", required=True)
    ap.add_argument("--cols", type=int, default=8)
    ap.add_argument("--size", type=int, default=160)
    args = ap.parse_args()
    video = Path(args.clip) if args.clip.endswith(".mp4") else DATA / f"{args.clip}.mp4"
    lm = video.with_suffix(".landmarks68.csv")
    points = read_landmarks(lm).reindex().points if lm.exists() else None
    frames = list(range(args.first, args.last + 1, args.step))
    cv2.imwrite(args.out, sheet(video, frames, args.cols, args.size, points))
    print(args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
