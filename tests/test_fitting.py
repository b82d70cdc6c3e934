"""Video fitting and tracking (§3.2): AAM search from detection alone, lost faces, streaming, bad input.

Synthetic tests use identity 11 (no other test uses it); real-data tests use
person_c_take1 and skip where ../shared/data is absent. No timing assertions:
speed is measured by scripts/bench_fit.py.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.errors import FaceMapError
from facemap_core.model.schemes import inter_ocular_distance

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
needs_real_data = pytest.mark.skipif(not (SHARED_DATA / "person_c_take1.mp4").exists(),
                                     reason=f"real videos not present at {SHARED_DATA}")

FIT_IDENTITY = 11
PERF_SEED = 110
FACEMAP = [sys.executable, "-m", "facemap_core.cli.main"]


def run(*args: str | Path) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True, cwd=REPO,
                          env={"FACEMAP_PROGRESS": "0", "PATH": "/usr/bin:/bin", "OPENBLAS_NUM_THREADS": "1"})


def one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("facemap: error: ") and "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def errors_iod(points: np.ndarray, reference: np.ndarray, scheme) -> np.ndarray:
    return np.linalg.norm(points - reference, axis=2).mean(axis=1) / inter_ocular_distance(reference, scheme)


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.synth import make_take, write_take

    out = tmp_path_factory.mktemp("fit_synth")
    write_take(make_take(FIT_IDENTITY, "training", n_frames=300), out / "train")
    write_take(make_take(FIT_IDENTITY, "performance", seed=PERF_SEED, n_frames=150), out / "perf")
    return out


@pytest.fixture(scope="module")
def synth_model(synth_dir: Path):
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.io.labels import read_labels
    from facemap_core.model.build import load_training_data

    d = synth_dir / "train"
    return build_tracked_model(load_training_data(d / "video.mp4", d / "landmarks.csv"), labels=read_labels(d / "labels.json"))


@pytest.fixture(scope="module")
def synth_model_path(synth_model, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.model.storage import save_model

    p = tmp_path_factory.mktemp("fit_models") / "action.npz"
    save_model(p, synth_model)
    return p


@pytest.fixture(scope="module")
def real_model():
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.model.build import load_training_data

    data = load_training_data(SHARED_DATA / "person_c_take1.mp4", SHARED_DATA / "person_c_take1.landmarks68.csv",
                              "ibug68", every=5)
    return build_tracked_model(data, standard=True, variance=0.95)


@pytest.fixture(scope="module")
def real_model_path(real_model, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from facemap_core.model.storage import save_model

    p = tmp_path_factory.mktemp("fit_models") / "person_c.npz"
    save_model(p, real_model)
    return p


@pytest.fixture(scope="module")
def short_clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 60 frames of person_c_take1, re-encoded."""
    out = tmp_path_factory.mktemp("fit_clip") / "clip.mp4"
    cap = cv2.VideoCapture(str(SHARED_DATA / "person_c_take1.mp4"))
    w = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), 25, (400, 300))
    for _ in range(60):
        ok, f = cap.read()
        assert ok
        w.write(f)
    w.release()
    return out


# ----------------------------------------------------------------------------- the search
def test_fast_projection_equals_model_projection(synth_dir: Path, synth_model):
    from facemap_core.fit.search import get_fitter
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader

    _, pts = read_landmarks_csv(synth_dir / "perf" / "landmarks.csv")
    fitter = get_fitter(synth_model)
    assert get_fitter(synth_model) is fitter  # kept for the model
    for i, img in zip(range(3), VideoReader(synth_dir / "perf" / "video.mp4")):
        ext = synth_model.scheme.extend(pts[i])
        c_ref, _ = synth_model.project(img, ext)
        c = fitter.project(img, ext)
        assert np.allclose(c, c_ref, atol=1e-3 * max(1.0, np.abs(c_ref).max()))


