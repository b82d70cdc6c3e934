"""Live in the add-on (the bpy module, headless; the test calls the timer's tick itself): Live Link Face packets
from a loopback sender drive an ARKit head's keys and its head bone and Stop puts them back; a video played as
the camera drives the keys through the mapping table, which may change while Live runs; bad input is refused
before anything changes; the panel draws the Live box. The installed zips in Blender 4.2 and 5.0, Record and
its bake against ``facemap keyframe``: tests/test_addon_live_zip.py."""

from __future__ import annotations

import socket
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bpy_scene import addon, fresh  # noqa: E402, F401
from conftest import TEST_IDENTITY  # noqa: E402
from test_blender_addon import _FakeLayout  # noqa: E402
from test_livelink import app_packet, free_udp_port  # noqa: E402

from blender_addon import headless as fm  # noqa: E402
from blender_addon import live  # noqa: E402
from facemap_core.targets.head_rotation import head_matrices  # noqa: E402

pytestmark = pytest.mark.blender


@pytest.fixture(autouse=True)
def no_session_left(fresh: None) -> object:  # noqa: F811  (after the fresh scene)
    yield
    sess = live.session()
    if sess is not None:
        sess.stop(bake=False)
    assert live.session() is None


def tick_until(cond: object, limit: float = 60.0) -> None:
    """What Blender's timer does every few milliseconds: one tick of the running session."""
    sess = live.session()
    end = time.monotonic() + limit
    while not cond():
        assert sess is not None and not sess.ended, sess and bpy.context.object.facemap.status
        assert time.monotonic() < end, "gave up waiting"
        sess.tick()
        time.sleep(0.003)


def keys(obj: bpy.types.Object) -> dict[str, float]:
    return {kb.name: kb.value for kb in obj.data.shape_keys.key_blocks}


