"""A recording aligned to its protocol from the face's own motion: t_rec = offset_s + rate * t_prompt.

The protocol says which regions move in each window (its actions' regions, ``motion.channels_for``); the
landmarks say how far each region is from its rest (``motion.channel_signals``). The expected motion, a box
per window smoothed by the time a face takes to change, is correlated with the measured motion channel by
channel (Pearson r over the recording's frames, a frame outside the timeline expecting rest and a frame in
another prompt's window not counting; r averaged over the channels), for every rate on a grid and every
whole-frame offset at once (FFTs). From the best few, the rests are re-estimated from the frames each calls
neutral, the search repeated near its rate and refined to a fraction of a frame; the best wins, and the best
alignment elsewhere gives the margin. A reaction lag is part of the offset: the windows found are the
performed ones. A protocol recorded with its prompts (``Protocol.recording``) is where it says, with no
search. docs/recording.md says why.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.fft import irfft, next_fast_len, rfft
from scipy.ndimage import maximum_filter1d
from scipy.optimize import minimize
from scipy.special import erf

from ..actions import ActionSet
from ..errors import FaceMapError
from ..io.protocol import Protocol, Segment
from ..model.regions import resolve_action_regions
from ..model.schemes import Scheme
from .motion import Channel, aligned_shapes, channel_signals, channels_for

#: Rates searched by default (recording seconds per prompt second).
RATE_RANGE = (0.9, 1.1)
#: Spacing of the rate grid before refinement.
RATE_STEP = 0.0025
#: Time (seconds, one standard deviation) a face takes to reach or leave a prompted movement.
EDGE_S = 0.25
#: The protocol and the recording must overlap by this share of the shorter of the two.
MIN_OVERLAP = 0.5
#: First guesses followed (each re-estimates the rest shapes from its neutral frames and searches again).
STARTS = 3
#: Rate grid steps either side of a first guess searched again after the rests are re-estimated.
NEAR_RATES = 4
#: Quality thresholds for ``AlignmentQuality.verdict``: r at the optimum and margin over the next-best offset.
GOOD_R, GOOD_MARGIN = 0.5, 0.1
WEAK_R, WEAK_MARGIN = 0.3, 0.05


@dataclass(frozen=True)
class AlignmentQuality:
    """How well the protocol's timeline explains the recording's motion at the optimum."""

    r: float  # mean over channels of Pearson r between expected and measured motion
    margin: float  # r minus the best r at an offset at least ``separation_s`` away
    next_offset_s: float  # that next-best offset
    separation_s: float
    overlap_s: float  # prompt seconds the recording covers
    regions: dict[str, float] = field(default_factory=dict)  # r per channel
    prompts_inside: int = 0  # prompt windows (not neutral) at least partly in the recording
    prompts: int = 0  # prompt windows in the protocol
    recorded: bool = False  # the protocol's own recorded place (no search: no margin)

    @property
    def verdict(self) -> str:
        """``good``, ``weak`` (a fit, but a poor one) or ``ambiguous`` (another offset fits nearly as well).

        A recorded alignment is exact; it is ``weak`` when the face hardly follows its windows (r below 0.3).
        """
        if self.recorded:
            return "good" if self.r >= WEAK_R else "weak"
        if self.r >= GOOD_R and self.margin >= GOOD_MARGIN:
            return "good"
        if self.r >= WEAK_R and self.margin >= WEAK_MARGIN:
            return "weak"
        return "ambiguous"


@dataclass(frozen=True)
class Window:
    """A segment's recording frames, ``first``..``last`` inclusive (None when the window is wholly outside)."""

    index: int  # the segment's index in the protocol
    segment: Segment
    first: int | None
    last: int | None
    clipped: bool  # part of the window lies outside the recording

    @property
    def outside(self) -> bool:
        return self.first is None


