"""Shape-key weights of one live sample (§3.3, Eq. 1's w_i): a mapping table, or ARKit's 52 blendshapes.

The same arithmetic as a take's bake (``targets.weights.plan_weights``, ``targets.arkit.arkit_curves``),
one sample at a time: each entry's ``clip(gain * x + offset, clamp_min, clamp_max)`` summed per shape
key and clipped to the union of its entries' limits; ARKit columns summed and clipped to [0, 1]. There is
no lost-frame policy here (the live filter holds and eases), and no neutral re-zeroing: the model's
values are already 0 at its rest. A NaN value (an action the model lacks) counts as 0.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..io.livelinkface import ARKIT_SHAPES
from ..targets.arkit import arkit_mapping, match_columns
from ..targets.table import Mapping
from ..targets.weights import signed_input


class SampleWeights:
    """``weights(values) -> {shape key: weight}`` for a mapping and the model's action order."""

    def __init__(self, mapping: Mapping, actions: Sequence[str]):
        mapping.validate()
        self.actions = tuple(actions)
        self.mapping = mapping
        entries = [e for e in mapping.entries if e.action in self.actions
                   and signed_input(np.zeros(1), mapping.sign_mode, e.side) is not None]
        self.shape_keys: list[str] = list(dict.fromkeys(e.shape_key for e in entries))
        self._entries = [(self.actions.index(e.action), self.shape_keys.index(e.shape_key), e) for e in entries]
        lo = {k: min(e.clamp_min for e in entries if e.shape_key == k) for k in self.shape_keys}
        hi = {k: max(e.clamp_max for e in entries if e.shape_key == k) for k in self.shape_keys}
        self._lo = np.array([lo[k] for k in self.shape_keys])
        self._hi = np.array([hi[k] for k in self.shape_keys])

    def array(self, values: np.ndarray) -> np.ndarray:
        """The weights in ``shape_keys`` order, (K,)."""
        v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0)
        w = np.zeros(len(self.shape_keys))
        for a, k, e in self._entries:
            x = signed_input(v[a : a + 1], self.mapping.sign_mode, e.side)
            assert x is not None
            w[k] += float(np.clip(e.gain * x[0] + e.offset, e.clamp_min, e.clamp_max))
        return np.clip(w, self._lo, self._hi)

    def __call__(self, values: np.ndarray) -> dict[str, float]:
        return dict(zip(self.shape_keys, self.array(values).tolist()))


class ArkitWeights:
    """ARKit's 52 blendshape weights of a sample, in the Live Link Face CSV's column order (``ARKIT_SHAPES``).

    ``mapping`` (default ``targets.arkit.arkit_mapping``, name matching) must name ARKit shapes.
    """

    def __init__(self, actions: Sequence[str], mapping: Mapping | None = None, sign_mode: str = "signed"):
        m = arkit_mapping(sign_mode) if mapping is None else mapping
        self._keys = SampleWeights(m, actions)
        cols = match_columns(self._keys.shape_keys, ARKIT_SHAPES)
        unknown = [k for k in self._keys.shape_keys if k not in cols]
        if unknown:
            from ..errors import FaceMapError

            raise FaceMapError(f"shape key(s) {unknown} of the mapping are not ARKit blendshapes")
        self._column = np.array([ARKIT_SHAPES.index(cols[k]) for k in self._keys.shape_keys], dtype=np.int64)
        self.mapped = [c for c in ARKIT_SHAPES if c in set(cols.values())]

    def array(self, values: np.ndarray) -> np.ndarray:
        """(52,) in ``ARKIT_SHAPES`` order; unmapped shapes 0."""
        out = np.zeros(len(ARKIT_SHAPES))
        np.add.at(out, self._column, self._keys.array(values))
        return np.clip(out, 0.0, 1.0)

    def __call__(self, values: np.ndarray) -> dict[str, float]:
        return dict(zip(ARKIT_SHAPES, self.array(values).tolist()))


__all__ = ["SampleWeights", "ArkitWeights"]
