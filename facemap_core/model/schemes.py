"""Landmark schemes and the face regions R1-R4 of §3.1 (Fig. 4), as data.

A scheme is a JSON file (see ``data/schemes/*.json`` and the README): it names
its points, says which belong to each region (points may belong to several
regions: the shared grey areas of Fig. 4), and, for a markup with no forehead
points such as iBUG 68, how to derive forehead points so that the
shape-free texture covers region R1. Its ``roles`` name the points the label
proposals measure (the mouth corners, the lids, ...: ``ROLES``), so that no
point number is written in the code that measures them.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..actions import REGIONS
from ..errors import FaceMapError

SCHEME_DIR = Path(__file__).parent.parent / "data" / "schemes"
BUILTIN_SCHEMES = ("facemap77", "ibug68")

#: The landmark roles a scheme may name (``"roles"`` in its JSON), each ``(what it is, kind)``: kind ``points`` is
#: a list of stored point indices, ``pair`` two of them in the order said, ``pairs`` a list of such pairs.
#: "Left" and "right" are the subject's own. ``annotate.measures`` measures expressions on them.
ROLES: dict[str, tuple[str, str]] = {
    "rigid": ("points expressions hardly move (the eye corners, the nose bridge): frames are aligned on them",
              "points"),
    "right_brow": ("the right brow", "points"),
    "left_brow": ("the left brow", "points"),
    "inner_brow": ("the inner halves' ends of both brows", "points"),
    "outer_brow": ("the outer ends of both brows", "points"),
    "brow_inner_ends": ("the innermost point of each brow, right then left", "pair"),
    "right_eye_corners": ("the right eye's corners, outer then inner", "pair"),
    "left_eye_corners": ("the left eye's corners, outer then inner", "pair"),
    "right_lids": ("the right eye's upper and lower lid points facing each other, (upper, lower) each", "pairs"),
    "left_lids": ("the left eye's upper and lower lid points facing each other, (upper, lower) each", "pairs"),
    "nose_bottom": ("the bottom of the nose, between the nostrils", "points"),
    "nostril_wings": ("the nostrils' outer wings", "points"),
    "mouth_corners": ("the mouth corners, right then left", "pair"),
    "mouth_centre": ("points on the mouth's vertical centre line (the lips' middles)", "points"),
    "upper_lip_top": ("the top edge of the upper lip, near its middle", "points"),
    "lower_lip": ("the lower lip's middle (its outer and inner edge)", "points"),
    "inner_lip_middle": ("the inner lips' middle points, upper then lower", "pair"),
    "inner_lips": ("upper and lower inner-lip points facing each other, (upper, lower) each", "pairs"),
}


@dataclass
class Scheme:
    name: str
    n_points: int  # points as stored in a landmarks file
    point_names: list[str]
    regions: dict[str, list[int]]  # indices into the *extended* points
    inter_ocular: tuple[int, int]
    groups: dict[str, list[int]] = field(default_factory=dict)
    derived: dict | None = None
    description: str = ""
    roles: dict[str, list] = field(default_factory=dict)  # ROLES: name -> indices or pairs of stored points

    @property
    def n_model_points(self) -> int:
        """Points after derivation (what the model is built on)."""
        return self.n_points + (len(self.derived["bases"]) if self.derived else 0)

    def to_json(self) -> dict:
        d = {"format": "facemap-scheme", "version": 1, "name": self.name, "n_points": self.n_points,
             "point_names": self.point_names, "regions": self.regions, "inter_ocular": list(self.inter_ocular),
             "groups": self.groups, "description": self.description}
        if self.derived:
            d["derived_points"] = self.derived
        if self.roles:
            d["roles"] = self.roles
        return d

    def role(self, name: str) -> tuple:
        """The stored points of a landmark role (``ROLES``): a tuple of indices, or of (a, b) pairs for a
        ``pairs`` role; a FaceMapError if the scheme does not name it."""
        if name not in self.roles:
            raise FaceMapError(f"landmark scheme {self.name!r} names no {name!r} landmark role ({ROLES[name][0]}): "
                               "add it to the scheme's \"roles\"")
        v = self.roles[name]
        return tuple(tuple(int(i) for i in x) for x in v) if ROLES[name][1] == "pairs" else tuple(int(i) for i in v)

    def extend(self, points: np.ndarray) -> np.ndarray:
        """Append derived points. ``points`` is (n_points, 2) or (F, n_points, 2)."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.shape[-2] != self.n_points:
            raise ValueError(f"scheme {self.name} expects {self.n_points} points, got {pts.shape[-2]}")
        if not self.derived:
            return pts
        single = pts.ndim == 2
        p = pts[None] if single else pts
        d = self.derived
        right = p[:, d["right_eye"]].mean(axis=1)
        left = p[:, d["left_eye"]].mean(axis=1)
        centre = 0.5 * (right + left)
        across = left - right
        iod = np.linalg.norm(p[:, self.inter_ocular[1]] - p[:, self.inter_ocular[0]], axis=1)
        ex = across / np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-9)
        up = np.stack([ex[:, 1], -ex[:, 0]], axis=1)  # image y grows downwards: rotate -90 degrees
        new = []
        for bases, h in zip(d["bases"], d["heights"]):
            base = p[:, bases].mean(axis=1)
            x_along = np.sum((base - centre) * ex, axis=1, keepdims=True)
            new.append(centre + x_along * ex + (h * iod)[:, None] * up)
        out = np.concatenate([p, np.stack(new, axis=1)], axis=1)
        return out[0] if single else out

    def region_points(self, region: str) -> list[int]:
        return self.regions[region]


