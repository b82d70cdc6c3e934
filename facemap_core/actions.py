"""The 10 facial actions of Table 1 and the four face regions of §3.1.

numpy-free on purpose: the Blender add-on imports this module.
"""

from __future__ import annotations

#: Table 1's actions, in its order (1..10). These are the trajectory CSV columns.
ACTIONS: tuple[str, ...] = (
    "surprised_forehead",  # 1
    "smile",  # 2
    "sad_forehead",  # 3
    "frown",  # 4
    "annoyed_forehead",  # 5
    "nose_wrinkle",  # 6
    "left_brow_raise",  # 7
    "left_brow_lower",  # 8
    "right_brow_raise",  # 9
    "right_brow_lower",  # 10
)

#: Region names of §3.1 / Fig. 4.
REGIONS: tuple[str, ...] = ("forehead", "lower_face", "left_brow", "right_brow")  # R1..R4

#: Which region carries each action (§3.1: actions 1,3,5 -> R1; 2,4,6 -> R2; 7,8 -> R3; 9,10 -> R4).
ACTION_REGION: dict[str, str] = {
    "surprised_forehead": "forehead",
    "smile": "lower_face",
    "sad_forehead": "forehead",
    "frown": "lower_face",
    "annoyed_forehead": "forehead",
    "nose_wrinkle": "lower_face",
    "left_brow_raise": "left_brow",
    "left_brow_lower": "left_brow",
    "right_brow_raise": "right_brow",
    "right_brow_lower": "right_brow",
}

#: Table 1's expressions: each pairs a forehead action with a lower-face action.
EXPRESSIONS: dict[str, tuple[str, str]] = {
    "happiness": ("surprised_forehead", "smile"),
    "sadness": ("sad_forehead", "frown"),
    "disgust": ("annoyed_forehead", "nose_wrinkle"),
}

#: Actions that are each other's opposite on the same brow (may share one mode, opposite signs).
OPPOSITE_ACTION: dict[str, str] = {
    "left_brow_raise": "left_brow_lower",
    "left_brow_lower": "left_brow_raise",
    "right_brow_raise": "right_brow_lower",
    "right_brow_lower": "right_brow_raise",
}


def check_action_names(names: list[str] | tuple[str, ...], source: str = "") -> None:
    """Raise ValueError naming every unknown action in ``names``."""
    unknown = [n for n in names if n not in ACTIONS]
    if unknown:
        where = f"{source}: " if source else ""
        raise ValueError(f"{where}unknown action(s) {unknown}; known actions are {list(ACTIONS)}")
