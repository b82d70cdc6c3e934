"""Head rotation in Blender (bpy, headless): keyed onto the mesh object or a named bone, with the axes and
signs of ``targets.head_rotation``, switchable off, Eq. 1's shape keys untouched, and Clear restoring the rest."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bpy_scene import addon, fresh  # noqa: E402, F401

from blender_addon import headless as fm  # noqa: E402
from facemap_core.actions import ACTIONS  # noqa: E402
from facemap_core.cli.main import main as cli_main  # noqa: E402
from facemap_core.errors import FaceMapError  # noqa: E402
from facemap_core.io.livelinkface import livelinkface_head, write_livelinkface  # noqa: E402
from facemap_core.io.trajectories import HEAD_COLUMNS, Trajectories, write_trajectories  # noqa: E402
from facemap_core.targets import mapping as M  # noqa: E402
from facemap_core.targets.head_rotation import head_matrices  # noqa: E402

pytestmark = pytest.mark.blender
N = 40


@pytest.fixture(autouse=True)
def at_25_fps(fresh: None) -> None:  # noqa: F811  (after the fresh scene)
    bpy.context.scene.render.fps, bpy.context.scene.render.fps_base = 25, 1.0


def angles(n: int = N) -> np.ndarray:
    """(n, 3) roll, yaw, pitch in degrees: three different smooth curves, up to about 20 degrees."""
    t = np.arange(n) / 25.0
    return np.stack([8 * np.sin(2 * np.pi * 0.7 * t), 20 * np.sin(2 * np.pi * 0.4 * t + 1),
                     12 * np.cos(2 * np.pi * 0.5 * t)], axis=1)


def take(path: Path, head: bool = True, lost: tuple[int, ...] = ()) -> Path:
    frames = np.arange(N)
    t = np.arange(N) / 25.0
    vals = np.clip(np.stack([0.6 * np.sin(2 * np.pi * 0.3 * t + i) for i in range(len(ACTIONS))], axis=1), 0, 1)
    extra: dict[str, np.ndarray] = {}
    if head:
        a = angles()
        extra = {k: np.zeros(N) for k in HEAD_COLUMNS}
        extra.update(head_roll=a[:, 0], head_yaw=a[:, 1], head_pitch=a[:, 2])
        for f in lost:
            vals[f] = np.nan
            for k in extra:
                extra[k][f] = np.nan
    write_trajectories(path, Trajectories(frames, frames / 25.0, vals, ACTIONS, 25.0, extra))
    return path


def world_rotation(obj: bpy.types.Object, frame: int) -> np.ndarray:
    bpy.context.scene.frame_set(frame)
    return np.array(obj.matrix_world.to_3x3().normalized())


def eq1_local(obj: bpy.types.Object, frame: int) -> float:
    """|evaluated - Eq. 1| at ``frame``, in the mesh's own coordinates (the head rotation is the object's)."""
    basis, targets = fm.key_block_coords(obj)
    names = list(targets)
    bpy.context.scene.frame_set(frame)
    w = np.array([obj.data.shape_keys.key_blocks[n].value for n in names])
    expected = M.eq1_blend(basis, np.stack([targets[n] for n in names]), w)
    return float(np.abs(fm.evaluated_vertices(obj, frame) - expected).max())


def test_object_rotation_keyed_with_signs_and_eq1_unaffected(tmp_path: Path) -> None:
    obj = fm.make_default_head("Head")
    traj = fm.load_trajectories(take(tmp_path / "t.csv"))
    result = fm.bake_trajectories(obj, traj)
    msg = fm.bake_take_head(obj, traj, M.Timing(), "t")
    assert "Keyed head rotation (40 keys" in msg
    from bpy_extras import anim_utils

    ad = obj.animation_data
    fcs = list(anim_utils.action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves)
    assert sorted((fc.data_path, fc.array_index) for fc in fcs) == [("rotation_euler", i) for i in range(3)]
    assert all(len(fc.keyframe_points) == N for fc in fcs)
    a = angles()
    nose = np.array(obj.data.shape_keys.reference_key.data[int(np.argmin(
        [v.co.y for v in obj.data.vertices]))].co)  # the most forward vertex: the nose tip
    for f in (1, 9, 23, 40):
        r = world_rotation(obj, f)
        np.testing.assert_allclose(r, head_matrices(a[f - 1])[0], atol=1e-5)
        assert eq1_local(obj, f) < 1e-5  # the shape keys are Eq. 1 whatever the head does
    # signs: yaw > 0 turns the nose to the subject's left (+X); pitch > 0 lifts it (+Z); roll > 0 tips the crown to +X
    for col, axis in ((1, 0), (2, 2)):
        one = np.zeros((1, 3))
        one[0, col] = 15.0
        assert (head_matrices(one)[0] @ nose)[axis] > nose[axis] + 0.05
    crown = head_matrices(np.array([[10.0, 0, 0]]))[0] @ np.array([0, 0, 1.0])
    assert crown[0] > 0.1
    # Clear removes both bakes and puts the head back at rest
    assert "head rotation" in fm.clear_bake(obj)
    assert obj.animation_data.action is None
    np.testing.assert_allclose(world_rotation(obj, 9), np.eye(3), atol=1e-6)
    assert result.n_frames == N


def test_bone_rotation_keyed_in_the_bones_axes(tmp_path: Path) -> None:
    head = fm.make_default_head("Head")
    arm_data = bpy.data.armatures.new("Rig")
    arm = bpy.data.objects.new("Rig", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    b = arm_data.edit_bones.new("neck.head")
    b.head, b.tail, b.roll = (0, 0.1, -0.9), (0, 0.1, 0.4), 0.4  # up the neck, rolled: not the world's axes
    bpy.ops.object.mode_set(mode="OBJECT")
    head.parent = arm
    pb = arm.pose.bones["neck.head"]
    traj = fm.load_trajectories(take(tmp_path / "t.csv"))
    with pytest.raises(FaceMapError, match="no such bone"):
        fm.bake_take_head(head, traj, M.Timing(), "t", bone="skull")
    msg = fm.bake_take_head(head, traj, M.Timing(), "t", bone="neck.head")
    assert "bone 'neck.head' of 'Rig'" in msg and head.animation_data is None  # the mesh object is not keyed
    rest = np.array((arm.matrix_world @ pb.bone.matrix_local).to_3x3().normalized())
    a = angles()
    for f in (5, 30):
        bpy.context.scene.frame_set(f)
        got = np.array((arm.matrix_world @ pb.matrix).to_3x3().normalized())
        np.testing.assert_allclose(got, head_matrices(a[f - 1])[0] @ rest, atol=1e-5)


def test_cli_keyframe_keys_head_and_no_head_and_plain_takes_bake_as_before(tmp_path: Path) -> None:
    out = tmp_path / "o.blend"
    assert cli_main(["keyframe", str(take(tmp_path / "h.csv", lost=(10, 11))), "-o", str(out)]) == 0
    with fm.quiet_blender():
        bpy.ops.wm.open_mainfile(filepath=str(out))
    obj = bpy.data.objects[fm.DEFAULT_HEAD_NAME]
    assert obj.animation_data.action.name == "FaceMap_h_head"
    bpy.context.scene.frame_set(11)  # a lost frame: bridged by the curve, as the shape keys are
    assert np.isfinite(np.array(obj.rotation_euler)).all() and abs(obj.rotation_euler.z) > 0
    for argv in (["keyframe", str(take(tmp_path / "n.csv")), "--no-head", "-o", str(tmp_path / "n.blend")],
                 ["keyframe", str(take(tmp_path / "p.csv", head=False)), "-o", str(tmp_path / "p.blend")]):
        assert cli_main(argv) == 0
        with fm.quiet_blender():
            bpy.ops.wm.open_mainfile(filepath=argv[-1])
        obj = bpy.data.objects[fm.DEFAULT_HEAD_NAME]
        assert obj.animation_data is None or obj.animation_data.action is None
        assert obj.data.shape_keys.animation_data.action is not None
    assert cli_main(["keyframe", str(tmp_path / "h.csv"), "--head-bone", "head", "-o",
                     str(tmp_path / "b.blend")]) == 2  # the default head has no armature
    assert not (tmp_path / "b.blend").exists()


def test_live_link_face_head_angles_are_keyed(tmp_path: Path) -> None:
    obj = fm.make_default_head("Head", arkit=True, arkit_spelling="apple")
    a = angles()
    t = np.arange(N) / 25.0
    head = livelinkface_head({"head_roll": a[:, 0], "head_yaw": a[:, 1], "head_pitch": a[:, 2]})
    path = tmp_path / "iphone.csv"
    write_livelinkface(path, t, {"JawOpen": np.linspace(0, 1, N)}, head=head, fps=25)
    llf = fm.load_trajectories(path)
    fm.bake_trajectories(obj, llf)
    assert "Keyed head rotation" in fm.bake_take_head(obj, llf, M.Timing(), "iphone")
    np.testing.assert_allclose(world_rotation(obj, 13), head_matrices(a[12])[0], atol=1e-5)
