"""A recording aligned to its protocol from the face's motion: generated performances with a known offset and
rate, and the posed woman's real clip against a protocol of what she performs."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import SHARED_DATA, needs_real_data, reference_points
from protocol_landmarks import neutral_face, perform

from facemap_core.actions import DEFAULT_SET, ActionDef, ActionSet
from facemap_core.annotate.alignment import Alignment, AlignmentQuality, align_recording
from facemap_core.annotate.motion import channels_for
from facemap_core.annotate.protocol import default_protocol
from facemap_core.errors import FaceMapError
from facemap_core.io.protocol import parse_protocol
from facemap_core.model.schemes import load_scheme

IBUG = load_scheme("ibug68")


def test_channels_come_from_the_scheme_regions_and_leave_out_derived_points():
    names = [a for s in default_protocol().prompts for a in s.actions]
    chans = channels_for(IBUG, DEFAULT_SET, names)
    assert {c.name for c in chans} == {"left_brow", "right_brow", "lower_face", "mouth", "left_eye", "right_eye"}
    covered = sorted(i for c in chans for i in c.points)
    assert len(covered) == len(set(covered)) and max(covered) < IBUG.n_points  # disjoint, stored points only
    for c in chans:  # each channel lies in every region it is named for
        assert all(set(c.points) <= set(IBUG.regions[r]) for r in c.regions)
    mouth = next(c for c in chans if c.name == "mouth")
    assert set(mouth.points) == set(IBUG.regions["mouth"]) and mouth.regions == {"mouth", "lower_face"}
    # a scheme with stored forehead points puts them in the brow channels; a user's point list is its own
    f77 = load_scheme("facemap77")
    brows = [c for c in channels_for(f77, DEFAULT_SET, ["left_brow_raise", "right_brow_raise"])]
    assert any(i >= 68 for c in brows for i in c.points)
    mine = ActionSet((ActionDef("lip_corner", (48, 54, 60, 64)),))
    assert [c.points for c in channels_for(IBUG, DEFAULT_SET.plus(mine), ["lip_corner"])] == [(48, 54, 60, 64)]


CASES = {
    "started together": dict(offset_s=0.3, rate=1.0, fps=30.0, seed=1),
    "recording started first, drifting fast": dict(offset_s=9.0, rate=1.035, fps=30.0, seed=2, fidget_s=9.0),
    "recording started late, 25 fps, slow": dict(offset_s=-14.0, rate=0.965, fps=25.0, seed=3),
}


@pytest.mark.parametrize("case", list(CASES))
def test_offset_and_rate_are_recovered_from_a_performance(case: str):
    perf = perform(default_protocol(), lag_jitter_s=0.1, **CASES[case])
    points = perf.points.copy()
    points[np.random.default_rng(0).random(len(points)) < 0.03] = np.nan  # the detector missed a few frames
    al = align_recording(points, perf.fps, IBUG, default_protocol())
    offset, rate = perf.expected
    assert abs(al.offset_s - offset) * perf.fps <= 1.5, (al.summary(), offset)
    assert abs(al.rate / rate - 1) <= 0.005, (al.summary(), rate)
    assert al.quality.verdict == "good" and al.quality.margin > 0.1
    assert al.quality.overlap_s == pytest.approx(min(default_protocol().duration_s,
                                                     al.prompt_time((len(points) - 1) / perf.fps))
                                                 - max(0.0, float(al.prompt_time(0.0))), abs=1e-6)


def test_windows_cover_the_performed_windows():
    p = default_protocol()
    perf = perform(p, offset_s=4.0, rate=1.01, fps=30.0, seed=5, lag_jitter_s=0.0, release_jitter_s=0.0)
    al = align_recording(perf.points, perf.fps, IBUG, p)
    edges = perf.edges.reshape(-1, 2, 2)  # per prompt: (start, performed onset), (end, performed release)
    prompts = [w for w in al.windows() if not w.segment.is_neutral]
    assert len(prompts) == len(edges) and not any(w.outside or w.clipped for w in prompts)
    for w, ((_, on), (_, off)) in zip(prompts, edges):
        assert abs(w.first - on * perf.fps) <= 2 and abs(w.last + 1 - off * perf.fps) <= 2


def test_a_face_that_follows_no_protocol_does_not_fit_well():
    p = default_protocol()
    rng = np.random.default_rng(7)
    still = neutral_face(IBUG)[None] + rng.normal(0, 0.8, (3300, 68, 2))
    assert align_recording(still, 30.0, IBUG, p).quality.verdict != "good"
    # a performance of the prompts in another order fits its own protocol, not this one
    other = default_protocol(["jaw_open", "left_brow_raise", "happiness", "right_brow_lower", "eyes_closed",
                              "sadness", "left_brow_lower", "disgust", "right_brow_raise"])
    perf = perform(other, offset_s=2.0, seed=8)
    wrong = align_recording(perf.points, perf.fps, IBUG, p)
    right = align_recording(perf.points, perf.fps, IBUG, other)
    assert right.quality.verdict == "good" and wrong.quality.verdict != "good"
    assert wrong.quality.r < right.quality.r - 0.2


def test_a_protocol_naming_actions_the_set_lacks_is_refused():
    mine = ActionSet((ActionDef("lip_corner", (48, 54, 60, 64)),))
    p = default_protocol(["lip_corner", "smile"], user_actions=mine)
    perf = perform(p, offset_s=1.0, seed=9)
    with pytest.raises(FaceMapError, match=r"prompts action\(s\) \['lip_corner'\] that are not defined"):
        align_recording(perf.points, perf.fps, IBUG, p, action_set=DEFAULT_SET)
    assert align_recording(perf.points, perf.fps, IBUG, p).quality.verdict == "good"  # its own user actions


def test_windows_are_clipped_to_the_recording_and_those_outside_are_reported():
    p = default_protocol()
    q = AlignmentQuality(0.9, 0.2, np.nan, 3.0, 0.0)
    al = Alignment(offset_s=-10.0, rate=1.02, quality=q, protocol=p, fps=30.0, n_frames=2400)
    wins = al.windows()
    assert len(wins) == len(p.segments)
    inside = [w for w in wins if not w.outside]
    assert all(b.first == a.last + 1 for a, b in zip(inside, inside[1:]))  # contiguous, no frame twice
    for w in wins:
        start = -10.0 + 1.02 * w.segment.start_s
        end = -10.0 + 1.02 * w.segment.end_s
        if end <= 0 or start >= 2400 / 30:
            assert w.outside and w.first is None
        elif w.first is not None:
            assert w.first == max(0, int(np.ceil(start * 30 - 1e-6)))
            assert w.last == min(2399, int(np.ceil(end * 30 - 1e-6)) - 1)
            assert w.clipped == (start < 0 or end > 80)
    assert wins[0].outside and wins[-1].outside
    assert inside[0].first == 0 and inside[0].clipped and inside[-1].last == 2399 and inside[-1].clipped
    # the same windows at another frame rate
    w25 = al.windows(n_frames=2000, fps=25.0)[5]
    assert w25.first == int(np.ceil((-10.0 + 1.02 * p.segments[5].start_s) * 25 - 1e-6))  # 107: at 4.28 s exactly


# --------------------------------------------------------------------------- the posed woman (real)
#: What she performs, in order, with rough timings (seconds): both eyes closed, a strong frown (brows down and
#: knitted: annoyed_forehead), the eyes closed and the frown again, then a surprise (brows raised, jaw dropped).
POSED_WOMAN = [(1.5, "neutral"), (2.0, "eyes_closed"), (0.5, "neutral"), (2.0, "annoyed_forehead"),
               (1.5, "neutral"), (1.0, "eyes_closed"), (1.5, "annoyed_forehead"), (0.5, "neutral"),
               (2.0, "surprise")]
COMBINED = {"eyes_closed": ["left_eye_blink", "right_eye_blink"], "surprise": ["surprised_forehead", "jaw_open"]}


def _posed_protocol():
    segs, t = [], 0.0
    for d, name in POSED_WOMAN:
        seg = {"start_s": t, "end_s": t + d, "prompt": name}
        if name in COMBINED:
            seg |= {"kind": "expression", "actions": COMBINED[name]}
        segs.append(seg)
        t += d
    return parse_protocol({"format": "facemap-protocol", "version": 1, "name": "posed woman", "segments": segs})


def _share(mask: np.ndarray, w) -> float:
    return float(mask[w.first:w.last + 1].mean())


@pytest.mark.realdata
@needs_real_data
def test_the_posed_womans_windows_land_on_her_performances():
    pts = reference_points("posed_woman")
    assert (SHARED_DATA / "posed_woman.mp4").exists()
    # a 12-second clip cannot show a webcam's drift: the rate is fixed, the offset found
    al = align_recording(pts, 30.0, IBUG, _posed_protocol(), rate_range=(1.0, 1.0))
    assert al.quality.verdict == "good", al.summary()
    # independent measures from the landmarks, in each frame's inter-ocular distances (iBUG points)
    iod = np.linalg.norm(pts[:, 45] - pts[:, 36], axis=1)

    def gap(a: int, b: int) -> np.ndarray:
        return np.linalg.norm(pts[:, a] - pts[:, b], axis=1) / iod

    eyes_open = (gap(37, 41) + gap(38, 40) + gap(43, 47) + gap(44, 46)) / 4
    across = (pts[:, 45] - pts[:, 36]) / iod[:, None]
    up = np.stack([across[:, 1], -across[:, 0]], axis=1)
    brow_height = np.einsum("fpk,fk->f", pts[:, 17:27] - 0.5 * (pts[:, 36] + pts[:, 45])[:, None], up) / 10 / iod
    # the brows knit (inner ends drawn together: 0.23-0.26 at rest) or lowered (0.21-0.24 over the eyes at rest)
    frowning = (gap(21, 22) < 0.205) | (brow_height < 0.20)
    closed = eyes_open < 0.075  # the lids' gap (0.09-0.13 open)
    jaw_dropped = gap(62, 66) > 0.15  # the inner lips apart (below 0.06 closed)
    wins = {}
    for w in al.windows():
        if not w.segment.is_neutral:
            assert not w.outside
            wins.setdefault(w.segment.prompt, []).append(w)
    for w in wins["eyes_closed"]:
        assert _share(closed, w) >= 0.6, (w, al.summary())
        assert _share(jaw_dropped, w) == 0
    for w in wins["annoyed_forehead"]:
        assert _share(frowning, w) >= 0.8, (w, al.summary())
    (surprise,) = wins["surprise"]
    assert _share(jaw_dropped, surprise) >= 0.9 and _share(frowning, surprise) == 0
    # the frowns are where the brows knit most, the surprise where the jaw drops most
    frown_frames = np.concatenate([np.arange(w.first, w.last + 1) for w in wins["annoyed_forehead"]])
    assert np.nanmean(gap(21, 22)[frown_frames]) < np.nanmean(np.delete(gap(21, 22), frown_frames)) - 0.03
