"""Shared fixtures: the real-data folder (skipped where absent), small synthetic takes and the models that several
test files use, each built once per session (docs/development.md#shared-fixtures)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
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


def facemap_interrupted(args: list[str], ready: Callable[[], bool], env: dict[str, str],
                        timeout: float = 120) -> subprocess.CompletedProcess:
    """``facemap ARGS`` in a child, stopped with SIGINT (a user's Ctrl-C) once ``ready()`` or when it ends first.

    The child starts with SIGINT's default action: a shell runs a background command (``make test &``, a CI
    runner) with SIGINT ignored, which its children would inherit."""
    import signal
    import time

    proc = subprocess.Popen([sys.executable, "-m", "facemap_core.cli.main", *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        while proc.poll() is None and not ready():
            time.sleep(0.05)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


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


#: Session fixtures kept in memory rather than in files (``built_once``): under pytest-xdist the tests that use
#: one run on one worker, so that each is made once.
IN_MEMORY = ("person_c_second_half",)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under ``pytest -n N --dist loadgroup`` (``make test``): each test file runs on one worker, in order, so
    that its module fixtures are made once; the tests of an ``IN_MEMORY`` fixture run on one worker."""
    if not config.pluginmanager.hasplugin("xdist"):
        return
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            group = next((f for f in IN_MEMORY if f in getattr(item, "fixturenames", ())), item.nodeid.split("::")[0])
            item.add_marker(pytest.mark.xdist_group(group))


@pytest.fixture(scope="session")
def shared_data() -> Path:
    return SHARED_DATA


# ------------------------------------------------------------------------------------ built once per run
#: Where built test assets are kept across runs (``make test-fast`` sets it): unset, each run builds its own.
CACHE = os.environ.get("FACEMAP_TEST_CACHE", "")


def _cache_key(name: str, inputs: tuple[Path, ...]) -> str:
    """A hash of everything that determines a built asset: facemap_core's files, this file (the recipes), the
    input files' bytes and the versions of Python, numpy, OpenCV and scipy."""
    import hashlib

    import cv2
    import numpy as np
    import scipy

    h = hashlib.sha256(f"{name}|{sys.version}|{np.__version__}|{cv2.__version__}|{scipy.__version__}".encode())
    core = sorted(f for f in (REPO / "facemap_core").rglob("*") if f.is_file() and "__pycache__" not in f.parts)
    for f in (*core, Path(__file__), *inputs):
        h.update(str(f.relative_to(REPO) if f.is_relative_to(REPO) else f).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def built_once(tmp_path_factory: pytest.TempPathFactory, name: str, build: Callable[[Path], object],
               inputs: tuple[Path, ...] = ()) -> Path:
    """The folder that ``build(folder)`` fills, built once per test run and read-only to the tests.

    pytest-xdist's workers share it (they run in subfolders of one base folder): a file lock makes the
    first build it and the others wait for it and reuse it. Where ``FACEMAP_TEST_CACHE`` names a folder, it
    is kept there across runs, under a hash of everything that determines it (``_cache_key``).
    """
    import fcntl
    import shutil

    if CACHE:
        root, name = Path(CACHE).resolve(), f"{name}-{_cache_key(name, inputs)}"
    else:
        root = tmp_path_factory.getbasetemp()
        root = root.parent if os.environ.get("PYTEST_XDIST_WORKER") else root  # the run's, not the worker's
    root.mkdir(parents=True, exist_ok=True)
    d = root / name
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file is closed
        if not (d / ".built").exists():
            shutil.rmtree(d, ignore_errors=True)
            d.mkdir()
            build(d)
            (d / ".built").touch()
    return d


def _synth_take(name: str, tmp_path_factory: pytest.TempPathFactory, take: str, **kw: object) -> Path:
    from facemap_core.synth import make_take, write_take

    return built_once(tmp_path_factory, name, lambda d: write_take(make_take(TEST_IDENTITY, take, **kw), d))


@pytest.fixture(scope="session")
def synth_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A training take of the test identity, written as files."""
    return _synth_take("synth_training", tmp_path_factory, "training")


@pytest.fixture(scope="session")
def synth_performance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _synth_take("synth_performance", tmp_path_factory, "performance", n_frames=200)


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
def action_model_build(synth_training: Path, tmp_path_factory: pytest.TempPathFactory) -> dict:
    """``facemap build`` of ``synth_training`` with its labels: the test identity's action-specific model (Table
    1's ten actions; its arrays are ``_tracked_model``'s), and the command's output (``stdout``, ``stderr``)."""

    def build(d: Path) -> None:
        p = subprocess.run([sys.executable, "-m", "facemap_core.cli.main", "build", "--video",
                            str(synth_training / "video.mp4"), "--landmarks", str(synth_training / "landmarks.csv"),
                            "--labels", str(synth_training / "labels.json"), "-o", str(d / "action.npz")],
                           capture_output=True, text=True, env={"FACEMAP_PROGRESS": "0", "PATH": "/usr/bin:/bin"},
                           cwd=REPO)
        assert p.returncode == 0, p.stderr
        (d / "stdout.txt").write_text(p.stdout)
        (d / "stderr.txt").write_text(p.stderr)

    d = built_once(tmp_path_factory, "action_model", build)
    return {"model": d / "action.npz", "stdout": (d / "stdout.txt").read_text(),
            "stderr": (d / "stderr.txt").read_text()}


