"""The result of tracking a video (§3.2): ``FrameFit`` per frame, ``Track`` for a take, and ``TrackWriter``.

``TrackWriter`` streams a track to the trajectories, landmarks and parameters files row by row.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..actions import ACTIONS
from ..io.files import check_writable
from ..io.trajectories import HEAD_COLUMNS, Trajectories, fps_from_times
from ..model.fit_quality import FitQuality

if TYPE_CHECKING:
    from ..model.appearance import AppearanceModel
    from .headpose import HeadPose


@dataclass
class FrameFit:
    """One frame's result."""

    index: int
    time_s: float
    points: np.ndarray  # (n_points, 2) stored-scheme landmarks (NaN when lost and lost="nan")
    c: np.ndarray  # (k,)
    values: np.ndarray  # (A,) the model's actions
    quality: float
    residual: float
    lost: bool
    detected: bool  # a detection (re)started the fit on this frame
    iterations: int
    regions: np.ndarray | None = None  # the refined fit's residual per region of the model (``fit.refine``)


@dataclass
class Track:
    """A tracked video: per-frame small arrays, no images."""

    frames: np.ndarray  # (F,) int
    time_s: np.ndarray  # (F,)
    landmarks: np.ndarray  # (F, n_points, 2)
    params: np.ndarray  # (F, k)
    values: np.ndarray  # (F, A) in ``actions`` order
    quality: np.ndarray  # (F,)
    lost: np.ndarray  # (F,) bool
    fps: float = 25.0
    frames_read: int = 0
    truncated: bool = False
    detections: int = 0
    lost_mode: str = "nan"
    actions: tuple[str, ...] = ACTIONS  # the model's actions (its trajectory columns)
    #: ``track_frames``' counters: frames, tracked, lost, detections, boxes (detections that found a face),
    #: best_residual (a detection's best fit) and lost_threshold (the last one)
    stats: dict[str, float] = field(default_factory=dict)
    #: the take's fit quality (``model.fit_quality``: the tracker's and each region's residual), over every frame
    #: fitted, kept or not; per tracked frame (kept), the region residuals in ``region_names``' order (NaN: lost)
    fit_quality: FitQuality | None = None
    region_residuals: np.ndarray | None = None
    region_names: tuple[str, ...] = ()

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def n_lost(self) -> int:
        return int(self.lost.sum())

    @property
    def lost_fraction(self) -> float:
        return self.n_lost / max(len(self.frames), 1)

    def to_trajectories(self, head: HeadPose | None = None) -> Trajectories:
        """``head`` (a ``fit.headpose.HeadPose``) adds the head pose columns, NaN on lost frames."""
        extra = {"quality": self.quality.copy(), "lost": self.lost.astype(np.int64)}
        if head is not None:
            pose = head.frames(self.landmarks)
            pose[self.lost] = np.nan
            extra.update({k: pose[:, j] for j, k in enumerate(HEAD_COLUMNS)})
        return Trajectories(self.frames.copy(), self.time_s.copy(), self.values.copy(), tuple(self.actions), self.fps,
                            extra)


class _RowFile:
    """A CSV written row by row to a hidden temporary file, renamed into place on ``commit``."""

    def __init__(self, path: str | Path, header: list[str]):
        self.path = check_writable(path)
        self.tmp = self.path.with_name(f".{self.path.name}.partial")
        self._fh = open(self.tmp, "w", newline="")
        self._w = csv.writer(self._fh, lineterminator="\n")
        self._w.writerow(header)

    def row(self, values: list) -> None:
        self._w.writerow(values)

    def restart(self, header: list[str], preamble: list[str] | None = None) -> None:
        """Start again with another header, after ``preamble`` comment lines (before any row)."""
        self._fh.seek(0)
        self._fh.truncate()
        for line in preamble or []:
            self._fh.write(line + "\n")
        self._w.writerow(header)

    def commit(self) -> None:
        self._fh.close()
        os.replace(self.tmp, self.path)

    def abort(self) -> None:
        self._fh.close()
        if self.tmp.exists():
            self.tmp.unlink()


def _num(v: float, decimals: int) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.{decimals}f}"


#: The forms of a parameters file (``--params-out`` of ``facemap fit`` and ``facemap project``).
PARAMS_SUFFIXES = (".csv", ".npz")


