"""Write facemap_core/data/generic_face_3d.json, the generic 3-D face that head pose solves against.

Usage: .venv/bin/python scripts/make_generic_face.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from facemap_core.fit.headpose import GENERIC_FACE_FILE  # noqa: E402
from facemap_core.io.files import write_text_atomic  # noqa: E402
from facemap_core.targets.generic_face import derive_generic_face, generic_face_json  # noqa: E402

if __name__ == "__main__":
    write_text_atomic(GENERIC_FACE_FILE, json.dumps(generic_face_json(derive_generic_face()), indent=1) + "\n")
    print(f"wrote {GENERIC_FACE_FILE}")