@pytest.fixture(scope="session")
def action_model_path(action_model_build: dict) -> Path:
    """The test identity's action-specific model (Table 1's ten actions) of ``synth_training``."""
    return action_model_build["model"]


@pytest.fixture(scope="session")
def extended_training(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A training take of the test identity with the jaw and the eyes too (``make_take(extended=True)``)."""
    return _synth_take("synth_extended_training", tmp_path_factory, "training", extended=True)


@pytest.fixture(scope="session")
def extended_performance(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 200-frame performance that also talks and blinks."""
    return _synth_take("synth_extended_performance", tmp_path_factory, "performance", n_frames=200, extended=True)


@pytest.fixture(scope="session")
def extended_model_path(extended_training: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test identity's model with all 13 default actions (Table 1's ten, the jaw and the blinks)."""
    d = built_once(tmp_path_factory, "extended_model",
                   lambda d: _tracked_model(extended_training, d / "extended.npz"))
    return d / "extended.npz"


# ------------------------------------------------------------------------------------ person C, first half
PERSON_C_VIDEO = SHARED_DATA / "person_c_take1.mp4"
PERSON_C_REFERENCE = SHARED_DATA / "person_c_take1.landmarks68.csv"
#: person_c_take1 has 765 frames: the first half (0-381) trains person C's model, the second (382-764) is
#: "another take" of him.
PERSON_C_HALF = 382


def frames_from(video: Path, start: int) -> Iterator:
    """The frames of ``video`` from frame ``start`` on, read in order."""
    from facemap_core.io.video import VideoReader

    reader = VideoReader(video)
    for i, frame in enumerate(reader):
        if i >= start:
            yield frame
    reader.close()


@pytest.fixture(scope="session")
def person_c_model(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Person C's model of the first half of person_c_take1, built as a user builds it: ``facemap label`` proposes
    labels from the first half's reference landmarks, ``facemap build --every 2`` builds the action-specific
    model (scripts/walkthrough_real.sh's recipe).

    The model is the one ``build_tracked_model(load_training_data(video, first_half, "ibug68", every=2),
    labels=propose_labels(first_half_points).labels)`` gives, array for array; the real-data tests of
    test_real_footage, test_real_chain, test_headpose and test_addon_track all read it. Returns the folder
    (read-only: ``built_once``), the paths of ``first_half.csv``, ``labels.json`` and ``model.npz``, and the two
    commands' output.
    """
    if not (PERSON_C_VIDEO.exists() and PERSON_C_REFERENCE.exists()):
        pytest.skip(f"real videos not present at {SHARED_DATA}")

    def run(*args: object) -> str:
        p = subprocess.run([sys.executable, "-m", "facemap_core.cli", *map(str, args)], capture_output=True,
                           text=True)
        assert p.returncode == 0, f"facemap {' '.join(map(str, args))}: rc {p.returncode}\n{p.stderr}"
        return p.stdout + p.stderr

    def build(d: Path) -> None:
        rows = PERSON_C_REFERENCE.read_text().splitlines(keepends=True)
        (d / "first_half.csv").write_text("".join(rows[:1 + PERSON_C_HALF]))  # the header and frames 0-381
        (d / "label.txt").write_text(run("label", PERSON_C_VIDEO, "--landmarks", d / "first_half.csv", "-o",
                                         d / "labels.json"))
        (d / "build.txt").write_text(run("build", "--video", PERSON_C_VIDEO, "--landmarks", d / "first_half.csv",
                                         "--labels", d / "labels.json", "--scheme", "ibug68", "--every", "2", "-o",
                                         d / "model.npz"))

    d = built_once(tmp_path_factory, "person_c_half", build, inputs=(PERSON_C_VIDEO, PERSON_C_REFERENCE))
    return {"dir": d, "first_half": d / "first_half.csv", "labels": d / "labels.json", "model": d / "model.npz",
            "label": (d / "label.txt").read_text(), "build": (d / "build.txt").read_text()}


@pytest.fixture(scope="session")
def person_c_second_half(person_c_model: dict) -> tuple:
    """``person_c_model`` loaded, and its track of the second half of person_c_take1 from detection alone
    (``fit_video`` on the original video's frames 382-764, at 25 fps)."""
    from facemap_core.fit.tracking import fit_video
    from facemap_core.model.storage import load_model

    model = load_model(person_c_model["model"])
    return model, fit_video(model, frames_from(PERSON_C_VIDEO, PERSON_C_HALF), fps=25.0)
