"""Live Link Face UDP packets (Epic's iPhone app, "Live Link (ARKit)" mode): encoded, sent, received, decoded.

The wire format is Unreal's Apple ARKit Live Link packet, version 6, in network byte order; the byte
layout is in docs/formats.md ("Live Link Face packets"). ARKit's 52 blendshapes travel in Unreal's
``EARFaceBlendShape`` order (``WIRE_SHAPES``: Jaw and Mouth Left before Right, unlike the CSV), then
the head and eye angles in the app's unit, degrees / 180. stdlib + numpy only.
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import FaceMapError
from ..io.livelinkface import ANGLE_COLUMNS, ANGLE_UNIT_DEGREES, ARKIT_SHAPES, HEAD_POSE

if TYPE_CHECKING:
    from ..targets.table import Mapping as TargetMapping
    from .pipeline import LiveSample

#: The packet version this module reads and writes (Unreal's ``BLEND_SHAPE_PACKET_VER``).
PACKET_VERSION = 6
#: The app's default UDP port.
DEFAULT_PORT = 11111
#: ARKit's 52 blendshapes in the packet's order (Unreal's ``EARFaceBlendShape`` enum).
WIRE_SHAPES: tuple[str, ...] = tuple(
    {"JawRight": "JawLeft", "JawLeft": "JawRight", "MouthRight": "MouthLeft", "MouthLeft": "MouthRight"}.get(n, n)
    for n in ARKIT_SHAPES)
#: Every value a packet carries, in order: the 52 blendshapes, then HeadYaw..RightEyeRoll (61).
WIRE_VALUES: tuple[str, ...] = WIRE_SHAPES + ANGLE_COLUMNS
#: Longest device id or subject name written (Unreal's receive buffer holds 256 characters of each).
MAX_NAME_BYTES = 256
_TIME = struct.Struct(">ifiiB")


@dataclass(frozen=True)
class LiveLinkPacket:
    """One decoded packet: who sent it, its frame time, and its 61 values (None: a packet without a face)."""

    device_id: str
    subject: str
    frame: int
    subframe: float
    rate: tuple[int, int]  # frame rate numerator, denominator
    values: np.ndarray | None  # (61,) in WIRE_VALUES order, float32 precision

    @property
    def time_s(self) -> float:
        """The frame time in seconds ((frame + subframe) / rate)."""
        num, den = self.rate
        return (self.frame + self.subframe) * den / num if num > 0 and den > 0 else math.nan

    def shapes(self) -> dict[str, float]:
        """The 52 blendshape weights by the app's CSV names (``EyeBlinkLeft``); empty without a face."""
        if self.values is None:
            return {}
        return {n: float(v) for n, v in zip(WIRE_SHAPES, self.values[:52])}

    def shape_key_weights(self, shape_keys: Iterable[str]) -> dict[str, float]:
        """The weights of the mesh's shape keys named like ARKit's blendshapes (``eyeBlinkLeft``,
        ``EyeBlinkLeft``, ``eyeBlink_L``: the Live Link Face CSV import's name matching,
        ``targets.arkit.match_columns``); keys that match no blendshape are left out."""
        from ..targets.arkit import match_columns

        shapes = self.shapes()
        if not shapes:
            return {}
        by_key: dict[str, float] = {}
        for col, key in match_columns(list(shapes), list(shape_keys)).items():
            by_key[key] = min(1.0, max(0.0, by_key.get(key, 0.0) + shapes[col]))
        return by_key

    def angles(self) -> dict[str, float]:
        """HeadYaw .. RightEyeRoll in the app's unit (degrees / 180); empty without a face."""
        if self.values is None:
            return {}
        return {n: float(v) for n, v in zip(ANGLE_COLUMNS, self.values[52:])}

    def head_pose(self) -> dict[str, float]:
        """FaceMap's ``head_yaw``, ``head_pitch``, ``head_roll`` in degrees (``io.livelinkface.head_pose_columns``)."""
        a = self.angles()
        return {ours: a[app] * ANGLE_UNIT_DEGREES for app, ours in HEAD_POSE.items() if app in a}