def _validate(d: dict, source: str) -> Scheme:
    def fail(msg: str) -> FaceMapError:
        return FaceMapError(f"invalid landmark scheme: {msg}", source)

    if not isinstance(d, dict) or d.get("format") != "facemap-scheme":
        raise fail("not a facemap-scheme JSON file (missing \"format\": \"facemap-scheme\")")
    if d.get("version") != 1:
        raise fail(f"unsupported scheme version {d.get('version')!r} (this FaceMap reads version 1)")
    for key in ("name", "n_points", "regions", "inter_ocular"):
        if key not in d:
            raise fail(f"missing key {key!r}")
    n = int(d["n_points"])
    derived = d.get("derived_points")
    n_model = n + (len(derived["bases"]) if derived else 0)
    names = d.get("point_names") or [f"p{i}" for i in range(n)]
    if len(names) != n:
        raise fail(f"point_names has {len(names)} names but n_points is {n}")
    missing = [r for r in REGIONS if r not in d["regions"]]
    if missing:
        raise fail(f"regions {missing} are not defined (every scheme needs {list(REGIONS)})")
    for r, idx in d["regions"].items():
        bad = [i for i in idx if not (0 <= int(i) < n_model)]
        if bad:
            raise fail(f"region {r!r} names points {bad} outside 0..{n_model - 1}")
        if len(idx) < 3:
            raise fail(f"region {r!r} needs at least 3 points")
    if derived:
        if derived.get("method") != "above_eye_line":
            raise fail(f"unknown derived_points method {derived.get('method')!r}")
        if len(derived["bases"]) != len(derived["heights"]):
            raise fail("derived_points: bases and heights differ in length")
    io = d["inter_ocular"]
    if len(io) != 2 or not all(0 <= int(i) < n for i in io):
        raise fail("inter_ocular must name two stored points")
    roles = d.get("roles", {})
    if not isinstance(roles, dict):
        raise fail("roles must map role names to point indices")
    for name, v in roles.items():
        problem = _role_problem(name, v, n)
        if problem:
            raise fail(f"role {name!r}: {problem}")
    return Scheme(name=str(d["name"]), n_points=n, point_names=list(names),
                  regions={k: [int(i) for i in v] for k, v in d["regions"].items()},
                  inter_ocular=(int(io[0]), int(io[1])), groups=d.get("groups", {}), derived=derived,
                  description=d.get("description", ""), roles={k: roles[k] for k in ROLES if k in roles})


def _role_problem(name: str, value: object, n_points: int) -> str:
    """What is wrong with a role's value (``ROLES``), or ''."""
    if name not in ROLES:
        return f"not a landmark role (roles: {', '.join(ROLES)})"
    kind = ROLES[name][1]

    def index(i: object) -> bool:
        return isinstance(i, int) and not isinstance(i, bool) and 0 <= i < n_points

    if not isinstance(value, list) or not value:
        return "give a list of point indices" if kind != "pairs" else "give a list of [upper, lower] index pairs"
    if kind == "pairs":
        if not all(isinstance(x, list) and len(x) == 2 and all(index(i) for i in x) for x in value):
            return f"give a list of [upper, lower] pairs of stored points 0..{n_points - 1}"
    elif not all(index(i) for i in value) or (kind == "pair" and len(value) != 2):
        return f"give {'two' if kind == 'pair' else 'a list of'} stored point indices 0..{n_points - 1}"
    return ""


def load_scheme(name_or_path: str | Path) -> Scheme:
    """A built-in scheme by name (``facemap77``, ``ibug68``) or a scheme JSON file."""
    s = str(name_or_path)
    path = SCHEME_DIR / f"{s}.json" if s in BUILTIN_SCHEMES else Path(s)
    if not path.exists():
        raise FaceMapError(f"no such landmark scheme (built-in schemes: {', '.join(BUILTIN_SCHEMES)})", s)
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise FaceMapError(f"cannot read scheme JSON: {e}", path) from None
    return _validate(d, str(path))


def scheme_from_json(d: dict) -> Scheme:
    return _validate(d, "<model file>")


def scheme_for_points(n_points: int) -> Scheme:
    """The built-in scheme with this many stored points."""
    for name in BUILTIN_SCHEMES:
        s = load_scheme(name)
        if s.n_points == n_points:
            return s
    raise FaceMapError(f"no built-in scheme has {n_points} points; pass --scheme FILE")


def inter_ocular_distance(points: np.ndarray, scheme: Scheme) -> np.ndarray:
    """Distance between the scheme's outer eye corners; (F,) for (F, n, 2) input."""
    p = np.asarray(points)
    a, b = scheme.inter_ocular
    return np.linalg.norm(p[..., b, :] - p[..., a, :], axis=-1)
