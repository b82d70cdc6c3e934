"""Trajectories onto morph-target (shape-key) weights, §3.3 and Eq. 1: the public mapping API.

Eq. 1 as printed, ``E = N + Σ((w_i m_i) − N)``, has a typo; it means ``E = N + Σ w_i (m_i − N)``,
Blender's relative shape keys (``eq1_blend``). This module gathers the mapping table
(``table``), the weights (``weights``), lost frames (``gaps``), auto-matching by name
(``automap``) and presets (``presets``). numpy + stdlib only: the Blender add-on vendors it.
"""

from __future__ import annotations

from .automap import MATCH_CANDIDATES, auto_match, normalize_name, unmatched_actions
from .gaps import LONG_GAP_S, apply_lost_policy, empty_actions, lost_rows
from .presets import load_mapping, mapping_from_json, mapping_to_json, save_mapping
from .table import (
    FORMAT,
    LOST_POLICIES,
    NEUTRAL_MODES,
    SIDES,
    SIGN_MODES,
    VERSION,
    Mapping,
    MappingEntry,
    Timing,
)
from .weights import (
    WeightPlan,
    check_shape_keys,
    compute_weights,
    entry_weights,
    eq1_blend,
    missing_actions,
    neutral_values,
    plan_weights,
    retime,
    signed_input,
    trajectory_times,
    weights_csv,
)

__all__ = [
    "FORMAT", "LONG_GAP_S", "LOST_POLICIES", "MATCH_CANDIDATES", "NEUTRAL_MODES", "SIDES", "SIGN_MODES", "VERSION",
    "Mapping", "MappingEntry", "Timing", "WeightPlan", "apply_lost_policy", "auto_match",
    "check_shape_keys", "compute_weights", "empty_actions", "entry_weights", "eq1_blend", "load_mapping",
    "lost_rows", "mapping_from_json", "mapping_to_json", "missing_actions", "neutral_values", "normalize_name",
    "plan_weights", "retime", "save_mapping", "signed_input", "trajectory_times", "unmatched_actions", "weights_csv",
]
