"""facemap build from several clips (take groups) and the standard-model tracker a model carries (§2, §3.2)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core.fit.calibrate import build_tracked_model
from facemap_core.fit.projection import project_video
from facemap_core.io.labels import merge_labels, read_labels, shift_labels
from facemap_core.io.landmarks import read_landmarks_csv
from facemap_core.model.build import load_training_data, load_training_takes
from facemap_core.model.storage import TRACKER_PREFIX, load_model, save_model

FACEMAP = [sys.executable, "-m", "facemap_core.cli"]


def run(*args: object, ok: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
    assert (p.returncode == 0) == ok, f"rc {p.returncode}: {p.stderr}"
    return p


def _halves(d: Path, tmp: Path) -> tuple[Path, Path]:
    """The training take's landmarks split into two clips of the same video (first and second half)."""
    lines = (d / "landmarks.csv").read_text().splitlines()
    half = (len(lines) - 1) // 2
    a, b = tmp / "a.csv", tmp / "b.csv"
    a.write_text("\n".join([lines[0], *lines[1:1 + half]]) + "\n")
    b.write_text("\n".join([lines[0], *lines[1 + half:]]) + "\n")
    return a, b


def test_two_clips_give_the_model_of_their_frames(tmp_path: Path, synth_training: Path,
                                                  synth_performance: Path) -> None:
    d = synth_training
    a, b = _halves(d, tmp_path)
    one = load_training_data(d / "video.mp4", d / "landmarks.csv")
    two = load_training_takes([(d / "video.mp4", a), (d / "video.mp4", b)])
    n_a = len(read_landmarks_csv(a)[0])
    assert [o for _, o in two.takes] == [0, n_a] and len(two.frames) == len(one.frames)
    assert np.allclose(two.shapes, one.shapes) and np.array_equal(two.textures, one.textures)
    labels = read_labels(d / "labels.json")
    # each clip's labels are in its own frame numbers; merged, they are the single take's labels again
    merged = merge_labels([shift_labels(labels, 0), shift_labels(labels, n_a)])
    m1 = build_tracked_model(one, labels=labels, tracking_noise=False, tracker=False)
    m2 = build_tracked_model(two, labels=merged, tracking_noise=False, tracker=False)
    frames, pts = read_landmarks_csv(synth_performance / "landmarks.csv")
    t1, _ = project_video(m1, synth_performance / "video.mp4", frames, pts)
    t2, _ = project_video(m2, synth_performance / "video.mp4", frames, pts)
    np.testing.assert_allclose(t2.values, t1.values, atol=1e-6)


def test_build_cli_takes_groups_and_reports_bad_groups(tmp_path: Path, synth_training: Path) -> None:
    d = synth_training
    a, b = _halves(d, tmp_path)
    out = tmp_path / "m.npz"
    p = run("build", "--video", d / "video.mp4", "--landmarks", a, "--labels", d / "labels.json",
            "--video", d / "video.mp4", "--landmarks", b, "--labels", d / "labels.json", "--every", 3, "-o", out)
    assert "from 2 clips" in p.stdout and out.exists()
    assert load_model(out).tracker is not None
    # a missing video: one line naming it, nothing written
    bad = tmp_path / "bad.npz"
    p = run("build", "--video", d / "video.mp4", "--landmarks", a, "--labels", d / "labels.json",
            "--video", tmp_path / "missing.mp4", "--landmarks", b, "--labels", d / "labels.json", "-o", bad,
            ok=False)
    assert "missing.mp4" in p.stderr and len(p.stderr.strip().splitlines()) == 1 and not bad.exists()
    p = run("build", "--video", d / "video.mp4", "--landmarks", a, "--video", d / "video.mp4", "--landmarks", b,
            "-o", bad, ok=False)  # a clip without labels is appearance variation, but some clip needs labels
    assert "give --labels or --protocol for at least one clip" in p.stderr and not bad.exists()
    p = run("build", "--landmarks", a, "--video", d / "video.mp4", "-o", bad, ok=False)
    assert "must follow the --video" in p.stderr


def test_no_landmarks_says_how_to_get_them(tmp_path: Path, synth_training: Path) -> None:
    from facemap_core.annotate.autolandmarks import extra_available

    if extra_available():
        pytest.skip("the [landmarks] extra is installed: the build would detect landmarks itself")
    p = run("build", "--video", synth_training / "video.mp4", "--standard", "-o", tmp_path / "m.npz", ok=False)
    assert "--keyframes" in p.stderr and "landmarks" in p.stderr and not (tmp_path / "m.npz").exists()


