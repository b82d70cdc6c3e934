"""The default recording protocol (§2's expressions, then single actions) and each prompt's words.

A protocol opens with a neutral lead-in, then prompts each expression or action ``repetitions`` times, a
neutral rest after each. The default prompts Table 1's three expressions (happiness, sadness, disgust: §2's
training videos), its four one-brow actions, then the extended jaw and both eyes closed. The file format is
``io/protocol.py``'s; docs/recording.md says how to record with it.
"""

from __future__ import annotations

from collections.abc import Sequence

from ..actions import DEFAULT_SET, ActionSet, expressions
from ..errors import FaceMapError
from ..io.protocol import Protocol, Segment

#: Prompts that label several actions without being an expression of the actions file.
COMBINATIONS: dict[str, tuple[str, ...]] = {"eyes_closed": ("left_eye_blink", "right_eye_blink")}

#: The default protocol's prompts, in order: Table 1's expressions, its one-brow actions, the extended set.
DEFAULT_PROMPTS: tuple[str, ...] = ("happiness", "sadness", "disgust", "left_brow_raise", "left_brow_lower",
                                    "right_brow_raise", "right_brow_lower", "jaw_open", "eyes_closed")
DEFAULT_HOLD_S = 3.0
DEFAULT_REST_S = 2.5
DEFAULT_LEAD_IN_S = 3.0
DEFAULT_REPETITIONS = 2

#: What the person is asked to do: a short title and one instruction (left and right are the person's own).
PROMPT_WORDS: dict[str, tuple[str, str]] = {
    "neutral": ("Neutral", "Relax your face"),
    "happiness": ("Happiness", "Smile broadly, with raised brows"),
    "sadness": ("Sadness", "Raise the inner ends of your brows, pull the mouth corners down"),
    "disgust": ("Disgust", "Lower your brows and wrinkle your nose"),
    "surprised_forehead": ("Brows up", "Raise both brows, mouth relaxed"),
    "smile": ("Smile", "Smile broadly, brows relaxed"),
    "sad_forehead": ("Worried brows", "Raise the inner ends of your brows, mouth relaxed"),
    "frown": ("Mouth corners down", "Pull the mouth corners down, brows relaxed"),
    "annoyed_forehead": ("Brows down", "Lower and knit your brows, mouth relaxed"),
    "nose_wrinkle": ("Nose wrinkle", "Wrinkle your nose and lift your upper lip"),
    "left_brow_raise": ("Left brow up", "Raise your LEFT brow only"),
    "left_brow_lower": ("Left brow down", "Lower your LEFT brow only"),
    "right_brow_raise": ("Right brow up", "Raise your RIGHT brow only"),
    "right_brow_lower": ("Right brow down", "Lower your RIGHT brow only"),
    "jaw_open": ("Jaw open", "Drop your jaw: mouth wide open"),
    "left_eye_blink": ("Left eye closed", "Close your LEFT eye only"),
    "right_eye_blink": ("Right eye closed", "Close your RIGHT eye only"),
    "eyes_closed": ("Eyes closed", "Close both eyes, count slowly to three, open"),
}


def prompt_title(prompt: str) -> str:
    """The prompt's short title ("Happiness", "Left brow up"; a user's action: its name in words)."""
    return PROMPT_WORDS.get(prompt, (prompt.replace("_", " ").capitalize(), ""))[0]


def prompt_text(prompt: str, kind: str) -> str:
    """The default instruction for a prompt."""
    if prompt in PROMPT_WORDS:
        return PROMPT_WORDS[prompt][1]
    words = prompt.replace("_", " ")
    return f"Make the expression: {words}" if kind == "expression" else f"Perform: {words}"


def resolve_prompt(name: str, action_set: ActionSet = DEFAULT_SET) -> tuple[str, tuple[str, ...]]:
    """(kind, actions) of a prompt name: an action, an expression of ``action_set``, or a combination."""
    exprs = expressions(action_set)
    if name in action_set:
        return "action", (name,)
    if name in exprs:
        return "expression", exprs[name]
    if name in COMBINATIONS:
        return "expression", COMBINATIONS[name]
    raise FaceMapError(f"unknown prompt {name!r}; prompts are actions ({', '.join(action_set.names)}), "
                       f"expressions ({', '.join(exprs)}) or {', '.join(COMBINATIONS)}")


def default_protocol(prompts: Sequence[str] | None = None, *, user_actions: ActionSet | None = None,
                     hold_s: float = DEFAULT_HOLD_S, rest_s: float = DEFAULT_REST_S,
                     lead_in_s: float = DEFAULT_LEAD_IN_S, repetitions: int = DEFAULT_REPETITIONS,
                     name: str = "default") -> Protocol:
    """A protocol prompting each of ``prompts`` ``repetitions`` times (take 1, 2, ...), a neutral rest after each.

    ``user_actions``: a user's actions file (``actions.read_actions_file``); its actions and expressions may be
    prompted and those prompted are stored in the protocol.
    """
    for what, v in (("hold", hold_s), ("rest", rest_s)):
        if not v > 0:
            raise FaceMapError(f"the {what} must be more than 0 seconds, got {v:g}")
    if not lead_in_s >= 0:
        raise FaceMapError(f"the lead-in must be 0 seconds or more, got {lead_in_s:g}")
    if repetitions < 1:
        raise FaceMapError(f"repetitions must be at least 1, got {repetitions}")
    user = user_actions if user_actions is not None else ActionSet(())
    full = DEFAULT_SET.plus(user) if len(user) else DEFAULT_SET
    names = list(DEFAULT_PROMPTS if prompts is None else prompts)
    if not names:
        raise FaceMapError("a protocol needs at least one prompt")
    if len(set(names)) != len(names):
        raise FaceMapError(f"prompt(s) named twice: {sorted({n for n in names if names.count(n) > 1})}")
    segments: list[Segment] = []
    t = 0.0

    def add(duration: float, prompt: str, kind: str, actions: tuple[str, ...], text: str,
            take: int | None = None) -> None:
        nonlocal t
        segments.append(Segment(round(t, 6), round(t + duration, 6), prompt, kind, actions, text, take))
        t += duration

    if lead_in_s > 0:
        add(lead_in_s, "neutral", "neutral", (), "Relax your face and look into the camera")
    used: set[str] = set()
    for p in names:
        kind, actions = resolve_prompt(p, full)
        used.update(actions)
        for take in range(1, repetitions + 1):
            add(hold_s, p, kind, actions, prompt_text(p, kind), take)
            add(rest_s, "neutral", "neutral", (), "A neutral face, eyes on the camera")
    prompted = ActionSet(tuple(a for a in user.actions if a.name in used))
    return Protocol(tuple(segments), name, float(lead_in_s), prompted)
