"""The read-out's region gate (model/region_gate.py): an action reads only where its own region's shape moves.

Faces are made from the test identity's action-specific model: landmarks (the model's shape, moved into an
image by a similarity) and c from a shape and a texture, each of a chosen mix of the actions' directions
(``params_from_sample``), so that the appearance of one region can change while its landmarks stay at rest.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facemap_core.model.action_modes import action_values
from facemap_core.model.region_gate import GATE_SLACK, REGION_GATE, region_geometry
from facemap_core.model.storage import load_model


@pytest.fixture(scope="module")
def model(action_model_path: Path):
    return load_model(action_model_path)


def _c(model, **amounts: float) -> np.ndarray:
    """c of the neutral face plus each action's direction times its amount (1: the action's training maximum)."""
    t = model.actions
    c = np.array(t.neutral_c, dtype=np.float64)
    for a, x in amounts.items():
        c = c + x * t.metric.direction_max[a] * t.directions[a]
    return c


def _face(model, shape_of: np.ndarray, texture_of: np.ndarray) -> np.ndarray:
    """c of a face with the shape of c ``shape_of`` and the texture of c ``texture_of``."""
    return model.params_from_sample(model.shape_from_params(shape_of).reshape(-1),
                                    model.texture_from_params(texture_of))


def _points(model, c: np.ndarray) -> np.ndarray:
    """The landmarks of the face of c in an image: its shape scaled, turned and shifted."""
    s = model.shape_from_params(c)[: model.scheme.n_points]
    turn = np.array([[np.cos(0.1), -np.sin(0.1)], [np.sin(0.1), np.cos(0.1)]])
    return 180.0 * s @ turn.T + [120.0, 90.0]


def _smile(model, c: np.ndarray, points: np.ndarray, gate: float | None = None) -> float:
    return float(action_values(model, c[None], points=points[None], gate=gate)[0, model.action_names.index("smile")])


def test_the_geometry_is_the_directions_own_amount(model) -> None:
    """Along an action's own direction its region's geometry reads the same amount as the mix (1 at the max)."""
    t = model.actions
    i = t.direction_names.index("smile")
    g = region_geometry(model, np.stack([_points(model, _c(model, smile=x)) for x in (0.0, 0.5, 1.0)]))[:, i]
    np.testing.assert_allclose(g / t.metric.direction_max["smile"], [0.0, 0.5, 1.0], atol=0.01)  # the similarity is refitted


def test_only_the_brows_move_and_the_smile_stays_near_0(model) -> None:
    """Brows raised; the mouth's texture smiles but its landmarks are at rest: no smile (the gate), brows read."""
    brows = _c(model, surprised_forehead=1.0)
    face, points = _face(model, brows, _c(model, surprised_forehead=1.0, smile=1.0)), _points(model, brows)
    assert _smile(model, face, points, gate=0.0) > 0.2  # without the gate the smile's texture alone reads
    assert _smile(model, face, points) <= GATE_SLACK + 0.02  # at most the slack: near 0
    assert _smile(model, brows, points) < 0.1
    surprised = action_values(model, face[None], points=points[None])[0, model.action_names.index("surprised_forehead")]
    assert surprised > 0.8


def test_the_mouth_corners_move_and_the_smile_rises(model) -> None:
    """The smile's shape with or without its texture: the smile reads, rising with the corners' motion."""
    values = [_smile(model, _c(model, smile=x), _points(model, _c(model, smile=x))) for x in (0.0, 0.3, 0.6, 1.0)]
    assert values[0] < 0.1 and values[-1] > 0.9
    assert np.all(np.diff(values) > 0.15)
    smile = _c(model, smile=1.0)
    assert _smile(model, _face(model, smile, _c(model)), _points(model, smile)) > 0.3  # the shape alone


def test_no_gate_reads_as_before(model) -> None:
    """The default gate leaves each action's own face as the mix alone (gate 0, or no landmarks) reads it."""
    t = model.actions
    faces = np.stack([_c(model, **{a: 1.0}) for a in t.direction_names])
    points = np.stack([_points(model, c) for c in faces])
    cols = [model.action_names.index(a) for a in t.direction_names]
    off = action_values(model, faces, points=points, gate=0.0)[:, cols]
    np.testing.assert_array_equal(off, action_values(model, faces)[:, cols])
    on = action_values(model, faces, points=points)[:, cols]
    assert REGION_GATE > 0
    np.testing.assert_allclose(np.diag(on), np.diag(off), atol=0.02)