def test_fitters_are_kept_per_model_and_options_and_do_not_keep_the_model(action_model_path: Path):
    """``get_fitter`` and ``get_refiner`` build once per model object and options, and let the model be freed."""
    import gc
    import weakref

    from facemap_core.fit.cache import ModelCache
    from facemap_core.fit.refine import CombinedRefiner, get_refiner
    from facemap_core.fit.search import Fitter, get_fitter
    from facemap_core.model.storage import load_model

    model = load_model(action_model_path)
    fitter, refiner = get_fitter(model), get_refiner(model)
    assert get_fitter(model) is fitter and get_refiner(model) is refiner
    assert get_fitter(model, refine=0) is not fitter and get_fitter(model, refine=0) is get_fitter(model, refine=0)
    assert get_fitter(load_model(action_model_path)) is not fitter  # an equal model is another object
    cache: ModelCache[Fitter] = ModelCache(Fitter)
    assert cache.get(model) is cache.get(model) and len(cache) == 1
    refiners: ModelCache[CombinedRefiner] = ModelCache(CombinedRefiner)
    refiners.get(model)
    alive = weakref.ref(model)
    del model
    gc.collect()
    assert alive() is None  # no cached fitter or refiner refers to its model
    assert len(cache) == 0 and len(refiners) == 0  # and the freed model's entries are gone


def test_pose_parameters_and_the_residual_of_any_points(synth_dir: Path, synth_model):
    """The tracker's view of the search: pose <-> (a, b, tx, ty), and the residual of points it did not fit."""
    from facemap_core.fit.search import get_fitter, pose_from_params, pose_params
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader
    from facemap_core.model.shapes import Similarity

    fitter = get_fitter(synth_model)
    pose = Similarity(1.7, 0.3, np.array([120.0, 80.0]))
    a, b, tx, ty = pose_params(pose)
    x = fitter.shape_points(Similarity(1.0, 0.0, np.zeros(2)), np.zeros(fitter.n_shape))
    assert np.allclose(pose.apply(x), x @ np.array([[a, -b], [b, a]]).T + [tx, ty])
    back = pose_from_params(np.array([a, b, tx, ty]))
    assert back.scale == pytest.approx(1.7) and back.angle == pytest.approx(0.3)
    assert np.allclose(back.translation, pose.translation)
    _, pts = read_landmarks_csv(synth_dir / "perf" / "landmarks.csv")
    img = next(iter(VideoReader(synth_dir / "perf" / "video.mp4")))
    fit = fitter.fit(img, *fitter.project_points(synth_model.scheme.extend(pts[0])))
    pyr = fitter.prepare(img)
    assert fitter.residual(pyr, fit.points, 0) == pytest.approx(fit.residual, rel=5e-3, abs=1e-5)
    for level in range(len(fitter.levels)):
        assert fitter.residual(pyr, fit.points + [6.0, 0.0], level) > fitter.residual(pyr, fit.points, level)


def test_search_converges_from_a_displaced_start(synth_dir: Path, synth_model):
    """Pose off by 6 % in scale, 4 degrees and 5 px, mean shape: the search comes back to the truth."""
    from facemap_core.fit.search import get_fitter
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader
    from facemap_core.model.shapes import Similarity

    _, pts = read_landmarks_csv(synth_dir / "perf" / "landmarks.csv")
    fitter = get_fitter(synth_model)
    sch = synth_model.scheme
    for i, img in zip(range(0, 150, 50), itertools.islice(VideoReader(synth_dir / "perf" / "video.mp4"), 0, 150, 50)):
        truth = sch.extend(pts[i])
        pose, _ = fitter.project_points(truth)
        start = Similarity(pose.scale * 1.06, pose.angle + np.radians(4), pose.translation + np.array([5.0, -3.0]))
        before = errors_iod(fitter.shape_points(start, np.zeros(fitter.n_shape))[None, :sch.n_points], pts[i][None], sch)
        fit = fitter.fit(img, start, None, levels=fitter.detect_levels)
        after = errors_iod(fit.points[None, :sch.n_points], pts[i][None], sch)
        assert before[0] > 0.05
        assert after[0] < 0.02, (i, before, after)
        assert fit.quality > 0.7


