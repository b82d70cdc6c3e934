"""The whole real chain as a user runs it, on person_c_take1 (``../shared/data``; skipped where absent).

Commands only (``python -m facemap_core.cli``), each output the next one's input: ``facemap label`` proposes
labels from the first half's reference landmarks (frames 0-381), ``facemap build --every 2`` (as
``scripts/walkthrough_real.sh`` does) builds the person's model from the first half, ``facemap fit`` tracks the
second half (frames 382-764, cut from the clip as "another take") with no landmarks, ``facemap keyframe --head
arkit`` bakes it onto the ARKit-named head (shape keys matched by name) and renders frames, and ``facemap export``
writes .blend, .glb, .fbx and a weights CSV. What a user would check: the baked smile and brow keys move where
the take's smiles and brow raises are (the reference landmarks' mouth-corner spread and brow height,
``geometric_measures``, as scripts/evaluate_real.py measures them), the renders show a face that changes, and
the exports open. And the walkthrough script resumes at any step and never replaces edited labels (with a
stand-in facemap command: no data needed).

Run with ``-s`` to see the measured numbers.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import stat
import struct
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import needs_real_data

from facemap_core.annotate.measures import geometric_measures
from facemap_core.io.landmark_formats import read_landmarks

REAL = (pytest.mark.realdata, pytest.mark.blender, needs_real_data,
        pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module"))

REPO = Path(__file__).resolve().parents[1]
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]
HALF = 382  # person_c_take1 has 765 frames: the first half is 0-381, the second 382-764
SMILE_KEYS = ("mouthSmile_L", "mouthSmile_R")
BROW_KEYS = ("browInnerUp", "browOuterUp_L", "browOuterUp_R")
JAW_KEYS = ("jawOpen",)  # the proposals find the first half's talking (jaw_open)
BLINK_KEYS = ("eyeBlink_L", "eyeBlink_R")  # the face's own left and right, as FaceMap's blinks
KEYS = (*SMILE_KEYS, *BROW_KEYS, *JAW_KEYS, *BLINK_KEYS)
BLINK = (425, 431)  # his one blink in the second half (both eyes; the reference lids close by about 40 %)
MIN_R_SMILE = 0.6
MIN_R_BROW = 0.85

READ_BLENDS = """
import json, sys
import bpy
from blender_addon import bake
out = {}
for path in sys.argv[1:]:
    bpy.ops.wm.open_mainfile(filepath=path)
    s = bpy.context.scene
    frames, w = bake.read_baked_weights(bpy.data.objects["FaceMapHead"])
    out[path] = {"frames": frames.tolist(), "keys": {k: v.tolist() for k, v in w.items()},
                 "fps": s.render.fps / s.render.fps_base, "engine": s.render.engine}
