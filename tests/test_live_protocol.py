"""A training video recorded live with its protocol's prompts: the prompt shown at each time, the frames kept,
the protocol as it ran (its windows in the recording's frames, offset 0), its file, and the chain into
alignment; `facemap live --protocol` on a video stand-in camera, cut short by Ctrl-C, and its errors.

No real camera, no timed assertions: the stand-in camera is a generated video, and the Ctrl-C test waits
for frames to be written, however long that takes.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import facemap_interrupted

from facemap_core import synth
from facemap_core.annotate.alignment import Alignment, AlignmentQuality, align_recording
from facemap_core.annotate.protocol import default_protocol
from facemap_core.errors import FaceMapError
from facemap_core.io.protocol import Protocol, Recorded, parse_protocol, read_protocol, write_protocol
from facemap_core.io.video import VideoReader, VideoWriter
from facemap_core.live import VideoSource
from facemap_core.live.prompting import (
    PromptedRecording,
    missed_frames,
    prompt_state,
    protocol_path_for,
    recorded_protocol,
    state_text,
)
from facemap_core.model.schemes import load_scheme

REPO = Path(__file__).resolve().parents[1]
FACEMAP = [sys.executable, "-m", "facemap_core.cli.main"]
ENV = {**os.environ, "FACEMAP_PROGRESS": "0", "OPENBLAS_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
FPS = 25.0
#: A short protocol: 1 s lead-in, jaw open, a brow raised, a smile, each 1.2 s with 1 s of rest after it.
PROTOCOL = default_protocol(["jaw_open", "left_brow_raise", "smile"], hold_s=1.2, rest_s=1.0, lead_in_s=1.0,
                            repetitions=1, name="short")


def run_cli(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([*FACEMAP, *map(str, args)], capture_output=True, text=True, cwd=REPO, env=ENV)


def stamped(image: np.ndarray, k: int) -> np.ndarray:
    """``image`` with k's 8 bits along its top 8 rows, as 8 stripes, light for 1 and dark for 0."""
    out = image.copy()
    w = out.shape[1] // 8
    for b in range(8):
        out[:8, b * w:(b + 1) * w] = 220 if (k >> b) & 1 else 30
    return out


def frame_number(image: np.ndarray) -> int:
    """The number a stamped frame shows (after lossy coding)."""
    w = image.shape[1] // 8
    stripes = image[2:6, :8 * w].astype(np.float64).mean(axis=(0, 2)).reshape(8, w)[:, 2:-2].mean(axis=1)
    return int(np.sum((stripes > 125) << np.arange(8)))


