"""The add-on's Build Model (Capture section) through the bpy module: a person's model from a training video,
with labels proposed as ``facemap label`` proposes them and the model ``facemap build`` builds; an edited
labels.json is kept; bad input and existing outputs write nothing.

The training take is the synthetic actor's, 200 frames (every action once, neutral between), built from every
2nd frame, so each build takes a few seconds.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import TEST_IDENTITY

bpy = pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:  # the repository's blender_addon package, whatever the venv's install says
    sys.path.insert(0, str(ROOT))

from bpy_scene import addon, fresh  # noqa: E402, F401

from blender_addon import build_job, build_model  # noqa: E402
from blender_addon import headless as fm  # noqa: E402
from facemap_core.model.storage import load_model  # noqa: E402

pytestmark = pytest.mark.blender
FACEMAP = [sys.executable, "-m", "facemap_core.cli"]


@pytest.fixture(scope="module")
def take(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.synth import make_take, write_take

    d = tmp_path_factory.mktemp("short_training")
    write_take(make_take(TEST_IDENTITY, "training", n_frames=200), d)
    return d


def head() -> bpy.types.Object:
    obj = fm.make_default_head()
    bpy.context.view_layer.objects.active = obj
    return obj


def build(obj: bpy.types.Object, **kw: object) -> tuple[set[str], str]:
    """Run the operator (synchronously, as a script does); its result and the panel's status."""
    kw.setdefault("every", 2)
    try:
        ret = bpy.ops.facemap.build_model(**{k: str(v) if isinstance(v, Path) else v for k, v in kw.items()})
    except RuntimeError:  # the operator reported an error
        ret = {"CANCELLED"}
    return ret, obj.facemap.status


def cli(*args: object) -> None:
    r = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def labelled(labels_json: Path) -> set[str]:
    acts = json.loads(labels_json.read_text())["actions"]
    return {a for a, r in acts.items() if r and a != "neutral"}


def sheet_images() -> dict[str, str]:
    return {Path(bpy.path.abspath(i.filepath)).name: i.name for i in bpy.data.images
            if i.name.startswith(build_model.IMAGE_PREFIX)}


@pytest.fixture(scope="module")
def first(take: Path, tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """A build from the take's landmarks with proposed labels, and what the scene held right after it."""
    out = tmp_path_factory.mktemp("built")
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=out / "person.npz")
    return SimpleNamespace(out=out, ret=ret, status=status, images=sheet_images(), model=obj.facemap.capture_model,
                           size={n: tuple(bpy.data.images[i].size) for n, i in sheet_images().items()})


def test_build_proposes_labels_shows_sheets_and_sets_the_model(first: SimpleNamespace) -> None:
    out = first.out
    assert first.ret == {"FINISHED"}, first.status
    assert first.status.startswith("Built person.npz") and "Proposed labels into labels.json" in first.status
    assert first.model == str(out / "person.npz")  # Track's Model
    model = load_model(out / "person.npz")
    want = labelled(out / "labels.json")
    assert len(want) >= 6  # the take shows most of Table 1's actions; the proposal finds them
    assert set(model.actions.modes) == want
    assert model.tracker is not None
    sheets = sorted(p.name for p in (out / "person_sheets").glob("*.png"))
    assert "neutral.png" in sheets and len(sheets) > len(want)
    assert sorted(first.images) == sheets  # each sheet is an image, for the Image Editor
    assert all(w > 0 and h > 0 for w, h in first.size.values())
    assert sorted(p.name for p in out.iterdir()) == ["labels.json", "person.npz", "person_sheets"]


def test_build_is_facemap_label_then_facemap_build(first: SimpleNamespace, take: Path, tmp_path: Path) -> None:
    """The same labels, sheets and model, array for array, as the command line makes."""
    cli("label", take / "video.mp4", "--landmarks", take / "landmarks.csv", "-o", tmp_path / "labels.json",
        "--sheets", tmp_path / "sheets")
    cli("build", "--video", take / "video.mp4", "--landmarks", take / "landmarks.csv", "--labels",
        tmp_path / "labels.json", "--every", 2, "-o", tmp_path / "cli.npz")
    mine, theirs = (json.loads(p.read_text()) for p in (first.out / "labels.json", tmp_path / "labels.json"))
    assert mine["actions"] == theirs["actions"] and mine["neutral_frame"] == theirs["neutral_frame"]
    for p in (tmp_path / "sheets").iterdir():
        assert (first.out / "person_sheets" / p.name).read_bytes() == p.read_bytes(), p.name
    assert len(list((first.out / "person_sheets").iterdir())) == len(list((tmp_path / "sheets").iterdir()))
    a, b = np.load(first.out / "person.npz"), np.load(tmp_path / "cli.npz")
    assert sorted(a.files) == sorted(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_a_second_build_keeps_the_edited_labels_json(first: SimpleNamespace, take: Path, tmp_path: Path) -> None:
    out = tmp_path / "built"
    shutil.copytree(first.out, out)
    doc = json.loads((out / "labels.json").read_text())
    dropped = "smile"
    assert doc["actions"][dropped]
    doc["actions"][dropped] = []  # the user decides these frames are not a smile
    edited = json.dumps(doc, indent=2)
    (out / "labels.json").write_text(edited)
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=out / "person.npz")
    assert ret == {"CANCELLED"} and "exists; tick Overwrite" in status  # the model is there: refused
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=out / "person.npz",
                        overwrite=True)
    assert ret == {"FINISHED"}, status
    assert "Reused the existing labels.json" in status
    assert (out / "labels.json").read_text() == edited
    model = load_model(out / "person.npz")
    assert set(model.actions.modes) == labelled(first.out / "labels.json") - {dropped}
    sheets = {p.name for p in (out / "person_sheets").glob("*.png")}
    assert not any(n.startswith(dropped) for n in sheets)  # the earlier build's smile sheet is gone
    assert set(sheet_images()) == sheets


