"""FaceMap settings stored on each object (``obj.facemap``), and their conversion to the core's types."""

from __future__ import annotations

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ._core import FaceMapError
from ._core import actions as core_actions
from ._core import mapping as core_mapping
from .takes import BakeOptions


def action_candidates(s: FaceMapSettings | None = None) -> list[tuple[str, str]]:
    """The actions a mapping row offers by name: the built-in ones, the user actions of files read in
    this session (trajectories, models, actions files), and those the rows of ``s`` already name."""
    names = list(core_actions.DEFAULT_ACTIONS) + list(core_actions.user_actions())
    names += [it.action for it in (s.mapping if s is not None else ()) if it.action and it.action not in names]
    return [(a, "Table 1" if a in core_actions.PAPER_ACTIONS else "built in" if a in core_actions.DEFAULT_ACTIONS
             else "user action") for a in names]


def _search_actions(item: FaceMapMappingItem, _context: object, _edit_text: str) -> list[tuple[str, str]]:
    """The Action field's search list (Blender filters it by what is typed; any other name may be typed)."""
    return action_candidates(getattr(item.id_data, "facemap", None))  # id_data: the object the row is on


_SIDE_ITEMS = [
    ("positive", "+", "Driven by the positive part of the action (or |value| in Positive mode)"),
    ("negative", "-", "Driven by the negative part of the action (Signed mode only)"),
]
_SIGN_ITEMS = [
    ("signed", "Signed", "Positive part to '+' rows, negative part to '-' rows: a paired action drives two keys"),
    ("positive", "All Positive", "The paper's §3.3: use |value| for every action (an action's opposite "
     "then drives its key too)"),
]
_NEUTRAL_ITEMS = [
    ("none", "None", "Use the trajectories as they are"),
    ("frame", "Frame", "Subtract each action's value at one trajectory frame"),
    ("range", "Range", "Subtract each action's mean over a range of trajectory frames"),
]
_LIVE_SOURCES = [
    ("camera", "Camera", "A camera (OpenCV index or stream URL), tracked with the Model"),
    ("video", "Video", "The Video above, played at its own frame rate as a stand-in camera, tracked with the Model"),
    ("livelink", "Live Link", "Live Link Face packets from an iPhone (UDP): its ARKit values drive the keys by name"),
]
_LOST_ITEMS = [
    ("auto", "Auto", "No key on lost frames: short gaps interpolate, long ones (> 0.5 s) hold the last value"),
    ("gap", "Interpolate", "No key on lost frames: the curves interpolate across every gap"),
    ("hold", "Hold", "Key lost frames with the last tracked value"),
    ("neutral", "Neutral", "Key lost frames at 0, the neutral face"),
]


class FaceMapMappingItem(bpy.types.PropertyGroup):
    action: StringProperty(name="Action", default=core_actions.DEFAULT_ACTIONS[0], search=_search_actions,
                           description="Trajectory column: a FaceMap action, or a user action, by name")
    shape_key: StringProperty(name="Shape Key", description="Shape key this action drives")
    gain: FloatProperty(name="Gain", default=1.0, soft_min=-4.0, soft_max=4.0, description="w = gain * x + offset")
    offset: FloatProperty(name="Offset", default=0.0, soft_min=-1.0, soft_max=1.0)
    clamp_min: FloatProperty(name="Min", default=0.0, min=-10.0, max=10.0, description="Lower clamp of the weight")
    clamp_max: FloatProperty(name="Max", default=1.0, min=-10.0, max=10.0, description="Upper clamp of the weight")
    side: EnumProperty(name="Side", items=_SIDE_ITEMS, default="positive")