def _name(text: str, what: str) -> bytes:
    b = text.encode("utf-8")
    if len(b) > MAX_NAME_BYTES:
        raise FaceMapError(f"the Live Link {what} is longer than {MAX_NAME_BYTES} bytes: {text[:40]!r}...")
    return struct.pack(">i", len(b)) + b


def encode_packet(device_id: str, subject: str, frame: int, subframe: float, rate: tuple[int, int],
                  values: np.ndarray | None) -> bytes:
    """The bytes of a packet; ``values`` (61,) in ``WIRE_VALUES`` order, or None for a packet without a face."""
    out = struct.pack(">B", PACKET_VERSION) + _name(device_id, "device id") + _name(subject, "subject name")
    if values is None:
        return out + struct.pack(">ifii", int(frame), float(subframe), int(rate[0]), int(rate[1]))
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if len(v) != len(WIRE_VALUES):
        raise ValueError(f"a Live Link Face packet carries {len(WIRE_VALUES)} values, not {len(v)}")
    return (out + _TIME.pack(int(frame), float(subframe), int(rate[0]), int(rate[1]), len(v))
            + np.nan_to_num(v, nan=0.0).astype(">f4").tobytes())


def _read_name(data: bytes, at: int) -> tuple[str, int]:
    if at + 4 > len(data):
        raise ValueError("packet ends inside a name's length")
    (n,) = struct.unpack_from(">i", data, at)
    if n < 0 or n > MAX_NAME_BYTES or at + 4 + n > len(data):
        raise ValueError(f"bad name length {n}")
    return data[at + 4 : at + 4 + n].decode("utf-8", errors="replace"), at + 4 + n


def decode_packet(data: bytes) -> LiveLinkPacket:
    """A packet's fields; ValueError if it is not a version-6 Live Link Face packet."""
    if len(data) < 1 or data[0] != PACKET_VERSION:
        raise ValueError(f"not a version-{PACKET_VERSION} Live Link Face packet")
    device, at = _read_name(data, 1)
    subject, at = _read_name(data, at)
    if at + 16 > len(data):
        raise ValueError("packet ends inside its frame time")
    frame, subframe, num, den = struct.unpack_from(">ifii", data, at)
    at += 16
    if at == len(data):  # the app sends these while it sees no face
        return LiveLinkPacket(device, subject, frame, subframe, (num, den), None)
    count = data[at]
    at += 1
    if count != len(WIRE_VALUES) or len(data) - at != 4 * count:
        raise ValueError(f"{count} values in {len(data) - at} bytes; a packet carries {len(WIRE_VALUES)}")
    values = np.frombuffer(data, dtype=">f4", count=count, offset=at).astype(np.float64)
    if not np.isfinite(values).all():
        raise ValueError("a value is NaN or infinite")
    return LiveLinkPacket(device, subject, frame, subframe, (num, den), values)


def wire_values(shapes: Mapping[str, float] | np.ndarray, head_pose: Mapping[str, float] | None = None
                ) -> np.ndarray:
    """The 61 packet values of ARKit weights (a mapping by CSV name, or (52,) in ``ARKIT_SHAPES`` order) and
    FaceMap's head pose in degrees (``head_yaw``, ``head_pitch``, ``head_roll``); eye angles 0."""
    if isinstance(shapes, Mapping):
        w = {k: float(shapes.get(k, 0.0)) for k in ARKIT_SHAPES}
    else:
        w = dict(zip(ARKIT_SHAPES, np.asarray(shapes, dtype=np.float64).tolist()))
    out = np.zeros(len(WIRE_VALUES))
    out[:52] = [w[n] for n in WIRE_SHAPES]
    for app, ours in HEAD_POSE.items():
        if head_pose and ours in head_pose and math.isfinite(head_pose[ours]):
            out[52 + ANGLE_COLUMNS.index(app)] = head_pose[ours] / ANGLE_UNIT_DEGREES
    return out


