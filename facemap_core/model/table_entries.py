"""The action table's entries (``model.action_table``): an action as built, its mode, a blink's lids; and the
helpers the table's JSON reading shares (read-only arrays and mappings, key checks)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np


def read_only_array(x: object, ndim: int, what: str, n_modes: int | None = None) -> np.ndarray:
    """A read-only float64 copy of ``x``, checked to have ``ndim`` dimensions of ``n_modes`` each (if given)."""
    a = np.array(x, dtype=np.float64, order="C")  # C order: products match those of a file's arrays bit for bit
    if a.ndim != ndim or (n_modes is not None and a.shape != (n_modes,) * ndim):
        want = "x".join([str(n_modes if n_modes is not None else "k")] * ndim)
        raise ValueError(f"{what} has shape {a.shape}, not {want}")
    a.flags.writeable = False
    return a


def frozen(d: Mapping | None = None) -> Mapping:
    return MappingProxyType(dict(d or {}))


def checked_keys(d: object, required: Iterable[str], optional: Iterable[str], what: str) -> dict:
    """``d`` as a dict, checked to hold every required key and no key outside required and optional."""
    if not isinstance(d, dict):
        raise ValueError(f"{what} is not a JSON object")
    required, optional = set(required), set(optional)
    lacking, unknown = sorted(required - set(d)), sorted(set(d) - required - optional)
    if lacking or unknown:
        raise ValueError(f"{what}: " + "; ".join(([f"lacks {lacking}"] if lacking else [])
                                                  + ([f"unknown key(s) {unknown}"] if unknown else [])))
    return d


def whitener_matrix(whitener: np.ndarray) -> np.ndarray:
    """W (k, k); a (k,) vector is taken as the modes' sd, W = diag(1 / sd)."""
    w_mat = np.asarray(whitener, dtype=np.float64)
    return np.diag(1.0 / np.maximum(w_mat, 1e-12)) if w_mat.ndim == 1 else w_mat


@dataclass(frozen=True)
class ModelAction:
    """One of a model's actions as built: its region (a key of ``model.region_masks``) and the region's model
    points, and, from its actions file, its expression, opposite and number in Table 1."""

    name: str
    region: str
    points: tuple[int, ...]
    expression: str | None = None
    opposite: str | None = None
    table1: int | None = None

    def to_json(self) -> dict:
        d: dict[str, Any] = {"name": self.name, "region": self.region}
        for k in ("expression", "opposite", "table1"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        d["points"] = list(self.points)
        return d

    @classmethod
    def from_json(cls, d: object) -> ModelAction:
        d = checked_keys(d, ("name", "region", "points"), ("expression", "opposite", "table1"), "an action definition")
        return cls(str(d["name"]), str(d["region"]), tuple(int(k) for k in d["points"]), d.get("expression"),
                   d.get("opposite"), None if d.get("table1") is None else int(d["table1"]))


@dataclass(frozen=True)
class ModeEntry:
    """An action's mode of c (§3.2): the mode, the action's sign on it, and the training limits of
    sign * c[mode]; ``share`` is the mode's share of the direction's energy, ``shared_with`` the opposite
    action that shares the mode (a brow's raise and lowering), ``direction_norm`` |d_a|."""

    mode: int
    sign: float
    max: float
    min: float
    share: float
    shared_with: str | None
    direction_norm: float

    KEYS = ("mode", "sign", "max", "min", "share", "shared_with", "direction_norm")

    def to_json(self) -> dict:
        return {k: getattr(self, k) for k in self.KEYS}

    @classmethod
    def from_json(cls, d: object) -> ModeEntry:
        d = checked_keys(d, cls.KEYS, (), "an action's mode entry")
        return cls(int(d["mode"]), float(d["sign"]), float(d["max"]), float(d["min"]), float(d["share"]),
                   d["shared_with"], float(d["direction_norm"]))


@dataclass(frozen=True)
class LidReadout:
    """A blink's read-out from the lids (``model.lids``): its eye's six points and the eye aspect ratio at
    neutral (``open``) and at the labelled blink (``closed``)."""

    points: tuple[int, ...]
    open: float
    closed: float

    def to_json(self) -> dict:
        return {"points": list(self.points), "open": self.open, "closed": self.closed}

    @classmethod
    def from_json(cls, d: object) -> LidReadout:
        d = checked_keys(d, ("points", "open", "closed"), (), "a blink's lids")
        return cls(tuple(int(k) for k in d["points"]), float(d["open"]), float(d["closed"]))



__all__ = ["LidReadout", "ModeEntry", "ModelAction", "checked_keys", "frozen", "read_only_array", "whitener_matrix"]
