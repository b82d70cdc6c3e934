"""Synthetic takes: action schedules, head motion, lighting, labels and ground truth.

A *training* take follows §2: the three expressions of Table 1 (each a forehead
action with a lower-face action), then the four eyebrow actions one at a time,
each ramping up, holding and ramping down between neutral frames; then, where
``make_take(extended=True)``, the jaw dropping and the eyes closing (actions beyond Table 1). A
*performance* take has smooth, random, overlapping trajectories of all 10
actions, and, extended, talking (the jaw) and blinks of a few frames; its truth has
``TRUTH_ACTIONS`` columns. A take of a later ``session`` (2: glasses, another light and
room) is the same performance, frame for frame, seen differently; ``protocol_take``
has the actor follow a timed prompt list. ``files.write_take`` writes a take out.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..actions import ACTIONS, DEFAULT_ACTIONS, EXPRESSIONS
from ..io.trajectories import Trajectories
from .identity import seed_words
from .render import NOISE_SIGMA, SynthActor, get_actor
from .session import Session, session_look

if TYPE_CHECKING:
    from .protocol_take import ProtocolTruth

__all__ = ["EXTENDED_TRAINING_FRAMES", "LABEL_THRESHOLD", "PERFORMANCE_FRAMES", "TRAINING_FRAMES", "TRAINING_SEGMENTS",
           "TRUTH_ACTIONS", "SynthTake", "make_take"]

#: The truth's columns (and the labels' actions) of an extended take (``make_take(extended=True)``):
#: Table 1's ten, then the jaw and the blinks. A default take has Table 1's ten alone.
TRUTH_ACTIONS: tuple[str, ...] = DEFAULT_ACTIONS



def _segments(actions: tuple[str, ...]) -> tuple[tuple[str, ...], ...]:
    """The training schedule of §2 for ``actions``: each entry is performed together (ramp up, hold, ramp down)."""
    return (
        *(EXPRESSIONS[e] for e in ("happiness", "sadness", "disgust")),
        ("left_brow_raise",),
        ("left_brow_lower",),
        ("right_brow_raise",),
        ("right_brow_lower",),
        # beyond Table 1, where ``actions`` names them: the jaw alone, then both eyes closed
        *(seg for seg in (tuple(a for a in extra if a in actions)
                          for extra in (("jaw_open",), ("left_eye_blink", "right_eye_blink"))) if seg),
    )


#: The default training schedule (Table 1's ten).
TRAINING_SEGMENTS: tuple[tuple[str, ...], ...] = _segments(ACTIONS)
# Base training timing in frames (scaled to fit ``n_frames``).
_T_LEAD, _T_UP, _T_HOLD, _T_DOWN, _T_GAP = 16.0, 10.0, 30.0, 10.0, 14.0
_T_SEGMENT = _T_UP + _T_HOLD + _T_DOWN + _T_GAP
TRAINING_FRAMES = int(_T_LEAD + len(TRAINING_SEGMENTS) * _T_SEGMENT)  # 464
#: An extended take's training length (the jaw and the closed eyes too).
EXTENDED_TRAINING_FRAMES = int(_T_LEAD + len(_segments(TRUTH_ACTIONS)) * _T_SEGMENT)  # 592
PERFORMANCE_FRAMES = 300
LABEL_THRESHOLD = 0.5


@dataclass
class SynthTake:
    """A synthetic take: true landmarks, true action intensities, labels; frames rendered lazily."""

    identity: int
    take: str
    fps: float
    size: tuple[int, int]
    landmarks: np.ndarray  # (F, 77, 2) true image positions
    truth: np.ndarray  # (F, len(actions)) intensities in [0, 1], ``actions`` order
    labels: dict[str, list[tuple[int, int]]] | None = None  # training only
    seed: int = 0
    pose: np.ndarray | None = field(default=None, repr=False)  # (F, 4) tx, ty, log-scale, rotation
    lighting: np.ndarray | None = field(default=None, repr=False)  # (F, 4) gain, offset, x/y gradient
    actions: tuple[str, ...] = ACTIONS  # the truth's columns: Table 1's ten, or TRUTH_ACTIONS (extended)
    noise_sigma: float = NOISE_SIGMA
    session: Session = field(default_factory=Session)  # what the recording session adds (glasses, light, room)
    protocol: ProtocolTruth | None = field(default=None, repr=False)  # a protocol take's true timing

    @property
    def n_frames(self) -> int:
        return int(self.truth.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def actor(self) -> SynthActor:
        return get_actor(self.identity, tuple(self.size))

    def render_frame(self, i: int) -> np.ndarray:
        """Frame ``i`` as BGR uint8 (deterministic)."""
        i = int(i)
        if not 0 <= i < self.n_frames:
            raise IndexError(f"frame {i} outside 0..{self.n_frames - 1}")
        pose = None if self.pose is None else self.pose[i]
        light = None if self.lighting is None else self.lighting[i]
        frame, _ = self.actor.render(self.truth[i], pose, light, (self.seed, i, 7), self.noise_sigma, self.session)
        return frame

    def frames(self) -> Iterator[np.ndarray]:
        """Render the frames one by one (the same every call)."""
        for i in range(self.n_frames):
            yield self.render_frame(i)

    def trajectories(self) -> Trajectories:
        frames = np.arange(self.n_frames)
        # the true in-plane head roll, degrees, FaceMap's sign (fit.headpose): clockwise in the image
        extra = {} if self.pose is None else {"head_roll": np.degrees(self.pose[:, 3])}
        return Trajectories(frames, frames / self.fps, self.truth.copy(), self.actions, self.fps, extra)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _bump(t: np.ndarray, start: float, length: float, peak: float, ramp: float) -> np.ndarray:
    """Ramp up, hold, ramp down over [start, start + length]; ``ramp`` is each ramp's share of it."""
    x = (t - start) / length
    env = np.minimum(_smoothstep(x / ramp), _smoothstep((1 - x) / ramp))
    return peak * np.where((x >= 0) & (x <= 1), env, 0.0)