def test_synthetic_performance_from_detection(synth_dir: Path, synth_model):
    """§3.2 on synthetic data: no landmarks given; landmark error and action trajectories against the truth."""
    from facemap_core.fit.search import get_fitter
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.trajectories import read_trajectories
    from facemap_core.io.video import VideoReader
    from facemap_core.model.action_modes import action_values

    perf = synth_dir / "perf"
    track = fit_video(synth_model, perf / "video.mp4")
    _, pts = read_landmarks_csv(perf / "landmarks.csv")
    truth = read_trajectories(perf / "truth.csv").values
    assert len(track) == 150 and track.n_lost == 0
    err = errors_iod(track.landmarks, pts, synth_model.scheme)
    assert np.median(err) <= 0.02, np.median(err)
    assert np.isfinite(track.values).all() and np.isfinite(track.params).all()
    # every action's trajectory, from detection alone, follows the truth
    r_fit = {a: np.corrcoef(track.values[:, i], truth[:, i])[0, 1] for i, a in enumerate(ACTIONS)}
    assert min(r_fit.values()) >= 0.9, r_fit
    # and the fit loses little against the read-out with the true landmarks
    fitter = get_fitter(synth_model)
    c_true = np.stack([fitter.project(img, synth_model.scheme.extend(p))
                       for img, p in zip(VideoReader(perf / "video.mp4"), pts)])
    v_true = action_values(synth_model, c_true)
    for i, a in enumerate(ACTIONS):
        r_true = np.corrcoef(v_true[:, i], truth[:, i])[0, 1]
        assert r_fit[a] >= r_true - 0.1, (a, r_fit[a], r_true)


def test_lost_frames_are_marked_and_never_invented(synth_dir: Path, synth_model):
    """Frames with the face blanked out are lost: NaN (or the held value), and tracking recovers after them."""
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.video import VideoReader

    frames = [img for img in itertools.islice(VideoReader(synth_dir / "perf" / "video.mp4"), 40)]
    gone = range(15, 22)
    for i in gone:
        frames[i] = np.full_like(frames[i], 128)
    nan_track = fit_video(synth_model, frames, lost="nan")
    assert nan_track.lost[list(gone)].all() and not nan_track.lost[:15].any() and not nan_track.lost[23:].any()
    assert np.isnan(nan_track.values[list(gone)]).all() and np.isnan(nan_track.landmarks[list(gone)]).all()
    assert (nan_track.quality[list(gone)] == 0).all()
    assert nan_track.stats["frames"] == len(nan_track) and nan_track.stats["lost"] == nan_track.n_lost
    held = fit_video(synth_model, frames, lost="hold")
    for i in gone:
        assert np.array_equal(held.values[i], held.values[14]) and np.array_equal(held.landmarks[i], held.landmarks[14])
    assert held.lost[list(gone)].all()
    traj = held.to_trajectories()
    assert list(traj.extra["lost"][14:23]) == [0] + [1] * 7 + [int(held.lost[22])]
    with pytest.raises(FaceMapError):
        fit_video(synth_model, frames, lost="zero")


def test_smoothing_is_optional_and_reduces_jitter(synth_dir: Path, synth_model):
    from facemap_core.fit.tracking import OneEuroFilter, fit_video
    from facemap_core.io.video import VideoReader

    f = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    rng = np.random.default_rng(0)
    noisy = 1.0 + 0.1 * rng.standard_normal((100, 3))
    out = np.stack([f(x, i / 25) for i, x in enumerate(noisy)])
    assert out[20:].std(axis=0).max() < 0.5 * noisy[20:].std(axis=0).min()
    # it follows a change of the signal: a step is reached within a few tenths of a second, not at once
    g = OneEuroFilter(min_cutoff=1.0, beta=0.0)
    step = np.r_[np.zeros((50, 3)), np.ones((50, 3))]
    followed = np.stack([g(x, i / 25) for i, x in enumerate(step)])
    assert (followed[50] < 0.5).all() and (np.abs(followed[75:] - 1.0) < 0.01).all()
    frames = list(itertools.islice(VideoReader(synth_dir / "perf" / "video.mp4"), 30))
    raw = fit_video(synth_model, frames)
    smooth = fit_video(synth_model, frames, smooth=True)
    assert np.abs(np.diff(smooth.params, axis=0)).mean() <= np.abs(np.diff(raw.params, axis=0)).mean()
    # ... and still follows the face: the smoothed landmarks stay close to the raw ones while the face moves
    iod = inter_ocular_distance(raw.landmarks, synth_model.scheme)
    lag = np.linalg.norm(smooth.landmarks - raw.landmarks, axis=2).mean(axis=1) / iod
    print(f"\n[smoothing] moving take: mean lag {lag.mean():.4f} IOD")
    assert lag.mean() < 0.05
    # a still face with fresh sensor noise in every frame: the truth is constant, so every frame-to-frame
    # change is jitter, and smoothing must take most of it away
    noise = np.random.default_rng(1)
    still = [np.clip(frames[0] + noise.normal(0.0, 4.0, frames[0].shape), 0, 255).astype(np.uint8)
             for _ in range(30)]
    raw_still = fit_video(synth_model, still)
    smooth_still = fit_video(synth_model, still, smooth=True)
    assert not raw_still.lost.any() and not smooth_still.lost.any()

    def jitter(a: np.ndarray) -> float:
        return float(np.var(np.diff(a[5:], axis=0), axis=0).sum())

    for name in ("params", "landmarks", "values"):
        r, s = jitter(getattr(raw_still, name)), jitter(getattr(smooth_still, name))
        print(f"[smoothing] still face: {name} jitter {r:.3g} raw, {s:.3g} smoothed")
        assert r > 0 and s < 0.25 * r, (name, r, s)