def test_a_labels_json_of_another_video_is_not_reused(first: SimpleNamespace, take: Path, tmp_path: Path) -> None:
    doc = json.loads((first.out / "labels.json").read_text())
    assert Path(doc["video"]) == (take / "video.mp4").resolve()  # the proposal names its video
    doc["video"] = str(tmp_path / "someone_else.mp4")
    (tmp_path / "labels.json").write_text(json.dumps(doc))
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=tmp_path / "m.npz")
    assert ret == {"CANCELLED"}
    assert status.startswith(f"Build Model failed: {tmp_path / 'labels.json'}: it holds the labels of "
                             f"{tmp_path / 'someone_else.mp4'}, not of this video")
    assert [p.name for p in tmp_path.iterdir()] == ["labels.json"]


def test_missing_landmarks_file_is_an_error_and_writes_nothing(take: Path, tmp_path: Path) -> None:
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=tmp_path / "nope.csv", output=tmp_path / "m.npz")
    assert ret == {"CANCELLED"}
    assert status == f"Build Model failed: {tmp_path / 'nope.csv'}: no such landmarks file"
    assert list(tmp_path.iterdir()) == [] and obj.facemap.capture_model == ""


@pytest.mark.skipif(build_job.core("annotate.autolandmarks").extra_available(),
                    reason="the [landmarks] extra is installed: its detector would make the landmarks")
def test_no_landmarks_without_the_extra_says_how_to_get_them(take: Path, tmp_path: Path) -> None:
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", output=tmp_path / "m.npz")
    assert ret == {"CANCELLED"}
    assert "no landmarks for this clip" in status and "pip install 'facemap[landmarks]'" in status
    assert "Keyframes" in status and list(tmp_path.iterdir()) == []


def test_an_existing_model_is_refused_without_overwrite(take: Path, tmp_path: Path) -> None:
    (tmp_path / "m.npz").write_bytes(b"someone's model")
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=tmp_path / "m.npz")
    assert ret == {"CANCELLED"}
    assert status == f"Build Model failed: {tmp_path / 'm.npz'}: exists; tick Overwrite or choose another output"
    assert (tmp_path / "m.npz").read_bytes() == b"someone's model"
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]


@pytest.mark.slow
def test_landmarks_from_keyframes_as_facemap_build_makes_them(take: Path, tmp_path: Path) -> None:
    from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
    from facemap_core.io.landmark_set import LandmarkSet

    ls = read_landmarks(take / "landmarks.csv")
    keys = [0, 20, 45, 100, 150]
    write_landmarks(tmp_path / "keyframes.csv", LandmarkSet(ls.frames[keys], ls.points[keys]))
    (tmp_path / "blender").mkdir()
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", keyframes=tmp_path / "keyframes.csv",
                        output=tmp_path / "blender" / "m.npz")
    assert ret == {"FINISHED"}, status
    made = tmp_path / "blender" / "m.take1.landmarks.csv"  # the name facemap build gives them
    cli("build", "--video", take / "video.mp4", "--keyframes", tmp_path / "keyframes.csv", "--labels",
        tmp_path / "blender" / "labels.json", "--every", 2, "-o", tmp_path / "cli.npz")
    assert made.read_text() == (tmp_path / "cli.take1.landmarks.csv").read_text()
    err = np.linalg.norm(read_landmarks(made).points - ls.points, axis=2).mean()
    assert err < 1.0  # pixels: propagated close to the take's true landmarks
    assert set(load_model(tmp_path / "blender" / "m.npz").actions.modes) == labelled(
        tmp_path / "blender" / "labels.json")


def test_a_cancelled_build_writes_no_model(take: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("FACEMAP_PROGRESS", "1")  # the core's progress bars, through which a build stops
    seen: list[str] = []

    def cancel_in_the_model_stage() -> None:
        while (job := build_job.running_build()) is None or job.stage != "model" or job.bar[1] < 3:
            time.sleep(0.01)
        seen.append(job.describe())
        job.cancel()

    threading.Thread(target=cancel_in_the_model_stage, daemon=True).start()
    obj = head()
    ret, status = build(obj, video=take / "video.mp4", landmarks=take / "landmarks.csv", output=tmp_path / "m.npz")
    assert ret == {"CANCELLED"}
    assert status.startswith("Build Model cancelled during model; no model was written"), status
    assert seen and seen[0].startswith("Building m.npz: model (tracking ")
    assert not (tmp_path / "m.npz").exists() and obj.facemap.capture_model == ""
    assert build_job.running_build() is None


def test_panel_draws_the_build_model_box() -> None:
    from test_blender_addon import _FakeLayout

    obj = head()
    log: list = []
    ctx = SimpleNamespace(object=obj, scene=bpy.context.scene, region=None)
    bpy.types.VIEW3D_PT_facemap.draw(SimpleNamespace(layout=_FakeLayout(log)), ctx)
    assert ("operator", "facemap.build_model") in log and ("label", "Build Model") in log
    props = {x[1] for x in log if x[0] == "prop"}
    assert {"build_video", "build_landmarks", "build_keyframes", "build_labels", "build_output", "build_every",
            "build_overwrite"} <= props