def _training_truth(n: int, rng: np.random.Generator, actions: tuple[str, ...]) -> np.ndarray:
    segments = _segments(actions)
    base_len = _T_LEAD + len(segments) * _T_SEGMENT
    cycles = max(1, int(round(n / base_len)))
    scale = n / (_T_LEAD + cycles * len(segments) * _T_SEGMENT)
    tau = np.arange(n) / scale  # frames on the base timeline
    truth = np.zeros((n, len(actions)))
    seg_len = _T_UP + _T_HOLD + _T_DOWN
    for c in range(cycles):
        for s, acts in enumerate(segments):
            start = _T_LEAD + (c * len(segments) + s) * _T_SEGMENT
            peak = 1.0 if c == 0 else float(rng.uniform(0.6, 1.0))  # an expression's two actions share it
            for a in acts:
                truth[:, actions.index(a)] += _bump(tau, start, seg_len, peak, _T_UP / seg_len)
    return truth


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Inclusive (start, end) ranges of True runs."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts, ends = np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def _labels_from_truth(truth: np.ndarray, actions: tuple[str, ...]) -> dict[str, list[tuple[int, int]]]:
    labels = {a: _runs(truth[:, j] >= LABEL_THRESHOLD) for j, a in enumerate(actions)}
    labels["neutral"] = _runs(np.all(truth <= 1e-6, axis=1))
    return labels


def _order_without_repeats(items: list, rng: np.random.Generator,
                           key: Callable[[Any], object] = lambda x: x) -> list:
    best, best_rep = items, len(items) + 1
    for _ in range(40):
        perm = [items[i] for i in rng.permutation(len(items))]
        rep = sum(key(a) == key(b) for a, b in zip(perm, perm[1:]))
        if rep < best_rep:
            best, best_rep = perm, rep
        if rep == 0:
            break
    return best