@pytest.fixture(scope="module")
def numbered(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 150-frame grey video at 25 fps whose frame k shows its number k."""
    path = tmp_path_factory.mktemp("numbered") / "numbered.mp4"
    with VideoWriter(path, FPS, (64, 48)) as w:
        for k in range(150):
            w.write(stamped(np.full((48, 64, 3), 128, np.uint8), k))
    return path


@pytest.fixture(scope="module")
def performed(tmp_path_factory: pytest.TempPathFactory) -> synth.SynthTake:
    """The synthetic actor performing ``PROTOCOL`` from its first frame (no lag), 15 frames past its end."""
    segs = [(s.start_s, s.end_s, {a: 1.0 for a in s.actions}) for s in PROTOCOL.segments]
    return synth.make_protocol_take(0, segs, fps=FPS, lag_s=0.0, jitter_s=0.0, size=(128, 128),
                                    n_frames=math.ceil(PROTOCOL.duration_s * FPS) + 15)


def expected_windows(protocol: Protocol, fps: float) -> list[tuple[int, int]]:
    """Each segment's frames of a recording that starts with the protocol: frame k (at k / fps) is in the
    segment whose [start, end) holds k / fps."""
    return [(math.ceil(round(s.start_s * fps, 6)), math.ceil(round(s.end_s * fps, 6)) - 1) for s in protocol.segments]


def windows_of(protocol: Protocol, n: int, fps: float) -> list[tuple[int | None, int | None]]:
    """The windows alignment gives a recorded protocol, at its recorded place (offset 0, rate 1)."""
    q = AlignmentQuality(r=1.0, margin=math.nan, next_offset_s=math.nan, separation_s=1.0, overlap_s=0.0)
    return [(w.first, w.last) for w in Alignment(0.0, 1.0, q, protocol, fps, n).windows()]


# ----------------------------------------------------------------------------- the prompt schedule
def test_the_prompt_at_each_time_with_the_time_left_and_the_next_prompt():
    p = PROTOCOL  # 0-1 neutral, 1-2.2 jaw, 2.2-3.2 rest, 3.2-4.4 brow, 4.4-5.4 rest, 5.4-6.6 smile, 6.6-7.6 rest
    st = prompt_state(p, 0.25)
    assert (st.index, st.number, st.next_prompt.prompt) == (0, None, "jaw_open")
    assert st.left_s == pytest.approx(0.75) and st.next_in_s == pytest.approx(0.75)
    assert "GET READY" in state_text(st) and "Jaw open in 1 s" in state_text(st)
    st = prompt_state(p, 1.0)  # a window's start is in the window
    assert (st.index, st.number, st.prompts, st.segment.prompt) == (1, 1, 3, "jaw_open")
    assert st.left_s == pytest.approx(1.2) and st.next_prompt.prompt == "left_brow_raise"
    assert "NOW Jaw open (1 of 3)" in state_text(st)
    st = prompt_state(p, 5.9)
    assert (st.segment.prompt, st.number, st.next_prompt) == ("smile", 3, None)
    assert state_text(st).endswith("then the end")
    st = prompt_state(p, 7.0)
    assert st.segment.is_neutral and st.next_prompt is None and "the end in 1 s" in state_text(st)
    assert prompt_state(p, -0.5).index == 0
    assert prompt_state(p, 7.6).done and prompt_state(p, 99.0).segment is None


def test_frames_the_camera_missed_are_counted_from_gaps_in_its_timing():
    t = np.arange(60) / 30.0
    assert missed_frames(t) == 0
    assert missed_frames(np.delete(t, [10, 11, 12, 40])) == 4
    assert missed_frames(np.arange(30) / 15.0) == 0  # a camera slower than it says is not dropping frames
    jitter = t + np.random.default_rng(0).uniform(-0.008, 0.008, len(t))
    assert missed_frames(np.sort(jitter)) == 0


# ----------------------------------------------------------------------------- the protocol as it ran
def test_the_recorded_windows_are_the_frames_captured_in_each_prompt():
    rng = np.random.default_rng(3)
    # a camera reporting 30 fps that delivers about 24, unevenly, and misses 5 frames in the brow window
    gaps = rng.uniform(0.035, 0.048, 400)
    gaps[100] += 5 / 24
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    times = times[times < PROTOCOL.duration_s]
    ran = recorded_protocol(PROTOCOL, times, 30.0, video="take.mp4", dropped=missed_frames(times))
    assert ran is not None and ran.recording == Recorded(0.0, 1.0, 30.0, len(times), "take.mp4", 5, True)
    assert [(s.prompt, s.take) for s in ran.segments] == [(s.prompt, s.take) for s in PROTOCOL.segments]
    # every frame's window is the segment its capture time fell in
    for (first, last), seg in zip(windows_of(ran, len(times), 30.0), PROTOCOL.segments):
        inside = np.flatnonzero((times >= seg.start_s) & (times < seg.end_s))
        assert (first, last) == (inside[0], inside[-1])
    assert ran.lead_in_s == ran.segments[0].end_s
    back = parse_protocol(json.loads(json.dumps(ran.to_json())))
    assert back == ran and windows_of(back, len(times), 30.0) == windows_of(ran, len(times), 30.0)  # as written


def test_a_recording_cut_short_keeps_the_windows_it_reached():
    times = np.arange(int(3.6 * FPS)) / FPS  # stopped 0.4 s into the brow window
    ran = recorded_protocol(PROTOCOL, times, FPS, complete=False)
    assert ran is not None and ran.recording is not None and not ran.recording.complete
    assert [s.prompt for s in ran.segments] == ["neutral", "jaw_open", "neutral", "left_brow_raise"]
    assert ran.duration_s == pytest.approx((len(times) - 0.5) / FPS)  # halfway past its last frame
    assert windows_of(ran, len(times), FPS)[-1] == (80, 89)
    assert recorded_protocol(PROTOCOL, np.arange(20) / FPS, FPS, complete=False) is None  # no prompt reached


def test_a_protocol_file_without_a_recording_still_loads_and_a_bad_recording_is_one_line(tmp_path: Path):
    old = PROTOCOL.to_json()
    assert "recording" not in old and parse_protocol(old).recording is None
    for bad, needle in (({"rate": 0}, "rate must be a positive"), ({"fps": "30"}, "fps must be"),
                        ({"frames": 0}, "frames must be a whole number"), ({"lag": 1}, "unknown key(s) ['lag']"),
                        ({"complete": "yes"}, "complete must be")):
        with pytest.raises(FaceMapError) as e:
            parse_protocol({**old, "recording": bad}, tmp_path / "p.json")
        assert needle in e.value.message and "\n" not in str(e.value)


# ----------------------------------------------------------------------------- recording on a stand-in camera
def test_a_prompted_recording_keeps_every_frame_of_the_protocol_with_exact_windows(numbered: Path, tmp_path: Path):
    protocol = default_protocol(["jaw_open", "smile"], hold_s=1.0, rest_s=0.8, lead_in_s=0.6, repetitions=1)
    source = VideoSource(numbered, realtime=False).open()  # every frame, none dropped
    rec = PromptedRecording(protocol, tmp_path / "take.mp4", source.fps, source.size)
    source.on_grab(rec.add)
    with source:
        for _ in source.frames():
            if rec.done:
                break
    take = rec.finish()
    n = round(protocol.duration_s * FPS)  # 4.2 s: frames 0..104 of the 150
    assert (take.frames, take.dropped, take.complete, take.prompts_recorded) == (n, 0, True, 2)
    assert [frame_number(f) for f in VideoReader(take.video)] == list(range(n))
    assert take.protocol_path == tmp_path / "take.protocol.json" == protocol_path_for(take.video)
    ran = read_protocol(take.protocol_path)
    assert ran.recording == Recorded(0.0, 1.0, FPS, n, "take.mp4", 0, True)
    assert windows_of(ran, n, FPS) == expected_windows(protocol, FPS)
    assert not list(tmp_path.glob(".*"))  # no partial file left


# ----------------------------------------------------------------------------- the command, and the chain
def test_facemap_live_records_a_training_video_that_aligns_to_its_protocol_with_no_search(performed, tmp_path: Path):
    camera = tmp_path / "camera.mp4"  # the actor's frames, each stamped with its number
    with VideoWriter(camera, FPS, performed.size) as w:
        for k, frame in enumerate(performed.frames()):
            w.write(stamped(frame, k))
    write_protocol(tmp_path / "short.json", PROTOCOL)
    video = tmp_path / "take.mp4"
    proc = run_cli("live", "--protocol", tmp_path / "short.json", "--save-video", video, "--video", camera,
                   "--no-preview")
    assert proc.returncode == 0, proc.stderr
    n = round(PROTOCOL.duration_s * FPS)
    assert f"recorded {n} frames" in proc.stdout and "3 of 3 prompt windows, 0 frames dropped" in proc.stdout
    assert "cut short" not in proc.stdout
    assert [frame_number(f) for f in VideoReader(video)] == list(range(n))  # the camera's first n frames
    ran = read_protocol(tmp_path / "take.protocol.json")
    assert ran.recording is not None and (ran.recording.frames, ran.recording.video) == (n, "take.mp4")
    assert windows_of(ran, n, FPS) == expected_windows(PROTOCOL, FPS)
    # alignment takes the recorded place as it is; a search of the same landmarks finds it too
    scheme = load_scheme("facemap77")
    points = performed.landmarks[:n]
    al = align_recording(points, FPS, scheme, ran)
    assert al.quality.recorded and (al.offset_s, al.rate) == (0.0, 1.0) and al.quality.verdict == "good"
    assert [(w.first, w.last) for w in al.windows()] == expected_windows(PROTOCOL, FPS)
    assert "recorded with its prompts" in al.summary()
    searched = align_recording(points, FPS, scheme, ran, recorded=False, rate_range=(1.0, 1.0))
    assert not searched.quality.recorded and abs(searched.offset_s) * FPS <= 1.5, searched.summary()
    # landmarks given at another rate (a rounded 24.9 fps, say) still land on the recorded frames
    other = align_recording(points, 24.9, scheme, ran)
    assert [(w.first, w.last) for w in other.windows()] == expected_windows(PROTOCOL, FPS)


def test_ctrl_c_cuts_a_prompted_recording_short_and_keeps_it(tmp_path: Path):
    noisy = tmp_path / "noisy.mp4"
    rng = np.random.default_rng(0)
    with VideoWriter(noisy, FPS, (96, 72)) as w:  # noise: a frame does not compress away, the file grows
        for _ in range(50):
            w.write(rng.integers(0, 256, (72, 96, 3), dtype=np.uint8))
    protocol = default_protocol(["jaw_open"], hold_s=60.0, rest_s=1.0, lead_in_s=0.2, repetitions=1)
    write_protocol(tmp_path / "long.json", protocol)
    video = tmp_path / "take.mp4"
    partial = tmp_path / ".take.partial.mp4"  # until some 20 frames are written, past the 0.2 s lead-in
    p = facemap_interrupted(["live", "--protocol", str(tmp_path / "long.json"), "--save-video", str(video),
                             "--video", str(noisy), "--loop", "--no-preview"],
                            lambda: partial.exists() and partial.stat().st_size > 200_000, ENV)
    out, err = p.stdout, p.stderr
    assert p.returncode == 0, err
    assert "cut short (Ctrl-C)" in out and "1 of 1 prompt windows" in out
    ran = read_protocol(tmp_path / "take.protocol.json")
    assert ran.recording is not None and not ran.recording.complete
    n = sum(1 for _ in VideoReader(video))
    assert ran.recording.frames == n >= 20 and ran.duration_s == pytest.approx((n - 0.5) / FPS)
    assert [s.prompt for s in ran.segments] == ["neutral", "jaw_open"]
    assert not list(tmp_path.glob(".*"))  # the video was renamed into place


def test_facemap_live_errors_are_one_line(numbered: Path, tmp_path: Path):
    p = tmp_path / "p.json"
    write_protocol(p, PROTOCOL)
    v = tmp_path / "v.mp4"
    cases = [
        ((), "a model is needed to track"),  # neither a model nor --protocol
        (("model.npz", "--protocol", p, "--save-video", v), "needs no model"),
        (("--protocol", p), "give --save-video"),
        (("--protocol", p, "--save-video", v, "--record", tmp_path / "t.csv"), "--record needs a model"),
        (("--protocol", p, "--save-video", v, "--seconds", "5"), "lasts as long as the protocol"),
        (("--protocol", tmp_path / "missing.json", "--save-video", v), "missing.json"),
    ]
    for args, needle in cases:
        proc = run_cli("live", "--video", numbered, "--no-preview", *args)
        assert proc.returncode == 2 and proc.stderr.startswith("facemap: error:"), (args, proc.stderr)
        assert proc.stderr.strip().count("\n") == 0 and needle in proc.stderr, (args, proc.stderr)
    (tmp_path / "v.protocol.json").write_text("{}")  # the protocol it would write exists: refused before any work
    proc = run_cli("live", "--video", numbered, "--protocol", p, "--save-video", v, "--no-preview")
    assert proc.returncode == 2 and "exists; pass --force" in proc.stderr and not v.exists()