def frame_time(seconds: float, fps: float) -> tuple[int, float, tuple[int, int]]:
    """``(frame, subframe, (numerator, denominator))`` of a time in seconds at a whole frame rate."""
    rate = max(1, round(fps))
    f = seconds * rate
    whole = math.floor(f)
    return int(whole) % (2**31 - 1), float(f - whole), (rate, 1)


def time_of_day(wall: float) -> float:
    """Seconds since local midnight of a ``time.time()`` value (the app stamps its frames with the time of day)."""
    now = time.localtime(wall)
    return now.tm_hour * 3600 + now.tm_min * 60 + now.tm_sec + wall % 1.0


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``HOST:PORT``, ``PORT`` or ``HOST`` (port 11111) as (host, port); FaceMapError if malformed."""
    text = text.strip()
    if ":" in text:
        host, port = text.rsplit(":", 1)
    elif text.isdigit():
        host, port = "", text
    else:
        host, port = text, str(DEFAULT_PORT)
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise FaceMapError(f"a UDP port must be 1-65535, not {port!r} (in {text!r})")
    return host or default_host, int(port)


class LiveLinkSender:
    """Sends packets to a Live Link receiver (Unreal's Live Link, or any receiver of the app) over UDP."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_PORT, subject: str = "FaceMap",
                 device_id: str | None = None, fps: float = 60.0):
        self.address = (host, int(port))
        self.subject, self.fps = subject, float(fps)
        self.device_id = device_id or str(uuid.uuid4()).upper()
        _name(subject, "subject name")
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as e:
            raise FaceMapError(f"cannot open a UDP socket: {e.strerror or e}") from None
        self.sent = 0

    def send(self, values: np.ndarray | None, seconds: float | None = None) -> bytes:
        """Send the 61 values (None: a packet without a face) stamped with ``seconds`` (default: now, as
        :func:`time_of_day`, the app's timecode); returns the bytes sent."""
        if seconds is None:
            seconds = time_of_day(time.time())
        frame, sub, rate = frame_time(seconds, self.fps)
        data = encode_packet(self.device_id, self.subject, frame, sub, rate, values)
        try:
            self._sock.sendto(data, self.address)
        except OSError as e:  # a receiver that is not there is not an error for UDP; a bad address is
            raise FaceMapError(f"cannot send to {self.address[0]}:{self.address[1]}: {e.strerror or e}") from None
        self.sent += 1
        return data

    def close(self) -> None:
        self._sock.close()


