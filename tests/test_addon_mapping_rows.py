"""The add-on's mapping rows keep their actions by name: a .blend saved in one Blender process reopens in another
with every row's action, whatever user actions that process has met (in another order, or none), and bakes them;
a .blend whose rows stored an action as a number reads the built-in ones back by name.

Each step runs in its own process (the bpy module: this venv's, and those of ``FACEMAP_BPY_PYTHONS``, e.g.
Blender 4.2's), as a user saves a file in one Blender session and opens it in another.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from facemap_core.actions import DEFAULT_ACTIONS
from facemap_core.io.trajectories import Trajectories, write_trajectories

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [pytest.mark.blender,
              pytest.mark.skipif(importlib.util.find_spec("bpy") is None, reason="needs the bpy module")]
#: Other Pythons with a bpy module (``FACEMAP_BPY_PYTHONS``, separated by ``:``), as in test_addon_track.
OTHER_BPY = [p for p in os.environ.get("FACEMAP_BPY_PYTHONS", "").split(":") if p]
PYTHONS = pytest.mark.parametrize("python", [sys.executable, *OTHER_BPY], ids=["this-bpy", *OTHER_BPY])

#: The rows saved: (action, shape key of the default head); two user actions and two built-in ones.
ROWS = [("cheek_puff", "smile"), ("lip_bite", "frown"), ("jaw_open", "jaw_open"),
        ("surprised_forehead", "surprised_forehead")]

PRELUDE = r"""
import atexit, json, sys
import bpy
import blender_addon
from blender_addon import headless as fm
from blender_addon import properties
from facemap_core import actions
bpy.ops.wm.read_factory_settings(use_empty=True)
blender_addon.register()
atexit.register(blender_addon.unregister)  # bpy 4.2 crashes on exit with a registered add-on
args = json.loads(sys.argv[1])
"""

SAVE = PRELUDE + r"""
fm.load_trajectories(args["first"])  # meets the user actions in this file's order
assert actions.user_actions() == tuple(args["order"]), actions.user_actions()
head = fm.make_default_head()
bpy.context.scene.render.fps = 25  # the takes' rate: no retiming
s = head.facemap
for action, key in args["rows"]:
    it = s.mapping.add()
    it.action, it.shape_key = action, key
bpy.ops.wm.save_as_mainfile(filepath=args["blend"])
"""

REOPEN = PRELUDE + r"""
for path in args["first"]:
    fm.load_trajectories(path)
res = {"met": list(actions.user_actions())}
bpy.ops.wm.open_mainfile(filepath=args["blend"])
head = bpy.data.objects[fm.DEFAULT_HEAD_NAME]
s = head.facemap
res["rows"] = [[it.action, it.shape_key] for it in s.mapping]
res["offered"] = [a for a, _ in properties._search_actions(s.mapping[0], bpy.context, "")]
s.filepath = args["take"]
with bpy.context.temp_override(object=head, active_object=head):
    res["bake"] = sorted(bpy.ops.facemap.bake())
