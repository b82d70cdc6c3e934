"""A take onto a mesh: trajectories read and checked, the mapping resolved, the weights planned and baked (Eq. 1).

:func:`bake_take` is the one bake that every caller runs (``facemap keyframe``, ``facemap export``,
``facemap batch``, the panel's Bake and Track), with a :class:`BakeOptions`: the shape keys
(:func:`bake_trajectories`), then the head rotation (:mod:`.head_bake`). The arithmetic is
``facemap_core.targets.mapping``'s; :mod:`.bake` writes the keyframes.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import bpy

from . import bake as _bake
from ._core import FaceMapError
from ._core import arkit as core_arkit
from ._core import livelinkface as core_llf
from ._core import mapping as core_mapping
from ._core import trajectories as core_traj
from .head_bake import bake_take_head, head_target

Take = core_traj.Trajectories | core_llf.LiveLinkFaceTake


def load_trajectories(path: str | Path) -> Take:
    """Read a trajectories CSV/JSON, or a Live Link Face CSV (by its header); bad input is a FaceMapError.

    NaN values are lost frames and actions the model lacks: the bake's lost-frame policy handles them.
    """
    if core_llf.is_livelinkface(path):
        return core_llf.read_livelinkface_take(path)
    return core_traj.read_trajectories(path)


def _as_trajectories(traj: str | Path | Take) -> tuple[Take, str]:
    if isinstance(traj, (core_traj.Trajectories, core_llf.LiveLinkFaceTake)):
        return traj, getattr(traj, "source", "")
    return load_trajectories(traj), str(traj)


def resolve_mapping(obj: bpy.types.Object, mapping: core_mapping.Mapping | str | Path | None = None,
                    sign_mode: str | None = None) -> core_mapping.Mapping:
    """``mapping`` as a Mapping: a preset path is loaded, None auto-matches ``obj``'s shape keys by name.

    ``sign_mode`` (if given) overrides the mapping's. Checks that every mapped
    shape key exists on ``obj``.
    """
    names = _bake.shape_key_names(obj)
    if mapping is None:
        m = core_mapping.auto_match(names, sign_mode or "signed")
        if not m.entries:
            raise FaceMapError(f"no shape key of '{obj.name}' matches a FaceMap action or an ARKit name "
                               f"(it has {names}); give a mapping preset")
    elif isinstance(mapping, core_mapping.Mapping):
        m = mapping
    else:
        m = core_mapping.load_mapping(mapping)
    if sign_mode is not None:
        m = core_mapping.Mapping(list(m.entries), sign_mode, m.timing)
    m.validate()
    core_mapping.check_shape_keys(m, names, f"mesh object '{obj.name}'")
    return m


def scene_fps(scene: bpy.types.Scene | None = None) -> float:
    scene = scene or bpy.context.scene
    return float(scene.render.fps) / float(scene.render.fps_base)


def plan_bake(obj: bpy.types.Object, traj: str | Path | Take,
              mapping: core_mapping.Mapping | str | Path | None = None, *, timing: core_mapping.Timing | None = None,
              sign_mode: str | None = None, scene: bpy.types.Scene | None = None,
              ) -> tuple[core_mapping.WeightPlan, core_mapping.Mapping | None, Take, str]:
    """Validate everything and plan the weights (lost frames, absent actions, retiming), changing nothing.

    Returns (the plan, mapping, trajectories, source path). A Live Link Face take needs no mapping
    (its ARKit columns drive the shape keys of the same names; the mapping is None).
    """
    _bake.shape_key_datablock(obj)
    t, source = _as_trajectories(traj)
    if isinstance(t, core_llf.LiveLinkFaceTake):
        tm = timing or core_mapping.Timing()
        plan = core_arkit.plan_livelinkface(t, _bake.shape_key_names(obj), scene_fps(scene), tm.start_frame,
                                            tm.retime)
        _bake.check_weights(obj, plan.frames, plan.weights)
        return plan, None, t, source
    m = resolve_mapping(obj, mapping, sign_mode)
    plan = core_mapping.plan_weights(t, m, timing, scene_fps(scene))
    _bake.check_weights(obj, plan.frames, plan.weights)
    return plan, m, t, source


def bake_trajectories(obj: bpy.types.Object, traj: str | Path | Take,
                      mapping: core_mapping.Mapping | str | Path | None = None, *,
                      timing: core_mapping.Timing | None = None, sign_mode: str | None = None,
                      take_name: str | None = None, scene: bpy.types.Scene | None = None,
                      set_frame_range: bool = True, progress: _bake.ProgressFn | None = None) -> _bake.BakeResult:
    """Bake a take onto ``obj``'s shape keys as a new Action ``FaceMap_<take>`` on its Key datablock.

    ``traj``: a trajectories file or a ``Trajectories``. ``mapping``: a
    ``Mapping``, a preset JSON path, or None to auto-match by name (FaceMap or
    ARKit names). ``timing`` overrides the mapping's neutral calibration,
    start frame and retiming. The previous animation is kept (see
    ``BakeResult.message``). Raises ``FaceMapError`` on bad input, with the
    scene unchanged.
    """
    scene = scene or bpy.context.scene
    plan, m, t, source = plan_bake(obj, traj, mapping, timing=timing, sign_mode=sign_mode, scene=scene)
    name = take_name or (Path(source).stem if source else "take")
    result = _bake.bake_weights(obj, plan.frames, plan.weights, name, source=source, scene=scene,
                                set_frame_range=set_frame_range, progress=progress)
    miss = core_mapping.missing_actions(t, m) if m is not None and isinstance(t, core_traj.Trajectories) else []
    if miss:
        result.notes.append(f"Actions {miss} are not in the trajectories; their rows were skipped.")
    result.notes += [n[0].upper() + n[1:] + "." for n in plan.notes]
    settings = getattr(obj, "facemap", None)  # the add-on's panel state, when it is registered
    if settings is not None and hasattr(settings, "status"):
        settings.status = result.message
    return result


@dataclass(frozen=True)
class BakeOptions:
    """How :func:`bake_take` bakes a take. ``None`` leaves a setting to the mapping (its preset's timing).

    ``mapping``: a ``Mapping``, a mapping preset (JSON path), or None to auto-match the shape keys by
    name (a Live Link Face take needs none: its ARKit columns name the keys). The timing fields override
    the mapping's ``Timing`` (the command line's ``--lost``, ``--start-frame``, ``--neutral-frame``,
    ``--neutral-range A:B`` as ``(A, B)``, ``--no-retime`` as ``retime=False``). ``head``: also key
    the head rotation, onto ``head_bone`` of the mesh's armature or the mesh object itself.
    ``take_name``: the action is ``FaceMap_<take_name>`` (default: the file's stem, or "take").
    """

    mapping: core_mapping.Mapping | str | Path | None = None
    sign_mode: str | None = None
    lost: str | None = None
    start_frame: int | None = None
    neutral_frame: int | None = None
    neutral_range: tuple[int, int] | None = None
    retime: bool | None = None
    head: bool = True
    head_bone: str = ""
    take_name: str | None = None

    def timing(self, base: core_mapping.Timing | None = None) -> core_mapping.Timing:
        """``base`` (the mapping's timing; default ``Timing()``) with these overrides."""
        t = dataclasses.replace(base or core_mapping.Timing())
        if self.lost:
            t.lost = self.lost
        if self.start_frame is not None:
            t.start_frame = self.start_frame
        if self.neutral_frame is not None:
            t.neutral, t.neutral_frame = "frame", self.neutral_frame
        if self.neutral_range is not None:
            t.neutral, t.neutral_range = "range", (int(self.neutral_range[0]), int(self.neutral_range[1]))
        if self.retime is not None:
            t.retime = self.retime
        return t


def bake_take(obj: bpy.types.Object, take: str | Path | Take, options: BakeOptions = BakeOptions(), *,
              scene: bpy.types.Scene | None = None, progress: _bake.ProgressFn | None = None) -> _bake.BakeResult:
    """Bake a take (a trajectories file or one read) onto ``obj``: its shape keys, then its head rotation.

    Everything is checked before the scene changes (the mapping against the mesh, a head bone by
    name); a bad input is a ``FaceMapError``. The result's ``mapping`` is the mapping baked (None for
    a Live Link Face take); the head rotation's summary is its last note.
    """
    scene = scene or bpy.context.scene
    t, source = _as_trajectories(take)
    m = None if isinstance(t, core_llf.LiveLinkFaceTake) else resolve_mapping(obj, options.mapping, options.sign_mode)
    timing = options.timing(m.timing if m is not None else None)
    name = options.take_name or (Path(source).stem if source else "take")
    if options.head:
        head_target(obj, options.head_bone)  # a wrong bone name fails before anything is baked
    result = bake_trajectories(obj, t, m, timing=timing, take_name=name, scene=scene, progress=progress)
    result.mapping = m
    if options.head:
        head = bake_take_head(obj, t, timing, name, options.head_bone, scene)
        if head:
            result.notes.append(head)
    return result
