"""Live Link Face packets over loopback UDP: FaceMap's packets decoded back to the values sent, packets in the
iPhone app's layout (built here byte by byte, independently of the encoder) decoded by the receiver, and a
received stream recorded as a Live Link Face CSV. Also the per-sample ARKit weights against a take's.
"""

from __future__ import annotations

import os
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from facemap_core.io.livelinkface import ARKIT_SHAPES, read_livelinkface_take
from facemap_core.io.trajectories import Trajectories
from facemap_core.live import ArkitWeights, LiveLinkReceiver, LiveLinkSender, LivePipeline, VideoSource
from facemap_core.live.livelink import (
    WIRE_SHAPES,
    WIRE_VALUES,
    LiveLinkOut,
    LiveLinkTake,
    decode_packet,
    encode_packet,
    parse_address,
)
from facemap_core.model.storage import load_model
from facemap_core.targets.arkit import arkit_curves

REPO = Path(__file__).resolve().parents[1]

#: Unreal's EARFaceBlendShape enum, written out here as the app sends it (not derived from the module).
UNREAL_ORDER = (
    "EyeBlinkLeft EyeLookDownLeft EyeLookInLeft EyeLookOutLeft EyeLookUpLeft EyeSquintLeft EyeWideLeft "
    "EyeBlinkRight EyeLookDownRight EyeLookInRight EyeLookOutRight EyeLookUpRight EyeSquintRight EyeWideRight "
    "JawForward JawLeft JawRight JawOpen MouthClose MouthFunnel MouthPucker MouthLeft MouthRight MouthSmileLeft "
    "MouthSmileRight MouthFrownLeft MouthFrownRight MouthDimpleLeft MouthDimpleRight MouthStretchLeft "
    "MouthStretchRight MouthRollLower MouthRollUpper MouthShrugLower MouthShrugUpper MouthPressLeft "
    "MouthPressRight MouthLowerDownLeft MouthLowerDownRight MouthUpperUpLeft MouthUpperUpRight BrowDownLeft "
    "BrowDownRight BrowInnerUp BrowOuterUpLeft BrowOuterUpRight CheekPuff CheekSquintLeft CheekSquintRight "
    "NoseSneerLeft NoseSneerRight TongueOut HeadYaw HeadPitch HeadRoll LeftEyeYaw LeftEyePitch LeftEyeRoll "
    "RightEyeYaw RightEyePitch RightEyeRoll").split()


def app_packet(values: dict[str, float], frame: int, device: str = "A1B2C3D4-0000-4000-8000-00000000CAFE",
               subject: str = "Anna's iPhone", face: bool = True) -> bytes:
    """A packet as the app sends it: u8 version 6, i32 length + UTF-8 device id, i32 length + UTF-8 subject,
    i32 frame, f32 subframe, i32 rate numerator, i32 denominator, u8 61, 61 f32, all big-endian."""
    d, s = device.encode(), subject.encode()
    out = bytes([6]) + struct.pack(">i", len(d)) + d + struct.pack(">i", len(s)) + s
    out += struct.pack(">ifii", frame, 0.25, 60, 1)
    if face:
        out += bytes([61]) + struct.pack(">61f", *[values.get(n, 0.0) for n in UNREAL_ORDER])
    return out


def wait_for(cond, what: str, limit: float = 60.0) -> None:
    end = time.monotonic() + limit
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.01)


def test_the_wire_order_is_unreals_enum():
    assert WIRE_VALUES == tuple(UNREAL_ORDER) and sorted(WIRE_SHAPES) == sorted(ARKIT_SHAPES)
    moved = [n for a, n in zip(ARKIT_SHAPES, WIRE_SHAPES) if a != n]
    assert moved == ["JawLeft", "JawRight", "MouthLeft", "MouthRight"]  # the CSV has Right before Left


def test_facemaps_packets_decode_back_to_the_values_sent_over_loopback(action_model_path: Path,
                                                                        synth_performance: Path):
    model = load_model(action_model_path)
    pipe = LivePipeline(model, VideoSource(synth_performance / "video.mp4", realtime=False))
    got, sent = [], []
    with LiveLinkReceiver(port=0, host="127.0.0.1") as rx:
        rx.on_packet(lambda p, t: got.append(p))
        out = LiveLinkOut(pipe.actions, LiveLinkSender("127.0.0.1", rx.port, subject="FaceMap test", fps=25))
        pipe.add_sink(lambda s: sent.append((s, out.values(s))))
        pipe.add_sink(out)
        pipe.run(max_frames=40)
        wait_for(lambda: len(got) == 40, "40 packets")
    assert rx.rejected == 0
    for (sample, values), packet in zip(sent, got):
        assert packet.subject == "FaceMap test" and packet.device_id == out.sender.device_id
        np.testing.assert_allclose(packet.values, values, atol=1e-6)
        weights = ArkitWeights(pipe.actions)(sample.values)
        assert packet.shapes() == pytest.approx(weights, abs=1e-6)
        for name, deg in packet.head_pose().items():
            assert deg == pytest.approx(sample.head_pose()[name], abs=1e-6 * 180)
    assert any(v > 0.05 for p in got for v in p.shapes().values())  # the actions move the shapes


