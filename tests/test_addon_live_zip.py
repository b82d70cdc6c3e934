"""Live and Record in the installed extension, in Blender 5.0 and 4.2 (``FACEMAP_BPY_PYTHONS``), headless.

The Live operator runs for a number of ticks on a video played at its own rate as the camera (the test calls
the timer's tick itself: the bpy module has no event loop), with the filter off: each tick's key values and
head rotation are what the bake of the recorded take shows at that sample's frame, and the take it records
bakes into the curves of ``facemap keyframe`` on the recorded CSV. A loopback sender of the iPhone app's
packets (built byte by byte) drives an ARKit head through the numpy-only zip, and its recorded take bakes as
``facemap keyframe`` bakes the Live Link Face CSV. Blender sees only bpy and numpy, as in
tests/test_addon_track.py; OpenCV and scipy come from the Linux zip's wheels.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_IDENTITY
from test_addon_track import CURVES, FACEMAP, OTHER_BPY, READ_CLI_ALL_CURVES, WHEELS, only_bpy_and_numpy
from test_livelink import app_packet

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.blender, pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module"),
]
needs_wheels = pytest.mark.skipif(len(list((WHEELS / "linux-x64").glob("*.whl"))) < 2,
                                  reason=f"no Linux wheels in {WHEELS}: run `make test` (its set-up fetches them)")

#: Installs a zip, makes the default head (its ARKit variant with "arkit") at a frame rate.
SETUP = CURVES + r"""
import importlib, json, socket, sys, time
from pathlib import Path
import bpy
zip_path, head_kind, fps, out_dir = sys.argv[1], sys.argv[2], float(sys.argv[3]), Path(sys.argv[4])
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                enable_on_install=True) == {"FINISHED"}
ext = "bl_ext.user_default.facemap"
live = importlib.import_module(ext + ".live")
scene_mod = importlib.import_module(ext + ".scene")
bake = importlib.import_module(ext + ".bake")
obj = scene_mod.make_default_head(scene_mod.DEFAULT_HEAD_NAME, arkit=head_kind == "arkit")  # as facemap keyframe
scene_mod.set_scene_fps(bpy.context.scene, fps)
bpy.context.view_layer.objects.active = obj
s = obj.facemap
s.live_folder = str(out_dir)

def keys():
    return {kb.name: kb.value for kb in obj.data.shape_keys.key_blocks}

def ticks(sess, until, limit=90.0):  # what Blender's timer does every few ms: one tick, the newest sample
    seen, end = [], time.perf_counter() + limit
    while not until(seen) and not sess.ended and time.perf_counter() < end:
        if sess.tick():
            seen.append({"keys": keys(), "rot": list(obj.rotation_euler), "last": describe(sess.last)})
        time.sleep(0.003)
    return seen
"""

CAMERA = SETUP + r"""
model, video = sys.argv[5:7]
s.live_source, s.capture_video, s.capture_model, s.live_smooth = "video", video, model, False
res = {"start": sorted(bpy.ops.facemap.live()), "mapped": len(s.mapping)}
sess = live.session()
describe = lambda x: {"index": x.index, "time_s": x.time_s, "state": x.state}
res["before"] = ticks(sess, lambda seen: len(seen) >= 3)
res["record"] = sorted(bpy.ops.facemap.live_record())
res["recording"] = str(sess.recording)
res["during"] = ticks(sess, lambda seen: len(seen) >= 12)
res["stop_record"] = sorted(bpy.ops.facemap.live_record())
res["status"] = s.status
res["curves"] = curves(obj, bake)
res["filepath"], res["take"] = s.filepath, s.take_name
res["after"] = ticks(sess, lambda seen: len(seen) >= 2)  # Live goes on after the take
res["stop"] = sorted(bpy.ops.facemap.live())
res["ended"] = sess.ended and live.session() is None
res["latency_ms"] = sess.latency_ms(50)
print("RESULT " + json.dumps(res))
"""

LINK = SETUP + r"""
packets = [bytes.fromhex(h) for h in json.loads(Path(sys.argv[5]).read_text())]
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a free port for the receiver
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
s.live_source, s.capture_model = "camera", "person.npz"
try:  # a camera needs OpenCV, which only the platform zips carry
    res = {"camera": sorted(bpy.ops.facemap.live())}
except RuntimeError as e:
    res = {"camera": str(e)}
