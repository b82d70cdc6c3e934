"""The command line: the documented forms work, and bad input gives one clear line and no output."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.io.trajectories import HEAD_COLUMNS

FACEMAP = [sys.executable, "-m", "facemap_core.cli.main"]


def run(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True,
                          env={"FACEMAP_PROGRESS": "0", "PATH": "/usr/bin:/bin"})


def assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode != 0
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("facemap: error: ")
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_help_for_every_command():
    for cmd in ("synth", "build", "project", "report"):
        proc = run(cmd, "--help")
        assert proc.returncode == 0 and "usage: facemap" in proc.stdout


def test_build_project_report(tmp_path: Path, synth_training: Path, synth_performance: Path,
                              action_model_build: dict):
    model = action_model_build["model"]  # conftest's: facemap build of synth_training with its labels
    assert "action-specific model" in action_model_build["stdout"] and model.exists()
    traj = tmp_path / "t.csv"
    proc = run("project", model, "--video", synth_performance / "video.mp4", "--landmarks",
               synth_performance / "landmarks.csv", "-o", traj)
    assert proc.returncode == 0, proc.stderr
    header = traj.read_text().splitlines()[0]  # the model's actions, then the head pose
    assert header == "frame,time_s," + ",".join([*ACTIONS, *HEAD_COLUMNS])
    out = tmp_path / "report"
    proc = run("report", model, "--video", synth_training / "video.mp4", "--landmarks",
               synth_training / "landmarks.csv", "--labels", synth_training / "labels.json",
               "--trajectories", traj, "--truth", synth_performance / "truth.csv", "-o", out)
    assert proc.returncode == 0, proc.stderr
    rep = json.loads((out / "report.json").read_text())
    assert rep["actions"] == list(ACTIONS)
    m = np.array(rep["orthogonality"], dtype=float)
    assert m.shape == (10, 10) and np.allclose(np.diag(m), 1)
    assert rep["mean_off_diagonal"] < rep["mean_off_diagonal_standard"]
    for png in ("orthogonality.png", "isolation.png", "modes_action_specific.png", "modes_standard.png",
                "trajectories.png"):
        img = cv2.imread(str(out / png))
        assert img is not None and img.shape[0] > 200 and img.std() > 5, png
    page = (out / "index.html").read_text()  # the same figures and numbers as a page
    srcs = re.findall(r'<img src="([^"]+)"', page)
    assert sorted(srcs) == sorted(["orthogonality.png", "isolation.png", "modes_standard.png",
                                   "modes_action_specific.png", "trajectories.png"])
    assert f"{rep['mean_off_diagonal']:.3f}" in page and "Table 2" in page and "Fig. 10" in page
    assert f"{rep['correlations']['smile']:.3f}" in page


def _truncate_video(src: Path, dst: Path, n: int) -> None:
    cap = cv2.VideoCapture(str(src))
    w = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), 25, (int(cap.get(3)), int(cap.get(4))))
    for _ in range(n):
        ok, f = cap.read()
        w.write(f)
    w.release()


@pytest.mark.parametrize("case", ["count", "short_video", "nan", "empty_labels", "unreadable_video"])
def test_build_bad_input(tmp_path: Path, synth_training: Path, case: str):
    video, lms, labels = synth_training / "video.mp4", synth_training / "landmarks.csv", synth_training / "labels.json"
    extra: list[str] = []
    if case == "count":
        extra, needle = ["--scheme", "ibug68"], ["landmarks.csv", "landmark count 77", "ibug68"]
    elif case == "short_video":
        video = tmp_path / "short.mp4"
        _truncate_video(synth_training / "video.mp4", video, 40)
        needle = ["short.mp4", "40 decodable frames"]
    elif case == "nan":
        lines = lms.read_text().splitlines()
        cells = lines[7].split(",")
        cells[3] = "nan"
        lines[7] = ",".join(cells)
        lms = tmp_path / "nan.csv"
        lms.write_text("\n".join(lines) + "\n")
        needle = ["nan.csv", "NaN"]
    elif case == "empty_labels":
        labels = tmp_path / "empty.json"
        labels.write_text(json.dumps({"format": "facemap-labels", "version": 1, "actions": {}}))
        needle = ["empty.json", "labels are empty"]
    else:
        video = tmp_path / "broken.mp4"
        video.write_bytes(b"this is not a video" * 100)
        needle = ["broken.mp4", "unreadable video"]
    out = tmp_path / "model.npz"
    proc = run("build", "--video", video, "--landmarks", lms, "--labels", labels, *extra, "-o", out)
    assert_one_line_error(proc, *needle)
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".model")] == []


def test_truncated_model_file(tmp_path: Path, action_model_path: Path, synth_performance: Path):
    bad = tmp_path / "cut.npz"
    bad.write_bytes(action_model_path.read_bytes()[:5000])
    out = tmp_path / "t.csv"
    proc = run("project", bad, "--video", synth_performance / "video.mp4", "--landmarks",
               synth_performance / "landmarks.csv", "-o", out)
    assert_one_line_error(proc, "cut.npz", "truncated or corrupt")
    assert not out.exists()


def test_unwritable_output_is_reported_before_work(tmp_path: Path, action_model_path: Path, synth_performance: Path):
    proc = run("project", action_model_path, "--video", synth_performance / "video.mp4", "--landmarks",
               synth_performance / "landmarks.csv", "-o", tmp_path / "no" / "such" / "dir" / "t.csv")
    assert_one_line_error(proc, "folder does not exist")


def test_debug_shows_traceback(tmp_path: Path):
    proc = subprocess.run([*FACEMAP, "--debug", "project", str(tmp_path / "missing.npz"), "--video", "v",
                           "--landmarks", "l", "-o", str(tmp_path / "o.csv")], capture_output=True, text=True)
    assert proc.returncode != 0 and "Traceback" in proc.stderr


def test_synth_command(tmp_path: Path):
    proc = run("synth", "--identity", "2", "--take", "performance", "--frames", "12", "-o", tmp_path / "s")
    assert proc.returncode == 0, proc.stderr
    assert {p.name for p in (tmp_path / "s").iterdir()} >= {"video.mp4", "landmarks.csv", "truth.csv"}
    header = (tmp_path / "s" / "truth.csv").read_text().splitlines()[0]
    assert header == "frame,time_s," + ",".join([*ACTIONS, "head_roll"])
    # the take has the 12 frames asked for, in the video, the landmarks and the truth alike
    truth = (tmp_path / "s" / "truth.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in truth] == list(range(12))
    assert len((tmp_path / "s" / "landmarks.csv").read_text().splitlines()) == 1 + 12
    cap = cv2.VideoCapture(str(tmp_path / "s" / "video.mp4"))
    n = 0
    while cap.read()[0]:
        n += 1
    cap.release()
    assert n == 12


def test_build_skips_frames_without_a_face_only_when_asked(tmp_path: Path, synth_training: Path):
    lines = (synth_training / "landmarks.csv").read_text().splitlines()
    cells = lines[10].split(",")
    lines[10] = cells[0] + "," * (len(cells) - 1)  # frame 9 marked as having no face
    lms = tmp_path / "lost.csv"
    lms.write_text("\n".join(lines) + "\n")
    args = ["build", "--video", synth_training / "video.mp4", "--landmarks", lms, "--labels",
            synth_training / "labels.json", "-o", tmp_path / "m.npz"]
    assert_one_line_error(run(*args), "lost.csv:11", "--skip-missing")
    proc = run(*args, "--skip-missing")
    assert proc.returncode == 0, proc.stderr
    assert "left out 1 frame(s)" in proc.stderr and (tmp_path / "m.npz").exists()


def test_project_skips_frames_without_landmarks(tmp_path: Path, action_model_path: Path, synth_performance: Path):
    """Lost frames of `facemap fit --landmarks-out` (empty rows) are an error unless --skip-missing."""
    rows = (synth_performance / "landmarks.csv").read_text().splitlines()
    blank = {5, 6, 40}
    lines = [rows[0]] + [r.split(",")[0] + "," * (len(r.split(",")) - 1) if i in blank else r
                         for i, r in enumerate(rows[1:])]
    lms = tmp_path / "tracked.csv"
    lms.write_text("\n".join(lines) + "\n")
    traj = tmp_path / "t.csv"
    args = ("project", action_model_path, "--video", synth_performance / "video.mp4", "--landmarks", lms, "-o", traj)
    assert_one_line_error(run(*args), "tracked.csv")
    assert not traj.exists()
    proc = run(*args, "--skip-missing")
    assert proc.returncode == 0, proc.stderr
    frames = [int(r.split(",")[0]) for r in traj.read_text().splitlines()[1:]]
    assert frames == [f for f in range(len(rows) - 1) if f not in blank]