def _performance_truth(n: int, rng: np.random.Generator, actions: tuple[str, ...]) -> np.ndarray:
    """Random, smooth, overlapping trajectories obeying the physical constraints.

    The upper face is one sequence of slots: a slot holds one forehead action, or a
    left-brow and a right-brow action at random offsets; so at most one forehead action is ever
    active, never together with a single-brow action, and a brow's raise and lower
    never overlap. The lower face is a second, independent sequence whose events
    may overlap their neighbours a little.
    """
    count = max(1, int(round(n / 150)))
    t = np.arange(n, dtype=np.float64)
    truth = np.zeros((n, len(actions)))
    col = actions.index
    lead = 0.03 * n
    span = n - 2 * lead

    def add(action: str, start: float, length: float) -> None:
        peak = float(rng.uniform(0.65, 1.0))
        length = max(length, 8.0)
        ramp = float(np.clip(rng.uniform(0.28, 0.4) * length, 5.0, 0.45 * length)) / length
        wobble = 1.0 + 0.08 * np.sin(2 * np.pi * ((t - start) / length * rng.uniform(0.6, 1.4) + rng.uniform(0, 1)))
        truth[:, col(action)] += _bump(t, start, length, peak, ramp) * wobble

    # upper face: forehead slots, and brow slots each holding a left-brow and a right-brow action
    fore = [a for a in ("surprised_forehead", "sad_forehead", "annoyed_forehead") for _ in range(count)]
    left = [str(a) for a in rng.permutation(["left_brow_raise", "left_brow_lower"] * count)]
    right = [str(a) for a in rng.permutation(["right_brow_raise", "right_brow_lower"] * count)]
    slots: list[tuple[str, ...]] = [(a,) for a in fore] + list(zip(left, right))
    slots = _order_without_repeats(slots, rng)
    wts = np.array([rng.uniform(0.8, 1.1) if len(s) == 1 else rng.uniform(1.1, 1.4) for s in slots])
    edges = lead + np.concatenate([[0.0], np.cumsum(wts / wts.sum() * span)])
    for (s0, s1), acts in zip(zip(edges[:-1], edges[1:]), slots):
        ls = s1 - s0
        if len(acts) == 1:
            length = ls * rng.uniform(0.8, 0.92)
            add(acts[0], s0 + rng.uniform(0, ls - length), length)
        else:
            for a in acts:
                length = ls * rng.uniform(0.5, 0.75)
                add(a, s0 + rng.uniform(0, ls - length), length)
    # lower face
    lower = _order_without_repeats([a for a in ("smile", "frown", "nose_wrinkle") for _ in range(count)], rng)
    wts = rng.uniform(0.8, 1.25, len(lower))
    edges = lead + np.concatenate([[0.0], np.cumsum(wts / wts.sum() * span)])
    for (s0, s1), a in zip(zip(edges[:-1], edges[1:]), lower):
        ls = s1 - s0
        length = ls * rng.uniform(0.8, 1.12)
        mid = 0.5 * (s0 + s1) + rng.uniform(-0.06, 0.06) * ls
        add(a, mid - length / 2, length)
    return np.clip(truth, 0.0, 1.0)


def _talking_and_blinks(truth: np.ndarray, fps: float, rng: np.random.Generator, actions: tuple[str, ...]) -> None:
    """Add the jaw and the blinks to a performance's ``truth`` in place, for whichever of them ``actions`` names.

    The jaw talks: bursts of syllables, each opening it by 0.15-0.6 for 0.16-0.32 s, and now and then
    opens wide (0.75-1) for about a second. A blink closes the lids fully for 0.16-0.32 s (4-8 frames at
    25 fps), both eyes mostly, one eye in a wink. Their own ``rng``, so the ten actions' truth, the head
    motion and the lighting of a take do not depend on them. A take under two seconds has neither.
    """
    n = len(truth)
    if n < 2 * fps:
        return
    t = np.arange(n, dtype=np.float64)
    lead, span = 0.03 * n, 0.94 * n
    if "jaw_open" in actions:
        jaw = np.zeros(n)
        events = ["talk"] * max(1, int(round(n / 120))) + ["wide"] * max(1, int(round(n / 300)))
        events = [str(e) for e in rng.permutation(events)]
        edges = lead + np.linspace(0.0, span, len(events) + 1)
        for (s0, s1), kind in zip(zip(edges[:-1], edges[1:]), events):
            ls = s1 - s0
            if kind == "wide":
                length = min(ls * 0.9, fps * rng.uniform(0.8, 1.4))
                start = s0 + rng.uniform(0, ls - length)
                jaw = np.maximum(jaw, _bump(t, start, length, float(rng.uniform(0.75, 1.0)), 0.35))
                continue
            length = ls * rng.uniform(0.55, 0.85)
            pos = s0 + rng.uniform(0, ls - length)
            end = pos + length
            while pos < end:
                syl = fps * rng.uniform(0.16, 0.32)
                jaw = np.maximum(jaw, _bump(t, pos, syl, float(rng.uniform(0.15, 0.6)), 0.45))
                pos += syl + rng.uniform(0.0, 0.08) * fps
        truth[:, actions.index("jaw_open")] = jaw
    eyes = [a for a in ("left_eye_blink", "right_eye_blink") if a in actions]
    if eyes:
        kinds = [("left_eye_blink", "right_eye_blink")] * 2 + [("left_eye_blink",), ("right_eye_blink",)]
        kinds += [kinds[int(rng.integers(len(kinds)))] for _ in range(max(0, int(round(n / 75)) - 4))]
        kinds = [kinds[i] for i in rng.permutation(len(kinds))]
        edges = lead + np.linspace(0.0, span, len(kinds) + 1)
        for (s0, s1), which in zip(zip(edges[:-1], edges[1:]), kinds):
            length = min(fps * rng.uniform(0.16, 0.32), 0.8 * (s1 - s0))
            start = s0 + rng.uniform(0.1, 0.9) * (s1 - s0 - length)
            peak = float(rng.uniform(0.85, 1.0))
            for a in which:
                if a in actions:
                    j = actions.index(a)
                    truth[:, j] = np.maximum(truth[:, j], _bump(t, start, length, peak, 0.4))
    np.clip(truth, 0.0, 1.0, out=truth)