def _params_header(k: int) -> list[str]:
    return ["frame", "time_s", *[f"c_{i}" for i in range(k)], "lost"]


def _save_params_npz(path: str | Path, frames: np.ndarray, c: np.ndarray) -> None:
    from ..io.files import atomic_path

    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, frames=np.asarray(frames).astype(np.int64), c=np.asarray(c).astype(np.float32))


def write_params(path: str | Path, frames: np.ndarray, time_s: np.ndarray, c: np.ndarray,
                 lost: np.ndarray | None = None) -> None:
    """c per frame as ``TrackWriter`` writes it: ``.npz`` (frames int64, c float32) or ``.csv`` rows."""
    c = np.asarray(c, dtype=np.float64).reshape(len(frames), -1)
    lost = np.zeros(len(frames), dtype=bool) if lost is None else np.asarray(lost, dtype=bool)
    if Path(path).suffix.lower() == ".npz":
        _save_params_npz(path, frames, c)
        return
    f = _RowFile(path, _params_header(c.shape[1]))
    try:
        for i, t, row, lo in zip(frames, time_s, c, lost):
            f.row([int(i), f"{float(t):.6f}", *[_num(v, 6) for v in row], int(lo)])
    except BaseException:
        f.abort()
        raise
    f.commit()


#: Frames whose head pose ``TrackWriter`` solves in one batch (``fit.pnp``); their rows wait till then.
HEAD_BATCH = 256


