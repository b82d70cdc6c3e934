"""The bpy adapter: write per-frame shape-key weights as one Action per take.

All the mathematics (mapping, sign modes, calibration, retiming) happens in
``facemap_core.targets.mapping``; this module only moves arrays into Blender:

* The Action lives on the mesh's **Key** datablock (``mesh.shape_keys``), with
  one F-curve per shape key, data path ``key_blocks["NAME"].value``.
* It is written through the slotted-action API (Blender 4.4+: a slot of type
  ``KEY``, a layer, a keyframe strip and its channelbag; Blender 4.2/4.3 fall
  back to ``Action.fcurves``), with ``keyframe_points.add`` + ``foreach_set``,
  LINEAR interpolation, then ``fcurve.update()``.
* Existing animation is never overwritten. An action already assigned to the
  Key is kept with a fake user: a previous FaceMap bake is simply unassigned,
  any other action is also stashed on a muted NLA track ("[Action Stash]", as
  Blender's own Stash does). If the new action's name is taken, the old action
  is renamed ``<name>.prev``. The result's ``message`` says which happened.
* :func:`clear_bake` removes a FaceMap shape-key bake and restores what was there before
  (:func:`.head_bake.clear_take` clears the head rotation too).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np

from ._core import FaceMapError
from ._core import mapping as core_mapping

STASH_TRACK = "[Action Stash]"
ACTION_PREFIX = "FaceMap_"
_LINEAR = 1  # index of 'LINEAR' in Keyframe.interpolation's enum
_SLIDER_LIMIT = 10.0  # Blender's hard range for slider_min / slider_max

ProgressFn = Callable[[int, int], None]


@dataclass
class BakeResult:
    action_name: str
    object_name: str
    shape_keys: list[str]
    n_frames: int
    frame_range: tuple[float, float]
    previous: str = ""  # what happened to previous animation ("" if there was none)
    notes: list[str] = field(default_factory=list)
    mapping: core_mapping.Mapping | None = None  # what ``takes.bake_take`` baked (None: a Live Link Face take)

    @property
    def message(self) -> str:
        s = (f"Baked {len(self.shape_keys)} shape key(s) x {self.n_frames} frames "
             f"({self.frame_range[0]:g}-{self.frame_range[1]:g}) onto '{self.object_name}' as action "
             f"'{self.action_name}'.")
        if self.previous:
            s += " " + self.previous
        for n in self.notes:
            s += " " + n
        return s


# --------------------------------------------------------------------------- validation


def shape_key_datablock(obj: object) -> bpy.types.Key:
    """The object's Key datablock, or a FaceMapError saying why there is none."""
    if obj is None:
        raise FaceMapError("no object: select a mesh with shape keys")
    if not isinstance(obj, bpy.types.Object):
        raise FaceMapError(f"{obj!r} is not a Blender object")
    if obj.type != "MESH":
        raise FaceMapError(f"object '{obj.name}' is not a mesh (its type is {obj.type}); FaceMap needs a mesh "
                           "with shape keys")
    key = obj.data.shape_keys
    if key is None or len(key.key_blocks) < 2:
        raise FaceMapError(f"mesh object '{obj.name}' has no shape keys (it needs a Basis and at least one "
                           "morph target)")
    if not key.use_relative:
        raise FaceMapError(f"the shape keys of '{obj.name}' are absolute (Relative is off); Eq. 1 needs relative "
                           "shape keys")
    return key


def shape_key_names(obj: bpy.types.Object) -> list[str]:
    """Names of the morph targets (every key block except the reference key)."""
    key = shape_key_datablock(obj)
    ref = key.reference_key
    return [kb.name for kb in key.key_blocks if kb != ref]


