"""A deterministic synthetic actor with ground truth, for tests and the demo.

``identity`` (the person), ``geometry`` (landmarks and action motion), ``drawing``
and ``texture`` (what the face looks like), ``render`` (posing and rendering a
frame) and ``takes`` (training and performance takes, and writing them out).
"""

from .identity import Identity, synth_identity
from .render import SynthActor, get_actor, render_expression
from .takes import PERFORMANCE_FRAMES, TRAINING_FRAMES, SynthTake, contact_sheet, make_take, write_take

__all__ = ["PERFORMANCE_FRAMES", "TRAINING_FRAMES", "Identity", "SynthActor", "SynthTake",
           "contact_sheet", "get_actor", "make_take", "render_expression", "synth_identity", "write_take"]