class FaceMapSettings(bpy.types.PropertyGroup):
    filepath: StringProperty(name="Trajectories", subtype="FILE_PATH",
                             description="Trajectories file (CSV or JSON, as facemap_core writes them)")
    traj_info: StringProperty(name="Loaded", default="")
    mapping: CollectionProperty(type=FaceMapMappingItem)
    mapping_index: IntProperty(name="Row", default=0)
    sign_mode: EnumProperty(name="Sign Mode", items=_SIGN_ITEMS, default="signed")
    neutral: EnumProperty(name="Neutral", items=_NEUTRAL_ITEMS, default="none",
                          description="Neutral calibration of the trajectories")
    neutral_frame: IntProperty(name="Neutral Frame", default=0, description="Trajectory frame number")
    neutral_first: IntProperty(name="First", default=0, description="First trajectory frame of the neutral range")
    neutral_last: IntProperty(name="Last", default=0, description="Last trajectory frame of the neutral range")
    start_frame: IntProperty(name="Start Frame", default=1,
                             description="Scene frame where the take's first frame lands (start-frame offset)")
    retime: BoolProperty(name="Retime to Scene FPS", default=True,
                         description="Resample the take from its own frame rate to the scene's (linear)")
    lost: EnumProperty(name="Lost Frames", items=_LOST_ITEMS, default="auto",
                       description="What the curves do where the tracker lost the face (NaN rows)")
    take_name: StringProperty(name="Take", default="",
                              description="Name of the take (the action is FaceMap_<take>; default: file name)")
    status: StringProperty(name="Status", default="")
    head_rotation: BoolProperty(name="Head Rotation", default=True,
                                description="Also key the take's head rotation (head_yaw/pitch/roll, or a Live Link "
                                            "Face CSV's HeadYaw..), onto this object or the Head Bone")
    head_bone: StringProperty(name="Head Bone", default="",
                              description="Bone of this mesh's armature that takes the head rotation (empty: the "
                                          "mesh object itself)")
    # Capture (capture.py): track a video inside Blender
    capture_video: StringProperty(name="Video", subtype="FILE_PATH", description="Video of the person to track")
    capture_model: StringProperty(name="Model", subtype="FILE_PATH",
                                  description="The person's model (.npz, made by facemap build)")
    capture_output: StringProperty(name="Output", subtype="FILE_PATH",
                                   description="Trajectories CSV the track writes (default: <video>_trajectories.csv "
                                               "beside the .blend)")
    capture_replace: BoolProperty(name="Replace", default=False, description="Replace an existing trajectories file")
    capture_landmarks: StringProperty(name="Fitted Landmarks", subtype="FILE_PATH",
                                      description="Landmarks CSV written by the last track (for Show Fit)")
    # Live (live.py): a source drives the mesh in real time, without keys; Record bakes what arrives as a take
    live_source: EnumProperty(name="Live Source", items=_LIVE_SOURCES, default="camera")
    live_camera: StringProperty(name="Camera", default="0",
                                description="OpenCV camera index (0, 1, ...) or a stream URL")
    live_port: IntProperty(name="UDP Port", default=11111, min=1, max=65535,
                           description="Port the Live Link Face app sends to (its Live Link target's port)")
    live_smooth: BoolProperty(name="Live Filter", default=True,
                              description="Smooth the tracked values for live use (One Euro); a recorded take "
                                          "stays raw, as facemap fit writes it")
    live_folder: StringProperty(name="Takes Folder", subtype="DIR_PATH",
                                description="Where Record writes its takes, live_NNN.csv or livelink_NNN.csv "
                                            "(empty: beside the .blend, or Blender's temp folder)")
    # Build Model (build_model.py): the person's model from a training video, as facemap label + facemap build
    build_video: StringProperty(name="Training Video", subtype="FILE_PATH",
                                description="Video of the person showing the actions, to build the model from")
    build_landmarks: StringProperty(name="Landmarks", subtype="FILE_PATH",
                                    description="Its landmarks (CSV, OpenFace CSV, JSON, .pts folder); empty: from "
                                                "Keyframes, or the optional [landmarks] extra's detector")
    build_keyframes: StringProperty(name="Keyframes", subtype="FILE_PATH",
                                    description="Instead of Landmarks: a few annotated frames, propagated through "
                                                "the clip (as facemap build --keyframes)")
    build_labels: StringProperty(name="Labels", subtype="FILE_PATH",
                                 description="Labels JSON; empty: labels.json beside the model, proposed as facemap "
                                             "label proposes them (an existing one is reused, never replaced)")
    build_output: StringProperty(name="Model File", subtype="FILE_PATH",
                                 description="Model to write (.npz; default: <video>_model.npz beside the .blend, or "
                                             "beside the video)")
    build_every: IntProperty(name="Every Nth Frame", default=1, min=1,
                             description="Build from every Nth frame (as facemap build --every)")
    build_overwrite: BoolProperty(name="Overwrite", default=False,
                                  description="Replace an existing model, made landmarks file and label sheets")


CLASSES = (FaceMapMappingItem, FaceMapSettings)


def _stored_position(item: FaceMapMappingItem) -> object:
    """A row's stored ``action`` before Blender reads it as a string (an int in a file that stored positions)."""
    props = item.bl_system_properties_get() if hasattr(item, "bl_system_properties_get") else item  # 5.0+ / 4.2
    return props.get("action") if props is not None else None