def rig(head: bpy.types.Object) -> tuple[bpy.types.Object, bpy.types.PoseBone]:
    """An armature with a bone up the neck, rolled (not the world's axes), parent of ``head``."""
    arm_data = bpy.data.armatures.new("Rig")
    arm = bpy.data.objects.new("Rig", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    b = arm_data.edit_bones.new("neck.head")
    b.head, b.tail, b.roll = (0, 0.1, -0.9), (0, 0.1, 0.4), 0.4
    bpy.ops.object.mode_set(mode="OBJECT")
    head.parent = arm
    bpy.context.view_layer.objects.active = head
    return arm, arm.pose.bones["neck.head"]


def test_live_link_packets_drive_the_arkit_keys_and_the_head_bone_and_stop_puts_them_back() -> None:
    head = fm.make_default_head("Head", arkit=True)
    arm, pb = rig(head)
    assert pb.rotation_mode == "QUATERNION"  # a pose bone's default: Live leaves the mode as it is
    for kb in head.data.shape_keys.key_blocks[1:]:
        kb.value = 0.05
    head.shape_key_add(name="wrinkles", from_mix=False).value = 0.4  # no ARKit name: left alone
    before, rest_q = keys(head), tuple(pb.rotation_quaternion)
    rest = np.array((arm.matrix_world @ pb.bone.matrix_local).to_3x3().normalized())
    s = head.facemap
    port = free_udp_port()
    s.live_source, s.live_port, s.head_bone = "livelink", port, "neck.head"
    assert bpy.ops.facemap.live() == {"FINISHED"}
    sess = live.session()
    assert sess is not None and "UDP port" in sess.label
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sent = {"JawOpen": 0.6, "EyeBlinkLeft": 0.25, "MouthSmileRight": 0.8, "BrowInnerUp": 0.5,
                "HeadYaw": 20 / 180, "HeadPitch": -10 / 180, "HeadRoll": 5 / 180}
        tx.sendto(app_packet(sent, 3_000_000), ("127.0.0.1", port))
        tick_until(lambda: sess.applied >= 1)
        got = keys(head)
        want = {"jawOpen": 0.6, "eyeBlink_L": 0.25, "mouthSmile_R": 0.8, "browInnerUp": 0.5}
        for k, v in want.items():  # by ARKit name, the app's own left (eyeBlink_L is EyeBlinkLeft)
            assert got[k] == pytest.approx(v, abs=1e-6), k
        for k in ("eyeBlink_R", "mouthSmile_L", "browDown_L"):
            assert got[k] == pytest.approx(0.0, abs=1e-7), k
        assert got["wrinkles"] == pytest.approx(0.4) and got["mouthPucker"] == 0.0  # 0 in the packet
        bpy.context.view_layer.update()
        world = np.array((arm.matrix_world @ pb.matrix).to_3x3().normalized())
        np.testing.assert_allclose(world, head_matrices(np.array([[5.0, 20.0, -10.0]]))[0] @ rest, atol=1e-5)
        assert pb.rotation_mode == "QUATERNION" and tuple(pb.rotation_quaternion) != rest_q
        assert head.data.shape_keys.animation_data is None  # without keys
        # the phone loses the face: its packets carry no values, and the rig keeps the last ones
        tx.sendto(app_packet({}, 3_000_001, face=False), ("127.0.0.1", port))
        tick_until(lambda: sess.state == "no face")
        assert keys(head)["jawOpen"] == pytest.approx(0.6, abs=1e-6)
        assert "no face" in sess.describe() and "Esc stops" in sess.describe()
    finally:
        tx.close()
    assert bpy.ops.facemap.live() == {"FINISHED"}  # pressed again: stops
    assert live.session() is None and sess.ended and s.status.startswith("Live stopped")
    assert keys(head) == pytest.approx(before, abs=1e-7)
    assert tuple(pb.rotation_quaternion) == pytest.approx(rest_q) and pb.rotation_mode == "QUATERNION"
    assert not bpy.data.actions  # nothing was keyed


def test_a_video_as_the_camera_drives_the_keys_through_the_table_and_the_object(action_model_path: Path,
                                                                              tmp_path: Path) -> None:
    """The filter off, each tick's key values are the mapping of the tracker's values (Eq. 1's weights), the head
    turns the object in world axes, and a gain changed in the table applies from the next sample on."""
    from facemap_core.synth import make_take, write_take

    out = tmp_path / "take"
    write_take(make_take(TEST_IDENTITY, "performance", n_frames=125), out)  # 5 s at 25 fps
    head = fm.make_default_head("Head")
    bpy.context.view_layer.objects.active = head
    before = keys(head)
    s = head.facemap
    s.live_source, s.capture_video, s.capture_model, s.live_smooth = "video", str(out / "video.mp4"), \
        str(action_model_path), False
    assert bpy.ops.facemap.live() == {"FINISHED"}
    sess = live.session()
    rows = {it.shape_key: it for it in s.mapping}  # the empty table was auto-mapped by name
    assert {"smile", "frown", "left_brow_raise"} <= set(rows) and "auto-mapped" in s.status

    def weight(sample: object, key: str) -> float:  # Eq. 1's w for the key's '+' row: clip(gain * v+, 0, 1)
        it = next(it for it in s.mapping if it.shape_key == key and it.side == "positive")
        v = sample.values[list(sample.actions).index(it.action)]
        return float(np.clip(it.gain * max(v, 0.0) + it.offset, it.clamp_min, it.clamp_max))

    seen: list[tuple[object, dict[str, float], np.ndarray]] = []

    def step() -> bool:
        if sess.tick():
            seen.append((sess.last, keys(head), np.array(head.rotation_euler.to_matrix())))  # no parent, at rest
        return len(seen) >= 4

    tick_until(step)
    for sample, got, world in seen:
        assert np.array_equal(sample.values, sample.raw) or sample.state != "tracking"  # the filter is off
        for key in ("smile", "frown", "surprised_forehead"):
            assert got[key] == pytest.approx(weight(sample, key), abs=1e-6), key
        np.testing.assert_allclose(world, head_matrices(sample.head[None])[0], atol=1e-5)
    rows["smile"].gain, rows["smile"].offset = 0.5, 0.25  # the table's edit reaches the next tick
    n = len(seen)
    tick_until(lambda: step() and len(seen) >= n + 3)
    for sample, got, _ in seen[n + 1:]:
        assert got["smile"] == pytest.approx(weight(sample, "smile"), abs=1e-6)
        assert got["smile"] >= 0.25  # the offset shows whatever the frame's smile
    assert head.data.shape_keys.animation_data is None and head.animation_data is None  # without keys
    assert live.session() is sess and not sess.ended
    s.live_folder = str(tmp_path)
    assert bpy.ops.facemap.live_record() == {"FINISHED"} and sess.recording == tmp_path / "live_001.csv"
    while not sess.ended:  # the video ends while recording: Live stops, and the take is kept and baked
        sess.tick()
        time.sleep(0.003)
    assert live.session() is None and s.status.startswith("Live stopped: video.mp4 ended. Recorded ")
    assert (tmp_path / "live_001.csv").exists() and s.filepath == str(tmp_path / "live_001.csv")
    act = head.data.shape_keys.animation_data.action
    assert act.name == "FaceMap_live_001" and head.animation_data.action.name == "FaceMap_live_001_head"
    assert bpy.ops.facemap.clear() == {"FINISHED"}  # what Clear puts back is the mesh before Live
    assert tuple(head.rotation_euler) == (0.0, 0.0, 0.0) and keys(head) == pytest.approx(before)


def test_what_cannot_work_is_refused_before_anything_changes(tmp_path: Path, action_model_path: Path) -> None:
    blob = bpy.data.objects.new("Blob", bpy.data.meshes.new("Blob"))  # shape keys with no ARKit name
    bpy.context.scene.collection.objects.link(blob)
    blob.data.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    blob.shape_key_add(name="Basis", from_mix=False)
    blob.shape_key_add(name="bulge", from_mix=False)
    bpy.context.view_layer.objects.active = blob
    with pytest.raises(RuntimeError, match="ARKit name"):
        blob.facemap.live_source = "livelink"
        bpy.ops.facemap.live()
    plain = fm.make_default_head("Plain")  # FaceMap's action names
    bpy.context.view_layer.objects.active = plain
    s = plain.facemap
    cases = [
        (dict(live_source="video", capture_model=str(action_model_path), capture_video=""), "choose"),
        (dict(live_source="video", capture_model=str(action_model_path), capture_video=str(tmp_path / "no.mp4")),
         "no such video file"),
        (dict(live_source="camera", capture_model=str(tmp_path / "none.npz")), "no such model file"),
        (dict(live_source="camera", capture_model=str(action_model_path), head_bone="skull"), "no armature"),
    ]
    for settings, message in cases:
        for k, v in settings.items():
            setattr(s, k, v)
        with pytest.raises(RuntimeError, match=message):
            bpy.ops.facemap.live()
        assert s.status.startswith("Live failed:") and message in s.status
        assert live.session() is None and len(s.mapping) == 0  # not even auto-mapped
        s.head_bone = ""
    arkit = fm.make_default_head("Arkit", arkit=True)
    bpy.context.view_layer.objects.active = arkit
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("0.0.0.0", 0))
        arkit.facemap.live_source, arkit.facemap.live_port = "livelink", taken.getsockname()[1]
        with pytest.raises(RuntimeError, match="cannot listen on UDP"):
            bpy.ops.facemap.live()
    assert live.session() is None


def test_the_panel_draws_the_live_box_while_live_runs() -> None:
    head = fm.make_default_head("Head", arkit=True)
    bpy.context.view_layer.objects.active = head
    head.facemap.live_source, head.facemap.live_port = "livelink", free_udp_port()

    def draw() -> list:
        log: list = []
        ctx = SimpleNamespace(object=head, scene=bpy.context.scene, region=None)
        bpy.types.VIEW3D_PT_facemap.draw(SimpleNamespace(layout=_FakeLayout(log)), ctx)
        return log

    log = draw()
    assert {"facemap.live", "facemap.live_record"} <= {x[1] for x in log if x[0] == "operator"}
    assert {"live_source", "live_port", "live_folder"} <= {x[1] for x in log if x[0] == "prop"}
    bpy.ops.facemap.live()
    text = " ".join(x[1] for x in draw() if x[0] == "label")  # the status line, wrapped to the panel
    assert "waiting for packets on UDP port" in text and "Esc stops" in text
    live.session().stop()
    text = " ".join(x[1] for x in draw() if x[0] == "label")
    assert "Esc stops" not in text and "Live stopped" in text