@dataclass(frozen=True)
class Alignment:
    """Where a protocol lies in a recording: ``t_rec = offset_s + rate * t_prompt`` (seconds)."""

    offset_s: float
    rate: float
    quality: AlignmentQuality
    protocol: Protocol
    fps: float
    n_frames: int

    def recording_time(self, t_prompt: float | np.ndarray) -> float | np.ndarray:
        return self.offset_s + self.rate * np.asarray(t_prompt)

    def prompt_time(self, t_rec: float | np.ndarray) -> float | np.ndarray:
        return (np.asarray(t_rec) - self.offset_s) / self.rate

    def windows(self, n_frames: int | None = None, fps: float | None = None) -> list[Window]:
        """Each segment's frames in the recording: frame f (at time f / fps) is in the segment whose
        [start_s, end_s) holds its prompt time; clipped to 0..n_frames-1."""
        n = self.n_frames if n_frames is None else int(n_frames)
        rate_fps = self.fps if fps is None else float(fps)
        out = []
        for i, s in enumerate(self.protocol.segments):
            a = int(np.ceil(round(self.recording_time(s.start_s) * rate_fps, 6)))
            b = int(np.ceil(round(self.recording_time(s.end_s) * rate_fps, 6))) - 1
            lo, hi = max(a, 0), min(b, n - 1)
            if lo > hi:
                out.append(Window(i, s, None, None, True))
            else:
                out.append(Window(i, s, lo, hi, lo != a or hi != b))
        return out

    def summary(self) -> str:
        """One line: the offset and rate, r, the margin over the next-best offset, the verdict, and the prompt
        windows outside the recording if any."""
        q = self.quality
        nxt = f" over the next-best offset ({q.next_offset_s:+.2f} s)" if np.isfinite(q.next_offset_s) else ""
        out = "" if q.prompts_inside == q.prompts else \
            f"; {q.prompts - q.prompts_inside} of {q.prompts} prompt windows outside the recording"
        if q.recorded:
            return f"recorded with its prompts (offset {self.offset_s:+.2f} s, rate {self.rate:.4f}): r {q.r:.2f}, " \
                   f"{q.verdict}{out}"
        return (f"offset {self.offset_s:+.2f} s, rate {self.rate:.4f}: r {q.r:.2f}, margin {q.margin:.2f}{nxt}, "
                f"{q.verdict}{out}")


def expected_motion(protocol: Protocol, channels: list[Channel], action_set: ActionSet, scheme: Scheme,
                    times: np.ndarray, edge_s: float = EDGE_S) -> tuple[np.ndarray, np.ndarray]:
    """(expected, weight), each (C, T) at prompt times ``times``: a channel expects motion (1) inside a window
    whose actions' regions contain it and rest (0) elsewhere, edges smoothed by ``edge_s``; it does not count
    (weight 0) inside the windows of other prompts, where a face may move it or not (eyes narrow in a smile)."""
    region = {a.name: a.region_key for a in action_set.actions}
    names = dict.fromkeys(a for s in protocol.prompts for a in s.actions)
    resolve_action_regions(ActionSet(tuple(action_set.get(a) for a in names)), scheme)
    t = np.asarray(times, dtype=np.float64)
    expected = np.zeros((len(channels), len(t)))
    other = np.zeros((len(channels), len(t)))
    k = 1.0 / (edge_s * np.sqrt(2.0))
    for s in protocol.prompts:
        moved = {region[a] for a in s.actions}
        box = 0.5 * (erf((t - s.start_s) * k) - erf((t - s.end_s) * k))
        for c, ch in enumerate(channels):
            if ch.regions & moved:
                expected[c] += box
            else:
                other[c] += box
    return np.minimum(expected, 1.0), 1.0 - np.minimum(other, 1.0)