def _smooth_signal(rng: np.random.Generator, n: int, fps: float, max_abs: float, f_lo: float = 0.04,
                   f_hi: float = 0.35, comps: int = 3) -> np.ndarray:
    t = np.arange(n) / fps
    sig = np.zeros(n)
    for _ in range(comps):
        sig += rng.uniform(0.4, 1.0) * np.sin(2 * np.pi * rng.uniform(f_lo, f_hi) * t + rng.uniform(0, 2 * np.pi))
    peak = max(float(np.abs(sig).max()), 1e-9)
    return sig / peak * max_abs * rng.uniform(0.7, 1.0)


def _nuisances(rng: np.random.Generator, n: int, fps: float, scale: float) -> tuple[np.ndarray, np.ndarray]:
    pose = np.stack([_smooth_signal(rng, n, fps, 3.0 * scale), _smooth_signal(rng, n, fps, 2.5 * scale),
                     _smooth_signal(rng, n, fps, math.log(1.03)), _smooth_signal(rng, n, fps, math.radians(3.0))],
                    axis=1)
    light = np.stack([1.0 + _smooth_signal(rng, n, fps, 0.05, 0.01, 0.08, 2), _smooth_signal(rng, n, fps, 5.0, 0.01, 0.08, 2),
                      _smooth_signal(rng, n, fps, 0.06, 0.01, 0.06, 2), _smooth_signal(rng, n, fps, 0.04, 0.01, 0.06, 2)],
                     axis=1)
    return pose, light


def _default_seed(identity: int, take: str) -> int:
    return int(np.random.SeedSequence(seed_words(int(identity), take, 2024)).generate_state(1)[0])


def make_take(identity: int, take: str = "training", seed: int | None = None, n_frames: int | None = None,
              size: tuple[int, int] = (256, 256), fps: float = 25.0, extended: bool = False,
              session: int | Session = 1) -> SynthTake:
    """A synthetic take of ``identity``: ``take`` is "training" (§2 schedule) or "performance".

    ``seed`` picks the random trajectories, head motion, lighting and noise (default:
    derived from identity and take). ``n_frames`` overrides the default length
    (training ``TRAINING_FRAMES``, 464 for Table 1's actions alone: a longer take repeats the schedule, the first pass at full
    intensity and later passes with peaks in [0.6, 1]; the schedule is stretched
    or squeezed to fit exactly. Performance: 300, each action at least
    round(n/150) times, at least once). Very short takes are allowed, but a
    training take needs about 60 frames for every action to reach its labels.
    ``extended``: the actor also opens its jaw and closes its eyes (``TRUTH_ACTIONS``; training
    ``EXTENDED_TRAINING_FRAMES``); a performance then talks and blinks.
    ``session``: 1, 2 (``session.SESSIONS``: glasses, a warm side light, another room) or a
    ``session.Session``. It changes only how frames look: the same seed gives the same
    truth, landmarks, head motion and noise in every session.
    """
    if take not in ("training", "performance"):
        raise ValueError(f"take must be 'training' or 'performance', got {take!r}")
    if int(identity) < 0:
        raise ValueError(f"identity must be a non-negative integer, got {identity}")
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    look = session_look(session)
    seed = _default_seed(identity, take) if seed is None else int(seed)
    actions = TRUTH_ACTIONS if extended else ACTIONS
    train_n = EXTENDED_TRAINING_FRAMES if extended else TRAINING_FRAMES
    n = (train_n if take == "training" else PERFORMANCE_FRAMES) if n_frames is None else int(n_frames)
    if n < 1:
        raise ValueError(f"n_frames must be at least 1, got {n}")
    size = (int(size[0]), int(size[1]))
    rng = np.random.default_rng(seed_words(seed, take))
    truth = _training_truth(n, rng, actions) if take == "training" else _performance_truth(n, rng, actions)
    if take == "performance" and extended:
        _talking_and_blinks(truth, fps, np.random.default_rng(seed_words(seed, take, "jaw and blinks")), actions)
    actor = get_actor(int(identity), size)
    pose, light = _nuisances(rng, n, fps, actor.scale)
    shapes = actor.points[None] + np.einsum("fa,apd->fpd", truth, actor.displacements[:truth.shape[1]])
    landmarks = np.stack([actor.rigid(shapes[i], pose[i]) for i in range(n)])
    labels = _labels_from_truth(truth, actions) if take == "training" else None
    return SynthTake(identity=int(identity), take=take, fps=float(fps), size=size, landmarks=landmarks,
                     truth=truth, labels=labels, seed=seed, pose=pose, lighting=light, actions=actions,
                     session=look)
