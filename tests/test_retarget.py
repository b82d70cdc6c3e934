"""Retargeting a performance onto another person's model (§3.2), the Fig. 9 montage and the HTML report.

Synthetic identities 5 (the performer, A) and 6 (the target, B); the core
tests use 3 and 4 and independent checks 11.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from facemap_core.actions import ACTIONS
from facemap_core.errors import FaceMapError
from facemap_core.io.trajectories import Trajectories, write_trajectories
from facemap_core.model.action_modes import action_values

A_ID, B_ID = 5, 6
TRAIN_FRAMES = 232  # a shortened training schedule: every action, fewer frames (keeps the suite quick)
PERF_FRAMES = 150


def _build(identity: int, out: Path):
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.io.labels import read_labels
    from facemap_core.model.build import load_training_data
    from facemap_core.model.storage import save_model
    from facemap_core.synth import make_take, write_take

    d = out / f"train{identity}"
    write_take(make_take(identity, "training", n_frames=TRAIN_FRAMES), d)
    data = load_training_data(d / "video.mp4", d / "landmarks.csv")
    model = build_tracked_model(data, labels=read_labels(d / "labels.json"))
    save_model(out / f"model{identity}.npz", model)
    return model, d


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Models of A and B, A's performance take and A's trajectories from projecting it with A's model."""
    from facemap_core.fit.projection import project_video
    from facemap_core.model.build import read_any_landmarks
    from facemap_core.synth import make_take, write_take

    root = tmp_path_factory.mktemp("retarget")
    model_a, train_a = _build(A_ID, root)
    model_b, train_b = _build(B_ID, root)
    perf = root / "perfA"
    write_take(make_take(A_ID, "performance", n_frames=PERF_FRAMES), perf)
    frames, points = read_any_landmarks(perf / "landmarks.csv")
    traj, _ = project_video(model_a, perf / "video.mp4", frames, points)
    write_trajectories(root / "trajA.csv", traj)
    return {"root": root, "A": model_a, "B": model_b, "train_a": train_a, "train_b": train_b, "perf": perf,
            "traj": traj, "traj_path": root / "trajA.csv", "A_path": root / f"model{A_ID}.npz",
            "B_path": root / f"model{B_ID}.npz"}


@pytest.fixture(scope="module")
def retargeted(world: dict) -> dict:
    """A's trajectories rendered on B (default placement), with PNGs and the rendered landmarks."""
    from facemap_core.targets.retarget import retarget_video

    root = world["root"]
    summary = retarget_video(world["traj"], world["B"], root / "B.mp4", png_dir=root / "B_png",
                             landmarks_out=root / "B_landmarks.csv", progress=False)
    return {"summary": summary, "video": root / "B.mp4", "landmarks": root / "B_landmarks.csv",
            "png": root / "B_png"}


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def run_cli(capsys: pytest.CaptureFixture[str]):
    """Run ``facemap ARGS`` in-process (as the console script does) and capture its output."""
    from facemap_core.cli.main import main

    def run(*args: str | Path) -> CliResult:
        capsys.readouterr()
        rc = main([str(a) for a in args])
        out = capsys.readouterr()
        return CliResult(rc, out.out, out.err)

    return run


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


# ----------------------------------------------------------------------------- the inverse read-out
def test_inverse_of_the_direction_readout_is_exact(world: dict):
    from facemap_core.targets.retarget import trajectories_to_params

    traj = world["traj"]
    c = trajectories_to_params(traj, world["B"])
    assert c.shape == (len(traj), world["B"].n_modes)
    back = action_values(world["B"], c)
    # NNLS under the noise-whitened metric solves to about 1e-4
    np.testing.assert_allclose(back, np.clip(traj.values, 0, 1), atol=1e-3)


