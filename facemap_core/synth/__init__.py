"""A deterministic synthetic actor with ground truth, for tests and the demo.

``identity`` (the person), ``geometry`` (landmarks and action motion), ``drawing``
and ``texture`` (what the face looks like), ``render`` (posing and rendering a
frame), ``session`` (a later session's glasses, light and room), ``takes``
(training and performance takes), ``protocol_take`` (a take following a timed
prompt list) and ``files`` (writing takes out).
"""

from .files import contact_sheet, keyframe_indices, write_take
from .identity import Identity, synth_identity
from .protocol_take import ProtocolTruth, ProtocolWindow, make_protocol_take
from .render import SynthActor, get_actor, render_expression
from .session import SESSIONS, Light, Session
from .takes import PERFORMANCE_FRAMES, TRAINING_FRAMES, SynthTake, make_take

__all__ = ["PERFORMANCE_FRAMES", "SESSIONS", "TRAINING_FRAMES", "Identity", "Light", "ProtocolTruth",
           "ProtocolWindow", "Session", "SynthActor", "SynthTake", "contact_sheet", "get_actor", "keyframe_indices",
           "make_protocol_take", "make_take", "render_expression", "synth_identity", "write_take"]
