"""`facemap label` on posed clips: a sneer's parted lips are the nose wrinkle's, not a jaw opening
(proposals_extended.jaw_beyond_wrinkle), so a model built from the proposals reads a frown as the annoyed
forehead; on generated landmarks and on real clips with reference landmarks."""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_DATA, TEST_IDENTITY, frames_of, needs_real_data, reference_points

from facemap_core import synth
from facemap_core.annotate.labelling import propose_labels

POSED = ("posed_woman", "posed_man")
needs_posed = pytest.mark.skipif(not all((SHARED_DATA / f"{c}.{x}").exists() for c in POSED
                                         for x in ("mp4", "landmarks68.csv")),
                                 reason=f"posed clips not present at {SHARED_DATA}")
#: posed_woman's first performances (the frames a model is built from, as scripts/evaluate_posed.py does):
#: 6-21 a wink with the nose wrinkled and the upper lip raised on one side, 34-50 the other wink and lip,
#: 56-108 eyes closed, 110-180 a strong frown (brows down and knitted, the eyes squeezed).
WOMAN_TRAIN = 200


def _held(neutral: np.ndarray, moves: list[tuple[dict[int, float], int]], iod: float) -> np.ndarray:
    """Frames of ``neutral`` (68, 2) with points moved up (negative) or down by a fraction of ``iod``,
    each pose held for its frame count and eased in and out over 3 frames; small landmark noise."""
    out = []
    for move, n in moves:
        ramp = np.minimum(1.0, np.minimum(np.arange(1, n + 1), np.arange(n, 0, -1)) / 3.0)
        for w in ramp:
            p = neutral.copy()
            for k, dy in move.items():
                p[k, 1] += w * dy * iod
            out.append(p)
    return np.stack(out) + np.random.default_rng(3).normal(0.0, 0.2, (len(out), *neutral.shape))


def test_a_sneers_parted_lips_are_no_jaw_opening_but_a_jaw_drop_in_a_sneer_is():
    """Generated: the upper lip and the nostrils drawn up (a sneer) part the lips by 0.1 inter-ocular
    distances, the jaw shut; then the same sneer with the lower lip and chin dropped; then a jaw drop."""
    pts = synth.get_actor(TEST_IDENTITY).points[:68].astype(np.float64)
    iod = float(np.linalg.norm(pts[45] - pts[36]))
    sneer = {k: -0.1 for k in (49, 50, 51, 52, 53, 61, 62, 63)} | {k: -0.05 for k in (31, 32, 34, 35)}  # nostrils
    drop = {k: 0.12 for k in (55, 56, 57, 58, 59, 65, 66, 67, 5, 6, 7, 8, 9, 10, 11)} | {
        k: 0.06 for k in (48, 54, 60, 64)}  # the lower lip and chin, and the mouth corners half as far
    rest: dict[int, float] = {}
    take = _held(pts, [(rest, 30), (sneer, 25), (rest, 30), (sneer | drop, 25), (rest, 30), (drop, 25),
                       (rest, 20)], iod)
    prop = propose_labels(take, "ibug68")
    lab = prop.labels
    assert {42, 97} <= frames_of(lab["nose_wrinkle"]), lab["nose_wrinkle"]  # both sneers are nose wrinkles
    assert prop.measures["inner_lip_gap"][35:50].min() > prop.thresholds["jaw_open"][0]  # the lips are apart
    jaw = frames_of(lab["jaw_open"])
    assert not jaw & set(range(30, 55)), lab["jaw_open"]  # but the jaw is shut
    assert set(range(88, 107)) <= jaw and set(range(143, 162)) <= jaw, lab["jaw_open"]  # a jaw drop, in a sneer too
    assert not jaw & (set(range(0, 28)) | set(range(57, 83)) | set(range(112, 138)) | set(range(167, 185)))