def test_inverse_of_the_paper_mode_readout_is_exact(world: dict):
    from facemap_core.targets.retarget import trajectories_to_params

    model = world["B"]
    rng = np.random.default_rng(0)
    vals = rng.uniform(-1, 1, (30, len(ACTIONS)))
    for a, e in model.actions.modes.items():  # a shared mode's pair never goes negative
        if e.shared_with:
            vals[:, ACTIONS.index(a)] = np.abs(vals[:, ACTIONS.index(a)])
    shared_pairs = {tuple(sorted((a, e.shared_with))) for a, e in model.actions.modes.items() if e.shared_with}
    for a, b in shared_pairs:  # one side of a shared mode at a time
        vals[::2, ACTIONS.index(a)] = 0.0
        vals[1::2, ACTIONS.index(b)] = 0.0
    frames = np.arange(len(vals))
    traj = Trajectories(frames, frames / 25.0, vals)
    c = trajectories_to_params(traj, model, readout="mode")
    np.testing.assert_allclose(action_values(model, c, readout="mode"), vals, atol=1e-9)


def test_values_are_clipped_nans_held_and_counted(world: dict):
    from facemap_core.targets.retarget import trajectories_to_params

    frames = np.arange(6)
    vals = np.zeros((6, len(ACTIONS)))
    j = ACTIONS.index("smile")
    vals[:, j] = [np.nan, 0.5, np.nan, 2.0, 1.0, np.nan]
    stats: dict = {}
    c = trajectories_to_params(Trajectories(frames, frames / 25.0, vals), world["B"], stats=stats)
    got = action_values(world["B"], c)[:, j]
    np.testing.assert_allclose(got, [0.0, 0.5, 0.5, 1.0, 1.0, 1.0], atol=1e-6)
    assert stats["nan_values"] == 3 and stats["clipped_values"] == 1


def test_a_subset_of_actions_drives_only_those(world: dict):
    from facemap_core.targets.retarget import trajectories_to_params

    frames = np.arange(3)
    traj = Trajectories(frames, frames / 25.0, np.array([[0.0], [0.5], [1.0]]), ("frown",))
    stats: dict = {}
    v = action_values(world["B"], trajectories_to_params(traj, world["B"], stats=stats))
    np.testing.assert_allclose(v[:, ACTIONS.index("frown")], [0, 0.5, 1.0], atol=1e-6)
    assert np.abs(np.delete(v, ACTIONS.index("frown"), axis=1)).max() < 1e-6
    assert stats["absent"] == [a for a in ACTIONS if a != "frown"]


# ----------------------------------------------------------------------------- fidelity
def test_fidelity_b_model_recovers_a_trajectories(world: dict, retargeted: dict):
    """Project the retargeted B video with B's model (at the rendered landmarks): r >= 0.9 per action."""
    from facemap_core.fit.projection import project_video
    from facemap_core.model.build import read_any_landmarks

    s = retargeted["summary"]
    assert s.n_frames == PERF_FRAMES and s.size == (256, 256) and s.readout == "directions"
    frames, points = read_any_landmarks(retargeted["landmarks"])
    assert points.shape == (PERF_FRAMES, world["B"].scheme.n_points, 2)
    recovered, _ = project_video(world["B"], retargeted["video"], frames, points)
    source = world["traj"].values
    r = {a: _pearson(recovered.values[:, j], source[:, j]) for j, a in enumerate(ACTIONS)}
    print("fidelity r per action:", {a: round(v, 3) for a, v in r.items()})
    assert min(r.values()) >= 0.9, r
    # the source performance really exercises every action
    assert (source.max(axis=0) > 0.3).all()


def test_png_frames_match_the_video(retargeted: dict):
    from facemap_core.io.video import VideoReader

    pngs = sorted(retargeted["png"].glob("frame_*.png"))
    assert len(pngs) == PERF_FRAMES and pngs[0].name == "frame_0000.png"
    first = next(iter(VideoReader(retargeted["video"])))
    png0 = cv2.imread(str(pngs[0]))
    assert png0.shape == first.shape
    assert np.abs(png0.astype(int) - first).mean() < 4  # the same frame, up to video compression


