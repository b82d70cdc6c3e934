"""Driving another person's appearance model with a performance (§3.2, Fig. 9).

A performance is a set of action trajectories (values in [-1, 1], positive =
the action is present), read out of the source person's model and normalised
by the *source's* training limits. Retargeting applies them to the *target*
model's action modes within the *target's* own limits, synthesises shape and
texture from the resulting appearance parameters c, and renders each frame.

Inverse read-out. ``trajectories_to_params`` inverts the read-out of
``action_modes`` for the target model:

* ``readout="directions"`` (the default for models that have them):
  ``c = c_neutral + sum_a value_a * direction_max_a * d_a``, where ``c_neutral``
  is the mean c of the target's neutral training frames and ``d_a`` is the target's
  action direction (the mean c offset of its region samples of the action
  from neutral, §3.1) and ``direction_max_a`` the largest unmixed value of the
  action over the target's training take. A value of 1 therefore reproduces
  the target's strongest trained instance of the action, and the target
  model's own read-out of the synthesised c gives the values back. Negative
  values (an action's opposite side, ``action_modes.opposite_sides``: a mouth
  narrower than neutral, say) are taken as 0: only actions are synthesised, so
  the target's read-out of its frames gives the positive parts back exactly.
* ``readout="mode"`` (the paper's): ``c[mode_a] = sign_a * value_a * max_a``
  for positive values and ``sign_a * value_a * |min_a|`` for negative ones,
  ``max_a`` / ``min_a`` being the largest and smallest value the mode took over
  the target's training set (§3.2: "limits on the values of these modes relate
  to the maximum and minimum mode-weight values recorded from the training
  set"). A brow's raise and lowering that share one mode each drive only their
  own side of it.

Limits. Values are clipped to [-1, 1] (counted in the summary). Each
synthesised c is then clipped per mode to the target's limits, the widest of:

* +-3 standard deviations of the mode over the target's training samples;
* for each action mode, the range it took over the training set (the action
  table's max / min, the paper's limits);
* with directions, the range reachable by the trained combinations of actions
  at their trained maxima: a lower-face action, plus either a forehead action
  or a left-brow and a right-brow action (the forehead region R1 contains
  both brows, so a forehead action and a brow action both move the brows).

(+-3 sd alone would be wrong: an action held in a few per cent of the
training samples sits far out on its mode, often 5-7 sd.) The clip binds only
for combinations the target never made, typically a forehead action read
together with single-brow actions, which would raise the brows past anything
in the target's training. The model file does not store every mode's
training range, so this is the nearest it allows.

Neutral. All values 0 give the target's neutral face (the mean c of its
neutral training frames), which its read-out reads as no action. (The model's
mean face, c = 0, is not neutral: it carries a trace of every trained action.
Models written before ``neutral_c`` existed start from it, as before.)

Missing values. NaN values (lost frames of a tracked take) hold the last
tracked value, and are 0 before the first; the summary says how many.

Placement and look. By default the target's mean face is centred upright in
a 256x256 frame, its width ``DEFAULT_FACE_WIDTH`` of the frame (the synthetic
actors' training framing), on a plain backdrop. ``background`` composites onto
an image instead; with ``background_landmarks`` (the landmarks of a face in
that image, e.g. a neutral frame of the target's own training video) the face
is placed exactly over that face and its brightness and contrast are taken
from it, so the result is the target person in their own setting. The
texture's brightness and contrast (it is stored photometrically normalised)
otherwise come from ``model.info["texture_offset"/"texture_gain"]`` when the
model has them, else ``DEFAULT_OFFSET`` / ``DEFAULT_GAIN``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..actions import ACTION_REGION, ACTIONS
from ..errors import FaceMapError
from ..io.files import check_writable
from ..io.trajectories import Trajectories, read_trajectories
from ..model.appearance import AppearanceModel, normalise_texture, sample_texture
from ..model.shapes import Similarity, fit_similarity
from ..progress import Progress
from .render import render_frame

#: Default output frame size (w, h): the synthetic actors' video size.
DEFAULT_SIZE = (256, 256)
#: Default face width (the mean shape's landmark extent) as a fraction of the frame width.
DEFAULT_FACE_WIDTH = 0.46
#: ... and at most this fraction of the frame height.
DEFAULT_FACE_HEIGHT = 0.62
#: Default texture brightness (mean) and contrast (standard deviation), in [0, 1] units.
DEFAULT_OFFSET = 0.45
DEFAULT_GAIN = 0.13
#: Backdrop colour (BGR) of the default background.
DEFAULT_BACKDROP = (92, 88, 84)
#: Soft edge, in pixels, outside the face outline.
DEFAULT_FEATHER = 2.0
#: Closed-loop texture corrections per frame (``render.face_image``): 0 is a plain warp.
DEFAULT_REFINE = 2
#: Per-mode limit on synthesised parameters, in training standard deviations.
PARAM_LIMIT_SD = 3.0

READOUTS = ("directions", "mode")
_CHUNK = 64
VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov", ".avi")


@dataclass
class RetargetSummary:
    """What ``retarget_video`` did."""

    output: Path
    n_frames: int
    fps: float
    size: tuple[int, int]
    readout: str
    actions: list[str]  # actions driven from the trajectories
    absent: list[str]  # target actions the trajectories do not have (held at 0)
    nan_values: int = 0  # NaN values filled by holding
    clipped_values: int = 0  # values outside the read-out's range, clipped
    clipped_params: int = 0  # c entries clipped to the target's limits
    offset: float = DEFAULT_OFFSET
    gain: float = DEFAULT_GAIN
    placement: str = "default"
    png_dir: Path | None = None
    png_files: list[Path] = field(default_factory=list)
    landmarks_out: Path | None = None
    seconds: float = 0.0

    def lines(self) -> list[str]:
        w, h = self.size
        out = [f"retargeted {self.n_frames} frames ({w}x{h}, {self.fps:g} fps, {self.readout} read-out, "
               f"{self.placement} placement) in {self.seconds:.1f} s -> {self.output}"]
        if self.png_dir is not None:
            out.append(f"  PNG frames: {len(self.png_files)} in {self.png_dir}/")
        if self.landmarks_out is not None:
            out.append(f"  landmarks:  {self.landmarks_out}")
        if self.absent:
            out.append(f"  note: the trajectories have no {', '.join(self.absent)}: held at neutral")
        if self.nan_values:
            out.append(f"  note: {self.nan_values} NaN value(s) (lost frames) held at the last tracked value")
        if self.clipped_values:
            out.append(f"  note: {self.clipped_values} value(s) outside the read-out's range were clipped")
        if self.clipped_params:
            out.append(f"  note: {self.clipped_params} parameter value(s) clipped to the target's limits")
        return out


# ----------------------------------------------------------------------------- checks
def check_target_model(model: AppearanceModel, path: str | Path = "target model") -> None:
    """The target must have an action table (it was built with labels)."""
    if not model.actions.get("actions"):
        raise FaceMapError("the target model has no action modes (it was built without labels): rebuild it "
                           "with `facemap build --labels`", path)


def check_schemes(source: AppearanceModel, target: AppearanceModel, source_path: str | Path = "source model",
                  target_path: str | Path = "target model") -> None:
    """Source and target must share a landmark scheme (the same points and regions, so the same actions)."""
    s, t = source.scheme, target.scheme
    if s.name != t.name or s.n_points != t.n_points or s.regions != t.regions:
        raise FaceMapError(f"the target model uses landmark scheme {t.name} ({t.n_points} points) but the source "
                           f"model {source_path} uses {s.name} ({s.n_points} points): build both models with "
                           f"the same scheme", target_path)


def check_actions(traj: Trajectories, model: AppearanceModel, readout: str, traj_path: str | Path = "trajectories",
                  model_path: str | Path = "target model") -> None:
    """Every action in the trajectories must have a mode (and, for directions, a direction) in the target."""
    table = model.actions
    have = set(table.get("actions", {}))
    if readout == "directions":
        have &= set(table.get("directions", {})) & set(table.get("direction_max", {}))
    lacking = [a for a in traj.actions if a not in have]
    if lacking:
        raise FaceMapError(f"the target model {model_path} has no action mode for {', '.join(lacking)} (no labelled "
                           f"frames of {'it' if len(lacking) == 1 else 'them'} when it was built): drop "
                           f"{'that column' if len(lacking) == 1 else 'those columns'} or rebuild the target with "
                           f"labels for {'it' if len(lacking) == 1 else 'them'}", traj_path)


def resolve_readout(model: AppearanceModel, readout: str | None) -> str:
    table = model.actions
    r = readout or table.get("readout", "mode")
    if r not in READOUTS:
        raise FaceMapError(f"unknown read-out {r!r}; use one of {', '.join(READOUTS)}")
    if r == "directions" and not table.get("directions"):
        raise FaceMapError("the target model has no action directions (it has only the paper's one-mode read-out): "
                           "use --readout mode")
    return r


# ----------------------------------------------------------------------------- values -> c
def action_matrix(traj: Trajectories) -> tuple[np.ndarray, int]:
    """(F, 10) values in ACTIONS order (NaN for absent columns), NaNs of present columns held; and their count."""
    out = np.full((len(traj), len(ACTIONS)), np.nan)
    n_nan = 0
    for j, a in enumerate(traj.actions):
        v = np.array(traj.values[:, j], dtype=np.float64)
        bad = ~np.isfinite(v)
        n_nan += int(bad.sum())
        if bad.any():
            idx = np.where(~bad, np.arange(len(v)), -1)
            np.maximum.accumulate(idx, out=idx)
            v = np.where(idx >= 0, v[np.maximum(idx, 0)], 0.0)
        out[:, ACTIONS.index(a)] = v
    return out, n_nan


def _params(values: np.ndarray, model: AppearanceModel, readout: str) -> tuple[np.ndarray, int]:
    table = model.actions
    k = model.n_modes
    c = np.zeros((len(values), k))
    clipped = 0
    if readout == "directions":
        if table.get("neutral_c") is not None:  # no action = the target's neutral face, not its mean sample
            c += np.asarray(table["neutral_c"], dtype=np.float64)[None, :]
        for j, a in enumerate(ACTIONS):
            v = values[:, j]
            if a not in table["directions"] or np.isnan(v).all():
                continue
            lo_hi = np.clip(v, 0.0, 1.0)
            clipped += int(np.sum(v > 1.0 + 1e-9))  # negative values are "absent", not an error
            d = np.asarray(table["directions"][a], dtype=np.float64)
            c += np.outer(lo_hi * float(table["direction_max"][a]), d)
        return c, clipped
    for j, a in enumerate(ACTIONS):
        e = table["actions"].get(a)
        v = values[:, j]
        if e is None or np.isnan(v).all():
            continue
        clipped += int(np.sum(np.abs(v) > 1.0 + 1e-9))
        n = np.clip(v, -1.0, 1.0)
        if e.get("shared_with"):
            n = np.maximum(n, 0.0)  # each of a shared pair drives its own side of the mode
        raw = np.where(n >= 0, n * float(e["max"]), n * abs(float(e["min"])))
        c[:, int(e["mode"])] += float(e["sign"]) * raw
    return c, clipped


def param_limits(model: AppearanceModel) -> np.ndarray:
    """Per-mode limits (k, 2) on synthesised parameters (see the module notes).

    The union of: +-PARAM_LIMIT_SD training standard deviations; for each action mode, the range the mode
    took over the training set (the action table's max / min); and, where the model has directions, the
    range reachable from the neutral face (``neutral_c``) by a lower-face action plus either a forehead action
    or a left- and a right-brow action, each at its trained maximum ``direction_max_a * d_a``.
    """
    sd = np.sqrt(np.asarray(model.combined_pca.variances, dtype=np.float64))
    lo, hi = -PARAM_LIMIT_SD * sd, PARAM_LIMIT_SD * sd
    table = model.actions or {}
    for e in table.get("actions", {}).values():
        m, sign = int(e["mode"]), float(e["sign"])
        a, b = sorted((sign * float(e["max"]), sign * float(e["min"])))
        lo[m], hi[m] = min(lo[m], a), max(hi[m], b)
    dirs = table.get("directions") or {}
    if dirs:
        dmax = table.get("direction_max") or {}

        def reach(region: str) -> tuple[np.ndarray, np.ndarray]:
            peaks = [float(dmax.get(a, 0.0)) * np.asarray(d, dtype=np.float64)
                     for a, d in dirs.items() if ACTION_REGION.get(a) == region]
            if not peaks:
                return np.zeros_like(sd), np.zeros_like(sd)
            return np.minimum(np.min(peaks, axis=0), 0.0), np.maximum(np.max(peaks, axis=0), 0.0)

        fore, left, right, lower = (reach(r) for r in ("forehead", "left_brow", "right_brow", "lower_face"))
        # the forehead region holds both brows: a forehead action, or a left- and a right-brow action
        up_lo = np.minimum(fore[0], left[0] + right[0])
        up_hi = np.maximum(fore[1], left[1] + right[1])
        base = np.asarray(table.get("neutral_c", np.zeros_like(sd)), dtype=np.float64)  # actions start from neutral
        lo, hi = np.minimum(lo, base + up_lo + lower[0]), np.maximum(hi, base + up_hi + lower[1])
    return np.stack([lo, hi], axis=1)


def trajectories_to_params(traj: Trajectories, target_model: AppearanceModel, readout: str | None = None,
                           stats: dict | None = None) -> np.ndarray:
    """Appearance parameters c (F, k) of the target model for a performance's trajectories (see the module notes).

    ``readout``: "directions" or "mode" (default: the target model's own). Raises
    ``FaceMapError`` if the trajectories have actions the target lacks. ``stats``
    (a dict) receives counters: nan_values, clipped_values, clipped_params,
    readout, actions, absent.
    """
    check_target_model(target_model)
    r = resolve_readout(target_model, readout)
    check_actions(traj, target_model, r)
    values, n_nan = action_matrix(traj)
    c, clipped = _params(values, target_model, r)
    lim = param_limits(target_model)
    c_clipped = np.clip(c, lim[:, 0], lim[:, 1])
    if stats is not None:
        have = target_model.actions["actions"]
        stats.update(nan_values=n_nan, clipped_values=clipped,
                     clipped_params=int(np.sum(np.abs(c_clipped - c) > 1e-12)), readout=r,
                     actions=[a for a in ACTIONS if a in traj.actions],
                     absent=[a for a in ACTIONS if a in have and a not in traj.actions])
    return c_clipped


# ----------------------------------------------------------------------------- placement
def default_pose(model: AppearanceModel, size: tuple[int, int] = DEFAULT_SIZE) -> Similarity:
    """The mean face upright, centred, ``DEFAULT_FACE_WIDTH`` of the frame wide (and fitting its height)."""
    w, h = size
    ms = np.asarray(model.mean_shape, dtype=np.float64)
    lo, hi = ms.min(axis=0), ms.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    scale = min(DEFAULT_FACE_WIDTH * w / ext[0], DEFAULT_FACE_HEIGHT * h / ext[1])
    centre = 0.5 * (lo + hi)
    return Similarity(float(scale), 0.0, np.array([0.5 * w, 0.52 * h]) - scale * centre)


def pose_from_landmarks(model: AppearanceModel, points: np.ndarray) -> Similarity:
    """The similarity placing the model's mean shape onto a face's (stored-scheme) landmarks."""
    ext = model.scheme.extend(np.asarray(points, dtype=np.float64))
    return fit_similarity(model.mean_shape, ext)


def default_background(size: tuple[int, int]) -> np.ndarray:
    """A plain backdrop, slightly lighter at the top (BGR uint8)."""
    w, h = size
    ramp = np.linspace(1.08, 0.88, h, dtype=np.float32)[:, None, None]
    img = np.broadcast_to(np.asarray(DEFAULT_BACKDROP, np.float32), (h, w, 3)) * ramp
    return np.clip(img, 0, 255).astype(np.uint8)


def render_defaults(model: AppearanceModel) -> tuple[float, float]:
    """(offset, gain) to denormalise the target's texture with: from the model's info, else the defaults."""
    info = model.info or {}
    off, gain = info.get("texture_offset"), info.get("texture_gain")
    if isinstance(off, (int, float)) and isinstance(gain, (int, float)) and gain > 0:
        return float(off), float(gain)
    return DEFAULT_OFFSET, DEFAULT_GAIN


def photometry_from_image(model: AppearanceModel, image: np.ndarray, points: np.ndarray) -> tuple[float, float]:
    """(offset, gain) of the face with landmarks ``points`` in ``image``."""
    ext = model.scheme.extend(np.asarray(points, dtype=np.float64))
    _, off, gain = normalise_texture(sample_texture(model.frame, image, ext, model.channels))
    return off, gain


# ----------------------------------------------------------------------------- inputs
def _load_traj(traj: Trajectories | str | Path) -> tuple[Trajectories, str]:
    if isinstance(traj, Trajectories):
        return traj, "trajectories"
    return read_trajectories(traj), str(traj)


def _load_model(model: AppearanceModel | str | Path) -> tuple[AppearanceModel, str]:
    if isinstance(model, AppearanceModel):
        return model, "target model"
    from ..model.storage import load_model

    return load_model(model), str(model)


def read_background(path: str | Path, frame: int = 0) -> np.ndarray:
    """A background image (BGR uint8) from an image file, or frame ``frame`` of a video file."""
    p = Path(path)
    if not p.is_file():
        raise FaceMapError("no such background image", p)
    if p.suffix.lower() in VIDEO_SUFFIXES:
        from ..io.video import VideoReader

        reader = VideoReader(p)
        for i, img in enumerate(reader):
            if i == frame:
                reader.close()
                return img
        raise FaceMapError(f"the video has {reader.frames_read} frames, no frame {frame}", p)
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    if img is None:
        raise FaceMapError("cannot read the background image (not an image OpenCV can decode)", p)
    return img


def read_background_landmarks(path: str | Path, model: AppearanceModel, frame: int | None = None) -> np.ndarray:
    """The landmarks (stored scheme points) of frame ``frame`` (default: the first row) of a landmarks file."""
    from ..model.build import read_any_landmarks

    frames, pts = read_any_landmarks(path)
    if pts.shape[1] != model.scheme.n_points:
        raise FaceMapError(f"{pts.shape[1]} landmarks per frame, but the target model's scheme {model.scheme.name} "
                           f"has {model.scheme.n_points}", path)
    if frame is None:
        return pts[0]
    hit = np.nonzero(frames == int(frame))[0]
    if not len(hit) and len(frames) == 1:
        return pts[0]
    if not len(hit):
        raise FaceMapError(f"no landmarks for frame {frame}", path)
    return pts[hit[0]]


def check_video_output(path: str | Path, what: str = "output video") -> Path:
    p = check_writable(path)
    if p.suffix.lower() not in VIDEO_SUFFIXES:
        raise FaceMapError(f"the {what} must be a video file ({', '.join(VIDEO_SUFFIXES)}), got {p.suffix or 'no suffix'!r}",
                           p)
    return p


def check_png_dir(path: str | Path) -> Path:
    """A folder for PNG frames: existing and writable, or creatable."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise FaceMapError("PNG output path exists and is not a folder", p)
        if not os.access(p, os.W_OK):
            raise FaceMapError("cannot write PNG frames here: the folder is not writable", p)
        return p
    parent = p.parent if str(p.parent) else Path(".")
    anc = parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir() or not os.access(anc, os.W_OK):
        raise FaceMapError("cannot create the PNG folder here (its parent is missing or not writable)", p)
    return p


def _distinct_outputs(paths: Sequence[Path | None]) -> None:
    seen: dict[str, Path] = {}
    for p in paths:
        if p is None:
            continue
        key = os.path.abspath(p)
        if key in seen:
            raise FaceMapError("the same path is given for two outputs", p)
        seen[key] = p


class PngStage:
    """PNGs written into a hidden folder beside the destination, moved in only on ``commit``."""

    def __init__(self, dest: str | Path, prefix: str = "frame_"):
        self.dest = check_png_dir(dest)
        self.prefix = prefix
        anchor = self.dest.parent if str(self.dest.parent) else Path(".")
        while not anchor.exists():
            anchor = anchor.parent
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.dest.name}.partial-", dir=anchor))
        self.names: list[str] = []

    def write(self, index: int, image: np.ndarray) -> None:
        name = f"{self.prefix}{index:04d}.png"
        if not cv2.imwrite(str(self.tmp / name), image):
            raise FaceMapError("cannot write PNG frame", self.dest / name)
        self.names.append(name)

    def write_named(self, name: str, image: np.ndarray) -> None:
        if not cv2.imwrite(str(self.tmp / name), image):
            raise FaceMapError("cannot write PNG", self.dest / name)
        self.names.append(name)

    def commit(self) -> list[Path]:
        self.dest.mkdir(parents=True, exist_ok=True)
        out = []
        for name in self.names:
            os.replace(self.tmp / name, self.dest / name)
            out.append(self.dest / name)
        shutil.rmtree(self.tmp, ignore_errors=True)
        return out

    def abort(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)


# ----------------------------------------------------------------------------- the video
def retarget_video(traj: Trajectories | str | Path, target_model: AppearanceModel | str | Path, out_path: str | Path,
                   background: np.ndarray | str | Path | None = None, size: tuple[int, int] | None = None,
                   pose: Similarity | Sequence[Similarity] | None = None, png_dir: str | Path | None = None,
                   landmarks_out: str | Path | None = None, readout: str | None = None, *,
                   background_landmarks: np.ndarray | str | Path | None = None, background_frame: int = 0,
                   offset: float | None = None, gain: float | None = None,
                   source_model: AppearanceModel | str | Path | None = None, fps: float | None = None,
                   feather: float = DEFAULT_FEATHER, refine: int = DEFAULT_REFINE,
                   progress: bool = True) -> RetargetSummary:
    """Render ``traj`` (trajectories or their file) on ``target_model`` (a model or its file) into ``out_path``.

    ``background``: an image (BGR array, image file, or a video file whose frame ``background_frame`` is used)
    to composite onto (default: a plain backdrop); ``background_landmarks``: the landmarks of the face in it
    (an array, or a landmarks file whose row for ``background_frame`` is used): the face is then placed over
    it and takes its brightness and contrast; ``size``:
    output (w, h) (default: the background's size, else 256x256; a background of another size is resized);
    ``pose``: one similarity (model frame -> image) or one per frame (default: from ``background_landmarks``,
    else the mean face centred upright); ``png_dir``: also write ``frame_0000.png``.. there; ``landmarks_out``:
    write the synthesised landmarks (stored scheme points, image pixels, one row per video frame) as a
    landmarks CSV; ``readout``: "directions" or "mode" (default: the target's own); ``offset``/``gain``:
    texture brightness and contrast (default: from the background's face, else the model's info, else
    DEFAULT_OFFSET/DEFAULT_GAIN); ``source_model``: if given, its landmark scheme must match the target's.

    Every input and output is checked before any rendering; on failure nothing partial is left behind.
    """
    t0 = time.perf_counter()
    traj, traj_name = _load_traj(traj)
    model, model_name = _load_model(target_model)
    check_target_model(model, model_name)
    if source_model is not None:
        src, src_name = (source_model, "source model") if isinstance(source_model, AppearanceModel) else \
            _load_model(source_model)
        check_schemes(src, model, src_name, model_name)
    r = resolve_readout(model, readout)
    check_actions(traj, model, r, traj_name, model_name)

    out = check_video_output(out_path)
    png = check_png_dir(png_dir) if png_dir is not None else None
    lm_out = check_writable(landmarks_out) if landmarks_out is not None else None
    _distinct_outputs([out, lm_out, Path(traj_name) if traj_name != "trajectories" else None,
                       Path(model_name) if model_name != "target model" else None])

    bg_img: np.ndarray | None = None
    if background is not None:
        bg_img = read_background(background, background_frame) if isinstance(background, (str, Path)) else \
            np.asarray(background)
        if bg_img.ndim == 2:
            bg_img = cv2.cvtColor(bg_img, cv2.COLOR_GRAY2BGR)
        if bg_img.dtype != np.uint8:
            raise FaceMapError("the background image must be 8-bit")
    bg_points = None
    if background_landmarks is not None:
        if bg_img is None:
            raise FaceMapError("background landmarks need a background image")
        bg_points = read_background_landmarks(background_landmarks, model, background_frame) if isinstance(
            background_landmarks, (str, Path)) else np.asarray(background_landmarks, dtype=np.float64)
        if bg_points.shape != (model.scheme.n_points, 2):
            raise FaceMapError(f"background landmarks must be {model.scheme.n_points} points of scheme "
                               f"{model.scheme.name}, got shape {bg_points.shape}")
    if size is None:
        size = (bg_img.shape[1], bg_img.shape[0]) if bg_img is not None else DEFAULT_SIZE
    size = (int(size[0]), int(size[1]))
    if size[0] < 16 or size[1] < 16:
        raise FaceMapError(f"output size {size[0]}x{size[1]} is too small")
    placement = "default"
    if bg_img is not None and (bg_img.shape[1], bg_img.shape[0]) != size:
        sx, sy = size[0] / bg_img.shape[1], size[1] / bg_img.shape[0]
        bg_img = cv2.resize(bg_img, size, interpolation=cv2.INTER_AREA if sx < 1 else cv2.INTER_LINEAR)
        if bg_points is not None:
            bg_points = bg_points * np.array([sx, sy])
    if offset is None or gain is None:
        if bg_points is not None:
            d_off, d_gain = photometry_from_image(model, bg_img, bg_points)
        else:
            d_off, d_gain = render_defaults(model)
        offset = d_off if offset is None else offset
        gain = d_gain if gain is None else gain
    if gain <= 0:
        raise FaceMapError(f"texture gain must be positive, got {gain}")
    n = len(traj)
    if n == 0:
        raise FaceMapError("the trajectories have no frames", traj_name)
    if pose is None:
        if bg_points is not None:
            poses = [pose_from_landmarks(model, bg_points)] * n
            placement = "background-landmarks"
        else:
            poses = [default_pose(model, size)] * n
    elif isinstance(pose, Similarity):
        poses = [pose] * n
        placement = "given"
    else:
        poses = list(pose)
        placement = "given per frame"
        if len(poses) != n:
            raise FaceMapError(f"{len(poses)} poses for {n} frames")
    background_img = bg_img if bg_img is not None else default_background(size)
    rate = float(fps or traj.fps or 25.0)
    if not np.isfinite(rate) or rate <= 0:
        rate = 25.0

    stats: dict = {}
    c = trajectories_to_params(traj, model, r, stats)

    from ..io.video import VideoWriter

    writer = VideoWriter(out, rate, size)
    stage = PngStage(png) if png is not None else None
    n_pts = model.scheme.n_points
    landmarks = np.empty((n, n_pts, 2))
    bar = Progress(n, "retargeting") if progress else None
    moved = lm_written = False
    try:
        for i in range(n):
            if i % _CHUNK == 0:  # synthesise shapes and textures a chunk of frames at a time
                shapes = model.shape_from_params(c[i:i + _CHUNK])
                textures = model.texture_from_params(c[i:i + _CHUNK])
            frame, pts = render_frame(model, None, poses[i], background_img, offset, gain, feather, refine,
                                      shape=shapes[i % _CHUNK], texture=textures[i % _CHUNK])
            writer.write(frame)
            if stage is not None:
                stage.write(i, frame)
            landmarks[i] = pts[:n_pts]
            if bar is not None:
                bar.update()
        if lm_out is not None:
            from ..io.landmarks import write_landmarks_csv

            write_landmarks_csv(lm_out, np.arange(n), landmarks, decimals=3)
            lm_written = True
        writer.close()
        moved = True
        files = stage.commit() if stage is not None else []
    except BaseException:
        if not moved:
            writer.abort()
            if lm_written and lm_out is not None:
                lm_out.unlink(missing_ok=True)
        if stage is not None:
            stage.abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    return RetargetSummary(output=out, n_frames=n, fps=rate, size=size, readout=r, actions=stats["actions"],
                           absent=stats["absent"], nan_values=stats["nan_values"],
                           clipped_values=stats["clipped_values"], clipped_params=stats["clipped_params"],
                           offset=float(offset), gain=float(gain), placement=placement, png_dir=png,
                           png_files=files, landmarks_out=lm_out, seconds=time.perf_counter() - t0)


__all__ = ["RetargetSummary", "trajectories_to_params", "retarget_video", "default_pose", "pose_from_landmarks",
           "check_schemes", "check_actions", "check_target_model", "param_limits", "DEFAULT_SIZE"]
