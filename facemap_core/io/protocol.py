"""Recording protocols: a timed prompt sequence a person follows while recording a training take (§2).

JSON, ``{"format": "facemap-protocol", "version": 1, "name", "lead_in_s", "segments": [...]}``; each segment
has ``start_s``, ``end_s`` (seconds of the prompt timeline, contiguous from 0), ``prompt`` (``neutral``, an
action or an expression), ``kind``, ``actions`` (what the window labels), ``text`` and ``take``. A protocol
that prompts a user's own actions carries their definitions (``user_actions``, as in an actions file), so the
file alone says which face region each window moves. A protocol recorded with its prompts (``facemap live
--protocol``) carries where it lies in that recording (``recording``: ``offset_s``, ``rate`` and the video's
``fps``), so its windows are known without an alignment search. docs/formats.md describes the format.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TypeGuard

from ..actions import (
    DEFAULT_SET,
    EXPRESSIONS,
    ActionSet,
    expressions,
    is_well_formed,
    parse_actions,
    register_user_actions,
)
from ..errors import FaceMapError
from .files import read_text, write_text_atomic

FORMAT = "facemap-protocol"
VERSION = 1
KINDS = ("neutral", "action", "expression")
#: Consecutive segments may leave a gap or overlap of this much (seconds) from rounding; more is an error.
TIME_TOLERANCE = 1e-6

_TOP_KEYS = {"format", "version", "name", "lead_in_s", "segments", "user_actions", "recording", "description",
             "comment"}
_SEGMENT_KEYS = {"start_s", "end_s", "prompt", "kind", "actions", "text", "take", "comment"}
_RECORDING_KEYS = {"offset_s", "rate", "fps", "frames", "video", "dropped", "complete", "comment"}


@dataclass(frozen=True)
class Segment:
    """One window of the prompt timeline: [start_s, end_s) in prompt seconds, and what the person does in it."""

    start_s: float
    end_s: float
    prompt: str
    kind: str = "neutral"
    actions: tuple[str, ...] = ()
    text: str = ""
    take: int | None = None

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def is_neutral(self) -> bool:
        return self.kind == "neutral"

    def to_json(self) -> dict:
        d: dict = {"start_s": _round(self.start_s), "end_s": _round(self.end_s), "prompt": self.prompt}
        if self.kind != "neutral":
            d["kind"] = self.kind
            d["actions"] = list(self.actions)
        if self.text:
            d["text"] = self.text
        if self.take is not None:
            d["take"] = self.take
        return d


@dataclass(frozen=True)
class Recorded:
    """Where a protocol lies in the one recording made with it: recording time = ``offset_s + rate * t_prompt``.

    Times are the video's own (frame k at k / ``fps``): ``facemap live --protocol`` writes the windows in the
    recording's frames, offset 0 and rate 1. ``frames``: the recording's length; ``dropped``: frames the camera
    missed (gaps in its timing); ``complete``: False when the recording stopped before the protocol's end.
    """

    offset_s: float = 0.0
    rate: float = 1.0
    fps: float | None = None
    frames: int | None = None
    video: str | None = None
    dropped: int = 0
    complete: bool = True

    def to_json(self) -> dict:
        d: dict = {"offset_s": _round(self.offset_s), "rate": _round(self.rate)}
        if self.fps is not None:
            d["fps"] = _round(self.fps)
        if self.frames is not None:
            d["frames"] = int(self.frames)
        if self.video is not None:
            d["video"] = self.video
        d["dropped"] = int(self.dropped)
        d["complete"] = bool(self.complete)
        return d


@dataclass(frozen=True)
class Protocol:
    """A named prompt timeline; ``user_actions`` defines the user actions its prompts name (an actions file's)."""

    segments: tuple[Segment, ...]
    name: str = "default"
    lead_in_s: float = 0.0
    user_actions: ActionSet = field(default_factory=lambda: ActionSet(()))
    recording: Recorded | None = None  # the recording made with it, where known (no alignment search)

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s if self.segments else 0.0

    @property
    def prompts(self) -> tuple[Segment, ...]:
        """The segments that ask for an action or an expression (not neutral)."""
        return tuple(s for s in self.segments if not s.is_neutral)

    @property
    def action_set(self) -> ActionSet:
        """FaceMap's default actions followed by the protocol's user actions (every name a window labels)."""
        return DEFAULT_SET.plus(self.user_actions) if len(self.user_actions) else DEFAULT_SET

    def segment_at(self, t: float) -> int | None:
        """Index of the segment containing prompt time ``t`` (None outside the timeline)."""
        for i, s in enumerate(self.segments):
            if s.start_s <= t < s.end_s:
                return i
        return None

    def to_json(self) -> dict:
        d: dict = {"format": FORMAT, "version": VERSION, "name": self.name, "lead_in_s": _round(self.lead_in_s)}
        if len(self.user_actions):
            d["user_actions"] = [a.to_json() for a in self.user_actions.actions]
        if self.recording is not None:
            d["recording"] = self.recording.to_json()
        d["segments"] = [s.to_json() for s in self.segments]
        return d


def _round(x: float) -> float:
    return round(float(x), 6)


def _number(v: object) -> TypeGuard[int | float]:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def parse_protocol(d: object, source: str | Path = "<protocol>") -> Protocol:
    """Validate a ``facemap-protocol`` document; errors are one line naming ``source`` (and the segment)."""
    src = str(source)

    def fail(msg: str) -> FaceMapError:
        return FaceMapError(f"invalid protocol: {msg}", src)

    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise fail(f'not a FaceMap protocol file (needs "format": "{FORMAT}")')
    if d.get("version") != VERSION:
        raise fail(f"unsupported protocol version {d.get('version')!r} (this FaceMap reads version {VERSION})")
    unknown = sorted(set(d) - _TOP_KEYS)
    if unknown:
        raise fail(f"unknown key(s) {unknown}")
    name = d.get("name", "protocol")
    if not (isinstance(name, str) and name.strip()):
        raise fail('"name" must be a non-empty string')
    lead_in = d.get("lead_in_s", 0.0)
    if not (_number(lead_in) and lead_in >= 0):
        raise fail(f'"lead_in_s" must be a number of seconds, 0 or more, got {lead_in!r}')
    user = ActionSet((), src)
    if d.get("user_actions") is not None:
        if not isinstance(d["user_actions"], list):
            raise fail('"user_actions" must be a list of action definitions (as in an actions file)')
        if d["user_actions"]:
            wrapped = {"format": "facemap-actions", "version": 1, "actions": d["user_actions"]}
            try:
                user = parse_actions(wrapped, src, DEFAULT_SET)
                DEFAULT_SET.plus(user)
            except FaceMapError as e:
                raise fail(f"user_actions: {e.message.removeprefix('invalid actions file: ')}") from None
    known = DEFAULT_SET.plus(user) if len(user) else DEFAULT_SET
    exprs = {**EXPRESSIONS, **expressions(user)}
    entries = d.get("segments")
    if not isinstance(entries, list) or not entries:
        raise fail('"segments" must be a non-empty list')
    segments: list[Segment] = []
    for i, entry in enumerate(entries):
        segments.append(_parse_segment(entry, i + 1, known, exprs, fail))
    if abs(segments[0].start_s) > TIME_TOLERANCE:
        raise fail(f"segment 1 starts at {segments[0].start_s:g} s; the timeline starts at 0")
    for k, (a, b) in enumerate(zip(segments, segments[1:]), start=2):
        if abs(b.start_s - a.end_s) > TIME_TOLERANCE:
            what = "a gap" if b.start_s > a.end_s else "an overlap"
            raise fail(f"segment {k} starts at {b.start_s:g} s but segment {k - 1} ends at {a.end_s:g} s "
                       f"({what}; segments are contiguous, in time order)")
        segments[k - 1] = replace(b, start_s=a.end_s)
    if lead_in > segments[-1].end_s:
        raise fail(f'"lead_in_s" {lead_in:g} is longer than the protocol ({segments[-1].end_s:g} s)')
    if not any(not s.is_neutral for s in segments):
        raise fail("no segment prompts an action or an expression")
    recording = _parse_recording(d["recording"], fail) if d.get("recording") is not None else None
    if len(user):
        register_user_actions(user.names)
    return Protocol(tuple(segments), name.strip(), float(lead_in), ActionSet(user.actions), recording)


def _parse_recording(e: object, fail: Callable[[str], FaceMapError]) -> Recorded:
    if not isinstance(e, dict):
        raise fail('"recording" must be an object with offset_s and rate')
    unknown = sorted(set(e) - _RECORDING_KEYS)
    if unknown:
        raise fail(f"recording: unknown key(s) {unknown}")
    offset, rate, fps = e.get("offset_s", 0.0), e.get("rate", 1.0), e.get("fps")
    if not _number(offset):
        raise fail(f"recording: offset_s must be a number of seconds, got {offset!r}")
    if not (_number(rate) and rate > 0):
        raise fail(f"recording: rate must be a positive number, got {rate!r}")
    if fps is not None and not (_number(fps) and fps > 0):
        raise fail(f"recording: fps must be a positive number, got {fps!r}")
    frames, dropped = e.get("frames"), e.get("dropped", 0)
    for key, v, least in (("frames", frames, 1), ("dropped", dropped, 0)):
        if v is not None and not (isinstance(v, int) and not isinstance(v, bool) and v >= least):
            raise fail(f"recording: {key} must be a whole number, at least {least}, got {v!r}")
    video, complete = e.get("video"), e.get("complete", True)
    if video is not None and not (isinstance(video, str) and video):
        raise fail(f"recording: video must be a file name, got {video!r}")
    if not isinstance(complete, bool):
        raise fail(f"recording: complete must be true or false, got {complete!r}")
    return Recorded(float(offset), float(rate), None if fps is None else float(fps), frames, video, int(dropped),
                    complete)


def _parse_segment(e: object, k: int, known: ActionSet, exprs: dict[str, tuple[str, ...]],
                   fail: Callable[[str], FaceMapError]) -> Segment:
    where = f"segment {k}"
    if not isinstance(e, dict):
        raise fail(f"{where} must be an object with start_s, end_s and prompt")
    unknown = sorted(set(e) - _SEGMENT_KEYS)
    if unknown:
        raise fail(f"{where}: unknown key(s) {unknown}")
    start, end = e.get("start_s"), e.get("end_s")
    if not (_number(start) and _number(end)):
        raise fail(f"{where}: start_s and end_s must be numbers of seconds")
    if end <= start:
        raise fail(f"{where}: end_s {end:g} is not after start_s {start:g}")
    prompt = e.get("prompt")
    if not (isinstance(prompt, str) and prompt):
        raise fail(f"{where}: prompt must be 'neutral', an action or an expression name")
    kind = e.get("kind")
    if kind is None:
        kind = "neutral" if prompt == "neutral" else "action" if prompt in known else \
            "expression" if prompt in exprs else None
        if kind is None:
            raise fail(f"{where}: prompt {prompt!r} is neither an action ({', '.join(known.names)}) nor an "
                       f"expression ({', '.join(exprs)}); give its kind and actions")
    if kind not in KINDS:
        raise fail(f"{where}: kind {kind!r} must be one of {', '.join(KINDS)}")
    actions = e.get("actions")
    if actions is not None and not (isinstance(actions, list) and all(isinstance(a, str) for a in actions)):
        raise fail(f"{where}: actions must be a list of action names")
    if kind == "neutral":
        if prompt != "neutral":
            raise fail(f"{where}: a neutral segment's prompt is 'neutral', not {prompt!r}")
        if actions:
            raise fail(f"{where}: a neutral segment labels no actions")
        acts: tuple[str, ...] = ()
    elif kind == "action":
        if prompt not in known:
            raise fail(f"{where}: unknown action {prompt!r}; known actions are {', '.join(known.names)} "
                       f"(define others in the protocol's user_actions)")
        if actions not in (None, [prompt]):
            raise fail(f"{where}: an action prompt labels itself; its actions are [{prompt!r}]")
        acts = (prompt,)
    else:
        if not is_well_formed(prompt):
            raise fail(f"{where}: expression name {prompt!r} must be a lower-case identifier")
        if prompt in known:
            raise fail(f"{where}: {prompt!r} is an action; its kind is 'action'")
        if actions is None:
            if prompt not in exprs:
                raise fail(f"{where}: expression {prompt!r} is not one of {', '.join(exprs)}; list its actions")
            actions = list(exprs[prompt])
        bad = [a for a in actions if a not in known]
        if not actions or bad:
            raise fail(f"{where}: expression {prompt!r} needs actions from {', '.join(known.names)}"
                       + (f"; unknown: {', '.join(bad)}" if bad else ""))
        if len(set(actions)) != len(actions):
            raise fail(f"{where}: expression {prompt!r} lists an action twice")
        acts = tuple(actions)
    text = e.get("text", "")
    if not isinstance(text, str):
        raise fail(f"{where}: text must be a string")
    take = e.get("take")
    if take is not None and not (isinstance(take, int) and not isinstance(take, bool) and take >= 1):
        raise fail(f"{where}: take must be a positive whole number, got {take!r}")
    return Segment(float(start), float(end), prompt, kind, acts, text, take)


def read_protocol(path: str | Path) -> Protocol:
    """A protocol JSON file, validated; its user actions become known names for this session."""
    p = Path(path)
    text = read_text(p, "protocol file")
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON in protocol file: {e.msg}", p, e.lineno) from None
    return parse_protocol(d, p)


def protocol_json(protocol: Protocol) -> str:
    """The protocol as JSON text, one segment per line."""
    d = protocol.to_json()
    segs = d.pop("segments")
    head = json.dumps(d, indent=2)[:-2]
    body = ",\n".join("    " + json.dumps(s) for s in segs)
    return f'{head},\n  "segments": [\n{body}\n  ]\n}}\n'


def write_protocol(path: str | Path, protocol: Protocol) -> Path:
    """Write ``protocol`` as JSON, atomically (validated first: what is written reads back)."""
    parse_protocol(protocol.to_json(), path)
    write_text_atomic(path, protocol_json(protocol))
    return Path(path)