class LiveLinkReceiver:
    """Receives packets on a UDP port in a thread and keeps the newest (``latest``); ``on_packet`` callbacks
    run in that thread. Malformed packets are counted (``rejected``) and skipped."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "0.0.0.0"):
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError as e:
            self._sock.close()
            raise FaceMapError(f"cannot listen on UDP {host}:{port}: {e.strerror or e}") from None
        self._sock.settimeout(0.1)
        self.port = self._sock.getsockname()[1]
        self._lock = threading.Lock()
        self._latest: tuple[LiveLinkPacket, float] | None = None
        self._callbacks: list[Callable[[LiveLinkPacket, float], None]] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.received = 0
        self.rejected = 0

    def on_packet(self, callback: Callable[[LiveLinkPacket, float], None]) -> None:
        """Call ``callback(packet, received)`` (``time.perf_counter()`` at arrival) for every good packet."""
        self._callbacks.append(callback)

    def start(self) -> LiveLinkReceiver:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="facemap-livelink-in", daemon=True)
            self._thread.start()
        return self

    def latest(self) -> tuple[LiveLinkPacket, float] | None:
        """The newest good packet and its arrival time (``time.perf_counter()``), or None before the first."""
        with self._lock:
            return self._latest

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data, _ = self._sock.recvfrom(4096)
            except TimeoutError:
                continue
            except OSError:
                break
            now = time.perf_counter()
            try:
                packet = decode_packet(data)
            except ValueError:
                self.rejected += 1
                continue
            with self._lock:
                self._latest = (packet, now)
                self.received += 1
            for callback in self._callbacks:
                callback(packet, now)

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._sock.close()

    def __enter__(self) -> LiveLinkReceiver:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class LiveLinkOut:
    """A pipeline sink (``LivePipeline.add_sink``): each sample's ARKit weights and head angles, sent as a packet.

    ``mapping`` (default: ARKit name matching) must name ARKit shapes (``live.weights.ArkitWeights``).
    A sample whose face is lost still sends its values (held, then easing to neutral), so a receiver
    never freezes on the last tracked frame. Frames are stamped with their grab time of day.
    """

    def __init__(self, actions: Sequence[str], sender: LiveLinkSender, mapping: TargetMapping | None = None):
        from .weights import ArkitWeights

        self.sender = sender
        self.weights = ArkitWeights(actions, mapping)

    def values(self, sample: LiveSample) -> np.ndarray:
        """The 61 packet values of a ``LiveSample``."""
        return wire_values(self.weights.array(sample.values), sample.head_pose())

    def __call__(self, sample: LiveSample) -> None:
        wall = time.time() - (time.perf_counter() - sample.grabbed)
        self.sender.send(self.values(sample), time_of_day(wall))


class LiveLinkTake:
    """Packets received, kept as a take and written as a Live Link Face CSV (``io.livelinkface``).

    Each packet with a face is a row at its own frame time, from the first packet's; a packet whose time
    does not follow the last row's (repeated, or from another device) is skipped (``skipped``). ``limit``:
    the most rows kept (later packets are ignored).
    """

    def __init__(self, limit: int | None = None) -> None:
        self.limit = limit
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []
        self.rate = 0.0
        self.skipped = 0
        self._t0: float | None = None
        self._lock = threading.Lock()

    def add(self, packet: LiveLinkPacket, received: float | None = None) -> None:
        if packet.values is None:
            return
        t = packet.time_s
        with self._lock:
            if not math.isfinite(t):
                self.skipped += 1
                return
            if self._t0 is None:
                self._t0 = t
                self.rate = packet.rate[0] / packet.rate[1]
            t -= self._t0
            if self.times and t <= self.times[-1]:
                self.skipped += 1
                return
            if self.limit is not None and len(self.times) >= self.limit:
                return
            self.times.append(t)
            self.rows.append(packet.values.copy())

    def __len__(self) -> int:
        return len(self.times)

    def write(self, path: str | Path) -> None:
        """The take as a Live Link Face CSV, atomically (FaceMapError if it has no rows)."""
        from ..io.livelinkface import write_livelinkface

        with self._lock:
            if not self.rows:
                raise FaceMapError("no Live Link Face packet with a face was received: nothing to write", path)
            v = np.stack(self.rows)
            t = np.asarray(self.times)
        cols = {n: v[:, j] for j, n in enumerate(WIRE_VALUES)}
        write_livelinkface(path, t, {n: cols[n] for n in WIRE_SHAPES}, head={n: cols[n] for n in ANGLE_COLUMNS[:3]},
                           eyes={n: cols[n] for n in ANGLE_COLUMNS[3:]}, fps=self.rate or 60.0)


__all__ = ["PACKET_VERSION", "DEFAULT_PORT", "WIRE_SHAPES", "WIRE_VALUES", "LiveLinkPacket", "encode_packet",
           "decode_packet", "wire_values", "frame_time", "time_of_day", "parse_address", "LiveLinkSender", "LiveLinkReceiver",
           "LiveLinkOut", "LiveLinkTake"]
