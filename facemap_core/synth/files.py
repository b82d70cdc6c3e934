"""Writing a synthetic take out (video, landmarks, truth, labels, a few annotated frames), and contact sheets."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from ..errors import FaceMapError
from ..io.files import check_writable, write_text_atomic
from ..io.landmarks import format_landmarks_csv
from ..io.trajectories import format_csv
from ..io.video import VideoWriter
from ..progress import progress
from .session import SESSIONS
from .takes import LABEL_THRESHOLD, SynthTake

__all__ = ["contact_sheet", "keyframe_indices", "write_take"]


def keyframe_indices(n_frames: int, count: int) -> np.ndarray:
    """``count`` frames spread evenly over a take of ``n_frames``: the middles of ``count`` equal parts."""
    if count < 1 or count > n_frames:
        raise ValueError(f"keyframes must be between 1 and the take's {n_frames} frames, got {count}")
    return ((np.arange(count) + 0.5) * n_frames / count).astype(np.int64)


def _session_meta(take: SynthTake) -> dict:
    """The labels file's record of a later session (a number where it is one of ``SESSIONS``)."""
    for number, look in SESSIONS.items():
        if look == take.session:
            return {"session": number}
    return {"session": asdict(take.session)}


def write_take(take: SynthTake, out_dir: str | Path, keyframes: int | Sequence[int] | None = None
               ) -> dict[str, Path]:
    """Write ``video.mp4``, ``landmarks.csv``, ``truth.csv`` and (training and protocol takes) ``labels.json``
    into ``out_dir``; with ``keyframes`` (a count, spread by ``keyframe_indices``, or frame numbers) also
    ``keyframes.csv``, the landmarks of those frames alone, as a user annotates a few frames of a recording.

    A later session's and a protocol's labels record the session and the protocol's true timing
    (``protocol_take.ProtocolTruth``). Every file is written atomically; if anything fails, none of this
    call's files is left behind.
    """
    from ..io.labels import FORMAT as LABELS_FORMAT
    from ..io.labels import VERSION as LABELS_VERSION

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FaceMapError("cannot write a take here: it is a file, not a folder", out)
    keys = None
    if keyframes is not None:
        keys = (keyframe_indices(take.n_frames, int(keyframes)) if isinstance(keyframes, (int, np.integer))
                else np.unique(np.asarray(keyframes, np.int64)))
        if len(keys) == 0 or keys[0] < 0 or keys[-1] >= take.n_frames:
            raise ValueError(f"keyframes must be frames of the take (0..{take.n_frames - 1}), got {keyframes!r}")
    out.mkdir(parents=True, exist_ok=True)
    paths = {"video": out / "video.mp4", "landmarks": out / "landmarks.csv", "truth": out / "truth.csv"}
    if take.labels is not None:
        paths["labels"] = out / "labels.json"
    if keys is not None:
        paths["keyframes"] = out / "keyframes.csv"
    for p in paths.values():
        check_writable(p)
    frames = np.arange(take.n_frames)
    texts = {"landmarks": format_landmarks_csv(frames, take.landmarks, decimals=3),
             "truth": format_csv(take.trajectories())}
    if take.labels is not None:
        doc = {"format": LABELS_FORMAT, "version": LABELS_VERSION, "source": "facemap synthetic actor",
               "identity": take.identity, "take": take.take, "seed": take.seed, "threshold": LABEL_THRESHOLD,
               **({} if take.session.is_first else _session_meta(take)),
               **({} if take.protocol is None else {"protocol": take.protocol.as_dict(take.fps)}),
               "actions": {k: [[int(a), int(b)] for a, b in v] for k, v in take.labels.items()}}
        texts["labels"] = json.dumps(doc, indent=1)
    if keys is not None:
        texts["keyframes"] = format_landmarks_csv(keys, take.landmarks[keys], decimals=3)
    done: list[Path] = []
    try:
        with VideoWriter(paths["video"], take.fps, take.size) as vw:
            for frame in progress(take.frames(), total=take.n_frames, label=f"synth {take.take} {take.identity}"):
                vw.write(frame)
        done.append(paths["video"])
        for key, text in texts.items():
            write_text_atomic(paths[key], text)
            done.append(paths[key])
    except BaseException:
        for p in done:
            p.unlink(missing_ok=True)
        raise
    return paths


def contact_sheet(take: SynthTake, frame_indices: Sequence[int], cols: int | None = None,
                  captions: bool = True) -> np.ndarray:
    """A BGR grid of the given frames, each captioned with its number and its active actions."""
    idx = [int(i) for i in frame_indices]
    if not idx:
        raise ValueError("no frames to show")
    cols = cols or min(len(idx), 6)
    rows = math.ceil(len(idx) / cols)
    w, h = take.size
    sheet = np.full((rows * h, cols * w, 3), 255, np.uint8)
    short = {"surprised_forehead": "surp", "smile": "smile", "sad_forehead": "sad", "frown": "frown",
             "annoyed_forehead": "annoy", "nose_wrinkle": "nose", "left_brow_raise": "LB+", "left_brow_lower": "LB-",
             "right_brow_raise": "RB+", "right_brow_lower": "RB-", "jaw_open": "jaw", "left_eye_blink": "Lblink",
             "right_eye_blink": "Rblink"}
    for n, i in enumerate(idx):
        tile = take.render_frame(i).copy()
        if captions:
            active = [f"{short.get(a, a[:6])} {take.truth[i, j]:.1f}" for j, a in enumerate(take.actions)
                      if take.truth[i, j] >= 0.2]
            fs = 0.35 * w / 256
            for text, y in ((f"#{i}", int(12 * h / 256)), (" ".join(active) or "neutral", h - int(6 * h / 256))):
                cv2.putText(tile, text, (4, y), cv2.FONT_HERSHEY_SIMPLEX, fs, (0, 0, 0), 3, cv2.LINE_AA)
                cv2.putText(tile, text, (4, y), cv2.FONT_HERSHEY_SIMPLEX, fs, (255, 255, 255), 1, cv2.LINE_AA)
        r, c = divmod(n, cols)
        sheet[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    return sheet
