"""Fixtures for the tests that drive the add-on in the bpy module (the module imports bpy: import it after
``pytest.importorskip("bpy")``, as ``from bpy_scene import addon, fresh  # noqa: F401``; both are autouse)."""

from __future__ import annotations

from collections.abc import Iterator

import bpy
import pytest

import blender_addon
from blender_addon import headless as fm


@pytest.fixture(scope="module", autouse=True)
def addon() -> Iterator[object]:
    """The add-on registered for the test module, from an empty factory scene."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blender_addon.register()
    yield blender_addon
    blender_addon.unregister()


@pytest.fixture(autouse=True)
def fresh() -> None:
    """bpy state is global per process: start each test from an empty factory scene."""
    with fm.quiet_blender():
        bpy.ops.wm.read_factory_settings(use_empty=True)
