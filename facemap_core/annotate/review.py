"""Outputs of semi-automatic annotation (§2): the landmarks file (keyframes' own landmarks written exactly) and
the review: ranking CSV, contact sheet of the worst frames, quality plot and JSON summary."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.files import ensure_dir, write_bytes_atomic, write_text_atomic
from ..io.landmark_formats import write_landmarks
from ..io.landmark_json import format_landmarks_json
from ..io.landmarks import landmarks_header
from ..io.video import VideoReader
from ..model.schemes import Scheme, inter_ocular_distance
from .annotation import Annotation
from .propagate import LOST, STATUS_NAMES, TRACKED


def _exact(v: float) -> str:
    return repr(float(v))


def format_annotation_csv(ann: Annotation, omit_lost: bool = False) -> str:
    """FaceMap landmarks CSV of every frame: keyframes at full precision, tracked frames to 0.01 px, lost
    frames empty (or left out, with ``omit_lost``)."""
    n = ann.points.shape[1]
    lines = [",".join(landmarks_header(n))]
    key = set(int(k) for k in ann.keyframes)
    for f, p in zip(ann.frames, ann.points):
        vals = np.concatenate([p[:, 0], p[:, 1]])
        if not np.isfinite(vals).all():
            if not omit_lost:
                lines.append(str(int(f)) + "," * (2 * n))
        elif int(f) in key:
            lines.append(str(int(f)) + "," + ",".join(_exact(v) for v in vals))
        else:
            lines.append(str(int(f)) + "," + ",".join(f"{v:.2f}" for v in vals))
    return "\n".join(lines) + "\n"


def write_annotation(path: str | Path, ann: Annotation, omit_lost: bool = False) -> None:
    """Write the landmarks by extension (``.csv``, ``.json``, or a folder of ``.pts`` files). Lost frames are
    written as missing, or left out with ``omit_lost`` (``facemap build`` needs every frame it is given to
    have landmarks)."""
    p = Path(path)
    ext = p.suffix.lower()
    ls = ann.to_landmark_set()
    if omit_lost:
        ls = ls.present_only()
    if ext == ".csv":
        write_text_atomic(p, format_annotation_csv(ann, omit_lost))
    elif ext == ".json":
        write_text_atomic(p, format_landmarks_json(ls, decimals=6, source="facemap annotate",
                                                   keyframes=[int(k) for k in ann.keyframes]))
    else:
        write_landmarks(p, ls)


REVIEW_HEADER = ["rank", "frame", "time_s", "status", "quality", "residual", "from_keyframe", "flagged"]


def format_review_csv(ann: Annotation) -> str:
    """Every non-keyframe frame, worst first (``Annotation.review_order``)."""
    flagged = set(int(f) for f in ann.flagged())
    q = ann.quality
    lines = [",".join(REVIEW_HEADER)]
    for rank, f in enumerate(ann.review_order(), 1):
        r = ann.residual[f]
        lines.append(",".join([str(rank), str(int(f)), f"{ann.time_s[f]:.4f}", STATUS_NAMES[int(ann.status[f])],
                               f"{q[f]:.4f}", f"{r:.5f}" if math.isfinite(r) else "", str(int(ann.source[f])),
                               str(int(int(f) in flagged))]))
    return "\n".join(lines) + "\n"


THUMB = 160


def _tile(image: np.ndarray | None, pts: np.ndarray | None, centre: np.ndarray, side: float, label: str,
          colour: tuple[int, int, int]) -> np.ndarray:
    s = THUMB / max(side, 8.0)
    m = np.array([[s, 0.0, THUMB / 2 - s * centre[0]], [0.0, s, THUMB / 2 - s * centre[1]]])
    if image is None:
        tile = np.full((THUMB, THUMB, 3), 40, np.uint8)
    else:
        tile = cv2.warpAffine(image, m, (THUMB, THUMB), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(40, 40, 40))
    if pts is not None and np.isfinite(pts).all():
        for x, y in pts @ m[:, :2].T + m[:, 2]:
            cv2.circle(tile, (int(round(x)), int(round(y))), 1, colour, -1, cv2.LINE_AA)
    cv2.rectangle(tile, (0, THUMB - 16), (THUMB, THUMB), (0, 0, 0), -1)
    cv2.putText(tile, label, (3, THUMB - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1, cv2.LINE_AA)
    return tile


def contact_sheet(ann: Annotation, video: str | Path, frames: list[int], cols: int = 6) -> np.ndarray:
    """BGR sheet of ``frames``, each cropped to the face with its landmarks (green tracked, red lost: the
    best fit found, not written to the output)."""
    wanted = set(int(f) for f in frames)
    images: dict[int, np.ndarray] = {}
    if wanted:
        reader = VideoReader(video)
        last = max(wanted)
        for i, image in enumerate(reader):
            if i in wanted:
                images[i] = image
            if i >= last:
                break
        reader.close()
    ok = ann.status != LOST
    iod = inter_ocular_distance(ann.guess[ok & np.isfinite(ann.guess).all(axis=(1, 2))], ann.scheme)
    side = 3.2 * float(np.median(iod)) if len(iod) else 200.0
    rows = max(1, math.ceil(len(frames) / cols))
    header = 22
    sheet = np.full((header + rows * (THUMB + 4), cols * (THUMB + 4), 3), 255, np.uint8)
    title = f"{Path(str(video)).name}: {len(frames)} frames worth checking, worst first"
    cv2.putText(sheet, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    q = ann.quality
    for n, f in enumerate(frames):
        pts = ann.guess[f]
        if np.isfinite(pts).all():
            centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        else:
            near = np.nonzero(ok)[0]
            g = near[np.argmin(np.abs(near - f))] if len(near) else None
            centre = (0.5 * (ann.guess[g].min(axis=0) + ann.guess[g].max(axis=0)) if g is not None
                      else np.array(ann.size, float) / 2)
            pts = None
        lost = ann.status[f] == LOST
        label = f"#{f} " + ("LOST" if lost else f"q {q[f]:.3f}")
        tile = _tile(images.get(int(f)), pts, centre, side, label, (0, 0, 255) if lost else (0, 220, 0))
        r, c = divmod(n, cols)
        y0, x0 = header + r * (THUMB + 4), c * (THUMB + 4)
        sheet[y0:y0 + THUMB, x0:x0 + THUMB] = tile
    return sheet


def plot_quality(ann: Annotation, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..io.files import atomic_path

    fig, ax = plt.subplots(figsize=(10, 3))
    q = ann.quality
    ax.plot(ann.frames, q, lw=0.8, color="tab:blue", label="fit quality (1 - residual)")
    lost = np.nonzero(ann.status == LOST)[0]
    if len(lost):
        ax.scatter(lost, np.zeros(len(lost)), s=6, color="tab:red", label=f"lost ({len(lost)})", zorder=3)
    for k in ann.keyframes:
        ax.axvline(k, color="tab:green", lw=0.8, alpha=0.7)
    tracked = q[ann.status == TRACKED]
    lo = float(np.min(tracked)) if len(tracked) else 0.0
    ax.set_ylim(max(0.0, lo - 0.05) if not len(lost) else -0.03, 1.005)
    ax.set_xlabel("frame (green lines: keyframes)")
    ax.set_ylabel("quality")
    ax.legend(loc="lower right", fontsize=8)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, dpi=100, bbox_inches="tight")
    plt.close(fig)


def summary(ann: Annotation) -> dict:
    q = ann.quality
    tracked = ann.status == TRACKED
    return {
        "video": ann.video, "frames": int(len(ann.frames)), "fps": ann.fps, "size": list(ann.size),
        "scheme": ann.scheme.name, "keyframes": [int(k) for k in ann.keyframes],
        "tracked": int(tracked.sum()), "lost": ann.n_lost, "flagged": int(len(ann.flagged())),
        "median_quality_tracked": float(np.median(q[tracked])) if tracked.any() else None,
        "worst": [int(f) for f in ann.review_order()[:20]],
        "rounds": [s.to_json() for s in ann.rounds],
    }


def write_review(out_dir: str | Path, ann: Annotation, video: str | Path, n_sheet: int = 24) -> dict[str, Path]:
    """``review.csv`` (ranking), ``review.png`` (contact sheet of the ``n_sheet`` worst frames),
    ``quality.png`` and ``annotate.json`` in ``out_dir``."""
    d = ensure_dir(out_dir, "report folder")
    paths = {"review": d / "review.csv", "sheet": d / "review.png", "quality": d / "quality.png",
             "summary": d / "annotate.json"}
    write_text_atomic(paths["review"], format_review_csv(ann))
    worst = [int(f) for f in ann.review_order()[:max(n_sheet, 0)]]
    if worst:
        ok, buf = cv2.imencode(".png", contact_sheet(ann, video, worst))
        if not ok:
            raise FaceMapError("cannot encode the contact sheet as PNG", paths["sheet"])
        write_bytes_atomic(paths["sheet"], buf.tobytes())
    else:
        paths.pop("sheet")
    plot_quality(ann, paths["quality"])
    write_text_atomic(paths["summary"], json.dumps(summary(ann), indent=1) + "\n")
    return paths


def landmark_error(points: np.ndarray, reference: np.ndarray, scheme: Scheme) -> np.ndarray:
    """Per frame: mean point-to-point distance over the stored points, in the reference's inter-ocular
    distances (NaN where either is missing)."""
    p = np.asarray(points, dtype=np.float64)
    r = np.asarray(reference, dtype=np.float64)
    n = min(p.shape[1], r.shape[1])
    err = np.linalg.norm(p[:, :n] - r[:, :n], axis=2).mean(axis=1)
    return err / inter_ocular_distance(r, scheme)


__all__ = ["format_annotation_csv", "format_review_csv", "landmark_error", "write_annotation", "write_review"]
