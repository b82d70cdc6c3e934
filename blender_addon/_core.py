"""Where the add-on finds ``facemap_core`` (numpy-only modules).

Installed as an extension, the core ships inside the zip as
``<addon>/_vendor/facemap_core`` (see ``scripts/build_addon.py``). Run from the
repository (``import blender_addon`` with the venv's bpy), the top-level
``facemap_core`` package is used. Either way it runs on Blender's own numpy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the type checker reads the repository's copy (the vendored one is the same code)
    from facemap_core import actions, errors, progress
    from facemap_core.io import livelinkface, trajectories
    from facemap_core.targets import arkit, framing, head, mapping
else:
    try:
        from ._vendor.facemap_core import actions, errors, progress
        from ._vendor.facemap_core.io import livelinkface, trajectories
        from ._vendor.facemap_core.targets import arkit, framing, head, mapping
    except ModuleNotFoundError as _e:  # not the built extension: the repository layout
        if "_vendor" not in str(_e.name):
            raise
        from facemap_core import actions, errors, progress
        from facemap_core.io import livelinkface, trajectories
        from facemap_core.targets import arkit, framing, head, mapping

FaceMapError = errors.FaceMapError

__all__ = ["FaceMapError", "actions", "arkit", "errors", "framing", "head", "livelinkface", "mapping", "progress",
           "trajectories"]
