"""FaceMap's actions as data: Table 1's ten, their regions R1-R4 (§3.1), and the extended set.

The default set ships as ``data/actions.json`` (format ``facemap-actions``); a
user's actions file (``facemap build --actions FILE``) adds actions, each with a
name, a region (a named region of the landmark scheme or a list of landmark
indices) and optionally the expression it belongs to. See docs/formats.md.

numpy-free on purpose: the Blender add-on imports this module.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import TypeGuard

from .errors import FaceMapError

FORMAT = "facemap-actions"
VERSION = 1
DEFAULT_FILE = Path(__file__).parent / "data" / "actions.json"

#: A well-formed action name: a lower-case identifier (it becomes a CSV column and a shape-key match).
NAME_PATTERN = re.compile(r"[a-z][a-z0-9_]{0,62}")
#: Names no action may take: the trajectory files' other columns and the labels' "neutral".
RESERVED_NAMES = frozenset({"frame", "time_s", "quality", "lost", "residual", "neutral", "timecode"})
#: Column prefixes kept for per-frame values that are not actions (head pose).
RESERVED_PREFIXES = ("head_",)


@dataclass(frozen=True)
class ActionDef:
    """One action: its name, its region (a scheme region's name or landmark indices), expression, opposite."""

    name: str
    region: str | tuple[int, ...]
    expression: str | None = None
    opposite: str | None = None
    table1: int | None = None  # its number in Table 1, for the paper's ten
    source: str = field(default="", compare=False)  # the actions file that defines it (for error messages)

    @property
    def region_key(self) -> str:
        """The region's name in a model: the scheme region, or ``<action>_points`` for an index list."""
        return self.region if isinstance(self.region, str) else f"{self.name}_points"

    def to_json(self) -> dict:
        d: dict = {"name": self.name, "region": self.region if isinstance(self.region, str) else list(self.region)}
        for k in ("expression", "opposite", "table1"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d


@dataclass(frozen=True)
class ActionSet:
    """An ordered set of actions and where it came from (for error messages)."""

    actions: tuple[ActionDef, ...]
    source: str = ""

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actions)

    def get(self, name: str) -> ActionDef:
        for a in self.actions:
            if a.name == name:
                return a
        raise KeyError(name)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def __len__(self) -> int:
        return len(self.actions)

    def plus(self, other: ActionSet) -> ActionSet:
        """This set followed by ``other``'s actions; a name in both is an error naming ``other``'s file."""
        dup = [a.name for a in other.actions if a.name in self]
        if dup:
            raise FaceMapError(f"action(s) {dup} are already defined (FaceMap's default actions are "
                               f"{list(DEFAULT_ACTIONS)})", other.source or None)
        return ActionSet(self.actions + other.actions, self.source)


def is_well_formed(name: object) -> TypeGuard[str]:
    """A usable action name: a lower-case identifier, not a reserved column name or prefix."""
    return (isinstance(name, str) and NAME_PATTERN.fullmatch(name) is not None and name not in RESERVED_NAMES
            and not name.startswith(RESERVED_PREFIXES))


def parse_actions(d: object, source: str = "", defaults: ActionSet | None = None) -> ActionSet:
    """Validate a ``facemap-actions`` document; errors are one line naming ``source``.

    Regions are checked against a scheme later (``model.regions.resolve_action_regions``).
    ``defaults``: actions an ``opposite`` may also name.
    """
    def fail(msg: str) -> FaceMapError:
        return FaceMapError(f"invalid actions file: {msg}", source or None)

    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise fail(f'not a FaceMap actions file (needs "format": "{FORMAT}")')
    if d.get("version") != VERSION:
        raise fail(f"unsupported actions file version {d.get('version')!r} (this FaceMap reads version {VERSION})")
    entries = d.get("actions")
    if not isinstance(entries, list) or not entries:
        raise fail('"actions" must be a non-empty list')
    out: list[ActionDef] = []
    for i, e in enumerate(entries):
        where = f"action {i + 1}"
        if not isinstance(e, dict):
            raise fail(f"{where} must be an object with a name and a region")
        unknown = sorted(set(e) - {"name", "region", "expression", "opposite", "table1", "comment"})
        if unknown:
            raise fail(f"{where}: unknown key(s) {unknown}")
        name = e.get("name")
        if not is_well_formed(name):
            raise fail(f"{where}: name {name!r} must be a lower-case identifier (a-z, 0-9, _), not a "
                       f"reserved column name")
        where = f"action {name!r}"
        region = e.get("region")
        if isinstance(region, list):
            if len(region) < 3 or not all(isinstance(k, int) and not isinstance(k, bool) for k in region):
                raise fail(f"{where}: a region given as landmark indices needs at least 3 integers")
            if len(set(region)) != len(region):
                raise fail(f"{where}: region lists a landmark twice")
            region = tuple(region)
        elif not (isinstance(region, str) and region):
            raise fail(f"{where}: region must be a region name or a list of landmark indices")
        for key in ("expression", "opposite"):
            if e.get(key) is not None and not (isinstance(e[key], str) and e[key]):
                raise fail(f"{where}: {key} must be a name")
        if any(a.name == name for a in out):
            raise fail(f"{where} is defined twice")
        out.append(ActionDef(name, region, e.get("expression"), e.get("opposite"), e.get("table1"), source))
    names = {a.name for a in out} | set(defaults.names if defaults else ())
    for a in out:
        if a.opposite is not None and a.opposite not in names:
            raise fail(f"action {a.name!r}: its opposite {a.opposite!r} is not an action")
    return ActionSet(tuple(out), source)


def read_actions_file(path: str | Path) -> ActionSet:
    """A user's actions file (JSON), validated; its actions come after the default set's in a model."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FaceMapError("no such actions file", p) from None
    except (OSError, UnicodeDecodeError) as e:
        raise FaceMapError(f"cannot read actions file ({e})", p) from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as e:
        raise FaceMapError(f"invalid JSON in actions file: {e.msg}", p, e.lineno) from None
    out = parse_actions(d, str(p), DEFAULT_SET)
    register_user_actions(out.names)
    return out


def _load_default() -> tuple[ActionSet, tuple[str, ...]]:
    d = json.loads(DEFAULT_FILE.read_text(encoding="utf-8"))
    return parse_actions(d, str(DEFAULT_FILE)), tuple(d["paper_regions"])


#: The default set (``data/actions.json``): Table 1's ten, then the extended actions.
DEFAULT_SET, _PAPER_REGIONS = _load_default()

#: Table 1's actions, in its order (1..10): the columns of a model built from the paper's labels.
PAPER_ACTIONS: tuple[str, ...] = tuple(a.name for a in sorted((a for a in DEFAULT_SET.actions if a.table1),
                                                               key=lambda a: a.table1 or 0))
ACTIONS: tuple[str, ...] = PAPER_ACTIONS
#: The built-in actions beyond Table 1 (built where labelled): jaw and blinks.
EXTENDED_ACTIONS: tuple[str, ...] = tuple(a.name for a in DEFAULT_SET.actions if not a.table1)
#: Every built-in action, Table 1's ten first: the names FaceMap knows without an actions file.
DEFAULT_ACTIONS: tuple[str, ...] = PAPER_ACTIONS + EXTENDED_ACTIONS

#: Region names of §3.1 / Fig. 4 (R1..R4): every action-specific model has their region samples.
REGIONS: tuple[str, ...] = _PAPER_REGIONS
#: Regions of the extended actions (defined by every built-in scheme).
EXTENDED_REGIONS: tuple[str, ...] = tuple(dict.fromkeys(
    str(DEFAULT_SET.get(a).region) for a in EXTENDED_ACTIONS if str(DEFAULT_SET.get(a).region) not in REGIONS))

#: Which region carries each built-in action (§3.1: actions 1,3,5 -> R1; 2,4,6 -> R2; 7,8 -> R3; 9,10 -> R4).
ACTION_REGION: dict[str, str] = {a.name: str(a.region) for a in DEFAULT_SET.actions}


def expressions(action_set: ActionSet) -> dict[str, tuple[str, ...]]:
    """Expression name -> its actions, in the set's order."""
    out: dict[str, list[str]] = {}
    for a in action_set.actions:
        if a.expression:
            out.setdefault(a.expression, []).append(a.name)
    return {k: tuple(v) for k, v in out.items()}


#: Table 1's expressions: each pairs a forehead action with a lower-face action.
EXPRESSIONS: dict[str, tuple[str, ...]] = expressions(DEFAULT_SET)

#: Actions that are each other's opposite on the same brow (may share one mode, opposite signs).
OPPOSITE_ACTION: dict[str, str] = {a.name: a.opposite for a in DEFAULT_SET.actions if a.opposite}


def action_region(name: str) -> str:
    """The named region of a built-in action."""
    return ACTION_REGION[name]


def check_action_names(names: list[str] | tuple[str, ...], source: str = "",
                       known: tuple[str, ...] | list[str] | None = None) -> None:
    """Raise ValueError naming every unknown action in ``names`` (``known``: default, every built-in action)."""
    known = known_actions() if known is None else tuple(known)
    unknown = [n for n in names if n not in known]
    if unknown:
        where = f"{source}: " if source else ""
        raise ValueError(f"{where}unknown action(s) {unknown}; known actions are {list(known)}")


#: User-defined action names met in this session (actions files, models, trajectory files), in order.
_USER_ACTIONS: list[str] = []


def register_user_actions(names: tuple[str, ...] | list[str]) -> None:
    """Make well-formed user action names known for this session (validation of labels, mappings, files)."""
    for n in names:
        if is_well_formed(n) and n not in DEFAULT_ACTIONS and n not in _USER_ACTIONS:
            _USER_ACTIONS.append(n)


def user_actions() -> tuple[str, ...]:
    """The user-defined actions registered so far (``register_user_actions``)."""
    return tuple(_USER_ACTIONS)


def known_actions(extra: tuple[str, ...] | list[str] = ()) -> tuple[str, ...]:
    """The built-in actions, then the session's user actions, then ``extra``."""
    out = list(DEFAULT_ACTIONS) + [a for a in _USER_ACTIONS]
    return tuple(out + [a for a in extra if a not in out])