res["status"] = s.status
frames, w = fm.read_baked_weights(head)
res["weights"] = {k: v.tolist() for k, v in w.items()}
print("RESULT " + json.dumps(res))
"""


def _run(python: str, script: str, args: dict, tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(PYTHONPATH=str(ROOT), PYTHONNOUSERSITE="1", HOME=str(tmp_path / "home"))
    r = subprocess.run([python, "-s", "-c", script, json.dumps(args)], capture_output=True, text=True, env=env,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
    return json.loads(lines[-1][len("RESULT "):]) if lines else {}


def _take(path: Path, actions: tuple[str, ...]) -> dict[str, np.ndarray]:
    """A 40-frame take at 25 fps of ``actions`` (user actions declared in this order), each its own curve in
    [0.05, 0.95] (where a row's weight is the action's value)."""
    t = np.arange(40) / 25.0
    cols = {a: np.round(0.5 + 0.45 * np.sin(2 * np.pi * (0.3 + 0.2 * i) * t + i), 5) for i, a in
            enumerate(sorted(actions))}
    write_trajectories(path, Trajectories(np.arange(40), t, np.stack([cols[a] for a in actions], 1), actions, 25.0))
    return cols


@PYTHONS
def test_rows_reopen_by_name_whatever_user_actions_were_met_first(python: str, tmp_path: Path) -> None:
    first = tmp_path / "met_first.csv"  # lip_bite, then cheek_puff
    _take(first, ("lip_bite", "cheek_puff", "smile"))
    blend = tmp_path / "rows.blend"
    _run(python, SAVE, {"first": str(first), "order": ["lip_bite", "cheek_puff"], "rows": ROWS,
                        "blend": str(blend)}, tmp_path)

    # another session meets the user actions the other way round, then bakes a take that has them all
    reversed_take = tmp_path / "reversed.csv"
    cols = _take(reversed_take, ("cheek_puff", "lip_bite", "jaw_open", "surprised_forehead"))
    res = _run(python, REOPEN, {"first": [str(reversed_take)], "blend": str(blend), "take": str(reversed_take)},
               tmp_path)
    assert res["met"] == ["cheek_puff", "lip_bite"]
    assert res["rows"] == [list(r) for r in ROWS]
    assert res["bake"] == ["FINISHED"], res["status"]
    for action, key in ROWS:  # each row drives its key with its own action's curve
        np.testing.assert_allclose(res["weights"][key], cols[action], rtol=0, atol=1e-6, err_msg=action)
    assert res["offered"][:len(DEFAULT_ACTIONS)] == list(DEFAULT_ACTIONS)
    assert set(res["offered"]) == set(DEFAULT_ACTIONS) | {"cheek_puff", "lip_bite"}

    # a session that has met no user action: the names alone bake; lip_bite, not in this take, is skipped
    no_lip = tmp_path / "no_lip_bite.csv"
    cols = _take(no_lip, ("cheek_puff", "jaw_open", "surprised_forehead"))
    res = _run(python, REOPEN, {"first": [], "blend": str(blend), "take": str(no_lip)}, tmp_path)
    assert res["met"] == []
    assert res["rows"] == [list(r) for r in ROWS]
    assert res["bake"] == ["FINISHED"], res["status"]
    assert "'lip_bite'" in res["status"] and "their rows were skipped" in res["status"], res["status"]
    assert sorted(res["weights"]) == ["jaw_open", "smile", "surprised_forehead"]
    np.testing.assert_allclose(res["weights"]["smile"], cols["cheek_puff"], rtol=0, atol=1e-6)
    assert {"cheek_puff", "lip_bite"} <= set(res["offered"])  # the rows' own names are offered


#: A .blend whose rows stored the action as a number: its position among the built-in actions, then the user
#: actions that session had met (lip_bite). Written with that layout of ``Object.facemap``, without the add-on.
SAVE_POSITIONS = r"""
import json, sys
import bpy
from bpy.props import CollectionProperty, EnumProperty, PointerProperty, StringProperty
from facemap_core.actions import DEFAULT_ACTIONS
from blender_addon import headless as fm
args = json.loads(sys.argv[1])
ITEMS = [(a, a, "", i) for i, a in enumerate((*DEFAULT_ACTIONS, "lip_bite"))]
class Row(bpy.types.PropertyGroup):
    action: EnumProperty(items=ITEMS)  # stored as the item's number, as the dynamic list stored it
    shape_key: StringProperty()
class Settings(bpy.types.PropertyGroup):
    mapping: CollectionProperty(type=Row)
for c in (Row, Settings):
    bpy.utils.register_class(c)
bpy.types.Object.facemap = PointerProperty(type=Settings)
bpy.ops.wm.read_factory_settings(use_empty=True)
head = fm.make_default_head()
for action, key in args["rows"]:
    it = head.facemap.mapping.add()
    it.shape_key = key
    if action:
        it.action = action
print("RESULT " + json.dumps({"stored": [it.get("action") for it in head.facemap.mapping]}))
bpy.ops.wm.save_as_mainfile(filepath=args["blend"])
del bpy.types.Object.facemap  # bpy 4.2 crashes on exit with classes registered
for c in (Settings, Row):
    bpy.utils.unregister_class(c)
"""

OPEN = PRELUDE + r"""
bpy.ops.wm.open_mainfile(filepath=args["blend"])
s = bpy.data.objects[fm.DEFAULT_HEAD_NAME].facemap
print("RESULT " + json.dumps({"rows": [[it.action, it.shape_key] for it in s.mapping], "status": s.status}))
"""


@PYTHONS
def test_rows_stored_as_numbers_read_back_their_built_in_actions(python: str, tmp_path: Path) -> None:
    blend = tmp_path / "positions.blend"
    rows = [("smile", "smile"), ("jaw_open", "jaw_open"), ("lip_bite", "frown"), ("", "sad_forehead")]
    saved = _run(python, SAVE_POSITIONS, {"rows": rows, "blend": str(blend)}, tmp_path)
    n = len(DEFAULT_ACTIONS)
    assert saved["stored"] == [DEFAULT_ACTIONS.index("smile"), DEFAULT_ACTIONS.index("jaw_open"), n, None]
    res = _run(python, OPEN, {"blend": str(blend)}, tmp_path)
    # built-in actions by their fixed positions; the user action's number is lost; an unset row is the first action
    assert res["rows"] == [["smile", "smile"], ["jaw_open", "jaw_open"], ["", "frown"],
                           [DEFAULT_ACTIONS[0], "sad_forehead"]]
    assert res["status"].startswith("1 mapping row(s) stored a user action as a number"), res["status"]
