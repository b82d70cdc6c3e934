"""Live Link Face CSV: the app's columns, the timecode, a round trip, errors with line numbers, and the
ARKit shapes a take drives (facemap_core.io.livelinkface, facemap_core.targets.arkit)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.cli.main import main as cli_main
from facemap_core.errors import FaceMapError
from facemap_core.io import livelinkface as llf
from facemap_core.io.trajectories import Trajectories, write_trajectories
from facemap_core.targets import arkit
from facemap_core.targets.automap import normalize_name

#: The header the Live Link Face app writes (File > Export take > CSV), as found in public importers of its
#: files (e.g. Blender/Unity/Dart readers that hard-code it): Timecode, BlendShapeCount, the 52 ARKit shapes
#: in the app's order (JawRight before JawLeft, MouthRight before MouthLeft, unlike Unreal's
#: EARFaceBlendShape enum), then the head and eye angles.
APP_HEADER = (
    "Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,EyeLookInLeft,EyeLookOutLeft,EyeLookUpLeft,"
    "EyeSquintLeft,EyeWideLeft,EyeBlinkRight,EyeLookDownRight,EyeLookInRight,EyeLookOutRight,EyeLookUpRight,"
    "EyeSquintRight,EyeWideRight,JawForward,JawRight,JawLeft,JawOpen,MouthClose,MouthFunnel,MouthPucker,"
    "MouthRight,MouthLeft,MouthSmileLeft,MouthSmileRight,MouthFrownLeft,MouthFrownRight,MouthDimpleLeft,"
    "MouthDimpleRight,MouthStretchLeft,MouthStretchRight,MouthRollLower,MouthRollUpper,MouthShrugLower,"
    "MouthShrugUpper,MouthPressLeft,MouthPressRight,MouthLowerDownLeft,MouthLowerDownRight,MouthUpperUpLeft,"
    "MouthUpperUpRight,BrowDownLeft,BrowDownRight,BrowInnerUp,BrowOuterUpLeft,BrowOuterUpRight,CheekPuff,"
    "CheekSquintLeft,CheekSquintRight,NoseSneerLeft,NoseSneerRight,TongueOut,HeadYaw,HeadPitch,HeadRoll,"
    "LeftEyeYaw,LeftEyePitch,LeftEyeRoll,RightEyeYaw,RightEyePitch,RightEyeRoll"
).split(",")


def take(n: int = 60, fps: float = 25.0, t0: float = 0.0) -> Trajectories:
    fr = np.arange(n)
    v = np.zeros((n, len(ACTIONS)))
    v[:, ACTIONS.index("smile")] = np.linspace(0, 1, n)
    v[:, ACTIONS.index("surprised_forehead")] = 0.5 + 0.4 * np.sin(fr / 7)
    v[:, ACTIONS.index("left_brow_raise")] = 0.6 * np.sin(fr / 5)  # signed: negative part lowers the brow
    v[:, ACTIONS.index("right_brow_lower")] = 0.3
    return Trajectories(fr, t0 + fr / fps, v, ACTIONS, fps)


def test_header_is_the_apps() -> None:
    assert list(llf.HEADER) == APP_HEADER
    assert len(llf.ARKIT_SHAPES) == 52 and len(set(llf.ARKIT_SHAPES)) == 52
    assert len({normalize_name(n) for n in llf.ARKIT_SHAPES}) == 52  # no two columns match the same key


def test_round_trip_and_timecode(tmp_path: Path) -> None:
    tr = take(60, 25.0, t0=3599.5)  # crosses an hour
    p = tmp_path / "take.csv"
    curves = arkit.write_take_livelinkface(p, tr)
    lines = p.read_text().splitlines()
    assert lines[0].split(",") == APP_HEADER
    assert len(lines) == 1 + len(tr)
    assert lines[1].startswith("00:59:59:12.500,61,") and lines[14].startswith("01:00:00:00.500,61,")
    assert llf.is_livelinkface(p)
    t, shapes, head = llf.read_livelinkface(p)
    np.testing.assert_allclose(t, tr.time_s, atol=1e-6)
    assert np.all(np.diff(t) > 0)
    assert set(shapes) == set(llf.ARKIT_SHAPES) and set(head) == set(llf.ANGLE_COLUMNS)
    for k in llf.ARKIT_SHAPES:
        np.testing.assert_allclose(shapes[k], curves.weights[k], atol=1e-4)
    assert all(np.all(v == 0) for v in head.values())


def test_mapped_shapes_carry_the_actions(tmp_path: Path) -> None:
    tr = take()
    w = arkit.arkit_curves(tr).weights
    smile = tr.column("smile")
    np.testing.assert_allclose(w["MouthSmileLeft"], smile, atol=1e-9)
    np.testing.assert_allclose(w["MouthSmileRight"], smile, atol=1e-9)
    raise_l = tr.column("left_brow_raise")
    # ARKit's Left is the subject's own left, as FaceMap's: left_brow_raise drives BrowOuterUpLeft
    np.testing.assert_allclose(w["BrowOuterUpLeft"],
                               np.clip(np.maximum(raise_l, 0) + tr.column("surprised_forehead"), 0, 1), atol=1e-9)
    np.testing.assert_allclose(w["BrowDownLeft"], np.maximum(-raise_l, 0), atol=1e-9)
    np.testing.assert_allclose(w["BrowDownRight"], 0.3, atol=1e-9)
    np.testing.assert_allclose(w["BrowInnerUp"], tr.column("surprised_forehead"), atol=1e-9)
    driven = {"MouthSmileLeft", "MouthSmileRight", "MouthFrownLeft", "MouthFrownRight", "BrowDownLeft",
              "BrowDownRight", "BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight", "NoseSneerLeft", "NoseSneerRight"}
    for k in set(llf.ARKIT_SHAPES) - driven:
        assert np.all(w[k] == 0), k


def test_lost_frames_follow_the_policy() -> None:
    tr = take()
    tr.values[20:23] = np.nan  # a short gap: 'auto' bridges it linearly
    w = arkit.arkit_curves(tr).weights["MouthSmileLeft"]
    np.testing.assert_allclose(w[20:23], np.interp([20, 21, 22], [19, 23], tr.values[[19, 23], 1]), atol=1e-9)
    w0 = arkit.arkit_curves(tr, timing=arkit.Timing(lost="neutral")).weights["MouthSmileLeft"]
    assert np.all(w0[20:23] == 0)


def test_bad_rows_name_the_line(tmp_path: Path) -> None:
    p = tmp_path / "bad.csv"
    llf.write_livelinkface(p, np.arange(5) / 30, {"eyeBlinkLeft": np.full(5, 0.5)}, fps=30)
    lines = p.read_text().splitlines()
    p.write_text("\n".join(lines[:3] + [lines[3] + ",0.1"] + lines[4:]) + "\n")
    with pytest.raises(FaceMapError, match=r"bad\.csv:4: row has 64 fields but the header has 63"):
        llf.read_livelinkface(p)
    cells = lines[2].split(",")
    cells[5] = "oops"
    p.write_text("\n".join(lines[:2] + [",".join(cells)] + lines[3:]) + "\n")
    with pytest.raises(FaceMapError, match=r"bad\.csv:3: EyeLookOutLeft: not a number: 'oops'"):
        llf.read_livelinkface(p)
    p.write_text("\n".join(lines[:2] + ["00:00:xx:01.000" + lines[2][15:]] + lines[3:]) + "\n")
    with pytest.raises(FaceMapError, match=r"bad\.csv:3: timecode"):
        llf.read_livelinkface(p)
    with pytest.raises(FaceMapError, match="not a Live Link Face blendshape column"):
        llf.write_livelinkface(p, np.arange(2.0), {"smile": np.zeros(2)})


def test_cli_export_livelinkface(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_trajectories(tmp_path / "a.csv", take(30, 30.0))
    assert cli_main(["export", str(tmp_path / "a.csv"), "-o", str(tmp_path / "out"), "--format", "livelinkface"]) == 0
    out = tmp_path / "out" / "a_livelinkface.csv"
    t, shapes, _ = llf.read_livelinkface(out)
    np.testing.assert_allclose(t, np.arange(30) / 30.0, atol=1e-6)
    assert shapes["MouthSmileLeft"][-1] == pytest.approx(1.0, abs=1e-6)
    assert "11 of 52 ARKit shapes" in capsys.readouterr().out


def test_plan_livelinkface_matches_names() -> None:
    n = 31
    t = np.arange(n) / 30.0
    tk = llf.LiveLinkFaceTake(t, {"EyeBlinkLeft": np.linspace(0, 1, n), "JawOpen": np.full(n, 0.25),
                                  "TongueOut": np.full(n, 0.5)}, {"HeadYaw": np.zeros(n)}, 30.0)
    plan = arkit.plan_livelinkface(tk, ["eyeBlink_L", "jawOpen", "mouthSmileLeft"], scene_fps=24.0)
    assert set(plan.weights) == {"eyeBlink_L", "jawOpen"}
    assert len(plan.frames) == 25 and plan.frames[0] == 1
    np.testing.assert_allclose(plan.weights["eyeBlink_L"], np.arange(25) / 24.0, atol=1e-9)
    assert any("TongueOut" in n for n in plan.notes)
