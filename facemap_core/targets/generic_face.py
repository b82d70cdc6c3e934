"""FaceMap's generic 3-D face for head pose (``fit.headpose``): derived from its own geometry.

``scripts/make_generic_face.py`` writes the result to ``facemap_core/data/generic_face_3d.json``,
which the fit reads (so tracking needs neither the synthetic actor nor the head mesh);
``tests/test_headpose.py`` checks that the file is what this derivation gives.
"""

from __future__ import annotations

import numpy as np

#: Identities whose neutral layouts are averaged for the generic face (the synthetic actor's seeds).
_LAYOUT_IDENTITIES = range(100, 132)


def derive_generic_face() -> np.ndarray:
    """The 68 iBUG points of a generic face in 3-D, (68, 3), OpenCV object axes (x right, y down, z away).

    Derived from FaceMap's own geometry, nothing downloaded: the synthetic actor's neutral landmark
    layout (``synth.geometry.neutral_points``, averaged over 32 identities) is laid onto the front of
    the default head (``targets.head.make_head``): x scaled so the eye centres sit on the head's eyes
    (``EYE_X``), heights mapped piecewise-linearly so the brows, eyes, nose tip, mouth and chin land
    on the head's (``BROW_Z`` ... ``CHIN_Z``), and depth read off the head's front skin at each
    point. Units are the head's (about 12 cm).
    """
    from ..synth.geometry import neutral_points
    from ..synth.identity import synth_identity
    from .head import make_head
    from .head_relief import BROW_Z, CHIN_Z, EYE_X, EYE_Z, MOUTH_Z, NOSE_TIP_Z

    layout = np.mean([neutral_points(synth_identity(i))[:68] for i in _LAYOUT_IDENTITIES], axis=0)
    eye_r, eye_l = layout[36:42].mean(axis=0), layout[42:48].mean(axis=0)
    cx = 0.5 * (eye_r[0] + eye_l[0])
    x = (layout[:, 0] - cx) * (EYE_X / (0.5 * (eye_l[0] - eye_r[0])))
    v_anchor = [layout[17:27, 1].mean(), 0.5 * (eye_r[1] + eye_l[1]), layout[30, 1], layout[[48, 54], 1].mean(),
                layout[8, 1]]
    z_anchor = [BROW_Z, EYE_Z, NOSE_TIP_Z, MOUTH_Z, CHIN_Z]
    v = layout[:, 1]
    z = np.interp(v, v_anchor, z_anchor)
    below, above = v > v_anchor[-1], v < v_anchor[0]  # beyond the anchors: the neighbouring slope
    z[below] = CHIN_Z + (v[below] - v_anchor[-1]) * (CHIN_Z - MOUTH_Z) / (v_anchor[-1] - v_anchor[-2])
    z[above] = BROW_Z + (v[above] - v_anchor[0]) * (EYE_Z - BROW_Z) / (v_anchor[1] - v_anchor[0])
    head = make_head()
    skin = head.verts[:head.skin_vertex_count]
    front = skin[skin[:, 1] < 0.0]  # the face half (it looks along -Y)
    d2 = (front[None, :, 0] - x[:, None]) ** 2 + (front[None, :, 2] - z[:, None]) ** 2
    depth = front[np.argmin(d2, axis=1), 1]
    # Blender head axes (x = subject's left, y = back, z = up) -> OpenCV object axes (x, -z, y)
    return np.stack([x, -z, depth], axis=1)


def generic_face_json(points: np.ndarray) -> dict:
    """The data file's content for :func:`derive_generic_face`'s points."""
    return {"format": "facemap-generic-face", "version": 1,
            "description": "68 iBUG points of FaceMap's generic face, OpenCV object axes (x right, y down, z away), "
                           "in the default head's units; derived by facemap_core.targets.generic_face",
            "points": [[round(float(v), 6) for v in row] for row in np.asarray(points)]}


__all__ = ["derive_generic_face", "generic_face_json"]