def check_weights(obj: bpy.types.Object, frames: np.ndarray, weights: dict[str, np.ndarray]) -> bpy.types.Key:
    """Everything :func:`bake_weights` needs, checked before anything is changed."""
    key = shape_key_datablock(obj)
    names = shape_key_names(obj)
    missing = [k for k in weights if k not in names]
    if missing:
        raise FaceMapError(f"shape key(s) {missing} are not on mesh '{obj.name}' (it has {names})")
    if not weights:
        raise FaceMapError("nothing to bake: no shape-key weights")
    frames = np.asarray(frames, dtype=np.float64)
    if frames.ndim != 1 or len(frames) == 0 or not np.all(np.isfinite(frames)):
        raise FaceMapError("frames must be a non-empty, finite 1-D array")
    if len(frames) > 1 and np.any(np.diff(frames) <= 0):
        raise FaceMapError("frames must increase")
    for k, w in weights.items():
        w = np.asarray(w)
        if w.shape != frames.shape:
            raise FaceMapError(f"weights for '{k}' have {w.shape[0] if w.ndim else 0} values for {len(frames)} frames")
        if not np.all(np.isfinite(w)):
            raise FaceMapError(f"weights for '{k}' contain NaN or infinity")
        if w.min() < -_SLIDER_LIMIT or w.max() > _SLIDER_LIMIT:
            raise FaceMapError(f"weights for '{k}' leave Blender's shape-key range [-10, 10] "
                               f"({w.min():.3g}..{w.max():.3g}); lower the gain")
    return key


# --------------------------------------------------------------------------- writing F-curves


def _new_action(key: bpy.types.ID, name: str, id_type: str = "KEY") -> tuple[bpy.types.Action, Any]:
    """A new action assigned to ``key`` (a Key, or an Object with ``id_type="OBJECT"``); returns (action,
    F-curve collection)."""
    act = bpy.data.actions.new(name)
    ad = key.animation_data or key.animation_data_create()
    if hasattr(act, "slots"):  # Blender 4.4+: slotted actions
        from bpy_extras import anim_utils

        slot = act.slots.new(id_type=id_type, name=key.name)
        ad.action = act
        ad.action_slot = slot
        bag = anim_utils.action_ensure_channelbag_for_slot(act, slot)
        return act, bag.fcurves
    ad.action = act  # Blender 4.2/4.3: legacy action
    return act, act.fcurves


def write_fcurves(fcurves: Any, frames: np.ndarray, weights: dict[str, np.ndarray],
                  progress: ProgressFn | None = None) -> None:
    """One LINEAR F-curve per shape key, written in bulk."""
    n = len(frames)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = frames
    interp = np.full(n, _LINEAR, dtype=np.int32)
    for i, (name, w) in enumerate(weights.items()):
        fc = fcurves.new(f'key_blocks["{bpy.utils.escape_identifier(name)}"].value', index=0)
        co[1::2] = w
        fc.keyframe_points.add(n)
        fc.keyframe_points.foreach_set("co", co)
        fc.keyframe_points.foreach_set("interpolation", interp)
        fc.update()
        if progress is not None:
            progress(i + 1, len(weights))


def _unique_action_name(base: str) -> str:
    if base not in bpy.data.actions:
        return base
    i = 1
    while f"{base}.prev{'' if i == 1 else i}" in bpy.data.actions:
        i += 1
    return f"{base}.prev{'' if i == 1 else i}"


def _stash(key: bpy.types.Key, act: bpy.types.Action) -> str:
    """Put ``act`` on a muted NLA track, like Blender's Stash; returns the track name."""
    ad = key.animation_data
    slot = getattr(ad, "action_slot", None)
    track = ad.nla_tracks.new()
    track.name = STASH_TRACK
    start = int(math.floor(act.frame_range[0]))
    strip = track.strips.new(act.name, start, act)
    if slot is not None and hasattr(strip, "action_slot"):
        try:
            strip.action_slot = slot
        except (TypeError, RuntimeError, AttributeError):
            pass
    track.mute = True
    track.lock = False
    return track.name