res["camera_status"], res["mapped"] = s.status, len(s.mapping)
s.live_source, s.live_port = "livelink", port
res.update(start=sorted(bpy.ops.facemap.live()), core=live.core("live.livelink").__name__)
sess = live.session()
describe = lambda x: {"subject": x[0].subject, "frame": x[0].frame}
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the phone: the app's packets over loopback
tx.sendto(packets[0], ("127.0.0.1", port))
res["first"] = ticks(sess, lambda seen: len(seen) >= 1)
res["record"] = sorted(bpy.ops.facemap.live_record())
for p in packets[1:]:
    tx.sendto(p, ("127.0.0.1", port))
    time.sleep(0.002)
    sess.tick()
res["during"] = ticks(sess, lambda seen: sess.feed.rx.received >= len(packets))
res["stop_record"] = sorted(bpy.ops.facemap.live_record())
res["status"], res["filepath"] = s.status, s.filepath
res["curves"] = curves(obj, bake)
res["stop"] = sorted(bpy.ops.facemap.live())
print("RESULT " + json.dumps(res))
"""


def build_zip(out: Path, platform: bool) -> Path:
    args = ["--wheels", str(WHEELS), "--platform", "linux-x64"] if platform else ["--no-smoke"]
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_addon.py"), *args, "-o", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    (z,) = out.glob("facemap-*-linux_x64.zip" if platform else "facemap-*.*.*.zip")
    return z


@pytest.fixture(scope="module")
def linux_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_zip(tmp_path_factory.mktemp("dist"), platform=True)


@pytest.fixture(scope="module")
def thin_zip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The numpy-only zip: no OpenCV, no scipy (Live Link needs neither)."""
    return build_zip(tmp_path_factory.mktemp("dist"), platform=False)


