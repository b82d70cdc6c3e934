"""The synthetic actor following a recording protocol: a timed prompt list, performed late and recorded askew.

Each prompt window asks for some actions at some intensities (a neutral window asks for
none). The actor starts a window's actions ``lag_s`` after it opens (a little jitter per
window), ramps up, holds with a small variation, and is back at rest before the window
ends; it blinks now and then in neutral windows. The camera's clock need not be the
prompts': a recording frame at time ``t_rec`` shows the prompt time
``(t_rec - offset_s) / rate`` (``t_rec = offset_s + rate * t_prompt``), so the recording
may start before the prompts (``offset_s`` > 0) or after them (< 0). The take keeps the
true timing (``ProtocolTruth``) so that tests can check a protocol alignment against it.
The protocol file format is not read here: segments are plain (start_s, end_s, actions).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .identity import seed_words
from .render import get_actor
from .session import Session, session_look
from .takes import TRUTH_ACTIONS, SynthTake, _default_seed, _nuisances, _runs, _smoothstep

__all__ = ["ProtocolTruth", "ProtocolWindow", "make_protocol_take"]

#: A prompt window in prompt seconds and the actions (intensity in (0, 1]) it asks for; neutral: none.
Segment = tuple[float, float, Mapping[str, float]]


@dataclass(frozen=True)
class ProtocolWindow:
    """One prompt window: its span in prompt seconds and its actions; in recording frames (inclusive, clipped to
    the recording, None where it falls outside) the frames it covers, ``first``..``last`` (its end belongs to
    the next window), and those where the actor is away from rest for it, ``onset``..``release``."""

    start_s: float
    end_s: float
    actions: dict[str, float]
    first: int | None
    last: int | None
    onset: int | None
    release: int | None


@dataclass(frozen=True)
class ProtocolTruth:
    """A protocol take's true timing: ``t_rec = offset_s + rate * t_prompt``, the actor's lag, its windows."""

    offset_s: float
    rate: float
    lag_s: float
    windows: tuple[ProtocolWindow, ...]

    def recording_time(self, t_prompt: float | np.ndarray) -> float | np.ndarray:
        return self.offset_s + self.rate * t_prompt

    def prompt_time(self, t_rec: float | np.ndarray) -> float | np.ndarray:
        return (t_rec - self.offset_s) / self.rate

    def as_dict(self, fps: float) -> dict:
        """A JSON-ready record (the labels file's ``protocol``)."""
        def span(a: int | None, b: int | None) -> list[int] | None:
            return None if a is None or b is None else [int(a), int(b)]

        return {"offset_s": self.offset_s, "rate": self.rate, "lag_s": self.lag_s, "fps": float(fps),
                "windows": [{"start_s": w.start_s, "end_s": w.end_s, "actions": dict(w.actions),
                             "frames": span(w.first, w.last), "performed": span(w.onset, w.release)}
                            for w in self.windows]}


def _check_segments(segments: Sequence[Segment]) -> list[tuple[float, float, dict[str, float]]]:
    out: list[tuple[float, float, dict[str, float]]] = []
    for k, seg in enumerate(segments):
        try:
            s0, s1, acts = seg
        except (TypeError, ValueError):
            raise ValueError(f"segment {k} must be (start_s, end_s, {{action: intensity}}), got {seg!r}") from None
        s0, s1 = float(s0), float(s1)
        if not s1 > s0:
            raise ValueError(f"segment {k} ends at {s1} s, not after its start {s0} s")
        if out and s0 < out[-1][1] - 1e-9:
            raise ValueError(f"segment {k} starts at {s0} s, before the previous one ends ({out[-1][1]} s)")
        unknown = [a for a in acts if a not in TRUTH_ACTIONS]
        if unknown:
            raise ValueError(f"segment {k}: unknown action(s) {unknown}; the actor performs {list(TRUTH_ACTIONS)}")
        bad = {a: v for a, v in acts.items() if not 0.0 <= float(v) <= 1.0}
        if bad:
            raise ValueError(f"segment {k}: intensities must lie in [0, 1], got {bad}")
        out.append((s0, s1, {a: float(v) for a, v in acts.items() if float(v) > 0}))
    if not out:
        raise ValueError("a protocol take needs at least one segment")
    return out


def _envelope(t: np.ndarray, onset: float, release: float, ramp: float) -> np.ndarray:
    """0 before ``onset``, a smooth ramp up over ``ramp`` s, 1, a ramp down ending at ``release``."""
    return np.minimum(_smoothstep((t - onset) / ramp), _smoothstep((release - t) / ramp))


def _frames_between(a_rec: float, b_rec: float, fps: float, n: int) -> tuple[int | None, int | None]:
    """The recording frames whose times lie in [a_rec, b_rec) (seconds), clipped to the take."""
    first, last = max(0, math.ceil(a_rec * fps - 1e-9)), min(n - 1, math.ceil(b_rec * fps - 1e-9) - 1)
    return (first, last) if first <= last else (None, None)


def make_protocol_take(identity: int, segments: Sequence[Segment], *, fps: float = 25.0, offset_s: float = 0.0,
                       rate: float = 1.0, lag_s: float = 0.35, jitter_s: float = 0.12, ramp_s: float = 0.5,
                       seed: int | None = None, n_frames: int | None = None, size: tuple[int, int] = (256, 256),
                       session: int | Session = 1, blinks: bool = True) -> SynthTake:
    """A take of ``identity`` following ``segments`` ((start_s, end_s, {action: intensity}) in prompt seconds).

    Recording time ``t_rec = offset_s + rate * t_prompt``; the take lasts until the last window closes
    (``n_frames`` overrides). In each window with actions the actor starts ``lag_s`` (prompt seconds, plus a
    uniform jitter of up to ``jitter_s`` either way) after it opens, ramps up over ``ramp_s`` (shorter in a
    short window), holds within 5 % below the asked intensity, and is back at rest up to ``jitter_s`` before it
    ends; a window shorter than the lag shows nothing. With ``blinks`` the actor blinks about every 3 s in the
    neutral windows. The truth has ``TRUTH_ACTIONS`` columns; the labels are each action's frames at half its
    window's intensity or more (blinks included) and the frames at rest (``neutral``); ``protocol`` holds the
    true timing. Head motion, lighting drift and noise as in the other takes; ``seed`` picks them and the
    jitter and blinks (default: from the identity). ``session`` as in ``make_take``.
    """
    if int(identity) < 0:
        raise ValueError(f"identity must be a non-negative integer, got {identity}")
    if fps <= 0 or rate <= 0:
        raise ValueError(f"fps and rate must be positive, got fps {fps}, rate {rate}")
    if lag_s < 0 or jitter_s < 0 or ramp_s <= 0:
        raise ValueError(f"lag_s and jitter_s must be non-negative and ramp_s positive, got {lag_s}, {jitter_s}, "
                         f"{ramp_s}")
    segs = _check_segments(segments)
    look = session_look(session)
    seed = _default_seed(identity, "protocol") if seed is None else int(seed)
    n = int(n_frames) if n_frames is not None else math.ceil((offset_s + rate * segs[-1][1]) * fps)
    if n < 1:
        raise ValueError(f"the take has no frames ({n}): the prompts end before the recording starts")
    t = (np.arange(n) / fps - offset_s) / rate  # each recording frame's prompt time
    actions = TRUTH_ACTIONS
    truth = np.zeros((n, len(actions)))
    shape = np.zeros((n, len(actions)))  # each action's envelope (0..1): its labels, whatever its intensity
    timing = np.random.default_rng(seed_words(seed, "protocol", "timing"))
    windows = []
    for s0, s1, acts in segs:
        onset = s0 + lag_s + float(timing.uniform(-jitter_s, jitter_s))
        onset = max(onset, s0)
        release = s1 - float(timing.uniform(0.0, jitter_s))
        phase = timing.uniform(0.0, 2 * np.pi, len(actions))
        freq = timing.uniform(0.3, 0.8, len(actions))
        first, last = _frames_between(offset_s + rate * s0, offset_s + rate * s1, fps, n)
        if not acts or release - onset < 0.1:
            windows.append(ProtocolWindow(s0, s1, dict(acts), first, last, None, None))
            continue
        env = _envelope(t, onset, release, min(ramp_s, 0.45 * (release - onset)))
        for a, peak in acts.items():
            j = actions.index(a)
            hold = 1.0 - 0.05 * (0.5 + 0.5 * np.sin(2 * np.pi * freq[j] * (t - onset) + phase[j]))
            truth[:, j] = np.maximum(truth[:, j], peak * env * hold)
            shape[:, j] = np.maximum(shape[:, j], env)
        on, off = _frames_between(offset_s + rate * onset, offset_s + rate * release, fps, n)
        windows.append(ProtocolWindow(s0, s1, dict(acts), first, last, on, off))
    if blinks:
        _blink_at_rest(truth, shape, t, segs, np.random.default_rng(seed_words(seed, "protocol", "blinks")))
    np.clip(truth, 0.0, 1.0, out=truth)
    labels = {a: _runs(shape[:, j] >= 0.5) for j, a in enumerate(actions)}
    labels["neutral"] = _runs(np.all(truth <= 1e-6, axis=1))
    actor = get_actor(int(identity), (int(size[0]), int(size[1])))
    pose, light = _nuisances(np.random.default_rng(seed_words(seed, "protocol")), n, fps, actor.scale)
    shapes = actor.points[None] + np.einsum("fa,apd->fpd", truth, actor.displacements[:truth.shape[1]])
    landmarks = np.stack([actor.rigid(shapes[i], pose[i]) for i in range(n)])
    return SynthTake(identity=int(identity), take="protocol", fps=float(fps), size=actor.size, landmarks=landmarks,
                     truth=truth, labels=labels, seed=seed, pose=pose, lighting=light, actions=actions,
                     session=look, protocol=ProtocolTruth(float(offset_s), float(rate), float(lag_s),
                                                          tuple(windows)))


def _blink_at_rest(truth: np.ndarray, shape: np.ndarray, t: np.ndarray,
                   segs: list[tuple[float, float, dict[str, float]]], rng: np.random.Generator) -> None:
    """Blinks (0.16-0.3 s, both eyes, now and then one) at random in the neutral windows, 0.3 s clear of
    their edges and at least 1 s apart, in place."""
    left, right = TRUTH_ACTIONS.index("left_eye_blink"), TRUTH_ACTIONS.index("right_eye_blink")
    for s0, s1, acts in segs:
        if acts:
            continue
        at = s0 + 0.3 + float(rng.exponential(3.0)) * 0.5
        while True:
            length = float(rng.uniform(0.16, 0.3))
            if at + length > s1 - 0.3:
                break
            env = _envelope(t, at, at + length, 0.4 * length)
            peak = float(rng.uniform(0.85, 1.0))
            u = float(rng.uniform())
            eyes = (left,) if u < 0.08 else (right,) if u < 0.16 else (left, right)
            for j in eyes:
                truth[:, j] = np.maximum(truth[:, j], peak * env)
                shape[:, j] = np.maximum(shape[:, j], env)
            at += length + max(1.0, float(rng.exponential(3.0)))
