"""Shared fixtures: the real-data folder (skipped where absent) and small synthetic takes."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

import pytest

os.environ.setdefault("FACEMAP_PROGRESS", "0")

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"

needs_real_data = pytest.mark.skipif(not (SHARED_DATA / "person_c_take1.mp4").exists(),
                                     reason=f"real videos not present at {SHARED_DATA}")

#: Synthetic identities the core tests use (others are left for independent checks).
TEST_IDENTITY = 3
TEST_IDENTITY_B = 4


def frames_of(ranges: list[tuple[int, int]]) -> set[int]:
    """The frames of inclusive label ranges."""
    return {f for a, b in ranges for f in range(a, b + 1)}


def reference_points(name: str):
    """A clip's reference landmarks in ../shared/data, (F, 68, 2), row i being frame i (NaN where missing)."""
    from facemap_core.io.landmark_formats import read_landmarks

    return read_landmarks(SHARED_DATA / f"{name}.landmarks68.csv").reindex().points


def write_v1_model(src: Path, dst: Path, table: Callable[[dict], dict] | None = None,
                   regions: list[str] | None = None) -> Path:
    """A version-1 copy of the model file ``src``: the action table as the dict version 1 stored (``{}`` for none).

    Version 2's table has version 1's keys (tests/test_model_versions.py checks them), so the dict is its JSON;
    ``table`` edits it (to make the layout of an older file), ``regions`` keeps only those region masks.
    """
    import numpy as np

    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    for m in (meta, meta.get("tracker", {})):
        if m:
            m["version"] = 1
            m["actions"] = m["actions"] if m["actions"] is not None else {}
    if table is not None:
        meta["actions"] = table(meta["actions"])
    if regions is not None:
        keep = [meta["regions"].index(r) for r in regions]
        arrays["region_masks"] = arrays["region_masks"][keep]
        meta["regions"] = list(regions)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    np.savez_compressed(dst, **arrays)
    return dst


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return SHARED_DATA


@pytest.fixture(scope="session")
def synth_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A training take of the test identity, written as files."""
    from facemap_core.synth import make_take, write_take

    out = tmp_path_factory.mktemp("synth_training")
    write_take(make_take(TEST_IDENTITY, "training"), out)
    return out


@pytest.fixture(scope="session")
def synth_performance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.synth import make_take, write_take

    out = tmp_path_factory.mktemp("synth_performance")
    write_take(make_take(TEST_IDENTITY, "performance", n_frames=200), out)
    return out


def _tracked_model(take_dir: Path, path: Path) -> Path:
    """The action-specific model (with its tracker) of a written training take, saved at ``path``."""
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.io.labels import read_labels
    from facemap_core.model.build import load_training_data
    from facemap_core.model.storage import save_model

    data = load_training_data(take_dir / "video.mp4", take_dir / "landmarks.csv")
    save_model(path, build_tracked_model(data, labels=read_labels(take_dir / "labels.json")))
    return path


@pytest.fixture(scope="session")
def action_model_path(synth_training: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _tracked_model(synth_training, tmp_path_factory.mktemp("models") / "action.npz")


@pytest.fixture(scope="session")
def extended_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A training take of the test identity with the jaw and the eyes too (``make_take(extended=True)``)."""
    from facemap_core.synth import make_take, write_take

    out = tmp_path_factory.mktemp("synth_extended_training")
    write_take(make_take(TEST_IDENTITY, "training", extended=True), out)
    return out


@pytest.fixture(scope="session")
def extended_performance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 200-frame performance that also talks and blinks."""
    from facemap_core.synth import make_take, write_take

    out = tmp_path_factory.mktemp("synth_extended_performance")
    write_take(make_take(TEST_IDENTITY, "performance", n_frames=200, extended=True), out)
    return out


@pytest.fixture(scope="session")
def extended_model_path(extended_training: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test identity's model with all 13 default actions (Table 1's ten, the jaw and the blinks)."""
    return _tracked_model(extended_training, tmp_path_factory.mktemp("models") / "extended.npz")