# ----------------------------------------------------------------------------- look (automated proxies)
def test_no_holes_or_tears_inside_the_face(world: dict):
    """On a magenta background, no pixel inside the synthesised face is background (no gaps at triangle edges)."""
    from facemap_core.model.warp import rasterize_triangles
    from facemap_core.targets.render import render_frame
    from facemap_core.targets.retarget import default_pose, trajectories_to_params

    model = world["B"]
    traj = world["traj"]
    c = trajectories_to_params(traj, model)
    strongest = int(np.argmax(np.abs(c).sum(axis=1)))
    bg = np.zeros((256, 256, 3), np.uint8)
    bg[:] = (255, 0, 255)
    frame, pts = render_frame(model, c[strongest], default_pose(model), bg, 0.45, 0.13, refine=1)
    inside = rasterize_triangles(pts, model.frame.triangles, (256, 256)) >= 0
    inside = cv2.erode(inside.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    magenta = (frame[..., 1].astype(int) < 40) & (frame[..., 0] > 200) & (frame[..., 2] > 200)
    assert inside.sum() > 5000
    assert not (magenta & inside).any()


def test_retargeted_face_is_b_not_a(world: dict, retargeted: dict):
    """The retargeted neutral face's shape-free texture is much closer to B's real face than to A's."""
    from facemap_core.io.video import VideoReader
    from facemap_core.model.appearance import normalise_texture, sample_texture
    from facemap_core.model.build import read_any_landmarks

    model = world["B"]
    neutral = int(np.argmin(world["traj"].values.sum(axis=1)))

    def tex(video: Path, landmarks: Path, frame: int) -> np.ndarray:
        frames, pts = read_any_landmarks(landmarks)
        for i, img in enumerate(VideoReader(video)):
            if i == frame:
                ext = model.scheme.extend(pts[list(frames).index(frame)])
                return normalise_texture(sample_texture(model.frame, img, ext, model.channels))[0]
        raise AssertionError("frame not found")

    ours = tex(retargeted["video"], retargeted["landmarks"], neutral)
    b_real = tex(world["train_b"] / "video.mp4", world["train_b"] / "landmarks.csv", 0)
    a_real = tex(world["perf"] / "video.mp4", world["perf"] / "landmarks.csv", neutral)
    # the synthetic people share a face layout, so both correlate highly; B's mismatch is a fraction of A's
    assert _pearson(ours, b_real) > 0.95
    assert 1 - _pearson(ours, b_real) < 0.5 * (1 - _pearson(ours, a_real))


def test_background_with_landmarks_places_the_face_there(world: dict, tmp_path: Path):
    from facemap_core.model.build import read_any_landmarks
    from facemap_core.targets.retarget import retarget_video

    short = Trajectories(world["traj"].frames[:5], world["traj"].time_s[:5], world["traj"].values[:5])
    tb = world["train_b"]
    s = retarget_video(short, world["B_path"], tmp_path / "bg.mp4", background=tb / "video.mp4",
                       background_landmarks=tb / "landmarks.csv", landmarks_out=tmp_path / "bg.csv",
                       size=(320, 320), progress=False)
    assert s.placement == "background-landmarks" and s.size == (320, 320)
    _, real = read_any_landmarks(tb / "landmarks.csv")
    _, ours = read_any_landmarks(tmp_path / "bg.csv")
    # neutral start: within a couple of pixels of the background face (scaled by 320/256)
    assert np.abs(ours[0] - real[0] * 1.25).max() < 6.0
    assert 0.3 < s.offset < 0.6 and 0.05 < s.gain < 0.25


# ----------------------------------------------------------------------------- bad input
@pytest.fixture(scope="module")
def bad_models(world: dict) -> dict:
    from facemap_core.model.schemes import load_scheme
    from facemap_core.model.storage import load_model, save_model

    root = world["root"]
    lacking = load_model(world["B_path"])
    t = lacking.actions

    def drop(d: Mapping) -> dict:
        return {a: v for a, v in d.items() if a != "nose_wrinkle"}

    lacking.actions = replace(t, modes=drop(t.modes), directions=drop(t.directions),
                              metric=replace(t.metric, direction_max=drop(t.metric.direction_max)))
    assert lacking.actions.missing == ("nose_wrinkle",)
    save_model(root / "lacking.npz", lacking)
    other = load_model(world["B_path"])
    other.scheme = load_scheme("ibug68")  # same model point count (68 + 9 derived), another scheme
    save_model(root / "ibug.npz", other)
    return {"lacking": root / "lacking.npz", "ibug": root / "ibug.npz"}


def _one_line_error(proc: CliResult) -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("facemap: error: "), proc.stderr
    return lines[0]


def test_cli_retarget_and_montage_work(world: dict, tmp_path: Path, run_cli):
    short = tmp_path / "short.csv"
    t = world["traj"]
    write_trajectories(short, Trajectories(t.frames[:8], t.time_s[:8], t.values[:8]))
    out = tmp_path / "out.mp4"
    proc = run_cli("retarget", short, "--model", world["B_path"], "-o", out, "--source-model", world["A_path"],
                    "--landmarks-out", tmp_path / "l.csv", "--readout", "mode")
    assert proc.returncode == 0, proc.stderr
    assert out.is_file() and (tmp_path / "l.csv").is_file() and "retargeted 8 frames" in proc.stdout
    proc = run_cli("montage", world["perf"] / "video.mp4", out, "-o", tmp_path / "m.mp4", "--png-dir",
                    tmp_path / "m", "--frames", "0,3,7")
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == ["fig9_montage.png", "montage_0000.png",
                                                                  "montage_0003.png", "montage_0007.png"]


def test_cli_target_lacking_an_action(world: dict, bad_models: dict, tmp_path: Path, run_cli):
    out = tmp_path / "x.mp4"
    line = _one_line_error(run_cli("retarget", world["traj_path"], "--model", bad_models["lacking"], "-o", out))
    assert "nose_wrinkle" in line and "no action mode" in line
    assert not out.exists() and not list(tmp_path.iterdir())


def test_cli_target_of_another_scheme(world: dict, bad_models: dict, tmp_path: Path, run_cli):
    out = tmp_path / "x.mp4"
    line = _one_line_error(run_cli("retarget", world["traj_path"], "--model", bad_models["ibug"], "-o", out,
                                    "--source-model", world["A_path"]))
    assert "scheme" in line and "ibug68" in line and "facemap77" in line
    assert not list(tmp_path.iterdir())
    # background landmarks of the wrong scheme
    lm = tmp_path / "lm68.csv"
    from facemap_core.io.landmarks import write_landmarks_csv

    write_landmarks_csv(lm, np.array([0]), np.zeros((1, 68, 2)))
    line = _one_line_error(run_cli("retarget", world["traj_path"], "--model", world["B_path"], "-o", out,
                                    "--background", world["train_b"] / "video.mp4", "--background-landmarks", lm))
    assert "68 landmarks" in line and not out.exists()


@pytest.mark.parametrize("case", ["no_folder", "is_folder", "bad_suffix", "png_is_file", "landmarks_no_folder"])
def test_cli_unwritable_outputs_fail_before_work(world: dict, tmp_path: Path, case: str, run_cli):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    out = tmp_path / "ok.mp4"
    extra: list[str | Path] = []
    if case == "no_folder":
        out = tmp_path / "missing" / "x.mp4"
    elif case == "is_folder":
        out = tmp_path / "adir"
    elif case == "bad_suffix":
        out = tmp_path / "x.txt"
    elif case == "png_is_file":
        extra = ["--png-dir", tmp_path / "afile"]
    else:
        extra = ["--landmarks-out", tmp_path / "missing" / "l.csv"]
    line = _one_line_error(run_cli("retarget", world["traj_path"], "--model", world["B_path"], "-o", out, *extra))
    assert "write" in line or "video file" in line or "folder" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]  # nothing partial left behind
    assert not list((tmp_path / "adir").iterdir())