def test_app_format_packets_are_decoded_by_the_receiver():
    with LiveLinkReceiver(port=0, host="127.0.0.1") as rx, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        tx.sendto(app_packet({"JawLeft": 0.25, "MouthRight": 0.5, "EyeBlinkLeft": 0.75, "HeadYaw": 0.1,
                              "HeadRoll": -0.05, "LeftEyePitch": 0.02}, frame=4321), ("127.0.0.1", rx.port))
        tx.sendto(b"\x05not a packet", ("127.0.0.1", rx.port))
        tx.sendto(app_packet({}, frame=4322, face=False), ("127.0.0.1", rx.port))
        wait_for(lambda: rx.received == 2 and rx.rejected == 1, "two packets and one reject")
    packet, _ = rx.latest()
    assert packet.values is None and packet.frame == 4322 and packet.shapes() == {}  # no face in view
    p = decode_packet(app_packet({"JawLeft": 0.25, "MouthRight": 0.5, "EyeBlinkLeft": 0.75, "HeadYaw": 0.1,
                                  "HeadRoll": -0.05}, frame=4321))
    assert p.device_id.endswith("CAFE") and p.subject == "Anna's iPhone" and p.rate == (60, 1)
    assert p.time_s == pytest.approx(4321.25 / 60)
    shapes = p.shapes()
    assert shapes["JawLeft"] == 0.25 and shapes["MouthRight"] == 0.5 and shapes["JawRight"] == 0.0
    assert p.head_pose() == pytest.approx({"head_yaw": 18.0, "head_pitch": 0.0, "head_roll": -9.0}, abs=1e-4)
    keys = ["Basis", "eyeBlinkLeft", "jawLeft", "mouthRight", "mouthSmile_L"]  # a mesh's ARKit-named keys
    assert p.shape_key_weights(keys) == pytest.approx({"eyeBlinkLeft": 0.75, "jawLeft": 0.25, "mouthRight": 0.5,
                                                       "mouthSmile_L": 0.0})


def test_malformed_packets_are_refused():
    good = app_packet({"JawOpen": 0.5}, frame=1)
    for bad in (good[:-3], good + b"\0", b"\x06" + struct.pack(">i", 10_000) + b"x", b""):
        with pytest.raises(ValueError):
            decode_packet(bad)
    with pytest.raises(ValueError):
        decode_packet(good[:-4] + struct.pack(">f", float("nan")))
    assert decode_packet(encode_packet("d", "s", 7, 0.5, (30, 1), None)).values is None
    assert parse_address("9000") == ("127.0.0.1", 9000) and parse_address("10.0.0.2") == ("10.0.0.2", 11111)
    assert parse_address("host:12") == ("host", 12)


def test_per_sample_arkit_weights_are_the_takes(action_model_path: Path):
    actions = load_model(action_model_path).action_names
    rng = np.random.default_rng(1)
    values = rng.uniform(-1, 1, (30, len(actions)))
    traj = Trajectories(np.arange(30), np.arange(30) / 25, values, actions, 25.0)
    take = arkit_curves(traj)
    live = ArkitWeights(actions)
    for i in range(30):
        assert live(values[i]) == pytest.approx({k: take.weights[k][i] for k in ARKIT_SHAPES}, abs=1e-12)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_facemap_live_records_received_packets_as_a_live_link_face_csv(tmp_path: Path):
    port, out = free_udp_port(), tmp_path / "phone.csv"
    env = {**os.environ, "PYTHONPATH": str(REPO), "FACEMAP_PROGRESS": "0"}
    proc = subprocess.Popen([sys.executable, "-m", "facemap_core.cli.main", "live", "--livelink-in",
                             f"127.0.0.1:{port}", "--record", str(out), "--frames", "30"],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stop = threading.Event()

    def send() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            f = 1000
            while not stop.is_set():
                jaw = (f % 50) / 50
                tx.sendto(app_packet({"JawOpen": jaw, "MouthLeft": 1 - jaw, "HeadPitch": jaw / 10}, f),
                          ("127.0.0.1", port))
                f += 1
                time.sleep(0.005)

    t = threading.Thread(target=send, daemon=True)
    t.start()
    try:
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        stop.set()
        t.join()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    take = read_livelinkface_take(out, fps=60)
    assert len(take) == 30 and "30 frames at 60 fps" in stdout
    # the packets' frame numbers, from the rows' times: the sender's jaw value is (frame % 50) / 50
    steps = np.round(take.time_s * 60).astype(int)
    expected = ((round(take.shapes["JawOpen"][0] * 50) + steps) % 50) / 50
    np.testing.assert_allclose(take.shapes["JawOpen"], expected, atol=1e-6)
    np.testing.assert_allclose(take.shapes["MouthLeft"], 1 - expected, atol=1e-6)
    np.testing.assert_allclose(take.head["HeadPitch"], expected / 10, atol=1e-6)


def test_a_take_of_packets_skips_repeated_times():
    take = LiveLinkTake()
    for f in (10, 11, 11, 9, 12):
        take.add(decode_packet(app_packet({"JawOpen": f / 100}, frame=f)))
    assert len(take) == 3 and take.skipped == 2 and take.rate == 60.0
