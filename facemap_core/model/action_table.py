"""A model's action table (§3.1, §3.2): its actions, each one's mode and direction, and the read-out's metric.

Frozen: the build makes it from its parts (``model.build.build_model``; the tracked read-out and the tracked
lids are added by ``fit.calibrate`` as a new table, ``dataclasses.replace``), and nothing changes it after.
Arrays are read-only numpy arrays; what the read-out derives from the fields (the columns, the direction
matrix, which actions are two-sided) is derived once, here. The model file stores it as JSON
(``to_json`` / ``from_json``; ``from_v1`` reads version-1 files, docs/formats.md#model-files).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from ..actions import DEFAULT_SET, PAPER_ACTIONS, REGIONS, is_well_formed
from .fit_quality import FitQuality
from .table_entries import (
    LidReadout,
    ModeEntry,
    ModelAction,
    checked_keys,
    frozen,
    read_only_array,
    whitener_matrix,
)

if TYPE_CHECKING:
    from .schemes import Scheme


@dataclass(frozen=True, eq=False)
class ReadoutMetric:
    """The directions read-out's metric (§3.2): the generalised least squares' W, the directions' origin
    c_neutral (None: a model from before it; c is then read from 0) and each action's training maximum.

    ``whitener``: W (k, k), W^T W the inverse of the neutral frames' scatter of c; None in models from before
    it, whose W is diag(1 / ``mode_sd``). ``weights`` is the W the read-out uses, either way.
    """

    whitener: np.ndarray | None
    neutral_c: np.ndarray | None
    direction_max: Mapping[str, float]
    mode_sd: np.ndarray | None = field(default=None, repr=False)
    weights: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.whitener is None and self.mode_sd is None:
            raise ValueError("a read-out metric needs a whitener or the modes' sd")
        k = len(self.mode_sd) if self.mode_sd is not None else None
        w = None if self.whitener is None else read_only_array(self.whitener, 2, "the whitener", k)
        object.__setattr__(self, "whitener", w)
        if self.mode_sd is not None:
            object.__setattr__(self, "mode_sd", read_only_array(self.mode_sd, 1, "mode_sd"))
        if self.neutral_c is not None:
            object.__setattr__(self, "neutral_c", read_only_array(self.neutral_c, 1, "neutral_c", k))
        object.__setattr__(self, "direction_max", frozen({a: float(v) for a, v in self.direction_max.items()}))
        weights = np.array(whitener_matrix(w if w is not None else cast(np.ndarray, self.mode_sd)))  # one is set
        weights.flags.writeable = False
        object.__setattr__(self, "weights", weights)


@dataclass(frozen=True, eq=False)
class TrackedReadout:
    """The tracked read-out's metric (``fit.calibrate``): the neutral scatter widened by the tracker's errors on
    its training take (``whitener``, W (k, k)), the actions' maxima in it, the number of training frames
    tracked, and the tracker's own reading of the neutral frames (None: fewer than 5 were tracked)."""

    whitener: np.ndarray
    direction_max: Mapping[str, float]
    frames: int
    neutral_c: np.ndarray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "whitener", read_only_array(self.whitener, 2, "whitener_tracking"))
        object.__setattr__(self, "direction_max", frozen({a: float(v) for a, v in self.direction_max.items()}))
        if self.neutral_c is not None:
            object.__setattr__(self, "neutral_c", read_only_array(self.neutral_c, 1, "neutral_c_tracking"))


#: The table's JSON keys in the order ``to_json`` writes them (the order the build made them in).
JSON_KEYS = ("actions", "missing", "frames", "separated", "columns", "definitions", "region_points", "left_out",
             "directions", "mode_sd", "whitener", "neutral_c", "signed", "direction_max", "readout", "lids",
             "whitener_tracking", "direction_max_tracking", "tracking_frames", "neutral_c_tracking", "fit_quality")
_REQUIRED = ("actions", "missing", "columns", "definitions", "frames", "separated", "region_points", "left_out",
             "signed", "readout")
