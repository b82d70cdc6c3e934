"""The blinks' lid read-out (model/lids.py): the fitted lids' closing, averaged with the model's read-out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facemap_core.model.lids import MIN_CLOSING, aspect_ratio, eye_points, lid_readout, with_lids
from facemap_core.model.schemes import load_scheme
from facemap_core.model.storage import load_model

COLUMNS = ("smile", "left_eye_blink", "right_eye_blink")


def _faces(left_gap: np.ndarray, right_gap: np.ndarray, seed: int = 0) -> np.ndarray:
    """(F, 68, 2) faces whose iBUG eyes (36-41 right, 42-47 left) open to ``gap`` times a 0.3 aspect ratio."""
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 200, (len(left_gap), 68, 2))
    for first, cx, gaps in ((36, 70.0, right_gap), (42, 130.0, left_gap)):
        for f, g in enumerate(gaps):
            h = 0.3 * 30.0 * g / 2  # half the lids' gap; the eye is 30 wide
            pts[f, first:first + 6] = [(cx - 15, 100), (cx - 5, 100 - h), (cx + 5, 100 - h), (cx + 15, 100),
                                       (cx + 5, 100 + h), (cx - 5, 100 + h)]
    return pts


def test_aspect_ratio_of_the_generated_eyes() -> None:
    pts = _faces(np.array([1.0, 0.5]), np.array([0.0, 1.0]))
    np.testing.assert_allclose(aspect_ratio(pts, list(range(42, 48))), [0.3, 0.15])
    np.testing.assert_allclose(aspect_ratio(pts, list(range(36, 42))), [0.0, 0.3])


def test_the_closing_is_0_open_1_at_the_labelled_blink_and_below_0_wider() -> None:
    gaps = np.r_[np.ones(20), np.full(5, 0.2), np.ones(5)]
    pts = _faces(gaps, np.ones(30))
    neutral = np.r_[np.ones(20, bool), np.zeros(10, bool)]
    blink = np.r_[np.zeros(20, bool), np.ones(5, bool), np.zeros(5, bool)]
    lids = lid_readout(load_scheme("ibug68"), pts, neutral, {"left_eye_blink": blink, "right_eye_blink": blink},
                       COLUMNS)
    assert set(lids) == {"left_eye_blink"}  # the right eye never closed: left to the model
    e = lids["left_eye_blink"]
    assert e.points == tuple(range(42, 48))
    assert e.open == pytest.approx(0.3) and e.closed == pytest.approx(0.06)
    assert not lid_readout(load_scheme("ibug68"), pts, neutral, {"left_eye_blink": blink}, ("smile",))  # no mode

    take = _faces(np.array([1.0, 0.2, 0.6, 1.2, 1.0]), np.ones(5), seed=1)
    model = np.array([[0.3, 0.0, 0.1], [0.3, 0.9, 0.1], [0.3, 0.4, 0.1], [0.3, 0.0, 0.1], [0.3, 0.0, 0.1]])
    out = with_lids(model, take, lids, COLUMNS)
    closing = np.array([0.0, 1.0, 0.5, -0.25, 0.0])
    np.testing.assert_allclose(out[:, 1], 0.5 * (model[:, 1] + closing))  # signed: wider than neutral is < 0
    np.testing.assert_array_equal(out[:, [0, 2]], model[:, [0, 2]])  # other columns untouched
    lost = take.copy()
    lost[2] = np.nan
    assert np.isnan(with_lids(model, lost, lids, COLUMNS)[2, 1])  # a lost frame stays lost
    assert with_lids(model, take, {}, COLUMNS) is model  # a model without lids reads as before


def test_a_blink_whose_lids_barely_close_or_a_scheme_without_eyes_is_left_to_the_model() -> None:
    gaps = np.r_[np.ones(20), np.full(5, 1 - 0.5 * MIN_CLOSING)]
    pts = _faces(gaps, gaps)
    neutral, blink = np.arange(25) < 20, np.arange(25) >= 20
    assert not lid_readout(load_scheme("ibug68"), pts, neutral, {"left_eye_blink": blink, "right_eye_blink": blink},
                           COLUMNS)
    assert eye_points(load_scheme("ibug68"), "left_eye") == list(range(42, 48))
    assert eye_points(load_scheme("ibug68"), "third_eye") is None


def test_the_extended_model_file_carries_both_blinks_lids(extended_model_path: Path) -> None:
    """Measured on the tracker's own landmarks of the training take, and kept through save and load."""
    lids = load_model(extended_model_path).actions.lids
    assert set(lids) == {"left_eye_blink", "right_eye_blink"}
    for e in lids.values():
        assert e.open > 0.2 and e.open - e.closed > 0.3 * e.open
