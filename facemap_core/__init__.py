"""FaceMap core: appearance models with action-specific modes (Cosker et al.).

Pure numpy / scipy / OpenCV. This package never imports bpy; the Blender layer
lives in ``blender_addon``. Modules that Blender itself loads (``actions``,
``mapping``, ``trajectories``, ``head``) depend on numpy alone.
"""

__version__ = "0.1.0"
