"""Auto-matching shape-key names to actions: FaceMap names and ARKit spellings (§3.3).

stdlib only (vendored into the Blender add-on).
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from ..actions import ACTIONS, DEFAULT_ACTIONS, OPPOSITE_ACTION, user_actions
from ..errors import FaceMapError
from .table import SIGN_MODES, Mapping, MappingEntry, Timing

_SIDE_TOKENS = {"l": "L", "left": "L", "r": "R", "right": "R"}
_TOKEN_RE = re.compile(r"[A-Z]+(?=[A-Z][a-z])|[A-Z]?[a-z]+|[A-Z]+|\d+")

#: Other rigs' names for the same ARKit shapes (Character Creator / Reallusion and friends).
_SYNONYMS = {
    "browraiseinner": "browinnerup",
    "browinnerraise": "browinnerup",
    "browraiseouter": "browouterup",
    "browouterraise": "browouterup",
    "browsdown": "browdown",
    "browdrop": "browdown",
}


def normalize_name(name: str) -> tuple[str, str]:
    """``(base, side)`` of a shape-key or action name, ignoring case, separators and side spelling.

    ``browDown_L``, ``browDownLeft``, ``BrowDownLeft``, ``brow_down.l``,
    ``BROW_DOWN_L`` and ``head:browDown_L`` all give ``("browdown", "L")``;
    ``left_brow_raise`` gives ``("browraise", "L")``; ``browInnerUp`` gives
    ``("browinnerup", "")``.
    """
    s = name.strip()
    if ":" in s:  # Maya / FBX namespaces
        s = s.rsplit(":", 1)[1]
    if "." in s:
        head, tail = s.rsplit(".", 1)
        if tail.lower() not in _SIDE_TOKENS and not tail.isdigit() and head:
            s = tail  # "blendShape1.browDown_L" -> "browDown_L"
    tokens = [t.lower() for t in _TOKEN_RE.findall(s)]
    side = ""
    if len(tokens) > 1 and tokens[-1] in _SIDE_TOKENS:
        side = _SIDE_TOKENS[tokens.pop()]
    elif len(tokens) > 1 and tokens[0] in _SIDE_TOKENS:
        side = _SIDE_TOKENS[tokens.pop(0)]
    base = "".join(tokens)
    if not side:
        for suffix in ("left", "right"):
            if base.endswith(suffix) and len(base) > len(suffix) + 2:
                base, side = base[: -len(suffix)], _SIDE_TOKENS[suffix]
                break
    return _SYNONYMS.get(base, base), side


#: Candidate shape-key groups per action, best first. The first group with at
#: least one name present on the mesh is used, with every name of it present.
#: ARKit "Left"/"_L" is the character's own left, as is FaceMap's (Apple's ARFaceAnchor.h: "the
#: eyeBlinkRight coefficient refers to the face's right eye"), so left_eye_blink -> eyeBlinkLeft.
MATCH_CANDIDATES: dict[str, list[list[str]]] = {
    "surprised_forehead": [["surprised_forehead"], ["browInnerUp", "browOuterUp_L", "browOuterUp_R"]],
    "smile": [["smile"], ["mouthSmile_L", "mouthSmile_R"], ["mouthSmile"]],
    "sad_forehead": [["sad_forehead"], ["browInnerUp"]],
    "frown": [["frown"], ["mouthFrown_L", "mouthFrown_R"], ["mouthFrown"]],
    "annoyed_forehead": [["annoyed_forehead"], ["browDown_L", "browDown_R"], ["browDown"]],
    "nose_wrinkle": [["nose_wrinkle"], ["noseSneer_L", "noseSneer_R"], ["noseSneer"]],
    "left_brow_raise": [["left_brow_raise"], ["browOuterUp_L"]],
    "left_brow_lower": [["left_brow_lower"], ["browDown_L"]],
    "right_brow_raise": [["right_brow_raise"], ["browOuterUp_R"]],
    "right_brow_lower": [["right_brow_lower"], ["browDown_R"]],
    "jaw_open": [["jaw_open"], ["jawOpen"], ["mouthOpen"]],
    "left_eye_blink": [["left_eye_blink"], ["eyeBlink_L"], ["eyeClosed_L"]],
    "right_eye_blink": [["right_eye_blink"], ["eyeBlink_R"], ["eyeClosed_R"]],
}


def _lookup(name: str, index: dict[tuple[str, str], str]) -> list[str]:
    base, side = normalize_name(name)
    if (base, side) in index:
        return [index[(base, side)]]
    if not side:  # a sideless ARKit shape (browInnerUp) split per side on some rigs
        return [index[(base, s)] for s in ("L", "R") if (base, s) in index]
    return []


def _match_groups(action: str, index: dict[tuple[str, str], str]) -> list[str]:
    for group in MATCH_CANDIDATES.get(action, [[action]]):  # a user action matches a key of its own name
        found = [k for n in group for k in _lookup(n, index)]
        if found:
            return list(dict.fromkeys(found))
    return []


def auto_match(shape_keys: Sequence[str], sign_mode: str = "signed", timing: Timing | None = None,
               actions: Sequence[str] | None = None) -> Mapping:
    """Build a mapping by matching shape-key names to actions (FaceMap names or ARKit spellings).

    ``shape_keys`` should not include the reference (Basis) key. Every action's
    positive part drives its own key(s). In ``"signed"`` mode each brow action's
    negative part also drives its opposite's key(s) (``OPPOSITE_ACTION``), so
    both conventions work: trajectories where a shared mode is one signed
    column (the paper's Fig. 7), and FaceMap's, where raise and lowering are
    separate non-negative columns. Use :func:`unmatched_actions` to list actions
    that found no key. ``actions``: those to match (default Table 1's and the extended ones (jaw_open, the blinks), then the session's user
    actions, ``actions.user_actions()``, each matching a shape key of its own name).
    """
    if sign_mode not in SIGN_MODES:
        raise FaceMapError(f"sign mode must be one of {list(SIGN_MODES)}, not {sign_mode!r}")
    index: dict[tuple[str, str], str] = {}
    for k in shape_keys:
        index.setdefault(normalize_name(k), k)
    entries: list[MappingEntry] = []
    for action in (tuple(DEFAULT_ACTIONS) + user_actions()) if actions is None else actions:
        entries += [MappingEntry(action, k) for k in _match_groups(action, index)]
        if sign_mode == "signed" and action in OPPOSITE_ACTION:
            entries += [MappingEntry(action, k, side="negative")
                        for k in _match_groups(OPPOSITE_ACTION[action], index)]
    return Mapping(entries, sign_mode, timing if timing is not None else Timing())


def unmatched_actions(mapping: Mapping) -> list[str]:
    """Actions of Table 1 that drive no shape key in ``mapping``."""
    used = set(mapping.actions())
    return [a for a in ACTIONS if a not in used]
