"""The mapping table of §3.3: action -> shape key, with gain, offset, clamp, sign mode and timing.

numpy-free and stdlib only (vendored into the Blender add-on). See ``docs/blender.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..actions import known_actions
from ..errors import FaceMapError

FORMAT = "facemap-mapping"
VERSION = 1

SIGN_MODES: tuple[str, ...] = ("positive", "signed")
SIDES: tuple[str, ...] = ("positive", "negative")
NEUTRAL_MODES: tuple[str, ...] = ("none", "frame", "range")
#: What a bake does on lost frames (NaN rows); see ``targets.gaps``.
LOST_POLICIES: tuple[str, ...] = ("auto", "gap", "hold", "neutral")



@dataclass
class MappingEntry:
    """One row of the mapping table: action -> shape key."""

    action: str
    shape_key: str
    gain: float = 1.0
    offset: float = 0.0
    clamp_min: float = 0.0
    clamp_max: float = 1.0
    side: str = "positive"


@dataclass
class Timing:
    """Neutral calibration, start-frame offset and retiming (see the module docstring)."""

    neutral: str = "none"
    neutral_frame: int = 0
    neutral_range: tuple[int, int] = (0, 0)
    start_frame: int = 1
    retime: bool = True
    lost: str = "auto"


@dataclass
class Mapping:
    """A mapping table plus its sign mode and timing options."""

    entries: list[MappingEntry] = field(default_factory=list)
    sign_mode: str = "signed"
    timing: Timing = field(default_factory=Timing)

    def shape_keys(self) -> list[str]:
        """Distinct shape-key names, in table order."""
        return list(dict.fromkeys(e.shape_key for e in self.entries))

    def actions(self) -> list[str]:
        """Distinct actions used, in table order."""
        return list(dict.fromkeys(e.action for e in self.entries))

    def validate(self, source: str | Path | None = None) -> None:
        """Raise :class:`FaceMapError` (naming ``source``) on any invalid field."""
        if self.sign_mode not in SIGN_MODES:
            raise FaceMapError(f"sign_mode must be one of {list(SIGN_MODES)}, not {self.sign_mode!r}", source)
        for i, e in enumerate(self.entries):
            where = f"mapping entry {i + 1}"
            if e.action not in known_actions():  # built in, or a user action met this session (by name)
                raise FaceMapError(f"{where}: unknown action {e.action!r}; known actions are {list(known_actions())}",
                                   source)
            if not isinstance(e.shape_key, str) or not e.shape_key.strip():
                raise FaceMapError(f"{where}: shape_key must be a non-empty string", source)
            if e.side not in SIDES:
                raise FaceMapError(f"{where}: side must be one of {list(SIDES)}, not {e.side!r}", source)
            for name in ("gain", "offset", "clamp_min", "clamp_max"):
                v = getattr(e, name)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise FaceMapError(f"{where}: {name} must be a finite number, not {v!r}", source)
            if e.clamp_min > e.clamp_max:
                raise FaceMapError(f"{where}: clamp_min {e.clamp_min} is above clamp_max {e.clamp_max}", source)
        t = self.timing
        if t.neutral not in NEUTRAL_MODES:
            raise FaceMapError(f"timing.neutral must be one of {list(NEUTRAL_MODES)}, not {t.neutral!r}", source)
        if t.lost not in LOST_POLICIES:
            raise FaceMapError(f"timing.lost must be one of {list(LOST_POLICIES)}, not {t.lost!r}", source)
        if t.neutral == "range" and t.neutral_range[0] > t.neutral_range[1]:
            raise FaceMapError(f"timing.neutral_range {list(t.neutral_range)} is reversed", source)