def bake_weights(obj: bpy.types.Object, frames: np.ndarray, weights: dict[str, np.ndarray], take_name: str,
                 source: str = "", scene: bpy.types.Scene | None = None, set_frame_range: bool = True,
                 progress: ProgressFn | None = None) -> BakeResult:
    """Bake ``weights`` (shape key -> per-frame values at ``frames``) onto ``obj`` as a new Action.

    Raises :class:`FaceMapError` before changing anything if the input is bad.
    """
    key = check_weights(obj, frames, weights)
    frames = np.asarray(frames, dtype=np.float64)
    weights = {k: np.asarray(v, dtype=np.float64) for k, v in weights.items()}
    name = ACTION_PREFIX + (take_name or "take")
    ad = key.animation_data
    old = ad.action if ad is not None else None
    notes: list[str] = []
    said: list[str] = []

    # Keep what was there: rename on a name clash, stash foreign actions, fake-user everything.
    renamed_from = ""
    clash = bpy.data.actions.get(name)
    if clash is not None:
        renamed_from = clash.name
        clash.name = _unique_action_name(name)
        clash.use_fake_user = True
        if clash != old:
            said.append(f"An older action named '{renamed_from}' was renamed to '{clash.name}' (kept, fake user).")
    prev_fake = bool(old.use_fake_user) if old is not None else False
    stashed = ""
    if old is not None:
        old.use_fake_user = True
        rn = f" (renamed from '{renamed_from}')" if clash == old else ""
        if old.get("facemap_take") is not None:
            said.append(f"The previous FaceMap bake is kept as '{old.name}'{rn}, unassigned, with a fake user; "
                        "Clear restores it.")
        else:
            stashed = _stash(key, old)
            said.append(f"The previous action '{old.name}'{rn} was stashed on the muted NLA track "
                        f"'{stashed}' and kept with a fake user; Clear restores it.")
    previous = " ".join(said)

    # Remember the key values and slider ranges so that Clear can restore them; then widen each slider range
    # to its weights (to hundredths). check_weights keeps them in Blender's [-10, 10], so no key is clipped.
    saved = {kb.name: [kb.value, kb.slider_min, kb.slider_max] for kb in key.key_blocks if kb.name in weights}
    for k, w in weights.items():
        kb = key.key_blocks[k]
        lo, hi = float(w.min()), float(w.max())
        if lo < kb.slider_min:
            kb.slider_min = max(-_SLIDER_LIMIT, math.floor(lo * 100) / 100)
        if hi > kb.slider_max:
            kb.slider_max = min(_SLIDER_LIMIT, math.ceil(hi * 100) / 100)

    act, fcurves = _new_action(key, name)
    act["facemap_take"] = take_name or "take"
    act["facemap_source"] = source
    act["facemap_saved_keys"] = json.dumps(saved)
    act["facemap_prev_action"] = old.name if old is not None else ""
    act["facemap_prev_name"] = renamed_from if (old is not None and clash == old) else ""
    act["facemap_prev_fake_user"] = prev_fake
    act["facemap_prev_stash"] = stashed
    write_fcurves(fcurves, frames, weights, progress)

    drivers = [k for k in weights if key.animation_data.drivers.find(
        f'key_blocks["{bpy.utils.escape_identifier(k)}"].value') is not None]
    if drivers:
        notes.append(f"Note: {drivers} have drivers, which override the baked animation.")
    if scene is None:
        scene = bpy.context.scene
    f0, f1 = float(frames[0]), float(frames[-1])
    if set_frame_range and scene is not None:
        scene.frame_start = int(math.floor(f0))
        scene.frame_end = max(int(math.ceil(f1)), scene.frame_start)
    return BakeResult(act.name, obj.name, list(weights), len(frames), (f0, f1), previous, notes)


# --------------------------------------------------------------------------- reading back, clearing


def facemap_action(obj: bpy.types.Object) -> bpy.types.Action | None:
    """The FaceMap bake assigned to the object's shape keys, if any."""
    key = obj.data.shape_keys if obj is not None and obj.type == "MESH" else None
    ad = key.animation_data if key is not None else None
    act = ad.action if ad is not None else None
    return act if act is not None and act.get("facemap_take") is not None else None


