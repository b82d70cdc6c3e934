"""Labels from what the user meant: a recording aligned to its protocol, whole-clip names (an action, an expression,
neutral), one labels file for several clips, and clips without labels (§2, §3.1; docs/formats.md#labels).

The synthetic actor follows a small protocol, late by a reaction lag, recorded with an offset and a drifting rate
(``synth.make_protocol_take``), so the true windows and intensities are known."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import TEST_IDENTITY

from facemap_core import synth
from facemap_core.actions import DEFAULT_SET, EXPRESSIONS
from facemap_core.annotate.alignment import align_recording
from facemap_core.annotate.named_labels import named_labels, rest_side
from facemap_core.annotate.protocol import default_protocol
from facemap_core.annotate.training_labels import named_actions
from facemap_core.annotate.window_labels import protocol_labels
from facemap_core.errors import FaceMapError
from facemap_core.io.labels import frames_mask, read_labels, read_labels_document, split_labels
from facemap_core.io.landmark_formats import read_landmarks
from facemap_core.io.protocol import protocol_json
from facemap_core.model.build import load_training_data
from facemap_core.synth.takes import TRUTH_ACTIONS

FACEMAP = [sys.executable, "-m", "facemap_core.cli"]
#: The protocol the actor follows: an expression, a one-brow action it skips, and the jaw (each twice).
PROMPTS = ("happiness", "left_brow_lower", "jaw_open")
SKIPPED = "left_brow_lower"


def run(*args: object, ok: bool = True) -> subprocess.CompletedProcess:
    p = subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True)
    assert (p.returncode == 0) == ok, f"rc {p.returncode}: {p.stderr}"
    return p


def segments_of(protocol, skip: str = "") -> list[tuple[float, float, dict[str, float]]]:
    """The protocol's windows as the actor performs them (at 0.9 intensity; ``skip``'s windows not at all)."""
    return [(s.start_s, s.end_s, {} if s.prompt == skip else {a: 0.9 for a in s.actions}) for s in protocol.segments]


def clip(segments: list[tuple[float, float, dict[str, float]]]) -> list[tuple[float, float, dict[str, float]]]:
    """Segments naming expressions as their actions."""
    return [(a, b, {x: v for k, v in acts.items() for x in EXPRESSIONS.get(k, (k,))}) for a, b, acts in segments]


@pytest.fixture(scope="module")
def protocol_take(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, np.ndarray]:
    """A take of the small protocol, recorded 1.7 s before the prompts start at rate 1.02, the actor 0.45 s
    late, with its protocol file; and the truth."""
    d = tmp_path_factory.mktemp("protocol_take")
    p = default_protocol(PROMPTS, hold_s=2.0, rest_s=1.5)
    (d / "protocol.json").write_text(protocol_json(p))
    take = synth.make_protocol_take(TEST_IDENTITY, segments_of(p, SKIPPED), offset_s=1.7, rate=1.02, lag_s=0.45,
                                    size=(160, 160))
    synth.write_take(take, d)
    return d, take.truth


def test_protocol_windows_label_their_actions_where_the_face_moves(protocol_take) -> None:
    d, truth = protocol_take
    p = default_protocol(PROMPTS, hold_s=2.0, rest_s=1.5)
    data = load_training_data(d / "video.mp4", d / "landmarks.csv")
    al = align_recording(read_landmarks(d / "landmarks.csv").reindex().points, data.fps, data.scheme, p)
    assert al.quality.verdict == "good" and abs(al.rate - 1.02) < 0.01, al.summary()
    got = protocol_labels(data, np.arange(len(data.frames)), 0, al, DEFAULT_SET)
    for a in ("surprised_forehead", "smile", "jaw_open"):
        j = TRUTH_ACTIONS.index(a)
        m = frames_mask(got.labels, a, data.frames)
        assert truth[m, j].min() >= 0.4, a  # the apex frames show the action
        held = truth[:, j] >= 0.85
        assert (m & held).sum() >= 0.7 * held.sum(), a  # ... most of its held frames
        assert len(got.labels[a]) == 2  # once per take of the prompt
    neutral = frames_mask(got.labels, "neutral", data.frames)
    assert truth[neutral].max() <= 0.05  # no action, no blink
    t_prompt = (np.arange(len(truth)) / data.fps - 1.7) / 1.02
    in_rest = np.any([(t_prompt >= s.start_s) & (t_prompt < s.end_s) for s in p.segments if s.is_neutral], axis=0)
    at_rest = in_rest & (truth.max(axis=1) == 0)
    assert neutral.sum() >= 0.6 * at_rest.sum(), (neutral.sum(), at_rest.sum())
    # the skipped prompt: its windows are labelled from their most moved frames, and said to barely move
    weak = [w for w in got.warnings if SKIPPED in w]
    assert len(weak) == 2 and all("barely moves" in w and "times its neutral noise" in w for w in weak)
    assert SKIPPED in got.labels and len(got.notes) == 1 + 6


def test_build_with_a_protocol_says_what_it_found_and_writes_the_labels(protocol_take, tmp_path: Path) -> None:
    d, truth = protocol_take
    out = tmp_path / "person.npz"
    p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--protocol",
            d / "protocol.json", "--every", 2, "--no-tracker", "-o", out)
    first = p.stdout.splitlines()[0]
    assert first.startswith("protocol 'default': offset +") and "rate 1.0" in first and "good" in first
    assert "6 of 6 prompt windows labelled" in p.stdout
    assert p.stderr.count("barely moves") == 2  # a warning, not a refusal
    found = out.with_name("person.labels.json")
    assert out.exists() and found.exists() and f"labels found -> {found}" in p.stdout
    labels = read_labels(found)
    doc = json.loads(found.read_text())
    assert doc["alignment"]["verdict"] == "good" and doc["made_by"] == "facemap build"
    j = TRUTH_ACTIONS.index("smile")
    frames = np.arange(len(truth))
    assert truth[frames_mask(labels, "smile", frames), j].min() >= 0.4
    # given back, the labels build the model again; a second build with the protocol needs --force for them
    run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--labels", found, "--every", 2,
        "--no-tracker", "-o", tmp_path / "again.npz")
    p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--protocol",
            d / "protocol.json", "-o", tmp_path / "again.npz", ok=False)
    assert "exists; pass --force" in p.stderr


def test_build_with_a_protocol_recorded_with_its_prompts_needs_no_search(protocol_take, tmp_path: Path) -> None:
    """``facemap live --protocol`` writes where the prompts lie in its recording: the build puts them there."""
    d, truth = protocol_take
    doc = json.loads((d / "protocol.json").read_text())
    doc["recording"] = {"offset_s": 1.7 + 0.45, "rate": 1.02}  # where the actor performed them
    (tmp_path / "take.protocol.json").write_text(json.dumps(doc))
    out = tmp_path / "person.npz"
    p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--protocol",
            tmp_path / "take.protocol.json", "--every", 2, "--no-tracker", "-o", out)
    first = p.stdout.splitlines()[0]
    assert "recorded with its prompts (offset +2.15 s, rate 1.0200)" in first and first.endswith("good"), first
    labels = read_labels(out.with_name("person.labels.json"))
    j = TRUTH_ACTIONS.index("jaw_open")
    assert truth[frames_mask(labels, "jaw_open", np.arange(len(truth))), j].min() >= 0.4


@pytest.fixture(scope="module")
def named_clips(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, np.ndarray]]:
    """Clips of one expression or action each, as a user records them: rest, the face twice, rest; one mostly
    in the expression; one neutral."""
    d = tmp_path_factory.mktemp("named_clips")
    specs = {
        "smile": [(0, 1.0, {}), (1.0, 3.0, {"smile": 0.8}), (3.0, 4.0, {}), (4.0, 6.0, {"smile": 0.8}), (6.0, 7.0, {})],
        "disgust": [(0, 0.4, {}), (0.4, 5.5, {"disgust": 0.9}), (5.5, 5.8, {})],
        "jaw": [(0, 1.0, {}), (1.0, 3.0, {"jaw_open": 0.9}), (3.0, 4.0, {})],
        "neutral": [(0, 2.0, {})],
    }
    out = {}
    for name, segs in specs.items():
        take = synth.make_protocol_take(TEST_IDENTITY, clip(segs), lag_s=0.1, size=(160, 160), seed=len(name))
        synth.write_take(take, d / name)
        out[name] = (d / name, take.truth)
    return out


@pytest.mark.parametrize("name, label", [("smile", "smile"), ("disgust", "disgust"), ("jaw", "jaw_open")])
def test_a_named_clip_gives_its_apex_and_its_neutral(named_clips, name: str, label: str) -> None:
    d, truth = named_clips[name]
    data = load_training_data(d / "video.mp4", d / "landmarks.csv")
    acts = EXPRESSIONS.get(label, (label,))
    got = named_labels(data, np.arange(len(data.frames)), 0, label, acts, DEFAULT_SET)
    assert not got.warnings and got.notes[0].startswith(f"whole-clip label {label}: ")
    for a in acts:
        j = TRUTH_ACTIONS.index(a)
        m = frames_mask(got.labels, a, data.frames)
        assert truth[m, j].min() >= 0.4 and m.sum() >= 0.7 * (truth[:, j] >= 0.85).sum(), a
    neutral = frames_mask(got.labels, "neutral", data.frames)
    assert neutral.sum() >= 5 and truth[neutral].max() <= 0.1


def test_the_rest_end_is_where_the_clip_starts_else_ends_else_the_landmarks_say() -> None:
    rising = np.linspace(0, 1, 100)
    assert rest_side(rising, None) == (True, "where the clip starts")
    assert rest_side(rising[::-1], None) == (False, "where the clip starts")
    mid_start = np.r_[np.full(10, 0.5), np.linspace(0.5, 1, 80), np.zeros(10)]
    assert rest_side(mid_start, None) == (True, "where the clip ends")
    both_mid = np.r_[np.full(10, 0.5), np.zeros(40), np.ones(40), np.full(10, 0.5)]
    assert rest_side(both_mid, 60) == (False, "at the landmarks' rest frame")


def test_whole_clip_names_are_actions_expressions_and_your_own_expressions(tmp_path: Path) -> None:
    from facemap_core.actions import read_actions_file

    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"format": "facemap-actions", "version": 1, "actions": [
        {"name": "left_corner_pull", "region": [52, 53, 54, 55, 56, 63, 64, 65], "expression": "smirk"}]}))
    full = DEFAULT_SET.plus(read_actions_file(f))
    assert named_actions("jaw_open", DEFAULT_SET) == ("jaw_open",)
    assert named_actions("disgust", DEFAULT_SET) == EXPRESSIONS["disgust"]
    assert named_actions("eyes_closed", DEFAULT_SET) == ("left_eye_blink", "right_eye_blink")
    assert named_actions("neutral", DEFAULT_SET) == ()
    assert named_actions("smirk", DEFAULT_SET) is None and named_actions("smirk", full) == ("left_corner_pull",)


def test_build_trusts_whole_clip_names(named_clips, tmp_path: Path) -> None:
    """``--labels ACTION``, ``EXPRESSION`` and ``neutral`` in one build; a clip that barely shows its name warns."""
    c = {k: v[0] for k, v in named_clips.items()}
    out = tmp_path / "m.npz"
    p = run("build", *[x for k, lab in (("smile", "smile"), ("disgust", "disgust"), ("jaw", "jaw_open"),
                                        ("neutral", "neutral"))
                       for x in ("--video", c[k] / "video.mp4", "--landmarks", c[k] / "landmarks.csv",
                                 "--labels", lab)],
            "--every", 2, "--no-tracker", "-o", out)
    for line in ("whole-clip label smile:", "whole-clip label disgust:", "whole-clip label jaw_open:",
                 "whole-clip label neutral: all"):
        assert line in p.stdout
    doc = json.loads(out.with_name("m.labels.json").read_text())
    assert [x["labels"] for x in doc["clips"]] == ["name smile", "name disgust", "name jaw_open", "name neutral"]
    from facemap_core.model.storage import load_model

    modes = load_model(out).actions.modes
    assert {"smile", "annoyed_forehead", "nose_wrinkle", "jaw_open"} <= set(modes)
    # a clip that does not show its name (a neutral face named smile) is not refused: it is built from its most
    # moved frames, and said to barely move where it moves less than WEAK_MOVE times its neutral noise
    from facemap_core.annotate.apex import WEAK_MOVE

    p = run("build", "--video", c["jaw"] / "video.mp4", "--landmarks", c["jaw"] / "landmarks.csv",
            "--labels", "jaw_open", "--video", c["neutral"] / "video.mp4", "--landmarks",
            c["neutral"] / "landmarks.csv", "--labels", "smile", "--every", 2, "--no-tracker",
            "-o", tmp_path / "weak.npz")
    line = next(x for x in p.stdout.splitlines() if "whole-clip label smile:" in x)
    moved = float(line.split("(moved ")[1].split("x")[0])
    warned = "whole-clip label smile: smile's region (lower_face) barely moves" in p.stderr
    assert warned == (moved < WEAK_MOVE), (line, p.stderr)
    assert "smile" in load_model(tmp_path / "weak.npz").actions.modes


def test_labels_name_and_neutral_only_files_are_accepted_and_refused_alone(named_clips, tmp_path: Path) -> None:
    d = named_clips["neutral"][0]
    neutral_only = tmp_path / "neutral.json"
    neutral_only.write_text(json.dumps({"format": "facemap-labels", "version": 1, "actions": {"neutral": [[0, 40]]}}))
    assert read_labels(neutral_only, require_action=False) == {"neutral": [(0, 40)]}
    with pytest.raises(FaceMapError, match="no action has any frames"):
        read_labels(neutral_only)
    for k, lab in enumerate((neutral_only, "neutral")):
        out = tmp_path / f"m{k}.npz"
        p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--labels", lab,
                "-o", out, ok=False)
        assert "no clip labels an action" in p.stderr and "--standard" in p.stderr and not out.exists()
        run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--labels", lab, "--standard",
            "-o", out)
    p = run("build", "--video", d / "video.mp4", "--landmarks", d / "landmarks.csv", "--labels", "grin",
            "-o", tmp_path / "x.npz", ok=False)
    assert "grin" in p.stderr and "an expression (happiness, sadness, disgust)" in p.stderr


def test_one_labels_file_for_several_clips(named_clips, tmp_path: Path) -> None:
    a, b = named_clips["smile"][0], named_clips["jaw"][0]
    labels = tmp_path / "all.json"
    run("label", a / "video.mp4", b / "video.mp4", "--landmarks", a / "landmarks.csv", b / "landmarks.csv",
        "-o", labels)
    joined, clips = read_labels_document(labels)
    assert [c["frames"] for c in clips] == [len(named_clips["smile"][1]), len(named_clips["jaw"][1])]
    parts = split_labels(joined, clips)
    assert max(e for rs in parts[1].values() for _, e in rs) < clips[1]["frames"]
    p = run("build", "--video", a / "video.mp4", "--landmarks", a / "landmarks.csv", "--video", b / "video.mp4",
            "--landmarks", b / "landmarks.csv", "--labels", labels, "--every", 2, "--no-tracker",
            "-o", tmp_path / "m.npz")
    assert "from 2 clips" in p.stdout and "without labels" not in p.stdout
    # clips that do not match its clips block: refused, naming the labels file and the landmarks
    p = run("build", "--video", b / "video.mp4", "--landmarks", b / "landmarks.csv", "--video", a / "video.mp4",
            "--landmarks", a / "landmarks.csv", "--labels", labels, "-o", tmp_path / "x.npz", ok=False)
    assert str(labels) in p.stderr and str(b / "landmarks.csv") in p.stderr and "clips block" in p.stderr
    p = run("build", "--video", a / "video.mp4", "--landmarks", a / "landmarks.csv", "--labels", labels,
            "-o", tmp_path / "x.npz", ok=False)
    assert "lists 2 clip(s), but the build has 1" in p.stderr
    p = run("build", "--video", a / "video.mp4", "--landmarks", a / "landmarks.csv", "--labels", "smile",
            "--video", b / "video.mp4", "--landmarks", b / "landmarks.csv", "--labels", labels,
            "-o", tmp_path / "x.npz", ok=False)
    assert "give it once for all of them" in p.stderr and not (tmp_path / "x.npz").exists()


def advised(message: str, **values: object) -> list[str]:
    """The command lines quoted in an error message (its `...` parts), placeholders filled from ``values``."""
    parts = message.split("`")[1::2]
    return [" ".join(str(values.get(w, w)) for w in part.split()) for part in parts]


def test_the_commands_error_messages_advise_work(action_model_build: dict, synth_training: Path,
                                                 tmp_path: Path) -> None:
    """A later session (glasses, another light and room) that the model cannot fit: ``facemap fit`` advises a
    few annotated frames of it as one more clip; that build, run as the message says, then tracks it."""
    s2 = tmp_path / "session2"
    run("synth", "--identity", TEST_IDENTITY, "--take", "performance", "--session", 2, "--keyframes", 5,
        "--frames", 40, "-o", s2)
    p = run("fit", action_model_build["model"], s2 / "video.mp4", "-o", tmp_path / "before.csv", ok=False)
    message = p.stderr.strip().splitlines()[-1]
    assert "Add a few annotated frames of this recording to the model" in message, p.stderr
    build, clip = advised(message, VIDEO=s2 / "video.mp4", **{"FRAMES.csv": s2 / "keyframes.csv"})
    assert build == "facemap build" and clip.startswith("--video ")
    first = ["--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv",
             "--labels", synth_training / "labels.json"]  # the model's own build (conftest's action_model)
    model = tmp_path / "with_session2.npz"
    p = run(*build.split()[1:], *first, *clip.split(), "-o", model)
    assert "clip(s) without labels (video.mp4)" in p.stdout
    p = run("fit", model, s2 / "video.mp4", "-o", tmp_path / "after.csv")
    tracked = int(p.stdout.split("tracked ")[1].split()[0])
    assert tracked >= 30, p.stdout  # of its 40 frames
    # the build's own advice: labels that are neutral only are refused, and `--standard` builds
    kf = ["--video", s2 / "video.mp4", "--landmarks", s2 / "keyframes.csv"]
    p = run("build", *kf, "--labels", "neutral", "-o", tmp_path / "m.npz", ok=False)
    assert "pass --standard for a tracking model" in p.stderr
    run("build", *kf, "--labels", "neutral", "--standard", "-o", tmp_path / "m.npz")


def test_retargeting_onto_a_model_without_labels_advises_a_build_that_works(synth_training: Path,
                                                                            tmp_path: Path) -> None:
    traj = tmp_path / "traj.csv"
    run("synth", "--identity", TEST_IDENTITY, "--take", "performance", "--frames", 12, "-o", tmp_path / "perf")
    traj.write_text((tmp_path / "perf" / "truth.csv").read_text())
    take = ["--video", synth_training / "video.mp4", "--landmarks", synth_training / "landmarks.csv"]
    run("build", *take, "--standard", "--every", 4, "-o", tmp_path / "standard.npz")
    p = run("retarget", traj, "--model", tmp_path / "standard.npz", "-o", tmp_path / "a.mp4", ok=False)
    (command,) = advised(p.stderr.strip().splitlines()[-1])
    assert command == "facemap build --labels", p.stderr
    build, option = command.rsplit(" ", 1)  # the same build, with the take's labels
    run(*build.split()[1:], *take, option, synth_training / "labels.json", "--every", 4, "--no-tracker",
        "-o", tmp_path / "action.npz")
    run("retarget", traj, "--model", tmp_path / "action.npz", "-o", tmp_path / "b.mp4")
    assert (tmp_path / "b.mp4").exists()
