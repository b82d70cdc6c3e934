"""The chain as a user runs it: each command's output is the next command's input (fit -> keyframe, export,
retarget, report, montage), on a take whose model lacks most actions and whose video loses the face twice."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.io.trajectories import read_trajectories

FACEMAP = [sys.executable, "-m", "facemap_core.cli"]
LABELLED = ("smile", "left_brow_raise")
SHORT_GAP = (40, 46)  # 6 frames, 0.24 s at 25 fps: bridged
LONG_GAP = (100, 125)  # 25 frames, 1 s: held

READ_BLEND = """
import json, sys
import bpy
from blender_addon import bake
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
obj = bpy.data.objects["FaceMapHead"]
frames, w = bake.read_baked_weights(obj)
s = bpy.context.scene
print(json.dumps({"frames": frames.tolist(), "keys": {k: v.tolist() for k, v in w.items()},
                  "camera": s.camera is not None, "lights": sum(o.type == "LIGHT" for o in s.objects),
                  "engine": s.render.engine, "fps": s.render.fps / s.render.fps_base}))
"""


def run(*args: object, ok: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
    assert (p.returncode == 0) == ok, f"facemap {' '.join(map(str, args))}: rc {p.returncode}\n{p.stderr}"
    return p


def blank_video(src: Path, dst: Path, gaps: list[tuple[int, int]]) -> int:
    """Copy ``src`` with the frames of each [a, b) gap replaced by a plain grey image (no face)."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS)
    out = None
    n = 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        if out is None:
            out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, (img.shape[1], img.shape[0]))
        if any(a <= n < b for a, b in gaps):
            img = np.full_like(img, 90)
        out.write(img)
        n += 1
    out.release()
    return n


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory, synth_training: Path, synth_performance: Path) -> Path:
    d = tmp_path_factory.mktemp("chain")
    labels = json.loads((synth_training / "labels.json").read_text())
    labels["actions"] = {k: v for k, v in labels["actions"].items() if k in ("neutral", *LABELLED)}
    (d / "labels.json").write_text(json.dumps(labels))
    blank_video(synth_performance / "video.mp4", d / "perf.mp4", [SHORT_GAP, LONG_GAP])
    run("build", "--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv",
        "--labels", d / "labels.json", "-o", d / "model.npz")
    run("fit", d / "model.npz", d / "perf.mp4", "-o", d / "traj.csv")
    return d


def test_fit_writes_nan_columns_and_lost_rows(chain: Path) -> None:
    t = read_trajectories(chain / "traj.csv")
    have = [a for a in ACTIONS if np.isfinite(t.column(a)).any()]
    assert have == list(LABELLED)
    lost = t.extra["lost"].astype(bool)
    assert lost[SHORT_GAP[0]:SHORT_GAP[1]].all() and lost[LONG_GAP[0]:LONG_GAP[1]].all()
    assert not np.isfinite(t.column("smile")[lost]).any()


def test_keyframe_bakes_fit_output_with_the_lost_frame_policy(chain: Path) -> None:
    p = run("keyframe", chain / "traj.csv", "-o", chain / "take.blend")
    out = p.stdout + p.stderr
    absent = [a for a in ACTIONS if a not in LABELLED]
    assert out.count(absent[0]) >= 1 and "no channel" in out, out
    assert "frames are lost" in out
    r = subprocess.run([sys.executable, "-c", READ_BLEND, str(chain / "take.blend")], capture_output=True,
                       text=True, check=True)
    info = json.loads(r.stdout.strip().splitlines()[-1])
    assert set(info["keys"]) == {"smile", "left_brow_raise", "left_brow_lower"}  # + the raise's negative side
    assert info["camera"] and info["lights"] >= 1 and info["engine"] == "BLENDER_WORKBENCH", info
    assert info["fps"] == pytest.approx(25.0)  # a fresh scene takes the take's rate: one key per frame
    frames = np.asarray(info["frames"]) - 1  # scene frame 1 is take frame 0
    assert not np.isin(np.arange(*SHORT_GAP), frames).any(), "no key on a short gap"
    inside = np.arange(LONG_GAP[0], LONG_GAP[1] - 1)
    assert not np.isin(inside, frames).any() and LONG_GAP[1] - 1 in frames, "a long gap holds to its last frame"
    smile = np.asarray(info["keys"]["smile"])
    k_before = int(np.nonzero(frames == LONG_GAP[0] - 1)[0][0])
    assert smile[k_before + 1] == pytest.approx(smile[k_before])


def test_export_retarget_and_report_read_fit_output(chain: Path, synth_training: Path) -> None:
    run("export", chain / "traj.csv", "-o", chain / "exports")
    ex = chain / "exports"
    assert (ex / "traj.glb").read_bytes()[:4] == b"glTF"
    assert (ex / "traj.fbx").read_bytes()[:18] == b"Kaydara FBX Binary"
    header = (ex / "traj_weights.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "frame" and set(header[1:]) == {"smile", "left_brow_raise", "left_brow_lower"}
    run("retarget", chain / "traj.csv", "--model", chain / "model.npz", "-o", chain / "target.mp4")
    cap = cv2.VideoCapture(str(chain / "target.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(read_trajectories(chain / "traj.csv"))
    tr = synth_training
    rep = run("report", chain / "model.npz", "--video", tr / "video.mp4", "--landmarks", tr / "landmarks.csv",
              "--labels", chain / "labels.json", "--trajectories", chain / "traj.csv", "-o", chain / "report")
    doc = json.loads((chain / "report" / "report.json").read_text())
    m = np.array(doc["orthogonality"], dtype=float)
    assert np.isfinite(np.diag(m)).sum() == len(LABELLED) and "report written" in rep.stdout


def test_montage_pairs_head_renders_with_the_take_by_time(chain: Path, synth_performance: Path) -> None:
    run("keyframe", chain / "traj.csv", "-o", chain / "head.blend", "--render", chain / "head", "--frames",
        "1:150:30", "--resolution", "64x64")
    run("retarget", chain / "traj.csv", "--model", chain / "model.npz", "-o", chain / "t2.mp4")
    run("montage", chain / "perf.mp4", chain / "t2.mp4", "--head", chain / "head", "--png-dir", chain / "mont",
        "-o", chain / "mont.mp4")
    shown = sorted(int(p.stem.split("_")[-1]) for p in (chain / "mont").glob("montage_*.png"))
    assert shown == [0, 30, 60, 90, 120]  # the take frames of scene frames 1, 31, ... (25 fps scene)
    sheet = cv2.imread(str(chain / "mont" / "fig9_montage.png"))
    assert sheet is not None and sheet.std() > 5


def test_an_entirely_lost_take_is_a_clear_error(chain: Path, synth_performance: Path) -> None:
    blank_video(synth_performance / "video.mp4", chain / "blank.mp4", [(0, 10_000)])
    p = run("fit", chain / "model.npz", chain / "blank.mp4", "-o", chain / "none.csv", ok=False)
    assert "blank.mp4" in p.stderr and "found none" in p.stderr
    assert not (chain / "none.csv").exists()
    t = read_trajectories(chain / "traj.csv")
    rows = ["frame,time_s,smile,quality,lost"] + [f"{f},{f / 25:.6f},nan,0,1" for f in t.frames[:20]]
    (chain / "lost.csv").write_text("\n".join(rows) + "\n")
    p = run("keyframe", chain / "lost.csv", "-o", chain / "lost.blend", ok=False)
    assert "lost.csv" in p.stderr or "smile" in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and not (chain / "lost.blend").exists()