def _action_fcurves(key: bpy.types.Key) -> list:
    ad = key.animation_data
    act = ad.action
    if hasattr(act, "slots"):
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(act, ad.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(act.fcurves)


def read_baked_weights(obj: bpy.types.Object) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The keyframes of the assigned action: (frames, shape key -> values), read in bulk."""
    key = shape_key_datablock(obj)
    if key.animation_data is None or key.animation_data.action is None:
        raise FaceMapError(f"the shape keys of '{obj.name}' have no action")
    frames = np.zeros(0)
    out: dict[str, np.ndarray] = {}
    for fc in _action_fcurves(key):
        n = len(fc.keyframe_points)
        co = np.empty(2 * n, dtype=np.float32)
        fc.keyframe_points.foreach_get("co", co)
        dp = fc.data_path
        if not dp.startswith('key_blocks["') or not dp.endswith('"].value'):
            continue
        name = dp[len('key_blocks["'):-len('"].value')].replace('\\"', '"').replace("\\\\", "\\")
        out[name] = co[1::2].astype(np.float64)
        frames = co[0::2].astype(np.float64)
    return frames, out


def clear_bake(obj: bpy.types.Object) -> str:
    """Remove the FaceMap shape-key bake from ``obj`` and restore the previous action and key values."""
    key = shape_key_datablock(obj)
    act = facemap_action(obj)
    if act is None:
        raise FaceMapError(f"'{obj.name}' has no FaceMap bake to clear")
    name = act.name
    ad = key.animation_data
    saved = json.loads(act.get("facemap_saved_keys", "{}"))
    prev_name = act.get("facemap_prev_action", "")
    orig_name = act.get("facemap_prev_name", "")
    prev_fake = bool(act.get("facemap_prev_fake_user", False))
    stash = act.get("facemap_prev_stash", "")
    ad.action = None
    bpy.data.actions.remove(act)
    for k, (value, smin, smax) in saved.items():
        kb = key.key_blocks.get(k)
        if kb is not None:
            kb.slider_min, kb.slider_max = smin, smax
            kb.value = value
    msg = f"Removed the FaceMap bake '{name}' from '{obj.name}'."
    prev = bpy.data.actions.get(prev_name) if prev_name else None
    if prev is not None:
        if stash:
            for track in list(ad.nla_tracks):
                if track.name.startswith(STASH_TRACK) and len(track.strips) == 1 and track.strips[0].action == prev:
                    ad.nla_tracks.remove(track)
                    break
        if orig_name and orig_name not in bpy.data.actions:
            prev.name = orig_name
        ad.action = prev
        if hasattr(ad, "action_slot") and ad.action_slot is None and len(prev.slots):
            for s in prev.slots:
                if s.target_id_type in ("KEY", "UNSPECIFIED"):
                    ad.action_slot = s
                    break
        prev.use_fake_user = prev_fake
        msg += f" Restored the previous action '{prev.name}'."
    return msg


def evaluated_vertices(obj: bpy.types.Object, frame: float | None = None,
                       scene: bpy.types.Scene | None = None) -> np.ndarray:
    """Vertex positions (V, 3) of ``obj`` as the depsgraph evaluates them (at ``frame`` if given)."""
    scene = scene or bpy.context.scene
    if frame is not None:
        f = int(math.floor(frame))
        scene.frame_set(f, subframe=float(frame) - f)
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    me = ev.to_mesh()
    try:
        co = np.empty(len(me.vertices) * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
    finally:
        ev.to_mesh_clear()
    return co.reshape(-1, 3).astype(np.float64)


def key_block_coords(obj: bpy.types.Object) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """(reference key coords (V, 3), name -> target coords (V, 3)) read from the key blocks."""
    key = shape_key_datablock(obj)
    n = len(obj.data.vertices)

    def coords(kb: bpy.types.ShapeKey) -> np.ndarray:
        a = np.empty(n * 3, dtype=np.float32)
        kb.data.foreach_get("co", a)
        return a.reshape(-1, 3).astype(np.float64)

    ref = key.reference_key
    return coords(ref), {kb.name: coords(kb) for kb in key.key_blocks if kb != ref}