def test_streaming_sink_without_keeping_arrays(synth_dir: Path, synth_model, tmp_path: Path):
    from facemap_core.fit.track import TrackWriter
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.trajectories import read_trajectories
    from facemap_core.io.video import VideoReader

    frames = itertools.islice(VideoReader(synth_dir / "perf" / "video.mp4"), 25)

    writer = TrackWriter(tmp_path / "t.csv", synth_model.scheme.n_points, synth_model.n_modes,
                         landmarks=tmp_path / "l.csv", params=tmp_path / "c.npz",
                         actions=synth_model.action_names)
    seen = []

    def sink(ff):
        seen.append(ff.index)
        writer(ff)

    track = fit_video(synth_model, frames, keep=False, sink=sink)
    assert not (tmp_path / "t.csv").exists()  # files appear only when complete
    writer.close()
    assert len(track) == 0 and track.frames_read == 25 and seen == list(range(25))
    traj = read_trajectories(tmp_path / "t.csv", require_all=True)
    assert len(traj) == 25 and set(traj.extra) == {"quality", "lost"}
    fr, pts = read_landmarks_csv(tmp_path / "l.csv", allow_missing=True)
    assert pts.shape == (25, synth_model.scheme.n_points, 2)
    with np.load(tmp_path / "c.npz") as z:
        assert z["c"].shape == (25, synth_model.n_modes) and list(z["frames"]) == list(range(25))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.npz", "l.csv", "t.csv"]


def test_detector_calibration_is_stored_in_the_model(synth_dir: Path, synth_model):
    from facemap_core.fit.detect import calibrate_detector, model_calibration

    cal = calibrate_detector(synth_model, synth_dir / "train" / "video.mp4", synth_dir / "train" / "landmarks.csv",
                             every=20)
    try:
        assert cal.samples >= 5 and synth_model.info["detector"]["k"] == pytest.approx(cal.k)
        assert 0.2 < cal.k < 0.8 and abs(cal.dx) < 0.1
        assert model_calibration(synth_model).k == pytest.approx(cal.k)
    finally:
        synth_model.info.pop("detector", None)


# ----------------------------------------------------------------------------- command line and bad input
def test_cli_fit_writes_all_outputs(synth_dir: Path, synth_model_path: Path, tmp_path: Path):
    from facemap_core.io.trajectories import read_trajectories

    proc = run("fit", synth_model_path, synth_dir / "perf" / "video.mp4", "-o", tmp_path / "traj.csv",
               "--landmarks-out", tmp_path / "lm.csv", "--params-out", tmp_path / "c.csv", "--lost", "hold",
               "--threads", "1")
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.strip() == ""
    assert "tracked 150 of 150 frames" in proc.stdout
    traj = read_trajectories(tmp_path / "traj.csv", require_all=True)
    assert len(traj) == 150 and np.isfinite(traj.values).all()
    assert (tmp_path / "lm.csv").read_text().count("\n") == 151
    assert (tmp_path / "c.csv").read_text().splitlines()[0].startswith("frame,time_s,c_0,")


