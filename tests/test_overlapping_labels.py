"""Actions labelled at once in overlapping regions (a smile while the jaw is open): each direction is
separated from the others' (``model.label_overlap``, docs/method.md "Overlapping labels")."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from facemap_core.io.labels import frames_mask, read_labels
from facemap_core.model.action_modes import action_directions, model_regions
from facemap_core.model.build import label_report, load_training_data
from facemap_core.model.label_overlap import MIN_APART_FRAMES, overlapping_labels, separate_effects, shared_frames
from facemap_core.model.regions import point_masks
from facemap_core.model.storage import load_model


def _cos(a: np.ndarray, b: np.ndarray) -> float:
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


@pytest.fixture(scope="module")
def extended(extended_training: Path, extended_model_path: Path):
    model = load_model(extended_model_path)
    data = load_training_data(extended_training / "video.mp4", extended_training / "landmarks.csv")
    return model, data, read_labels(extended_training / "labels.json")


def _directions(model, data, labels):
    return action_directions(model, data.shapes, data.textures, data.frames, labels,
                             action_region=dict(model.actions.action_regions), regions=model_regions(model))[0]


def test_a_smile_labelled_over_the_jaw_openings_keeps_its_own_direction(extended) -> None:
    """A user labels every jaw opening as a smile too: separated from the jaw's, the smile's direction
    stays the smile's (measured over all its frames, it would carry the jaw's opening: cos 0.33)."""
    model, data, labels = extended
    both = {**labels, "smile": sorted(labels["smile"] + labels["jaw_open"])}
    clean, mixed = _directions(model, data, labels), _directions(model, data, both)
    assert _cos(mixed["smile"], clean["smile"]) > 0.99


def test_only_overlapping_regions_with_shared_frames_count(extended) -> None:
    model, data, labels = extended
    regions = dict(model.actions.action_regions)
    masks = point_masks(model.scheme, model_regions(model))
    assert overlapping_labels("jaw_open", labels, data.frames, regions, masks) == []  # labelled apart
    over = {**labels, "smile": sorted(labels["smile"] + labels["jaw_open"]),
            "left_eye_blink": sorted(labels["left_eye_blink"] + labels["jaw_open"])}
    found = overlapping_labels("jaw_open", over, data.frames, regions, masks)
    # the smile (R2 holds the mouth) counts; the blink, in an eye, does not
    assert len(found) == 1 and (found[0] == frames_mask(over, "smile", data.frames)).all()
    # labelled on the same frames but one (a smile one frame longer): too few apart to tell them apart
    (a, b), = over["jaw_open"][:1]
    same = {**labels, "smile": [(a, b + 1)], "jaw_open": [(a, b)]}
    assert MIN_APART_FRAMES > 1 and overlapping_labels("jaw_open", same, data.frames, regions, masks) == []
    together = shared_frames(over, data.frames, regions, masks)
    n_jaw = int(frames_mask(over, "jaw_open", data.frames).sum())
    assert together["jaw_open"] == {"smile": n_jaw} and together["smile"] == {"jaw_open": n_jaw}
    assert "left_eye_blink" not in together
    # and the build's report says so
    table = replace(model.actions, separated=together)
    lines = label_report(SimpleNamespace(actions=table))
    assert any(x.split()[0] == "smile" and f"separated from jaw_open ({n_jaw} frames together)" in x for x in lines)
    assert not any("separated" in x for x in label_report(model))  # the take's own labels never meet so


def test_separate_effects_recovers_an_action_seen_only_with_another() -> None:
    """Offsets that add: a smile labelled only while the jaw is open, and the jaw also alone."""
    rng = np.random.default_rng(3)
    d_smile, d_jaw = rng.normal(size=(2, 12))
    jaw = np.r_[np.ones(40), np.zeros(20)].astype(bool)
    smile = np.r_[np.zeros(20), np.ones(20), np.zeros(20)].astype(bool)  # inside the jaw's frames
    x = np.stack([smile, jaw], axis=1)
    rows = x.any(axis=1)
    y = x[rows] @ np.stack([d_smile, d_jaw]) + 0.01 * rng.normal(size=(rows.sum(), 12))
    assert np.allclose(separate_effects(x[rows], y), d_smile, atol=0.02)
    assert np.allclose(separate_effects(x[rows][:, ::-1], y), d_jaw, atol=0.02)
    # the mean of the smile's frames, the direction without separation, carries the jaw
    assert np.linalg.norm(y[smile[rows]].mean(axis=0) - d_smile) > 0.5 * np.linalg.norm(d_jaw)
