"""File formats: trajectories, labels, landmarks CSV and model files, with their errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import read_labels, validate_labels, write_labels
from facemap_core.io.landmarks import read_landmarks_csv, write_landmarks_csv
from facemap_core.io.trajectories import Trajectories, read_trajectories, write_trajectories
from facemap_core.model.storage import load_model, save_model


def _traj(n: int = 30) -> Trajectories:
    t = np.arange(n) / 25.0
    values = np.stack([np.sin(t * (i + 1)) for i in range(10)], axis=1)
    return Trajectories(np.arange(n), t, values, fps=25.0)


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_trajectories_round_trip(tmp_path: Path, suffix: str):
    tr = _traj()
    p = tmp_path / f"t{suffix}"
    write_trajectories(p, tr)
    back = read_trajectories(p, require_all=True)
    assert back.actions == ACTIONS
    np.testing.assert_allclose(back.values, tr.values, atol=1e-5)
    np.testing.assert_array_equal(back.frames, tr.frames)
    assert back.fps == pytest.approx(25.0)
    if suffix == ".csv":
        assert p.read_text().splitlines()[0] == "frame,time_s," + ",".join(ACTIONS)


def test_trajectories_errors_name_file_and_line(tmp_path: Path):
    p = tmp_path / "bad.csv"
    p.write_text("frame,time_s,smile,grin\n0,0,0.1,0.2\n")
    with pytest.raises(FaceMapError, match=r"bad.csv:1: unknown column"):
        read_trajectories(p)
    p.write_text("frame,time_s,smile\n0,0,0.1\n1,0.04,abc\n")
    with pytest.raises(FaceMapError, match=r"bad.csv:3: not a number"):
        read_trajectories(p)
    p.write_text("")
    with pytest.raises(FaceMapError, match="empty"):
        read_trajectories(p)
    p.write_text("frame,time_s,smile\n0,0,nan\n")
    with pytest.raises(FaceMapError, match="NaN value for smile"):
        read_trajectories(p, allow_nan=False)


def test_labels_validation(tmp_path: Path):
    good = {"format": "facemap-labels", "version": 1, "actions": {"smile": [[10, 20]], "neutral": [[0, 5]]}}
    assert validate_labels(good)["smile"] == [(10, 20)]
    for bad, msg in [
        ({**good, "actions": {}}, "empty"),
        ({**good, "actions": {"grin": [[1, 2]]}}, "unknown action"),
        ({**good, "actions": {"smile": [[1, 10], [5, 12]]}}, "overlap"),
        ({**good, "actions": {"smile": [[10, 2]]}}, "backwards"),
        ({**good, "actions": {"neutral": [[0, 3]]}}, "no action has any frames"),
    ]:
        with pytest.raises(FaceMapError, match=msg):
            validate_labels(bad, "x.json")
    p = tmp_path / "l.json"
    write_labels(p, {"smile": [(3, 9)]})
    assert read_labels(p) == {"smile": [(3, 9)]}


def test_landmarks_csv_round_trip_and_nan(tmp_path: Path):
    pts = np.random.default_rng(0).uniform(0, 200, size=(5, 68, 2))
    p = tmp_path / "l.csv"
    write_landmarks_csv(p, np.arange(5), pts)
    frames, back = read_landmarks_csv(p)
    np.testing.assert_allclose(back, pts, atol=0.006)
    lines = p.read_text().splitlines()
    cells = lines[3].split(",")
    cells[5] = "nan"
    lines[3] = ",".join(cells)
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(FaceMapError, match=r"l.csv:4: NaN"):
        read_landmarks_csv(p)


def test_model_file_checks(tmp_path: Path, action_model_path: Path):
    model = load_model(action_model_path)
    assert model.kind == "action_specific"
    # truncated file
    data = action_model_path.read_bytes()
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(data[: len(data) // 2])
    with pytest.raises(FaceMapError, match=r"trunc.npz: not a readable FaceMap model"):
        load_model(trunc)
    # another format version
    with np.load(action_model_path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    meta["version"] = 99
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    other = tmp_path / "v99.npz"
    np.savez(other, **arrays)
    with pytest.raises(FaceMapError, match="version 99 is not supported"):
        load_model(other)
    # round trip keeps projection identical
    again = tmp_path / "again.npz"
    save_model(again, model)
    m2 = load_model(again)
    c = np.random.default_rng(0).normal(size=model.n_modes)
    np.testing.assert_allclose(m2.shape_from_params(c), model.shape_from_params(c))
    assert m2.actions.to_json() == model.actions.to_json()