def run_blender(script: str, args: list[object], tmp_path: Path, blender_python: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(HOME=str(tmp_path / "home"), PYTHONNOUSERSITE="1")
    if blender_python is None:
        env["PYTHONPATH"] = str(only_bpy_and_numpy(tmp_path / "site"))
        cmd = [sys.executable, "-S", "-s"]
    else:  # its own venv: bpy and numpy only
        cmd = [blender_python, "-s"]
    r = subprocess.run([*cmd, "-c", script, *map(str, args)], capture_output=True, text=True, env=env, cwd=tmp_path)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    assert r.returncode == 0 and lines, r.stdout[-3000:] + r.stderr[-3000:]
    return json.loads(lines[-1][len("RESULT "):])


def keyframe_curves(take: Path, tmp_path: Path, *head: str) -> dict:
    """``facemap keyframe TAKE`` on a fresh default head, its baked curves read back with this repository's bpy."""
    r = subprocess.run([*FACEMAP, "keyframe", str(take), *head, "-o", str(tmp_path / "cli.blend")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-c", READ_CLI_ALL_CURVES, str(tmp_path / "cli.blend"),
                        str(tmp_path / "cli.json")], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads((tmp_path / "cli.json").read_text())


def assert_same_curves(got: dict, want: dict) -> None:
    assert sorted(got) == sorted(want) and want
    for k, keys in want.items():
        g, w = np.array(got[k]), np.array(keys)
        assert g.shape == w.shape, k
        np.testing.assert_array_equal(g[:, 0], w[:, 0], err_msg=k)  # the same frames keyed
        np.testing.assert_allclose(g[:, 1], w[:, 1], rtol=0, atol=1e-6, err_msg=k)


@needs_wheels
@pytest.mark.parametrize("blender_python", [None, *OTHER_BPY], ids=["this-bpy", *OTHER_BPY])
def test_live_on_a_video_camera_sets_the_values_and_records_the_take_keyframe_bakes(
        linux_zip: Path, tmp_path: Path, action_model_path: Path, blender_python: str | None) -> None:
    from facemap_core.io.trajectories import read_trajectories
    from facemap_core.synth import make_take, write_take

    write_take(make_take(TEST_IDENTITY, "performance", n_frames=150), tmp_path / "take")  # 6 s at 25 fps
    video = tmp_path / "take" / "video.mp4"
    out = tmp_path / "takes"
    out.mkdir()
    res = run_blender(CAMERA, [linux_zip, "default", 25, out, action_model_path, video], tmp_path, blender_python)

    assert res["start"] == ["FINISHED"] and res["mapped"] > 0 and res["ended"]
    assert res["record"] == ["FINISHED"] and res["stop_record"] == ["FINISHED"], res["status"]
    assert len(res["before"]) == 3 and len(res["during"]) >= 5, (len(res["during"]), res["status"])
    rec = Path(res["recording"])
    assert rec.parent == out and rec.name == "live_001.csv" and res["filepath"] == str(rec)
    assert res["take"] == "live_001" and res["status"].startswith("Recorded ") and "FaceMap_live_001" in res["status"]
    assert (out / "live_001.landmarks.csv").exists()  # the stand-in camera's fit, for Show Fit

    # the take's curves are facemap keyframe's of the recorded CSV: the same bake, the same lost-frame policy
    want = keyframe_curves(rec, tmp_path)
    assert any(k.startswith("rotation_euler") for k in want) and any(k.startswith("key_blocks") for k in want)
    assert_same_curves(res["curves"], want)

    # what each tick set is the recorded take's bake at that sample's frame (the filter is off)
    traj = read_trajectories(rec)
    first, t0 = int(traj.frames[0]), float(traj.time_s[0])
    compared = 0
    for tick in res["during"]:
        sample = tick["last"]
        if sample["state"] != "tracking" or sample["index"] not in set(traj.frames.tolist()):
            continue  # the one sample tracked before the take began
        frame = 1 + sample["index"] - first if abs(traj.fps - 25) < 1e-6 else 1 + (sample["time_s"] - t0) * 25
        for path, keys in want.items():
            k = np.array(keys)
            live = tick["rot"][int(path[-2])] if path.startswith("rotation_euler") else \
                tick["keys"][path.split('"')[1]]
            assert live == pytest.approx(float(np.interp(frame, k[:, 0], k[:, 1])), abs=2e-5), (path, frame)
        compared += 1
    assert compared >= len(res["during"]) - 1
    moved = max(float(np.ptp(np.array(v)[:, 1])) for v in want.values())
    assert moved > 0.05  # the take moves the face
    assert 0 < res["latency_ms"] < 10_000


@pytest.mark.parametrize("blender_python", [None, *OTHER_BPY], ids=["this-bpy", *OTHER_BPY])
def test_live_link_packets_from_a_loopback_sender_drive_the_keys_and_record_the_take_keyframe_bakes(
        thin_zip: Path, tmp_path: Path, blender_python: str | None) -> None:
    """Through the numpy-only zip (no OpenCV): what the iPhone app sends, over 127.0.0.1."""
    from facemap_core.io.livelinkface import read_livelinkface_take

    n = 75  # 1.25 s at 60 fps: the Live Link Face CSV's rate is read from its timecodes' frame numbers
    t = np.arange(n) / 60.0
    frames = [{"JawOpen": 0.6, "EyeBlinkLeft": 0.25, "MouthSmileRight": 0.8, "HeadYaw": 18 / 180}]
    frames += [{"JawOpen": 0.5 + 0.4 * np.sin(3 * x), "EyeBlinkLeft": x / t[-1], "BrowInnerUp": 0.3 * np.cos(2 * x) ** 2,
                "HeadYaw": 10 * np.sin(2 * x) / 180, "HeadPitch": 4 / 180, "HeadRoll": -3 * x / 180} for x in t]
    packets = [app_packet(v, 3_000_000 + i).hex() for i, v in enumerate(frames)]
    (tmp_path / "packets.json").write_text(json.dumps(packets))
    out = tmp_path / "takes"
    out.mkdir()
    res = run_blender(LINK, [thin_zip, "arkit", 60, out, tmp_path / "packets.json"], tmp_path, blender_python)

    assert "cannot track" in res["camera"] and "zip for your platform" in res["camera"]
    assert res["camera_status"].startswith("Live failed:")
    assert res["mapped"] == 0  # refused before anything changed
    assert res["start"] == ["FINISHED"] and res["core"].endswith("_vendor.facemap_core.live.livelink")
    (first,) = res["first"]
    want = {"jawOpen": 0.6, "eyeBlink_L": 0.25, "mouthSmile_R": 0.8, "browInnerUp": 0.0, "eyeBlink_R": 0.0}
    for k, v in want.items():  # by ARKit name; the app's Left is the face's own left, as eyeBlink_L's
        assert first["keys"][k] == pytest.approx(v, abs=1e-6), k
    np.testing.assert_allclose(first["rot"], [0, 0, np.radians(18)], atol=1e-6)  # yaw about +Z
    assert res["record"] == ["FINISHED"] and res["stop_record"] == ["FINISHED"], res["status"]
    rec = out / "livelink_001.csv"
    assert res["filepath"] == str(rec) and res["status"].startswith(f"Recorded {n} frames into livelink_001.csv")
    take = read_livelinkface_take(rec)  # the packets received while recording, at their own frame times
    assert take.fps == 60 and len(take) == n
    np.testing.assert_allclose(take.shapes["JawOpen"], [f["JawOpen"] for f in frames[1:]], atol=1e-6)
    assert_same_curves(res["curves"], keyframe_curves(rec, tmp_path, "--head", "arkit"))