def test_failure_mid_render_leaves_nothing(world: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    from facemap_core.targets import retarget

    calls = {"n": 0}
    real = retarget.render_frame

    def flaky(*a, **k):
        calls["n"] += 1
        if calls["n"] > 3:
            raise RuntimeError("disk on fire")
        return real(*a, **k)

    monkeypatch.setattr(retarget, "render_frame", flaky)
    with pytest.raises(RuntimeError):
        retarget.retarget_video(world["traj"], world["B"], tmp_path / "v.mp4", png_dir=tmp_path / "png",
                                landmarks_out=tmp_path / "l.csv", progress=False)
    assert list(tmp_path.iterdir()) == []


def test_api_errors_are_facemap_errors(world: dict, bad_models: dict, tmp_path: Path):
    from facemap_core.model.storage import load_model
    from facemap_core.targets.retarget import retarget_video, trajectories_to_params

    with pytest.raises(FaceMapError, match="nose_wrinkle"):
        trajectories_to_params(world["traj"], load_model(bad_models["lacking"]))
    with pytest.raises(FaceMapError, match="scheme"):
        retarget_video(world["traj"], bad_models["ibug"], tmp_path / "v.mp4", source_model=world["A"])
    with pytest.raises(FaceMapError, match="read-out"):
        trajectories_to_params(world["traj"], world["B"], readout="bogus")
    assert list(tmp_path.iterdir()) == []


# ----------------------------------------------------------------------------- montage
def _video(path: Path, n: int, colour: tuple[int, int, int], size: tuple[int, int] = (128, 96)) -> Path:
    from facemap_core.io.video import VideoWriter

    with VideoWriter(path, 25.0, size) as w:
        for i in range(n):
            img = np.full((size[1], size[0], 3), colour, np.uint8)
            cv2.putText(img, str(i), (5, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.0, (255, 255, 255), 2)
            w.write(img)
    return path


def test_montage_three_columns_from_a_png_folder(tmp_path: Path):
    from facemap_core.io.video import VideoReader
    from facemap_core.targets.montage import montage

    src = _video(tmp_path / "s.mp4", 12, (40, 40, 160))
    tgt = _video(tmp_path / "t.mp4", 12, (40, 160, 40))
    head = tmp_path / "head"
    head.mkdir()
    for f in range(1, 11):  # Blender numbering from 1; frames 10 and 11 have no render
        cv2.imwrite(str(head / f"frame_{f:04d}.png"), np.full((200, 200, 3), (160, 40, 40), np.uint8))
    s = montage(src, tgt, head, tmp_path / "m.mp4", tmp_path / "png", frames=[0, 5, 11], progress=False)
    assert s.columns == 3 and s.n_frames == 12 and s.head_frames_missing == 2
    frames = list(VideoReader(tmp_path / "m.mp4"))
    assert len(frames) == 12 and frames[0].shape[1] == s.size[0] and frames[0].shape[0] == s.size[1]
    # panels at the source's height, side by side: the head panel (blue) is on the right
    mid = frames[0][s.size[1] // 2]
    assert mid[: s.size[0] // 3, 2].mean() > mid[: s.size[0] // 3, 0].mean()  # red-ish source on the left
    assert mid[-40:, 0].mean() > 120  # blue head on the right
    names = sorted(p.name for p in (tmp_path / "png").iterdir())
    assert names == ["fig9_montage.png", "montage_0000.png", "montage_0005.png", "montage_0011.png"]
    sheet = cv2.imread(str(tmp_path / "png" / "fig9_montage.png"))
    assert sheet.shape[0] > 3 * 90  # three rows


def test_montage_without_head_and_with_a_head_video(tmp_path: Path):
    from facemap_core.targets.montage import montage

    src = _video(tmp_path / "s.mp4", 10, (40, 40, 160))
    tgt = _video(tmp_path / "t.mp4", 8, (40, 160, 40))
    s2 = montage(src, tgt, None, tmp_path / "two.mp4", progress=False)
    assert s2.columns == 2 and s2.n_frames == 8 and any("shorter" in n for n in s2.notes)
    hv = _video(tmp_path / "h.mp4", 10, (160, 40, 40), size=(100, 100))
    s3 = montage(src, tgt, hv, tmp_path / "three.mp4", progress=False)
    assert s3.columns == 3 and s3.head_frames_missing == 0 and s3.size[0] > s2.size[0]


def test_expressive_frames_pick_neutral_and_peaks():
    from facemap_core.targets.montage import expressive_frames

    v = np.zeros((100, len(ACTIONS)))
    v[:, 0] = 0.05
    v[20:30, 1] = np.linspace(0.2, 1.0, 10)
    v[60:70, 3] = 0.8
    v[0, 0] = v[0, 1] = 0.3
    picks = expressive_frames(v, n=3)
    assert len(picks) == 3 and 29 in picks and 60 in picks
    assert v[picks[0]].sum() <= v[29].sum()


def test_montage_bad_input(tmp_path: Path):
    from facemap_core.targets.montage import montage, parse_frames

    src = _video(tmp_path / "s.mp4", 5, (40, 40, 160))
    with pytest.raises(FaceMapError, match="past the end"):
        montage(src, src, None, tmp_path / "m.mp4", frames=[9], progress=False)
    with pytest.raises(FaceMapError, match="no such head"):
        montage(src, src, tmp_path / "nohead", tmp_path / "m.mp4", progress=False)
    with pytest.raises(FaceMapError, match="write"):
        montage(src, src, None, tmp_path / "nope" / "m.mp4", progress=False)
    assert not (tmp_path / "m.mp4").exists()
    assert parse_frames("0,10:20:5, 3-4") == [0, 3, 4, 10, 15, 20]
    with pytest.raises(FaceMapError):
        parse_frames("a,b")


# ----------------------------------------------------------------------------- HTML report
def test_html_report(tmp_path: Path):
    from facemap_core.evaluate.page import write_html_report

    fig = tmp_path / "elsewhere" / "fig.png"
    fig.parent.mkdir()
    cv2.imwrite(str(fig), np.zeros((10, 10, 3), np.uint8))
    out = tmp_path / "report"
    page = write_html_report(out, [
        {"title": "Fig. 9 <montage>", "text": "One & two.\n\nThree.", "figures": [(fig, "rows: A, B, head")]},
        {"title": "Accuracy", "numbers": {"min r": np.float64(0.9634), "frames": np.int64(150), "lost": None},
         "tables": [{"caption": "per action", "columns": ["action", "r"], "rows": [["smile", 0.99]]}],
         "links": [("video", "B.mp4")]},
    ], title="Demo")
    text = page.read_text()
    assert page == out / "index.html" and (out / "figures" / "fig.png").is_file()
    assert 'src="figures/fig.png"' in text and "rows: A, B, head" in text
    assert "Fig. 9 &lt;montage&gt;" in text and "One &amp; two." in text
    assert "0.963" in text and ">150<" in text and "<script" not in text and "http" not in text
    with pytest.raises(FaceMapError, match="not found"):
        write_html_report(tmp_path / "r2", [{"title": "x", "figures": [tmp_path / "missing.png"]}])
    embedded = write_html_report(tmp_path / "r3", [{"title": "x", "figures": [fig]}], embed=True).read_text()
    assert "data:image/png;base64," in embedded


def test_negative_values_synthesise_no_action(world: dict):
    """A signed trajectory's negative part (an action's opposite side) is not synthesised: as 0."""
    from facemap_core.targets.retarget import trajectories_to_params

    traj = world["traj"]
    rng = np.random.default_rng(5)
    signed = traj.values.copy()
    dip = rng.random(signed.shape) < 0.3
    signed[dip] = -rng.uniform(0.05, 0.8, int(dip.sum()))
    neg = Trajectories(traj.frames, traj.time_s, signed, fps=traj.fps)
    clipped = Trajectories(traj.frames, traj.time_s, np.maximum(signed, 0.0), fps=traj.fps)
    stats: dict = {}
    c_neg = trajectories_to_params(neg, world["B"], stats=stats)
    np.testing.assert_allclose(c_neg, trajectories_to_params(clipped, world["B"]))
    assert stats["clipped_values"] == 0  # negative values are not counted as out of range