@pytest.mark.realdata
@needs_real_data
@needs_posed
def test_posed_womans_sneers_are_nose_wrinkles_and_her_frown_no_blink():
    """Her first 200 frames, as scripts/evaluate_posed.py labels them: the sneers part her lips (by more
    than a jaw opening's threshold) but are proposed as nose wrinkles alone; her closed eyes are blinks,
    the frown's squeezed eyes (as narrow) are not."""
    prop = propose_labels(reference_points("posed_woman")[:WOMAN_TRAIN], "ibug68")
    lab = prop.labels
    assert {12, 42} <= frames_of(lab["nose_wrinkle"]), lab["nose_wrinkle"]
    assert prop.measures["inner_lip_gap"][10:20].max() > prop.thresholds["jaw_open"][0]
    assert not frames_of(lab["jaw_open"]) & set(range(0, 60)), lab["jaw_open"]
    assert set(range(125, 166)) <= frames_of(lab["annoyed_forehead"]), lab["annoyed_forehead"]
    for a in ("left_eye_blink", "right_eye_blink"):
        got = frames_of(lab[a])
        assert set(range(60, 100)) <= got, (a, lab[a])  # eyes closed
        assert not got & set(range(115, 181)), (a, lab[a])  # the frown's squint
    closing = -prop.measures["left_eye_opening"]
    assert np.median(closing[125:166]) > np.median(closing[60:100])  # though the frown narrows them more


@pytest.mark.realdata
@needs_real_data
@needs_posed
def test_real_jaw_drops_are_still_proposed():
    """Outside a nose wrinkle nothing changes: her surprise's jaw drop, his jaw drop and wide open smile."""
    woman = propose_labels(reference_points("posed_woman"), "ibug68").labels
    assert set(range(305, 345)) <= frames_of(woman["jaw_open"]), woman["jaw_open"]
    man = propose_labels(reference_points("posed_man"), "ibug68").labels
    assert set(range(66, 92)) <= frames_of(man["jaw_open"]) and set(range(118, 150)) <= frames_of(man["jaw_open"])


@pytest.mark.realdata
@pytest.mark.slow
@needs_real_data
@needs_posed
def test_a_model_of_the_proposals_reads_her_second_frown_as_the_annoyed_forehead():
    """The bar of scripts/evaluate_posed.py: built from the proposals on her first 200 frames, the model
    tracks the rest, and over her second frown (240-285) the annoyed forehead rises most over the neutral
    stretch (200-230)."""
    from facemap_core.fit.calibrate import build_tracked_model
    from facemap_core.fit.tracking import fit_video
    from facemap_core.io.video import VideoReader
    from facemap_core.model.build import load_training_data

    video, csv = SHARED_DATA / "posed_woman.mp4", SHARED_DATA / "posed_woman.landmarks68.csv"
    labels = {a: [tuple(r) for r in rs] for a, rs in propose_labels(reference_points("posed_woman")[:WOMAN_TRAIN],
                                                                    "ibug68").labels.items()}
    with tempfile.TemporaryDirectory() as tmp:
        first = Path(tmp) / "train.csv"
        first.write_text("\n".join(csv.read_text().splitlines()[: 1 + WOMAN_TRAIN]) + "\n")
        data = load_training_data(video, first, "ibug68", every=1, skip_missing=True)
    model = build_tracked_model(data, labels=labels)
    reader = VideoReader(video)
    frames = list(reader)
    v = fit_video(model, frames[WOMAN_TRAIN:], fps=reader.fps).values
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an action never read in a stretch: its mean is NaN
        rise = np.nanmean(v[240 - WOMAN_TRAIN:285 - WOMAN_TRAIN], axis=0) - np.nanmean(v[0:30], axis=0)
    names = model.action_names
    have = {a: float(rise[i]) for i, a in enumerate(names) if np.isfinite(rise[i])}
    assert max(have, key=have.get) == "annoyed_forehead", have
    assert have["annoyed_forehead"] > have.get("nose_wrinkle", -np.inf) + 0.05, have