def _saturate(signal: np.ndarray, valid: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Each channel clipped at the level half its expected active frames exceed (``active``: the share of the
    protocol that moves it), so a strong or uneven hold weighs no more than a steady one."""
    out = signal.copy()
    for c, p in enumerate(active):
        level = np.quantile(signal[c, valid], 1.0 - min(max(p, 0.01), 0.9) / 2)
        out[c] = np.minimum(signal[c], level)
    return out


class _Lags:
    """Channel-mean Pearson r of the signal against the expected motion at every whole-frame lag, by FFTs.

    Lag k puts prompt-timeline sample g on frame g + k; every frame with landmarks counts, a frame outside
    the timeline expecting rest (0). The signal's transforms are computed once, each rate's template once.
    Frames count with the template's weight there (1 outside the timeline).
    """

    def __init__(self, signal: np.ndarray, mask: np.ndarray, max_template: int):
        self.n_frames = signal.shape[1]
        self.size = next_fast_len(self.n_frames + max_template)
        m = mask.astype(np.float64)
        sm = signal * m
        self.n, self.s, self.ss = float(m.sum()), sm.sum(axis=1)[:, None], (sm * signal).sum(axis=1)[:, None]
        self.fm = rfft(m, self.size)
        self.fs = rfft(sm, self.size, axis=1)
        self.fss = rfft(sm * signal, self.size, axis=1)

    def __call__(self, template: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lags, r, overlap): lags -(G-1)..F-1, the channel-mean r there, the frames the timeline covers."""
        g, size = template.shape[1], self.size

        def back(x: np.ndarray) -> np.ndarray:
            y = irfft(x, size, axis=-1)
            return np.concatenate([y[..., size - (g - 1):], y[..., :self.n_frames]], axis=-1)

        wa = weight * template
        fwa = np.conj(rfft(wa, size, axis=1))
        fu = np.conj(rfft(1.0 - weight, size, axis=1))
        overlap = np.maximum(np.rint(back(self.fm * np.conj(rfft(np.ones(g), size)))), 0.0)
        n = self.n - back(self.fm * fu)
        sw = self.s - back(self.fs * fu)
        ssw = self.ss - back(self.fss * fu)
        sa = back(self.fm * fwa)
        saa = back(self.fm * np.conj(rfft(wa * template, size, axis=1)))
        sas = back(self.fs * fwa)
        nn = np.maximum(n, 1.0)
        va, vs, cov = saa - sa * sa / nn, ssw - sw * sw / nn, sas - sa * sw / nn
        ok = (va > 1e-3 * np.maximum(overlap, 1.0)) & (vs > 1e-12 * nn) & (n >= 3)
        r = np.where(ok, cov / np.sqrt(np.where(ok, va * vs, 1.0)), 0.0)
        counted = ok.sum(axis=0)
        mean = np.where(counted > 0, r.sum(axis=0) / np.maximum(counted, 1), np.nan)
        return np.arange(-(g - 1), self.n_frames), mean, overlap


def _direct(signal: np.ndarray, mask: np.ndarray, fps: float, fine_t: np.ndarray, fine: np.ndarray,
            weight: np.ndarray, offset: float, rate: float) -> tuple[float, np.ndarray]:
    """Channel-mean r and per-channel r at one (offset, rate), the expected motion interpolated in time."""
    t = (np.arange(signal.shape[1]) / fps - offset) / rate
    rc = np.full(len(signal), np.nan)
    if (mask & (t >= fine_t[0]) & (t <= fine_t[-1])).sum() < 3:
        return -np.inf, rc
    for c in range(len(signal)):
        a = np.interp(t[mask], fine_t, fine[c], left=0.0, right=0.0)
        w = np.interp(t[mask], fine_t, weight[c], left=1.0, right=1.0)
        s = signal[c, mask]
        sw = w.sum()
        if sw < 3:
            continue
        ma, ms = (w * a).sum() / sw, (w * s).sum() / sw
        va, vs = (w * (a - ma) ** 2).sum(), (w * (s - ms) ** 2).sum()
        if va > 1e-3 and vs > 1e-12:
            rc[c] = float((w * (a - ma) * (s - ms)).sum() / np.sqrt(va * vs))
    return (float(np.nanmean(rc)) if np.isfinite(rc).any() else -np.inf), rc


@dataclass
class _Search:
    """The search over (offset, rate) for one set of signals (see the module docstring)."""

    mask: np.ndarray
    fps: float
    fine_t: np.ndarray
    fine: np.ndarray
    weight: np.ndarray
    rates: np.ndarray
    min_overlap: float
    offset_range: tuple[float, float] | None
    separation_s: float

    @property
    def duration(self) -> float:
        return float(self.fine_t[-1])

    def centre(self, offset: float, rate: float) -> float:
        """Recording time of the protocol's middle (alignments closer than the separation are one)."""
        return offset + rate * self.duration / 2

    def peaks(self, signal: np.ndarray, near: float | None = None) -> list[tuple[float, float, float]]:
        """(r, offset, rate) of every grid peak (best within the separation at its rate), best first; ``near``:
        only the rates within ``NEAR_RATES`` grid steps of it."""
        fps, n_valid = self.fps, int(self.mask.sum())
        lags_of = _Lags(signal, self.mask, int(np.floor(self.duration * fps * self.rates[-1])) + 1)
        out: list[tuple[float, float, float]] = []
        width = 2 * max(1, int(round(self.separation_s * fps))) + 1
        rates = self.rates
        if near is not None and len(rates) > 1:
            rates = rates[np.abs(rates - near) <= NEAR_RATES * (rates[1] - rates[0]) + 1e-12]
        for rate in rates:
            g = int(np.floor(self.duration * fps * rate)) + 1
            tg = np.arange(g) / (fps * rate)
            tpl = np.array([np.interp(tg, self.fine_t, f) for f in self.fine])
            lags, r, overlap = lags_of(tpl, np.array([np.interp(tg, self.fine_t, w) for w in self.weight]))
            off = lags / fps
            ok = np.isfinite(r) & (overlap >= self.min_overlap * min(g, n_valid))
            if self.offset_range is not None:
                ok &= (off >= self.offset_range[0]) & (off <= self.offset_range[1])
            score = np.where(ok, r, -np.inf)
            top = np.flatnonzero(ok & (score >= maximum_filter1d(score, width, mode="constant", cval=-np.inf)))
            out += [(float(r[j]), float(off[j]), float(rate)) for j in top]
        return sorted(out, key=lambda p: -p[0])

    def distinct(self, peaks: list[tuple[float, float, float]], k: int) -> list[tuple[float, float, float]]:
        """The ``k`` best peaks whose centres are at least the separation apart."""
        out: list[tuple[float, float, float]] = []
        for p in peaks:
            if len(out) >= k:
                break
            if all(abs(self.centre(p[1], p[2]) - self.centre(q[1], q[2])) >= self.separation_s for q in out):
                out.append(p)
        return out

    def refine(self, signal: np.ndarray, offset: float, rate: float) -> tuple[float, float, float]:
        """(r, offset, rate) maximising r from a grid point, to a fraction of a frame."""
        lo, hi, rng = self.rates[0], self.rates[-1], self.offset_range

        def cost(x: np.ndarray) -> float:
            q = float(x[1]) if len(x) > 1 else rate
            if not lo - 1e-9 <= q <= hi + 1e-9 or (rng is not None and not rng[0] <= x[0] <= rng[1]):
                return 10.0
            return -_direct(signal, self.mask, self.fps, self.fine_t, self.fine, self.weight, float(x[0]), q)[0]

        if hi > lo:
            simplex = [[offset, rate], [offset + 0.5 / self.fps, rate], [offset, rate + (self.rates[1] - lo) / 2]]
            res = minimize(cost, [offset, rate], method="Nelder-Mead",
                           options={"xatol": 1e-5, "fatol": 1e-7, "initial_simplex": simplex})
            o, q = float(res.x[0]), float(res.x[1])
        else:
            res = minimize(cost, [offset], method="Nelder-Mead", options={
                "xatol": 1e-3 / self.fps, "fatol": 1e-7, "initial_simplex": [[offset], [offset + 0.5 / self.fps]]})
            o, q = float(res.x[0]), rate
        r, r0 = -cost(np.array([o, q])), -cost(np.array([offset, rate]))
        return (r, o, q) if r >= r0 else (r0, offset, rate)


def neutral_frames(protocol: Protocol, n_frames: int, fps: float, offset: float, rate: float,
                   trim_s: float = 2 * EDGE_S) -> np.ndarray:
    """(F,) the frames an alignment puts inside a neutral segment, ``trim_s`` (at most a quarter of the
    segment) away from its edges."""
    t = (np.arange(n_frames) / fps - offset) / rate
    out = np.zeros(n_frames, dtype=bool)
    for s in protocol.segments:
        if s.is_neutral:
            trim = min(trim_s, s.duration_s / 4)
            out |= (t >= s.start_s + trim) & (t < s.end_s - trim)
    return out


def align_recording(points: np.ndarray, fps: float, scheme: Scheme, protocol: Protocol, *,
                    action_set: ActionSet | None = None, rate_range: tuple[float, float] = RATE_RANGE,
                    offset_range: tuple[float, float] | None = None,
                    min_overlap: float = MIN_OVERLAP, recorded: bool = True) -> Alignment:
    """Find ``offset_s`` and ``rate`` such that recording time = offset_s + rate * prompt time.

    ``points``: the recording's landmarks (F, n, 2) in ``scheme`` (NaN rows: no face), at ``fps``.
    ``action_set``: every action the protocol names (default: FaceMap's and the protocol's user actions).
    ``rate_range``: (lo, hi); equal values fix the rate. ``offset_range``: allowed offsets (seconds).
    ``recorded``: a protocol that knows its place in the recording (``protocol.recording``) is put there,
    frame for frame (its times are its video's, frame k at k / its fps), and only r is measured; False searches.
    """
    if not fps > 0:
        raise FaceMapError(f"the recording's frame rate must be positive, got {fps}")
    lo, hi = float(rate_range[0]), float(rate_range[1])
    if not 0 < lo <= hi:
        raise FaceMapError(f"the rate range must be positive and increasing, got {rate_range}")
    acts = action_set if action_set is not None else protocol.action_set
    missing = sorted({a for s in protocol.prompts for a in s.actions} - set(acts.names))
    if missing:
        raise FaceMapError(f"protocol {protocol.name!r} prompts action(s) {missing} that are not defined "
                           f"(give their actions file)")
    channels = channels_for(scheme, acts, [a for s in protocol.prompts for a in s.actions])
    shapes, valid = aligned_shapes(points, scheme)
    duration = protocol.duration_s
    fine_t = np.append(np.arange(0.0, duration, 0.01), duration)
    fine, weight = expected_motion(protocol, channels, acts, scheme, fine_t)
    active = fine.mean(axis=1)
    step = max(RATE_STEP, EDGE_S / duration)
    rates = np.linspace(lo, hi, max(2, int(np.ceil((hi - lo) / step)) + 1)) if hi > lo else np.array([lo])
    search = _Search(valid, float(fps), fine_t, fine, weight, rates, min_overlap, offset_range,
                     min(s.duration_s for s in protocol.prompts))
    n = len(valid)

    def signals(at: np.ndarray | None) -> np.ndarray:
        rest = None if at is None else {ch.name: at for ch in channels}
        return _saturate(channel_signals(shapes, valid, channels, fps, at_rest=rest), valid, active)

    known = protocol.recording if recorded else None
    if known is not None:  # frame k of the recording is at k / known.fps in the protocol's times
        scale = (known.fps or fps) / fps
        offset, rate = known.offset_s * scale, known.rate * scale
        sig = signals(neutral_frames(protocol, n, fps, offset, rate))
        rival = (np.nan, np.nan, np.nan)
    else:
        offset, rate, sig, rival = _searched(search, signals, protocol, min_overlap, n, fps)
    r, rc = _direct(sig, valid, fps, fine_t, fine, weight, offset, rate)
    t0, t1 = max(0.0, -offset / rate), min(duration, ((n - 1) / fps - offset) / rate)
    margin = np.nan if known is not None else float(r - rival[0]) if np.isfinite(rival[0]) else float(r)
    quality = AlignmentQuality(r=float(r), margin=margin, next_offset_s=float(rival[1]), separation_s=search.separation_s,
                               overlap_s=float(max(0.0, t1 - t0)),
                               regions={ch.name: float(v) for ch, v in zip(channels, rc)}, recorded=known is not None)
    al = Alignment(float(offset), float(rate), quality, protocol, float(fps), n)
    prompts = [w for w in al.windows() if not w.segment.is_neutral]
    return replace(al, quality=replace(quality, prompts=len(prompts),
                                       prompts_inside=sum(not w.outside for w in prompts)))


def _searched(search: _Search, signals: Callable[[np.ndarray | None], np.ndarray], protocol: Protocol,
              min_overlap: float, n: int, fps: float) -> tuple[float, float, np.ndarray, tuple[float, float, float]]:
    """(offset, rate, the signals at the winner's rests, the rival peak): the search of the module docstring."""
    valid, fine_t, fine, weight, duration = search.mask, search.fine_t, search.fine, search.weight, search.duration
    first = search.peaks(signals(None))
    if not first:
        raise FaceMapError(f"the recording ({n / fps:.1f} s) and the protocol ({duration:.1f} s) cannot overlap "
                           f"by {min_overlap:.0%} of the shorter within the allowed offsets")
    # from each of the best first guesses: rests from its neutral frames, search near its rate, refine
    results = []
    for _, o, q in search.distinct(first, STARTS):
        sig = signals(neutral_frames(protocol, n, fps, o, q))
        near = search.peaks(sig, near=q) or [(np.nan, o, q)]
        _, o, q = search.refine(sig, near[0][1], near[0][2])
        results.append((o, q, sig))
    offset, rate, sig = max(results, key=lambda x: _direct(x[2], valid, fps, fine_t, fine, weight, x[0], x[1])[0])
    # the winner's signals searched over every rate: a better peak is refined and taken, the next best is the rival
    final = search.distinct(search.peaks(sig), 2)
    if final and abs(search.centre(final[0][1], final[0][2]) - search.centre(offset, rate)) >= search.separation_s:
        r_new, o_new, q_new = search.refine(sig, final[0][1], final[0][2])
        if r_new > _direct(sig, valid, fps, fine_t, fine, weight, offset, rate)[0]:
            offset, rate = o_new, q_new
    rivals = [p for p in final if abs(search.centre(p[1], p[2]) - search.centre(offset, rate)) >= search.separation_s]
    return offset, rate, sig, (rivals[0] if rivals else (np.nan, np.nan, np.nan))
