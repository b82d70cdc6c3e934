"""FaceMap for Blender: action trajectories (Cosker et al., §3.3) onto shape keys.

Eq. 1 as meant, E = N + Σ w_i (m_i − N), is Blender's relative shape keys, so a
take becomes one Action on the mesh's Key datablock. The panel lives in the 3D
View's sidebar ("FaceMap" tab); scripts use :mod:`.headless`.

Installed as an extension (``scripts/build_addon.py`` builds the zip) the
numpy-only core ships inside it as ``_vendor/facemap_core``; imported from the
repository (``import blender_addon``) the top-level ``facemap_core`` is used.
Blender's own numpy is used either way.
"""

from __future__ import annotations

from . import build_model, capture, live_ops, operators, panel, properties

_MODULES = (properties, operators, capture, build_model, live_ops, panel)


def register() -> None:
    for m in _MODULES:
        m.register()


def unregister() -> None:
    for m in reversed(_MODULES):
        m.unregister()