print(json.dumps(out))
"""


def run(*args: object) -> str:
    p = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
    assert p.returncode == 0, f"facemap {' '.join(map(str, args))}: rc {p.returncode}\n{p.stderr}"
    return p.stdout + p.stderr


def cut_video(src: Path, dst: Path, start: int) -> int:
    """Copy ``src`` from frame ``start`` on (what a user would do with a video editor); the frames written."""
    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS)
    out, n, i = None, 0, 0
    while True:
        ok, img = cap.read()
        if not ok:
            break
        if i >= start:
            if out is None:
                out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, (img.shape[1], img.shape[0]))
            out.write(img)
            n += 1
        i += 1
    cap.release()
    out.release()
    return n


def real(test: Callable) -> Callable:
    """The marks of the tests on real data."""
    for mark in REAL:
        test = mark(test)
    return test


def _r(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


@pytest.fixture(scope="module")
def chain(shared_data: Path, person_c_model: dict, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The chain's first two steps are conftest's ``person_c_model``: ``facemap label`` on frames 0-381's
    reference landmarks, then ``facemap build --every 2``."""
    d = tmp_path_factory.mktemp("real_chain")
    video, reference = shared_data / "person_c_take1.mp4", shared_data / "person_c_take1.landmarks68.csv"
    rows = reference.read_text().splitlines(keepends=True)
    assert person_c_model["first_half"].read_text() == "".join(rows[:1 + HALF])  # the header and frames 0-381
    shutil.copy(person_c_model["labels"], d / "labels.json")
    n_take = cut_video(video, d / "take2.mp4", HALF)
    out = {"dir": d, "take_frames": n_take}
    out["label"], out["build"] = person_c_model["label"], person_c_model["build"]
    out["fit"] = run("fit", person_c_model["model"], d / "take2.mp4", "-o", d / "take2.csv")
    out["keyframe"] = run("keyframe", d / "take2.csv", "--head", "arkit", "-o", d / "take2.blend",
                          "--render", d / "head_frames", "--frames", f"1:{n_take}:16")
    out["export"] = run("export", d / "take2.csv", "-o", d / "exports", "--head", "arkit")
    blends = [d / "take2.blend", d / "exports" / "take2.blend"]
    p = subprocess.run([sys.executable, "-c", READ_BLENDS, *map(str, blends)], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    read = json.loads(p.stdout.strip().splitlines()[-1])
    out["bake"], out["exported_bake"] = (read[str(b)] for b in blends)
    ref = read_landmarks(reference)
    neutral = json.loads((d / "labels.json").read_text())["neutral_frame"]
    assert neutral < HALF, "the neutral frame is proposed from the first half's landmarks"
    out["measures"] = geometric_measures(ref.points, "ibug68", ref.points[neutral])
    return out


def _baked(bake: dict, names: tuple[str, ...]) -> np.ndarray:
    return np.mean([bake["keys"][k] for k in names], axis=0)


@real
def test_labels_and_model_come_from_the_first_half(chain: dict) -> None:
    labels = json.loads((chain["dir"] / "labels.json").read_text())["actions"]
    assert labels["smile"] and labels["surprised_forehead"], chain["label"]
    assert max(e for segs in labels.values() for _, e in segs) < HALF
    assert chain["take_frames"] == 765 - HALF
    assert "tracked" in chain["fit"]


@real
def test_bake_moves_the_smile_and_brow_keys_where_the_take_smiles_and_raises_its_brows(chain: dict) -> None:
    bake = chain["bake"]
    assert set(bake["keys"]) == set(KEYS), chain["keyframe"]
    assert "auto-matched by name" in chain["keyframe"] and "smile -> mouthSmile_L + mouthSmile_R" in chain["keyframe"]
    assert bake["fps"] == pytest.approx(25.0) and bake["engine"] == "BLENDER_WORKBENCH"
    frames = np.asarray(bake["frames"])
    take = np.rint(frames).astype(int) - 1  # a fresh scene runs at the take's rate: scene frame 1 is take frame 0
    np.testing.assert_allclose(frames - 1, take, atol=1e-3)
    assert take.min() >= 0 and take.max() < chain["take_frames"]
    m = {k: v[HALF:][take] for k, v in chain["measures"].items()}  # the reference at the keyed frames
    smile, brow = _baked(bake, SMILE_KEYS), _baked(bake, BROW_KEYS)
    assert smile.min() >= 0 and smile.max() <= 1 and brow.min() >= 0 and brow.max() <= 1
    r_smile, r_brow = _r(smile, m["mouth_corner_spread"]), _r(brow, m["brow_height"])
    print(f"\n[real chain] {len(take)} keyed frames of {chain['take_frames']} (second half); baked "
          f"mouthSmile_L/R ~ mouth-corner spread r = {r_smile:.3f}, browInnerUp/browOuterUp_* ~ brow height "
          f"r = {r_brow:.3f}; {chain['fit'].strip().splitlines()[-1]}")
    assert r_smile >= MIN_R_SMILE
    assert r_brow >= MIN_R_BROW


@real
def test_bake_closes_the_heads_eyes_where_the_take_blinks(chain: dict) -> None:
    """The default head's lid closings are keyed, and shut its eyes at his blink only."""
    bake = chain["bake"]
    take = np.rint(np.asarray(bake["frames"])).astype(int) - 1 + HALF
    for key in BLINK_KEYS:
        v = np.asarray(bake["keys"][key])
        assert BLINK[0] <= take[np.argmax(v)] <= BLINK[1], (key, take[np.argmax(v)])
        assert v.max() > 0.5 and np.median(v) < 0.2, (key, v.max(), np.median(v))


@real
def test_rendered_frames_show_a_face_that_smiles(chain: dict) -> None:
    d, bake = chain["dir"] / "head_frames", chain["bake"]
    shown = json.loads((d / "render.json").read_text())["frames"]
    assert len(shown) >= 20
    images = {f: cv2.imread(str(d / f"frame_{f:04d}.png"), cv2.IMREAD_GRAYSCALE) for f in shown}
    for f, img in images.items():
        assert img is not None and img.std() > 10, f"rendered frame {f} is blank"
        assert (img > 20).mean() > 0.05, f"rendered frame {f} shows no head"
    frames = np.asarray(bake["frames"])
    at = {k: np.interp(shown, frames, np.asarray(v)) for k, v in bake["keys"].items()}  # the animation there
    smile = np.mean([at[k] for k in SMILE_KEYS], axis=0)
    total = np.sum([at[k] for k in (*SMILE_KEYS, *BROW_KEYS)], axis=0)  # the jaw and lids rest a little above 0
    smiling, neutral = shown[int(np.argmax(smile))], shown[int(np.argmin(total))]
    assert smile.max() > 0.2 and total.min() < 0.05, (smile.max(), total.min())
    diff = np.abs(images[smiling].astype(int) - images[neutral].astype(int))
    print(f"\n[real chain] smiling frame {smiling} (mouthSmile {smile.max():.2f}) vs neutral frame {neutral}: "
          f"{int((diff > 16).sum())} pixels differ")
    assert (diff > 16).sum() > 100


@real
def test_exports_open(chain: dict) -> None:
    ex = chain["dir"] / "exports"
    glb = (ex / "take2.glb").read_bytes()
    magic, version, length = struct.unpack_from("<4sII", glb, 0)
    chunk_length, chunk_type = struct.unpack_from("<I4s", glb, 12)
    assert (magic, version, length, chunk_type) == (b"glTF", 2, len(glb), b"JSON")
    gltf = json.loads(glb[20:20 + chunk_length])
    assert gltf["animations"] and any(c["target"]["path"] == "weights" for c in gltf["animations"][0]["channels"])
    names = {n for mesh in gltf["meshes"] for n in mesh.get("extras", {}).get("targetNames", [])}
    assert set(KEYS) <= names
    assert (ex / "take2.fbx").read_bytes()[:20] == b"Kaydara FBX Binary  "
    lines = (ex / "take2_weights.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "frame" and set(header[1:]) == set(KEYS)
    table = np.loadtxt(lines[1:], delimiter=",", ndmin=2)
    bake = chain["bake"]
    np.testing.assert_allclose(table[:, 0], bake["frames"], atol=1e-3)
    for i, name in enumerate(header[1:], start=1):
        np.testing.assert_allclose(table[:, i], bake["keys"][name], atol=1e-5)
    exported = chain["exported_bake"]  # the exported .blend opens in bpy, with the same bake
    assert set(exported["keys"]) == set(bake["keys"])
    np.testing.assert_allclose(exported["keys"]["mouthSmile_L"], bake["keys"]["mouthSmile_L"], atol=1e-6)


# ------------------------------------------------------------------------------ the walkthrough script's steps
def test_walkthrough_resumes_from_any_step_and_keeps_edited_labels(tmp_path: Path) -> None:
    log = tmp_path / "calls.log"
    fake = tmp_path / "facemap"  # logs its arguments and creates the file after -o
    fake.write_text(f'#!/bin/sh\necho "$@" >> "{log}"\n'
                    'while [ $# -gt 0 ]; do [ "$1" = -o ] && touch "$2"; shift; done\n')
    fake.chmod(fake.stat().st_mode | stat.S_IXUSR)
    video, lms, out = tmp_path / "v.mp4", tmp_path / "l.csv", tmp_path / "out"
    video.write_bytes(b"x")
    lms.write_text("x")
    env = dict(os.environ, FACEMAP=str(fake))

    def walk(*opts: str, folder: Path = out) -> tuple[subprocess.CompletedProcess, list[str]]:
        log.unlink(missing_ok=True)
        r = subprocess.run(["bash", str(REPO / "scripts" / "walkthrough_real.sh"), *opts, str(video), str(lms),
                            str(folder)], env=env, capture_output=True, text=True)
        return r, log.read_text().splitlines() if log.exists() else []

    r, calls = walk()
    assert r.returncode == 0, r.stderr
    steps = ["label", "build", "report", "fit", "report", "keyframe", "export"]
    assert [c.split()[0] for c in calls] == steps
    (out / "trajectories.csv").write_text("frame\n" + "".join(f"{i}\n" for i in range(80)))
    (out / "labels.json").write_text('{"edited": true}')
    for start, first in (("labels", 1), ("build", 1), ("report", 2), ("fit", 3), ("plot", 4), ("blender", 5),
                         ("export", 6)):
        r, calls = walk("--from", start)
        assert r.returncode == 0, (start, r.stderr)
        assert [c.split()[0] for c in calls] == steps[first:], start
        assert (out / "labels.json").read_text() == '{"edited": true}', f"--from {start} replaced the labels"
    r, calls = walk("--from", "blender")
    keyframe = calls[0].split()
    assert keyframe[keyframe.index("--head") + 1] == "dense-arkit"
    assert keyframe[keyframe.index("--frames") + 1] == "1:80:10"  # a handful of the take's 80 frames
    assert "--force" in keyframe and "--render" in keyframe and "dense-arkit" in calls[1]
    assert f"{out}/exports/trajectories.blend" in r.stdout and "trajectories.glb" in r.stdout  # where all is
    assert f"{out}/head_frames" in r.stdout and "--from build" in r.stdout
    r, calls = walk("--from", "fit", folder=tmp_path / "empty")
    assert r.returncode == 2 and not calls and "labels.json is missing" in r.stderr
    r, calls = walk("--from", "bake")
    assert r.returncode == 2 and not calls and "not a step" in r.stderr
