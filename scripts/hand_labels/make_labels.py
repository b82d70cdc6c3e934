#!/usr/bin/env python
"""Write each clip's hand labels (``<clip>.labels.json``, FaceMap's labels format) from its ``<clip>.segments.json``.

Usage: .venv/bin/python scripts/hand_labels/make_labels.py [CLIP ...]

The labels are the sure, scored segments' actions at their apex frames and the neutral segments whole
(``people_labels.hand_labels``); the segments left out are listed under ``not_labelled``.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parents[1]), str(HERE.parent)]

from people_labels import hand_labels, hand_meta, load_clip  # noqa: E402

from facemap_core.io.labels import read_labels, write_labels  # noqa: E402

CLIPS = ("posed_woman", "posed_man", "grimaces_woman", "sad_to_happy_woman", "person_c_take1", "talking_face")


def main() -> int:
    for name in sys.argv[1:] or CLIPS:
        clip = load_clip(name)
        path = HERE / f"{name}.labels.json"
        write_labels(path, hand_labels(clip), **hand_meta(clip))
        labels = read_labels(path)
        print(f"{path.name}: " + ", ".join(f"{a} {len(r)}" for a, r in labels.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