def test_cli_no_face(synth_model_path: Path, tmp_path: Path):
    video = tmp_path / "wall.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25, (256, 256))
    for i in range(6):
        img = np.full((256, 256, 3), 90 + 10 * i, np.uint8)
        cv2.rectangle(img, (40, 60), (120, 200), (40, 120, 200), -1)
        w.write(img)
    w.release()
    one_line_error(run("fit", synth_model_path, video, "-o", tmp_path / "t.csv"), "no face found")
    assert not (tmp_path / "t.csv").exists()


def test_cli_video_far_smaller_than_the_reference_frame(synth_model_path: Path, tmp_path: Path):
    video = tmp_path / "tiny.mp4"
    w = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 25, (24, 24))
    for _ in range(3):
        w.write(np.full((24, 24, 3), 100, np.uint8))
    w.release()
    one_line_error(run("fit", synth_model_path, video, "-o", tmp_path / "t.csv"), "far smaller", "reference frame")


def test_cli_model_of_another_format_version(synth_model_path: Path, synth_dir: Path, tmp_path: Path):
    with np.load(synth_model_path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes().decode())
    meta["version"] = 99
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "old.npz", **arrays)
    one_line_error(run("fit", tmp_path / "old.npz", synth_dir / "perf" / "video.mp4", "-o", tmp_path / "t.csv"),
                   "version 99")


@needs_real_data
def test_cli_truncated_video_keeps_the_frames_read(real_model_path: Path, tmp_path: Path):
    from facemap_core.io.trajectories import read_trajectories

    data = (SHARED_DATA / "person_c_take1.mp4").read_bytes()
    video = tmp_path / "cut.mp4"
    video.write_bytes(data[: len(data) // 4])
    proc = run("fit", real_model_path, video, "-o", tmp_path / "t.csv", "--landmarks-out", tmp_path / "l.csv")
    line = one_line_error(proc, "corrupt or truncated")
    traj = read_trajectories(tmp_path / "t.csv")
    assert 20 < len(traj) < 765 and f"after {len(traj)} frames" in line
    assert list(traj.frames) == list(range(len(traj)))
    assert (tmp_path / "l.csv").read_text().count("\n") == len(traj) + 1


# ----------------------------------------------------------------------------- real video
@needs_real_data
def test_real_video_from_detection(real_model, short_clip: Path):
    """person_c_take1, model from every 5th frame, 200 frames fitted from detection alone."""
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.landmarks import read_landmarks_csv
    from facemap_core.io.video import VideoReader

    frames = itertools.islice(VideoReader(SHARED_DATA / "person_c_take1.mp4"), 200)
    track = fit_video(real_model, frames)
    _, ref = read_landmarks_csv(SHARED_DATA / "person_c_take1.landmarks68.csv")
    ok = ~track.lost
    assert track.lost_fraction < 0.02
    err = errors_iod(track.landmarks[ok], ref[:200][ok], real_model.scheme)
    assert np.median(err) <= 0.02, np.median(err)
    assert np.percentile(err, 95) <= 0.04
    assert np.isnan(track.values).all()  # a standard model has no action modes: NaN, not invented
    assert np.isfinite(track.params[ok]).all()
    clip = fit_video(real_model, short_clip)  # the same face, re-encoded: same result
    assert clip.n_lost == 0 and np.median(errors_iod(clip.landmarks, ref[:60], real_model.scheme)) <= 0.02


def test_limited_threads_restores_the_counts() -> None:
    """A block run with limited threads (a batch take run in the caller's process) leaves the counts as they were."""
    import cv2

    from facemap_core.fit import threads as T

    before = (cv2.getNumThreads(), T._BLAS[0]() if T._BLAS is not None else None)
    with T.limited_threads(1):
        assert cv2.getNumThreads() == 1
        if T._BLAS is not None:
            assert T._BLAS[0]() == 1
    assert (cv2.getNumThreads(), T._BLAS[0]() if T._BLAS is not None else None) == before
