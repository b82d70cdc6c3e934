"""Model file versions (model/storage.py, model/action_table.py): version 2 writes the typed action table;
version-1 files, the table as a dict whose keys grew over time, still load and read as they did."""

from __future__ import annotations

import json
from dataclasses import FrozenInstanceError, replace
from pathlib import Path

import numpy as np
import pytest
from conftest import write_v1_model

from facemap_core import actions as A
from facemap_core.errors import FaceMapError
from facemap_core.model.action_modes import action_values
from facemap_core.model.storage import VERSION, load_model, save_model

#: Version 1's action table, as ``model/action_modes.py``, ``model/build.py``, ``model/lids.py`` and
#: ``fit/calibrate.py`` wrote it, in that order (``git log -p facemap_core/model/action_modes.py``).
V1_KEYS = ("actions", "missing", "frames", "separated", "columns", "definitions", "region_points", "left_out",
           "directions", "mode_sd", "whitener", "neutral_c", "signed", "direction_max", "readout", "lids",
           "whitener_tracking", "direction_max_tracking", "tracking_frames", "neutral_c_tracking")
#: Keys version 2 adds after version 1's (``model/fit_quality.py``: the training take's fit quality).
V2_KEYS = ("fit_quality",)
V1_MODE_KEYS = ["mode", "sign", "max", "min", "share", "shared_with", "direction_norm"]


