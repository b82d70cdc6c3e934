"""A deterministic synthetic actor with ground truth, for tests and the demo.

``identity`` (the person), ``geometry`` (landmarks and action motion), ``drawing``
and ``texture`` (what the face looks like), ``render`` (posing and rendering a
frame), ``session`` (a later session's glasses, light and room), ``takes``
(training and performance takes) and ``files`` (writing takes out).
"""

from .files import contact_sheet, keyframe_indices, write_take
from .identity import Identity, synth_identity
from .render import SynthActor, get_actor, render_expression
from .session import SESSIONS, Light, Session
from .takes import PERFORMANCE_FRAMES, TRAINING_FRAMES, SynthTake, make_take

__all__ = ["PERFORMANCE_FRAMES", "SESSIONS", "TRAINING_FRAMES", "Identity", "Light",
           "Session", "SynthActor", "SynthTake", "contact_sheet", "get_actor", "keyframe_indices",
           "make_take", "render_expression", "synth_identity", "write_take"]