def test_model_file_carries_its_tracker_and_old_files_load(tmp_path: Path, action_model_path: Path) -> None:
    model = load_model(action_model_path)
    assert model.kind == "action_specific" and model.tracker is not None and model.tracker.kind == "standard"
    assert model.tracker.scheme.n_points == model.scheme.n_points
    # a file written before the tracker existed: the same arrays without the tracker's
    with np.load(action_model_path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if not k.startswith(TRACKER_PREFIX)}
    import json

    meta = json.loads(arrays["meta"].tobytes().decode())
    del meta["tracker"]
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    old = tmp_path / "old.npz"
    np.savez(old, **arrays)
    m_old = load_model(old)
    assert m_old.tracker is None and m_old.n_modes == model.n_modes
    save_model(tmp_path / "again.npz", m_old)  # and it saves again without inventing one
    assert load_model(tmp_path / "again.npz").tracker is None


def test_the_tracker_tracks_and_the_model_reads(tmp_path: Path, action_model_path: Path,
                                                synth_performance: Path) -> None:
    """With the tracker, landmarks stay as accurate as the model's own fit and the actions are read in the model."""
    from facemap_core.evaluate.metrics import trajectory_correlations
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.trajectories import read_trajectories
    from facemap_core.model.schemes import inter_ocular_distance

    model = load_model(action_model_path)
    frames, pts = read_landmarks_csv(synth_performance / "landmarks.csv")
    truth = read_trajectories(synth_performance / "truth.csv").values
    with_tracker = fit_video(model, synth_performance / "video.mp4")
    model.tracker = None
    alone = fit_video(model, synth_performance / "video.mp4")
    for tr in (with_tracker, alone):
        err = np.linalg.norm(tr.landmarks - pts, axis=2).mean(axis=1) / inter_ocular_distance(pts, model.scheme)
        assert np.nanmedian(err) < 0.008 and tr.n_lost <= 3
    r_with = trajectory_correlations(with_tracker.values, truth)
    assert min(r_with.values()) > 0.85, r_with
    assert not np.allclose(with_tracker.params, alone.params)  # the tracker's fit, not the model's own, was read


def _sunglasses(src: Path, landmarks: Path, dst: Path, n: int = 60) -> None:
    """The first ``n`` frames of a take with dark round glasses drawn over the eyes (a later, other-looking recording)."""
    import cv2

    _, pts = read_landmarks_csv(landmarks)
    cap = cv2.VideoCapture(str(src))
    out = None
    for i in range(n):
        ok, img = cap.read()
        assert ok
        for eye in (range(36, 42), range(42, 48)):
            e = pts[i][list(eye)]
            c, r = e.mean(axis=0), float((e.max(axis=0) - e.min(axis=0)).max()) * 0.9
            cv2.circle(img, (int(c[0]), int(c[1])), int(r), (20, 20, 20), -1)
        cv2.line(img, tuple(pts[i][39].astype(int)), tuple(pts[i][42].astype(int)), (20, 20, 20), 3)
        if out is None:
            out = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, (img.shape[1], img.shape[0]))
        out.write(img)
    out.release()


def test_a_recording_with_glasses_says_why_and_a_second_clip_fixes_it(tmp_path: Path, synth_training: Path,
                                                                      synth_performance: Path) -> None:
    d = synth_training
    glasses = tmp_path / "glasses.mp4"
    _sunglasses(synth_performance / "video.mp4", synth_performance / "landmarks.csv", glasses)
    run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--standard", "--every", 2,
        "-o", tmp_path / "m1.npz")
    p = run("fit", tmp_path / "m1.npz", glasses, "-o", tmp_path / "t1.csv", ok=False)
    assert "detector found a face" in p.stderr and "could not fit" in p.stderr and "--video" in p.stderr
    # the fix the message names: a few annotated frames of the new recording as a second clip
    lines = (synth_performance / "landmarks.csv").read_text().splitlines()
    (tmp_path / "some.csv").write_text("\n".join([lines[0], *lines[1:61:4]]) + "\n")
    run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--video", glasses,
        "--landmarks", tmp_path / "some.csv", "--standard", "--every", 2, "-o", tmp_path / "m2.npz")
    run("fit", tmp_path / "m2.npz", glasses, "-o", tmp_path / "t2.csv")
    from facemap_core.io.trajectories import read_trajectories

    lost = read_trajectories(tmp_path / "t2.csv").extra["lost"]
    assert lost.mean() < 0.1


def test_build_says_when_an_action_will_read_poorly(tmp_path: Path, synth_training: Path) -> None:
    import json

    d = synth_training
    doc = json.loads((d / "labels.json").read_text())
    a, _ = doc["actions"]["smile"][0]
    doc["actions"] = {"neutral": doc["actions"]["neutral"], "smile": [[a + 8, a + 9]],
                      "frown": doc["actions"]["frown"]}
    (tmp_path / "few.json").write_text(json.dumps(doc))
    p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--labels", tmp_path / "few.json",
            "--no-tracker", "-o", tmp_path / "m.npz")
    warned = [line for line in p.stderr.splitlines() if "will read poorly" in line]
    assert len(warned) == 1 and warned[0].startswith("warning: smile") and "label more" in warned[0]
