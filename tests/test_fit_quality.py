"""The training take's fit quality in the model, and `facemap fit`'s warning when a take lies outside what it spans."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from facemap_core.io.labels import read_labels
from facemap_core.model.storage import load_model, save_model

FACEMAP = [sys.executable, "-m", "facemap_core.cli.main"]
BROWS = ("left_brow_raise", "left_brow_lower", "right_brow_raise", "right_brow_lower")


def fit(model: Path, video: Path, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, "fit", str(model), str(video), "-o", str(out)], capture_output=True, text=True,
                          env={"FACEMAP_PROGRESS": "0", "PATH": "/usr/bin:/bin"})


def warnings(proc: subprocess.CompletedProcess) -> list[str]:
    return [ln for ln in proc.stderr.splitlines() if ln.startswith("warning:")]


@pytest.fixture(scope="module")
def brow_model(synth_training: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model of the synthetic person's brow actions alone: the training take from its first brow action on."""
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.io.landmark_formats import read_landmarks, write_landmarks
    from facemap_core.io.landmark_set import LandmarkSet
    from facemap_core.model.build import load_training_data

    labels = read_labels(synth_training / "labels.json")
    first = min(s for a in BROWS for s, _ in labels[a]) - 15  # with the neutral rest before it
    out = tmp_path_factory.mktemp("brow_model")
    marks = read_landmarks(synth_training / "landmarks.csv")
    keep = marks.frames >= first
    write_landmarks(out / "brows.csv", LandmarkSet(marks.frames[keep], marks.points[keep]))
    brow_labels = {a: [(max(s, first), e) for s, e in r if e >= first] for a, r in labels.items()
                   if a in BROWS or a == "neutral"}
    model = build_tracked_model(load_training_data(synth_training / "video.mp4", out / "brows.csv"),
                                labels={a: r for a, r in brow_labels.items() if r})
    assert set(model.actions.modes) == set(BROWS)
    save_model(out / "brows.npz", model)
    return out / "brows.npz"


def test_the_model_stores_its_training_takes_fit(action_model_path: Path):
    q = load_model(action_model_path).actions.fit_quality
    assert q is not None and q.frames > 100
    assert 0.9 < q.quality <= 1.0
    assert {"forehead", "lower_face", "left_brow", "right_brow"} <= set(q.regions)
    assert all(0 < v < 0.05 for v in q.regions.values())
    assert q.landmark_error is not None and q.landmark_error < 0.02  # inter-ocular distances, its own frames


def test_fit_warns_when_the_take_shows_what_the_training_lacked(brow_model: Path, synth_performance: Path,
                                                                 tmp_path: Path):
    """Brow actions only, fitted to a take of expressions: the lower face is what the model cannot explain."""
    proc = fit(brow_model, synth_performance / "video.mp4", tmp_path / "t.csv")
    assert proc.returncode == 0, proc.stderr
    lines = warnings(proc)
    assert len(lines) == 1, proc.stderr
    line = lines[0]
    assert str(synth_performance / "video.mp4") in line and "outside what the model spans" in line
    assert "lower face" in line and "smile" in line and "happiness" in line
    assert "forehead" not in line.split(";")[0]  # the figures name the region that fails, not the brows'
    assert (tmp_path / "t.csv").exists()


def test_fit_of_the_models_own_kind_of_take_does_not_warn(action_model_path: Path, synth_performance: Path,
                                                           tmp_path: Path):
    proc = fit(action_model_path, synth_performance / "video.mp4", tmp_path / "a.csv")
    assert proc.returncode == 0 and warnings(proc) == [], proc.stderr


def test_a_model_without_the_measurement_does_not_warn(brow_model: Path, synth_performance: Path, tmp_path: Path):
    """A model file without the training take's fit quality (written before it was measured) fits without a word."""
    from dataclasses import replace

    model = load_model(brow_model)
    model.actions = replace(model.actions, fit_quality=None)
    save_model(tmp_path / "old.npz", model)
    assert load_model(tmp_path / "old.npz").actions.fit_quality is None
    proc = fit(tmp_path / "old.npz", synth_performance / "video.mp4", tmp_path / "t.csv")
    assert proc.returncode == 0 and warnings(proc) == [], proc.stderr
