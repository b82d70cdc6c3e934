"""The built extension zip installs into Blender (the bpy module) the way a user installs it, and bakes."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("bpy")

ROOT = Path(__file__).resolve().parents[1]

INSTALL_AND_BAKE = """
import importlib, sys
import bpy
import numpy as np
bpy.ops.wm.read_factory_settings(use_empty=True)
assert bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                                enable_on_install=True) == {"FINISHED"}
fm = importlib.import_module("bl_ext.user_default.facemap.headless")
core = importlib.import_module("bl_ext.user_default.facemap._core")
assert core.mapping.__name__.startswith("bl_ext.user_default.facemap._vendor."), core.mapping.__name__
head = fm.make_default_head("Head")
bpy.context.scene.render.fps = 25
frames = np.arange(40)
values = np.zeros((40, 10))
values[:, core.actions.ACTIONS.index("smile")] = np.linspace(0, 1, 40)
values[10:15] = np.nan  # lost frames, as facemap fit writes them
result = fm.bake_trajectories(head, core.trajectories.Trajectories(frames, frames / 25.0, values,
                                                                   core.actions.ACTIONS, 25.0))
keyed, weights = fm.read_baked_weights(head)
assert 11 not in set(keyed.astype(int)), keyed  # take frame 10 -> scene frame 11: lost, no key
assert abs(weights["smile"][-1] - 1.0) < 1e-6
print("OK", result.message)
"""


def test_zip_installs_with_package_install_files_and_bakes(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "build_addon.py"), "-o", str(tmp_path), "--no-smoke"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    zips = list(tmp_path.glob("facemap-*.zip"))
    assert len(zips) == 1
    env = {**os.environ, "HOME": str(tmp_path / "home")}  # Blender's user folders, not the user's own
    r = subprocess.run([sys.executable, "-c", INSTALL_AND_BAKE, str(zips[0])], capture_output=True, text=True,
                       env=env, cwd=tmp_path)
    assert r.returncode == 0 and "OK Baked" in r.stdout, r.stdout + r.stderr