@bpy.app.handlers.persistent
def names_from_positions(*_args: object) -> None:
    """Give every mapping row that stored its action as a number the action's name.

    Such a row stored the action's position in the session's list of known actions: built-in
    actions first, in their fixed order, then the user actions in the order that session met them.
    A built-in action is read back by its position; a user action's position says nothing in
    another session, so that row is left without an action and the object's status says so.
    Runs after every file load (``load_post``) and on ``register``.
    """
    for obj in getattr(bpy.data, "objects", ()):  # none while Blender starts up (load_post runs later)
        s = obj.facemap
        lost = 0
        for it in s.mapping:
            pos = _stored_position(it)
            if isinstance(pos, int) and not isinstance(pos, bool):
                known = 0 <= pos < len(core_actions.DEFAULT_ACTIONS)
                it.action = core_actions.DEFAULT_ACTIONS[pos] if known else ""
                lost += not known
        if lost:
            s.status = (f"{lost} mapping row(s) stored a user action as a number, which named it only in the "
                        "session that saved the file: choose their action again")


def register() -> None:
    for c in CLASSES:
        bpy.utils.register_class(c)
    bpy.types.Object.facemap = PointerProperty(type=FaceMapSettings)
    bpy.app.handlers.load_post.append(names_from_positions)
    names_from_positions()  # the file already open when the add-on is enabled


def unregister() -> None:
    if names_from_positions in bpy.app.handlers.load_post:
        bpy.app.handlers.load_post.remove(names_from_positions)
    if hasattr(bpy.types.Object, "facemap"):
        del bpy.types.Object.facemap
    for c in reversed(CLASSES):
        bpy.utils.unregister_class(c)


# --------------------------------------------------------------------------- settings <-> core types


def timing_from_settings(s: FaceMapSettings) -> core_mapping.Timing:
    return core_mapping.Timing(neutral=s.neutral, neutral_frame=s.neutral_frame,
                               neutral_range=(s.neutral_first, s.neutral_last),
                               start_frame=s.start_frame, retime=s.retime, lost=s.lost)


def mapping_from_settings(s: FaceMapSettings) -> core_mapping.Mapping:
    """The panel's table, sign mode and timing as a Mapping; a FaceMapError names a row without an action name.

    A row names its action: a well-formed name is enough, and it is known by that name from here on
    (``register_user_actions``, as a trajectories file's declared actions are), so that a saved .blend
    bakes its rows in a session that has read no file with those actions (absent ones are skipped).
    """
    for i, it in enumerate(s.mapping):
        if not core_actions.is_well_formed(it.action):
            raise FaceMapError(f"mapping row {i + 1} ({it.shape_key or 'no shape key'}): "
                               + (f"{it.action!r} is not an action name (lower-case letters, digits and _)"
                                  if it.action else "it has no action: choose one"))
    core_actions.register_user_actions([it.action for it in s.mapping])
    entries = [core_mapping.MappingEntry(it.action, it.shape_key, it.gain, it.offset, it.clamp_min, it.clamp_max,
                                         it.side) for it in s.mapping]
    return core_mapping.Mapping(entries, s.sign_mode, timing_from_settings(s))


def options_from_settings(s: FaceMapSettings, mapping: core_mapping.Mapping | None, take_name: str) -> BakeOptions:
    """The panel's bake: ``mapping`` (the table's, or an auto-match), its timing and head rotation settings."""
    return BakeOptions(mapping=mapping, lost=s.lost, start_frame=s.start_frame,
                       neutral_frame=s.neutral_frame if s.neutral == "frame" else None,
                       neutral_range=(s.neutral_first, s.neutral_last) if s.neutral == "range" else None,
                       retime=s.retime, head=s.head_rotation, head_bone=s.head_bone, take_name=take_name)


def settings_from_mapping(s: FaceMapSettings, m: core_mapping.Mapping, with_timing: bool = True) -> None:
    s.mapping.clear()
    for e in m.entries:
        it = s.mapping.add()
        it.action, it.shape_key, it.side = e.action, e.shape_key, e.side
        it.gain, it.offset, it.clamp_min, it.clamp_max = e.gain, e.offset, e.clamp_min, e.clamp_max
    s.mapping_index = 0
    s.sign_mode = m.sign_mode
    if with_timing:
        t = m.timing
        s.neutral, s.neutral_frame = t.neutral, t.neutral_frame
        s.neutral_first, s.neutral_last = t.neutral_range
        s.start_frame, s.retime, s.lost = t.start_frame, t.retime, t.lost
