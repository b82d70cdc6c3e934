"""Model files: one ``.npz`` of plain arrays with a JSON metadata block.

Loaded with ``allow_pickle=False`` only. The metadata carries
``"format": "facemap-model"`` and ``"version"``; the loader refuses other
formats and versions, and checks every array's shape against the metadata.
Version 2 stores the action table as ``ActionTable.to_json`` writes it; version-1
files (the table as a dict whose keys grew over time) still load (``ActionTable.from_v1``).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from ..errors import FaceMapError
from ..io.files import atomic_path
from .action_table import ActionTable
from .appearance import AppearanceModel
from .pca import PCA
from .schemes import Scheme, scheme_from_json
from .warp import ReferenceFrame

FORMAT = "facemap-model"
VERSION = 2
#: The versions this FaceMap reads.
READABLE = (1, 2)


TRACKER_PREFIX = "tracker__"


def save_model(path: str | Path, model: AppearanceModel) -> None:
    """Write ``model`` (and its tracker, a standard model of the same frames, if it has one)."""
    meta, arrays = _parts(model)
    if model.tracker is not None:
        t_meta, t_arrays = _parts(model.tracker)
        meta["tracker"] = t_meta
        arrays.update({TRACKER_PREFIX + k: v for k, v in t_arrays.items()})
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def _parts(model: AppearanceModel) -> tuple[dict, dict[str, np.ndarray]]:
    from ..actions import REGIONS

    regions = list(model.region_masks) if model.region_masks else list(REGIONS)  # R1-R4, then any others
    meta = {
        "format": FORMAT, "version": VERSION, "kind": model.kind, "channels": model.channels,
        "scheme": model.scheme.to_json(), "frame_size": list(model.frame.size),
        "shape_to_frame": [model.frame.shape_to_frame[0], list(map(float, model.frame.shape_to_frame[1])),
                           model.frame.shape_to_frame[2]],
        "shape_weight": model.shape_weight,
        "actions": model.actions.to_json() if model.actions is not None else None, "info": model.info,
        "totals": {"shape": model.shape_pca.total_variance, "texture": model.texture_pca.total_variance,
                   "combined": model.combined_pca.total_variance},
        "regions": regions,
    }
    arrays = {
        "mean_shape": model.mean_shape, "frame_points": model.frame.points, "triangles": model.frame.triangles,
        "shape_mean": model.shape_pca.mean, "shape_components": model.shape_pca.components,
        "shape_variances": model.shape_pca.variances,
        "texture_mean": model.texture_pca.mean.astype(np.float32),
        "texture_components": model.texture_pca.components.astype(np.float32),
        "texture_variances": model.texture_pca.variances,
        "combined_components": model.combined_pca.components, "combined_variances": model.combined_pca.variances,
        "region_masks": np.stack([model.region_masks[r] for r in regions]) if model.region_masks else np.zeros((0, 0)),
    }
    return meta, arrays


def load_model(path: str | Path) -> AppearanceModel:
    p = Path(path)
    if not p.exists():
        raise FaceMapError("no such model file", p)
    try:
        with open(p, "rb") as fh:
            magic = fh.read(4)
    except OSError:
        magic = b""
    if magic[:2] != b"PK":  # an .npz is a zip archive; a CSV, video or .npy is not a model
        raise FaceMapError("not a FaceMap model file (expected the .npz that `facemap build` writes)", p)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as e:
        raise FaceMapError(f"not a readable FaceMap model (truncated or corrupt .npz: {e})", p) from None
    if "meta" not in data:
        raise FaceMapError("not a FaceMap model: no metadata block", p)
    try:
        meta = json.loads(data["meta"].tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise FaceMapError("not a FaceMap model: metadata is not JSON", p) from None
    if meta.get("format") != FORMAT:
        raise FaceMapError(f"not a FaceMap model (format {meta.get('format')!r})", p)
    if meta.get("version") not in READABLE:
        raise FaceMapError(f"model format version {meta.get('version')!r} is not supported; this FaceMap reads "
                           f"versions {', '.join(map(str, READABLE))} (rebuild the model with `facemap build`)", p)
    model = _model_from(meta, data, p, meta["version"])
    if "tracker" in meta:  # files written before the tracker have none: the model tracks for itself
        sub = {k[len(TRACKER_PREFIX):]: v for k, v in data.items() if k.startswith(TRACKER_PREFIX)}
        model.tracker = _model_from(meta["tracker"], sub, p, meta["version"], "the tracker's ")
    return model


def _model_from(meta: dict, data: dict[str, np.ndarray], p: Path, version: int, what: str = "") -> AppearanceModel:
    need = ["mean_shape", "frame_points", "triangles", "shape_mean", "shape_components", "shape_variances",
            "texture_mean", "texture_components", "texture_variances", "combined_components", "combined_variances"]
    missing = [k for k in need if k not in data]
    if missing:
        raise FaceMapError(f"model file lacks {what}arrays {missing}", p)
    try:
        scheme = scheme_from_json(meta["scheme"])
        frame = ReferenceFrame(data["frame_points"], data["triangles"], tuple(meta["frame_size"]))
        s2f = meta["shape_to_frame"]
        frame.shape_to_frame = (float(s2f[0]), np.asarray(s2f[1]), float(s2f[2]))
        channels = int(meta["channels"])
        n = scheme.n_model_points
        ks = data["shape_components"].shape[1]
        kg = data["texture_components"].shape[1]
        checks = [
            (data["mean_shape"].shape == (n, 2), "mean_shape"),
            (data["shape_components"].shape[0] == 2 * n, "shape_components"),
            (data["texture_components"].shape[0] == frame.n_pixels * channels, "texture_components"),
            (data["combined_components"].shape[0] == ks + kg, "combined_components"),
            (len(data["shape_variances"]) == ks and len(data["texture_variances"]) == kg, "variances"),
        ]
        bad = [name for ok, name in checks if not ok]
        if bad:
            raise FaceMapError(f"{what}model arrays are inconsistent: {bad}", p)
    except (KeyError, TypeError, ValueError) as e:
        raise FaceMapError(f"{what}model metadata is incomplete or inconsistent ({e})", p) from None
    tot = meta.get("totals", {})
    model = AppearanceModel(
        kind=meta["kind"], scheme=scheme, frame=frame, channels=channels, mean_shape=data["mean_shape"],
        shape_pca=PCA(data["shape_mean"], data["shape_components"], data["shape_variances"], tot.get("shape", 1.0)),
        texture_pca=PCA(data["texture_mean"], data["texture_components"], data["texture_variances"],
                        tot.get("texture", 1.0)),
        shape_weight=float(meta["shape_weight"]),
        combined_pca=PCA(np.zeros(ks + kg), data["combined_components"], data["combined_variances"],
                         tot.get("combined", 1.0)),
        actions=_action_table(meta.get("actions"), version, scheme, data["combined_components"].shape[1], p, what),
        info=meta.get("info", {}))
    if "region_masks" in data and data["region_masks"].size:
        names = meta.get("regions", [])
        if len(names) != len(data["region_masks"]):
            raise FaceMapError(f"{what}model has {len(data['region_masks'])} region masks but names {len(names)} "
                               "regions", p)
        model.region_masks = {r: data["region_masks"][i] for i, r in enumerate(names)}
    _check_actions(model, p, what)
    return model


def _action_table(d: object, version: int, scheme: Scheme, n_modes: int, p: Path, what: str) -> ActionTable | None:
    """The metadata's action table: version 2's ``ActionTable.to_json``, or version 1's dict (``{}``: none)."""
    try:
        if version == 1:
            return ActionTable.from_v1({} if d is None else d, scheme, n_modes)
        return None if d is None else ActionTable.from_json(d, n_modes)
    except (KeyError, TypeError, ValueError) as e:
        raise FaceMapError(f"{what}model's action table is invalid ({e})", p) from None


def _check_actions(model: AppearanceModel, p: Path, what: str) -> None:
    """A model's actions must have the texture masks of their regions; they are known by name from now on."""
    table = model.actions
    if table is None:
        return
    lacking = sorted({r for r in table.action_regions.values() if r not in model.region_masks})
    if lacking and model.region_masks:
        raise FaceMapError(f"{what}model lacks the texture masks of region(s) {lacking}", p)
    from ..actions import register_user_actions

    register_user_actions(table.columns)  # a model's own actions are known by name from now on