class TrackWriter:
    """Sink for ``fit_video``: writes trajectories, landmarks and c as CSV rows as frames arrive.

    Memory stays constant. Files appear only on ``close()`` (atomically); ``abort()`` leaves none.
    ``params`` may be ``.csv`` (written as it goes) or ``.npz`` (c is spooled to a temporary
    float32 file on disk and packed on close). ``head`` (a ``fit.headpose.HeadPose``) adds the head
    pose columns ``HEAD_COLUMNS``, NaN on lost frames. ``keep`` also keeps the trajectory rows it writes,
    for :meth:`trajectories` after ``close()``.
    """

    def __init__(self, trajectories: str | Path, n_points: int, k: int, landmarks: str | Path | None = None,
                 params: str | Path | None = None, head: HeadPose | None = None,
                 actions: tuple[str, ...] | list[str] | None = None, keep: bool = False):
        from ..io.landmarks import landmarks_header
        from ..io.trajectories import csv_preamble

        self.k = k
        self._head = head
        self._pending: list[tuple[list, np.ndarray | None]] = []
        self._head_cols = list(HEAD_COLUMNS) if head is not None else []
        self._files: list[_RowFile] = []
        self._actions = tuple(actions) if actions else ACTIONS
        self._traj = _RowFile(trajectories, ["frame", "time_s", *self._actions, "quality", "lost", *self._head_cols])
        if actions:
            self._traj.restart(self._traj_header(), csv_preamble(self._actions))
        self._files.append(self._traj)
        self._lm = None
        if landmarks is not None:
            self._lm = _RowFile(landmarks, landmarks_header(n_points))
            self._files.append(self._lm)
        self._pc = None
        self._npz = None
        if params is not None:
            p = Path(params)
            if p.suffix.lower() == ".npz":
                self._npz = check_writable(p)
                self._spool_path = p.with_name(f".{p.name}.spool")
                self._spool = open(self._spool_path, "wb")
            else:
                self._pc = _RowFile(p, _params_header(k))
                self._files.append(self._pc)
        self.n = 0
        self._kept: list[list[int | str]] | None = [] if keep else None
        self._closed = False

    @classmethod
    def for_model(cls, trajectories: str | Path, model: AppearanceModel, size: tuple[int, int],
                  landmarks: str | Path | None = None, params: str | Path | None = None,
                  keep: bool = False) -> TrackWriter:
        """``facemap fit``'s writer for ``model`` on frames of ``size`` (width, height): its actions' columns
        and the head pose (``fit.headpose``); the CLI, ``facemap batch`` and the add-on's Track all use it."""
        from .headpose import HeadPose

        return cls(trajectories, model.scheme.n_points, model.n_modes, landmarks=landmarks, params=params,
                   head=HeadPose.from_model(model, size), actions=model.action_names, keep=keep)

    @property
    def reads_params(self) -> bool:
        """Whether this writer writes c (``params``); ``fit_video`` skips reading c where nobody does."""
        return self._pc is not None or self._npz is not None

    def set_actions(self, actions: tuple[str, ...] | list[str]) -> None:
        """The trajectory columns: the model's actions (``fit_video`` calls this before the first frame)."""
        if self.n:
            raise RuntimeError("set_actions after rows were written")
        from ..io.trajectories import csv_preamble  # user actions are declared by the file

        self._actions = tuple(actions)
        self._traj.restart(self._traj_header(), csv_preamble(self._actions))

    def _traj_header(self) -> list[str]:
        return ["frame", "time_s", *self._actions, "quality", "lost", *self._head_cols]

    def __call__(self, ff: FrameFit) -> None:
        if len(ff.values) != len(self._actions):
            raise ValueError(f"the model gives {len(ff.values)} action values but the writer's columns are "
                             f"{len(self._actions)}: pass the model's actions (actions=model.action_names)")
        row: list[int | str] = [ff.index, f"{ff.time_s:.6f}", *[_num(v, 5) for v in ff.values],
                                f"{ff.quality:.4f}", int(ff.lost)]
        if self._head is None:
            self._traj_row(row)
        else:  # the head pose is solved for HEAD_BATCH frames at once (fit.pnp)
            self._pending.append((row, None if ff.lost else np.array(ff.points, dtype=np.float64)))
            if len(self._pending) >= HEAD_BATCH:
                self._flush_head()
        if self._lm is not None:
            pts = ff.points
            xy = np.concatenate([pts[:, 0], pts[:, 1]]).tolist()  # Python floats format ~3x faster than numpy's
            self._lm.row([ff.index, *["" if not math.isfinite(v) else f"{v:.2f}" for v in xy]])
        if self._pc is not None:
            self._pc.row([ff.index, f"{ff.time_s:.6f}", *[_num(v, 6) for v in ff.c], int(ff.lost)])
        if self._npz is not None:
            self._spool.write(np.r_[float(ff.index), np.asarray(ff.c, dtype=np.float64)].tobytes())
        self.n += 1

    def _traj_row(self, row: list[int | str]) -> None:
        self._traj.row(row)
        if self._kept is not None:
            self._kept.append(row)

    def _flush_head(self) -> None:
        if not self._pending or self._head is None:
            return
        n = self._head.n
        pts = np.stack([np.full((n, 2), np.nan) if p is None else p[:n] for _, p in self._pending])
        for (row, _), pose in zip(self._pending, self._head.frames(pts)):
            self._traj_row([*row, *[_num(float(v), 4) for v in pose]])
        self._pending.clear()

    def close(self) -> None:
        self._flush_head()
        for f in self._files:
            f.commit()
        if self._npz is not None:
            self._spool.close()
            rec = np.fromfile(self._spool_path, dtype=np.float64).reshape(-1, self.k + 1)
            _save_params_npz(self._npz, rec[:, 0], rec[:, 1:])
            self._spool_path.unlink()
        self._closed = True

    def trajectories(self) -> Trajectories:
        """The take as the closed trajectories file holds it (made with ``keep=True``), built from the rows
        it wrote, so its numbers are the file's and ``read_trajectories`` of the file gives the same."""
        if self._kept is None or not self._closed:
            raise RuntimeError("trajectories() needs a TrackWriter made with keep=True, after close()")
        header = self._traj_header()
        frames = np.array([int(r[0]) for r in self._kept], dtype=np.int64)
        cols = np.array([[float(v) for v in r[1:]] for r in self._kept], dtype=np.float64).reshape(
            len(self._kept), len(header) - 1)
        a = len(self._actions)
        extra = {k: cols[:, 1 + a + j].copy() for j, k in enumerate(header[2 + a:])}
        time_s = cols[:, 0].copy()
        return Trajectories(frames, time_s, cols[:, 1:1 + a].copy(), self._actions,
                            fps_from_times(time_s, frames), extra)

    def abort(self) -> None:
        self._pending.clear()
        for f in self._files:
            f.abort()
        if self._npz is not None:
            self._spool.close()
            if self._spool_path.exists():
                self._spool_path.unlink()


__all__ = ["FrameFit", "Track", "TrackWriter", "write_params", "PARAMS_SUFFIXES"]