_DIRECTIONS = ("directions", "mode_sd", "direction_max")
_TRACKING = ("whitener_tracking", "direction_max_tracking", "tracking_frames")


@dataclass(frozen=True, eq=False)
class ActionTable:
    """A model's actions (§3.1) and their read-out (§3.2); docs/formats.md#model-files lists the fields.

    ``definitions``: the model's actions, in its trajectory column order (Table 1's ten first);
    ``modes``: each labelled action's mode; ``labelled_frames``: its number of labelled frames;
    ``separated``: {action: {overlapping action: frames labelled with both}} (``model.label_overlap``);
    ``left_out``: actions of the set without labelled frames (and without a column);
    ``directions``: each labelled action's d_a (k,); ``metric``: the read-out's metric on annotated
    frames (with the modes' sd), ``tracking`` on tracked ones (None: not measured);
    ``signed``: values go below 0 on an action's opposite side; ``readout``: "directions" or "mode";
    ``lids``: the blinks read from the lids too; ``fit_quality``: the training take's own tracked fit
    (``model.fit_quality``; None: not measured).
    """

    definitions: tuple[ModelAction, ...]
    modes: Mapping[str, ModeEntry]
    labelled_frames: Mapping[str, int] = field(default_factory=frozen)
    separated: Mapping[str, Mapping[str, int]] = field(default_factory=frozen)
    left_out: tuple[str, ...] = ()
    directions: Mapping[str, np.ndarray] = field(default_factory=frozen)
    metric: ReadoutMetric | None = None
    signed: bool = False
    readout: str = "directions"
    lids: Mapping[str, LidReadout] = field(default_factory=frozen)
    tracking: TrackedReadout | None = None
    fit_quality: FitQuality | None = None
    # derived once from the fields above
    columns: tuple[str, ...] = field(init=False)
    missing: tuple[str, ...] = field(init=False)
    opposites: Mapping[str, str] = field(init=False, repr=False)
    action_regions: Mapping[str, str] = field(init=False, repr=False)
    region_points: Mapping[str, tuple[int, ...]] = field(init=False, repr=False)
    direction_names: tuple[str, ...] = field(init=False, repr=False)
    direction_columns: np.ndarray = field(init=False, repr=False)
    direction_matrix: np.ndarray = field(init=False, repr=False)
    two_sided: np.ndarray = field(init=False, repr=False)
    tracked_metric: ReadoutMetric | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__
        put(self, "definitions", tuple(self.definitions))
        columns = tuple(d.name for d in self.definitions)
        bad = [a for a in columns if not is_well_formed(a)]
        if bad or len(set(columns)) != len(columns):
            raise ValueError(f"action names {list(columns)} are not distinct well-formed names")
        unknown = sorted(set(self.modes) - set(columns))
        if unknown:
            raise ValueError(f"mode entries of actions {unknown} that are not among the columns {list(columns)}")
        put(self, "columns", columns)
        put(self, "modes", frozen(self.modes))
        put(self, "missing", tuple(a for a in columns if a not in self.modes))
        put(self, "labelled_frames", frozen({a: int(n) for a, n in self.labelled_frames.items()}))
        put(self, "separated", frozen({a: frozen({b: int(n) for b, n in m.items()})
                                        for a, m in self.separated.items()}))
        put(self, "left_out", tuple(self.left_out))
        put(self, "lids", frozen(self.lids))
        put(self, "opposites", frozen({d.name: d.opposite for d in self.definitions if d.opposite}))
        put(self, "action_regions", frozen({d.name: d.region for d in self.definitions}))
        put(self, "region_points", frozen({d.region: d.points for d in self.definitions if d.region not in REGIONS}))
        k = None if self.metric is None or self.metric.mode_sd is None else len(self.metric.mode_sd)
        dirs = {a: read_only_array(d, 1, f"the direction of {a}", k) for a, d in self.directions.items()}
        if sorted(set(dirs) - set(columns)):
            raise ValueError(f"directions of actions {sorted(set(dirs) - set(columns))} that are not columns")
        if (dirs or self.tracking is not None) and self.metric is None:
            raise ValueError("directions or a tracked metric without a read-out metric")
        if self.readout not in ("directions", "mode"):
            raise ValueError(f"unknown read-out {self.readout!r}")
        put(self, "directions", frozen(dirs))
        names = tuple(a for a in columns if a in dirs)
        put(self, "direction_names", names)
        cols = np.array([columns.index(a) for a in names], dtype=np.intp)
        mat = np.array([dirs[a] for a in names]) if names else np.zeros((0, k or 0))
        two = np.array([self.opposites.get(a) not in names for a in names], dtype=bool)
        for a in (cols, mat, two):
            a.flags.writeable = False
        put(self, "direction_columns", cols)
        put(self, "direction_matrix", mat)
        put(self, "two_sided", two)
        tracked = self.metric
        if self.tracking is not None and self.metric is not None:
            t = self.tracking
            tracked = ReadoutMetric(t.whitener, t.neutral_c if t.neutral_c is not None else self.metric.neutral_c,
                                    t.direction_max, mode_sd=self.metric.mode_sd)
        put(self, "tracked_metric", tracked)

    # --- reading ---------------------------------------------------------------------------------------
    def reads_directions(self, readout: str | None = None) -> bool:
        """Whether ``readout`` (default: the table's own) reads the mix of the directions (else one mode each)."""
        return (readout or self.readout) == "directions" and bool(self.directions)

    def metric_for(self, tracked: bool = False) -> ReadoutMetric | None:
        """The read-out's metric for annotated frames, or for tracked ones (where the model has that metric)."""
        return self.tracked_metric if tracked else self.metric

    @property
    def mode_sd(self) -> np.ndarray | None:
        return None if self.metric is None else self.metric.mode_sd

    @property
    def neutral_c(self) -> np.ndarray | None:
        """The read-out's origin: mean c of the neutral training frames (None: none stored)."""
        return None if self.metric is None else self.metric.neutral_c

    # --- the model file ----------------------------------------------------------------------------------
    def to_json(self) -> dict:
        """The table as JSON, every field named (``JSON_KEYS``' order; absent optional parts are left out)."""
        d: dict[str, Any] = {
            "actions": {a: e.to_json() for a, e in self.modes.items()},
            "missing": list(self.missing),
            "frames": dict(self.labelled_frames),
            "separated": {a: dict(m) for a, m in self.separated.items()},
            "columns": list(self.columns),
            "definitions": [a.to_json() for a in self.definitions],
            "region_points": {r: list(p) for r, p in self.region_points.items()},
            "left_out": list(self.left_out),
        }
        m = self.metric
        if m is not None:
            d["directions"] = {a: v.tolist() for a, v in self.directions.items()}
            if m.mode_sd is not None:
                d["mode_sd"] = m.mode_sd.tolist()
            if m.whitener is not None:
                d["whitener"] = m.whitener.tolist()
            if m.neutral_c is not None:
                d["neutral_c"] = m.neutral_c.tolist()
        d["signed"] = self.signed
        if m is not None:
            d["direction_max"] = dict(m.direction_max)
        d["readout"] = self.readout
        if self.lids:
            d["lids"] = {a: e.to_json() for a, e in self.lids.items()}
        t = self.tracking
        if t is not None:
            d["whitener_tracking"] = t.whitener.tolist()
            d["direction_max_tracking"] = dict(t.direction_max)
            d["tracking_frames"] = t.frames
            if t.neutral_c is not None:
                d["neutral_c_tracking"] = t.neutral_c.tolist()
        if self.fit_quality is not None:
            d["fit_quality"] = self.fit_quality.to_json()
        return d

    @classmethod
    def from_json(cls, d: object, n_modes: int | None = None) -> ActionTable:
        """A table written by ``to_json`` (model files of version 2); ValueError if it is not one."""
        d = checked_keys(d, _REQUIRED, set(JSON_KEYS) - set(_REQUIRED), "the action table")
        for group in (_DIRECTIONS, _TRACKING):
            if 0 < len(set(group) & set(d)) < len(group):
                raise ValueError(f"the action table has only some of {list(group)}")
        if "mode_sd" not in d and ("whitener" in d or "neutral_c" in d):
            raise ValueError("the action table has a whitener or neutral_c but no directions")
        defs = tuple(ModelAction.from_json(x) for x in d["definitions"])
        table = cls._from_parts(d, defs, n_modes)
        derived = table.to_json()
        for key in ("missing", "columns", "region_points"):
            if d[key] != derived[key]:
                raise ValueError(f"the action table's {key} {d[key]} do not match its definitions and modes")
        return table

    @classmethod
    def from_v1(cls, d: object, scheme: Scheme, n_modes: int | None = None) -> ActionTable | None:
        """The action table of a version-1 model file (a dict whose keys were added over time), or None (``{}``).

        Absent keys read as the code of their time did: no ``columns``/``definitions``: Table 1's ten on R1-R4;
        no ``whitener``: W = diag(1 / sd); no ``neutral_c``: c is read from 0; no ``signed``: not signed;
        no tracked metric: tracked takes use the neutral one; no ``lids``: blinks from the model alone.
        """
        if d == {}:
            return None
        d = checked_keys(d, ("actions",), set(JSON_KEYS) - {"actions"}, "the action table")
        if d.get("definitions"):
            defs = tuple(ModelAction.from_json(x) for x in d["definitions"])
            if [a.name for a in defs] != list(d.get("columns") or PAPER_ACTIONS):
                raise ValueError(f"action definitions {[a.name for a in defs]} do not match the columns "
                                 f"{d.get('columns')}")
        else:
            columns = tuple(d.get("columns") or PAPER_ACTIONS)
            unknown = [a for a in columns if a not in DEFAULT_SET]
            if unknown:
                raise ValueError(f"columns {unknown} have no stored definitions")
            defs = tuple(ModelAction(a.name, a.region_key, tuple(scheme.regions[str(a.region)]), a.expression,
                                     a.opposite, a.table1) for a in map(DEFAULT_SET.get, columns))
        return cls._from_parts(d, defs, n_modes)

    @classmethod
    def _from_parts(cls, d: dict, defs: tuple[ModelAction, ...], n_modes: int | None) -> ActionTable:
        metric = None
        if d.get("directions") and "mode_sd" not in d:
            raise ValueError("the action table has directions but no mode_sd")
        if "mode_sd" in d:
            metric = ReadoutMetric(d.get("whitener"), d.get("neutral_c"), d.get("direction_max", {}),
                                   mode_sd=read_only_array(d["mode_sd"], 1, "mode_sd", n_modes))
        tracking = None
        if "whitener_tracking" in d:
            tracking = TrackedReadout(read_only_array(d["whitener_tracking"], 2, "whitener_tracking", n_modes),
                                      d["direction_max_tracking"], int(d["tracking_frames"]),
                                      d.get("neutral_c_tracking"))
        return cls(
            definitions=defs,
            modes={a: ModeEntry.from_json(e) for a, e in d["actions"].items()},
            labelled_frames=d.get("frames", {}),
            separated=d.get("separated", {}),
            left_out=tuple(d.get("left_out", ())),
            directions=d.get("directions", {}) if metric is not None else {},
            metric=metric,
            signed=bool(d.get("signed", False)),
            readout=str(d.get("readout", "mode")),
            lids={a: LidReadout.from_json(e) for a, e in d.get("lids", {}).items()},
            tracking=tracking,
            fit_quality=FitQuality.from_json(d["fit_quality"]) if "fit_quality" in d else None,
        )


__all__ = ["JSON_KEYS", "ActionTable", "LidReadout", "ModeEntry", "ModelAction", "ReadoutMetric", "TrackedReadout",
           "whitener_matrix"]