def _meta(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return json.loads(z["meta"].tobytes())


def _readings(model, c: np.ndarray, points: np.ndarray) -> dict[str, np.ndarray]:
    """Every read-out of c: both limits, both read-outs, annotated and tracked, with and without the lids."""
    return {f"{lim} {r} {tr} {p is not None}": action_values(model, c, lim, r, tracked=tr, points=p)
            for lim in ("training", "take") for r in (None, "mode") for tr in (False, True) for p in (None, points)}


@pytest.fixture(scope="module")
def probe(extended_model_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """c of random faces (one lost) and their landmarks, for the extended model."""
    m = load_model(extended_model_path)
    c = np.random.default_rng(0).normal(size=(30, m.n_modes)) * np.sqrt(m.combined_pca.variances)
    points = np.stack([m.shape_from_params(x) for x in c])[:, : m.scheme.n_points]
    c[4] = np.nan
    return c, points


def test_version_2_writes_every_field_of_version_1_in_its_order(extended_model_path: Path) -> None:
    """The table's JSON keeps version 1's keys first, so readers of report.json's "action_modes" are unaffected."""
    meta = _meta(extended_model_path)
    assert meta["version"] == VERSION == 2
    assert tuple(meta["actions"]) == V1_KEYS + V2_KEYS  # the extended model has lids and a tracked metric
    assert all(list(e) == V1_MODE_KEYS for e in meta["actions"]["actions"].values())
    assert meta["tracker"]["actions"] is None  # the tracker, a standard model, has no action table


def test_a_version_1_file_reads_bit_for_bit_as_version_2(extended_model_path: Path, probe, tmp_path: Path) -> None:
    new = load_model(extended_model_path)
    old = load_model(write_v1_model(extended_model_path, tmp_path / "v1.npz"))
    assert old.actions.to_json() == new.actions.to_json() and old.tracker.actions is None
    c, points = probe
    want = _readings(new, c, points)
    for key, got in _readings(old, c, points).items():
        np.testing.assert_array_equal(got, want[key], err_msg=key)
    again = tmp_path / "again.npz"  # a version-1 model saved again is a version-2 file of the same table
    save_model(again, old)
    assert _meta(again)["version"] == 2 and load_model(again).actions.to_json() == new.actions.to_json()


def test_version_1_layouts_from_before_each_field(extended_model_path: Path, probe, tmp_path: Path) -> None:
    """Each absent key reads as the code of its time did."""
    new = load_model(extended_model_path)
    c, points = probe

    def without(*keys: str):
        return load_model(write_v1_model(extended_model_path, tmp_path / f"{keys[0]}.npz",
                                         lambda t: {k: v for k, v in t.items() if k not in keys}))

    # before the lids: the blinks are read from the model alone (the landmarks' region gate off)
    m = without("lids")
    assert not m.actions.lids
    np.testing.assert_array_equal(action_values(m, c, points=points, gate=0.0), action_values(new, c))
    # before the tracked read-out: tracked frames are read in the neutral metric
    m = without("whitener_tracking", "direction_max_tracking", "tracking_frames", "neutral_c_tracking")
    assert m.actions.tracking is None
    np.testing.assert_array_equal(action_values(m, c, tracked=True), action_values(new, c))
    # before the neutral offset (and signed models): c is read from 0, not from the neutral frames' mean
    m = without("neutral_c", "signed", "neutral_c_tracking")
    assert m.actions.neutral_c is None and m.actions.signed is False
    np.testing.assert_allclose(action_values(m, c - new.actions.neutral_c), action_values(new, c), atol=1e-9)
    # before the whitener: the metric is the modes' sd, W = diag(1 / sd)
    m = without("whitener")
    sd = new.actions.mode_sd
    diag = replace(new.actions, metric=replace(new.actions.metric, whitener=np.diag(1.0 / sd)))
    assert m.actions.metric.whitener is None
    np.testing.assert_array_equal(action_values(m, c), action_values(replace(new, actions=diag), c))
    # before the overlap separation and the frame counts
    m = without("separated", "frames")
    assert not m.actions.separated and not m.actions.labelled_frames


def test_a_version_1_model_of_table_1_without_definitions(action_model_path: Path, probe, tmp_path: Path) -> None:
    """Files from before actions became data have no columns or definitions: Table 1's ten on R1-R4."""
    new = load_model(action_model_path)
    assert new.action_names == A.ACTIONS
    later = ("columns", "definitions", "region_points", "left_out", "separated", "lids")
    old = load_model(write_v1_model(action_model_path, tmp_path / "old.npz",
                                    lambda t: {k: v for k, v in t.items() if k not in later}))
    assert old.action_names == A.ACTIONS and [d.to_json() for d in old.actions.definitions] == [
        d.to_json() for d in new.actions.definitions]  # the same names, regions, points and opposites
    c = np.random.default_rng(1).normal(size=(20, new.n_modes)) * np.sqrt(new.combined_pca.variances)
    for tracked in (False, True):
        np.testing.assert_array_equal(action_values(old, c, tracked=tracked), action_values(new, c, tracked=tracked))


def test_a_version_1_standard_model_has_no_action_table(tmp_path: Path, action_model_path: Path) -> None:
    m = load_model(action_model_path)
    save_model(tmp_path / "std.npz", m.tracker)
    old = load_model(write_v1_model(tmp_path / "std.npz", tmp_path / "std_v1.npz"))
    assert _meta(tmp_path / "std_v1.npz")["actions"] == {}
    assert old.actions is None and not old.has_action_modes and old.action_names == A.ACTIONS


def test_a_renamed_or_missing_key_is_an_error_naming_the_file(extended_model_path: Path, tmp_path: Path) -> None:
    def renamed(t: dict) -> dict:
        t["direction_maximum"] = t.pop("direction_max")
        return t

    with pytest.raises(FaceMapError, match=r"v1\.npz: .*action table is invalid.*direction_maximum"):
        load_model(write_v1_model(extended_model_path, tmp_path / "v1.npz", renamed))
    with np.load(extended_model_path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    del meta["actions"]["left_out"]
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v2.npz", **arrays)
    with pytest.raises(FaceMapError, match=r"v2\.npz: .*action table is invalid.*left_out"):
        load_model(tmp_path / "v2.npz")


def test_the_table_is_frozen(extended_model_path: Path) -> None:
    t = load_model(extended_model_path).actions
    with pytest.raises(FrozenInstanceError):
        t.signed = True  # type: ignore[misc]  # the write a frozen table refuses
    with pytest.raises(TypeError):
        t.modes["smile"] = t.modes["frown"]  # type: ignore[index]  # a read-only mapping, on purpose
    with pytest.raises(ValueError):
        t.directions["smile"][0] = 1.0


def test_a_table_made_in_memory_reads_bit_for_bit_as_its_file(extended_model_path: Path, probe) -> None:
    """A freshly built table (whose whitener comes out of a Cholesky factor in Fortran order) and the same table
    read back from JSON give identical values frame by frame, as the tracker reads them (one row at a time)."""
    from facemap_core.model.action_table import ActionTable, ReadoutMetric

    model = load_model(extended_model_path)
    table = model.actions
    w = table.metric.weights
    fortran = ReadoutMetric(np.asfortranarray(w), table.metric.neutral_c, table.metric.direction_max,
                            table.metric.mode_sd)
    assert fortran.weights.flags.c_contiguous and fortran.whitener.flags.c_contiguous
    c, points = probe
    in_memory = replace(table, metric=fortran)
    model.actions = in_memory
    a = np.stack([action_values(model, ci[None], tracked=True, points=pi[None])[0] for ci, pi in zip(c, points)])
    model.actions = ActionTable.from_json(json.loads(json.dumps(in_memory.to_json())))
    b = np.stack([action_values(model, ci[None], tracked=True, points=pi[None])[0] for ci, pi in zip(c, points)])
    assert np.array_equal(a, b, equal_nan=True)
