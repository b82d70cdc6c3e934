"""Face detection (OpenCV Haar cascades, shipped in ``cv2.data``) and placing the mean shape in the box.

Box -> shape mapping. A Haar box does not say where the landmarks are, only
roughly where the face is. FaceMap maps a box (x, y, w, h) to the two
inter-ocular points of the model's scheme (the outer eye corners for
``ibug68``) by three numbers:

    eye midpoint = box centre + w * (dx, dy),    inter-ocular distance = w * k,

with the eye line horizontal, and puts the model's mean shape on those two
points with a similarity. The numbers are a ``BoxCalibration``:

* ``DEFAULT_CALIBRATION`` was measured on two real takes (iBUG-68 reference
  landmarks, ``haarcascade_frontalface_default``): medians dx = -0.012,
  dy = -0.080, k = 0.475;
* ``calibrate_detector(model, video, landmarks)`` measures them on the model's
  own training take (median over frames where one face is found) and stores
  them in ``model.info["detector"]``, which the model file keeps; the tracker
  prefers that calibration when present;
* the tracker also refines the calibration on the fly from the boxes of the
  frames it re-detects and fits well (``BoxCalibration.update``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ..errors import FaceMapError

if TYPE_CHECKING:
    from ..model.appearance import AppearanceModel

#: The cascade used (shipped with opencv-python in cv2.data).
CASCADE = "haarcascade_frontalface_default.xml"
#: Tried in turn when the first cascade finds nothing (false boxes are rejected later by the fit's residual).
FALLBACK_CASCADES = ("haarcascade_frontalface_alt2.xml",)
#: Detection runs on a copy of the frame scaled so its longer side is at most this.
MAX_DETECT_SIDE = 480


@dataclass
class BoxCalibration:
    """Box -> inter-ocular points mapping (see the module notes)."""

    dx: float = -0.012
    dy: float = -0.080
    k: float = 0.475
    samples: int = 0
    source: str = "default"
    _history: list = field(default_factory=list, repr=False)

    def eyes(self, box: np.ndarray) -> np.ndarray:
        """The two inter-ocular points (2, 2) predicted for ``box`` (x, y, w, h); first point on the left."""
        x, y, w, h = (float(v) for v in box)
        cx, cy = x + 0.5 * w + self.dx * w, y + 0.5 * h + self.dy * w
        half = 0.5 * self.k * w
        return np.array([[cx - half, cy], [cx + half, cy]])

    @staticmethod
    def measure(box: np.ndarray, eyes: np.ndarray) -> tuple[float, float, float]:
        x, y, w, h = (float(v) for v in box)
        mid = 0.5 * (np.asarray(eyes[0]) + np.asarray(eyes[1]))
        return ((mid[0] - (x + 0.5 * w)) / w, (mid[1] - (y + 0.5 * h)) / w,
                float(np.linalg.norm(np.asarray(eyes[1]) - np.asarray(eyes[0]))) / w)

    def update(self, box: np.ndarray, eyes: np.ndarray, keep: int = 25) -> None:
        """Refine from a (box, well-fitted eye points) pair: running median of the last ``keep`` pairs."""
        self._history.append(self.measure(box, eyes))
        del self._history[:-keep]
        if len(self._history) >= 3:
            self.dx, self.dy, self.k = (float(v) for v in np.median(np.array(self._history), axis=0))
            self.source = "tracked"

    def to_json(self) -> dict:
        return {"cascade": CASCADE, "dx": self.dx, "dy": self.dy, "k": self.k, "samples": self.samples,
                "source": self.source}

    @classmethod
    def from_json(cls, d: dict | None) -> BoxCalibration:
        if not d:
            return cls()
        return cls(float(d["dx"]), float(d["dy"]), float(d["k"]), int(d.get("samples", 0)), str(d.get("source", "model")))


DEFAULT_CALIBRATION = BoxCalibration()


class FaceDetector:
    """Haar-cascade face detector returning boxes in full-frame pixels, largest first."""

    def __init__(self, cascade: str = CASCADE, min_neighbors: int = 5, scale_factor: float = 1.1,
                 max_side: int = MAX_DETECT_SIDE, fallbacks: tuple[str, ...] = FALLBACK_CASCADES):
        self._cascades = []
        for name in (cascade, *fallbacks):
            path = Path(cv2.data.haarcascades) / name
            c = cv2.CascadeClassifier(str(path))
            if c.empty():
                raise FaceMapError("cannot load the OpenCV Haar cascade", path)
            self._cascades.append(c)
        self.min_neighbors = min_neighbors
        self.scale_factor = scale_factor
        self.max_side = max_side

    def detect(self, image: np.ndarray, max_faces: int = 3) -> np.ndarray:
        """(m, 4) boxes (x, y, w, h) as float, largest first; (0, 4) if none."""
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        if gray.dtype != np.uint8:
            gray = np.clip(gray, 0, 255).astype(np.uint8)
        h, w = gray.shape[:2]
        f = min(1.0, self.max_side / max(h, w))
        small = cv2.resize(gray, (round(w * f), round(h * f)), interpolation=cv2.INTER_AREA) if f < 1 else gray
        min_side = max(24, int(0.12 * min(small.shape[:2])))
        boxes: np.ndarray | tuple = ()
        for cascade in self._cascades:
            boxes = cascade.detectMultiScale(small, scaleFactor=self.scale_factor, minNeighbors=self.min_neighbors,
                                             minSize=(min_side, min_side))
            if len(boxes):
                break
        if len(boxes) == 0:
            return np.zeros((0, 4))
        boxes = np.asarray(boxes, dtype=np.float64) / f
        order = np.argsort(-boxes[:, 2] * boxes[:, 3])
        return boxes[order[:max_faces]]


def calibrate_detector(model: AppearanceModel, video: str | Path, landmarks: str | Path, every: int = 5,
                       max_frames: int = 200, detector: FaceDetector | None = None) -> BoxCalibration:
    """Measure the box -> shape mapping on a training take and store it in ``model.info["detector"]``.

    ``landmarks`` are the take's (stored) landmarks; only frames with exactly one
    detected face whose box contains both inter-ocular points are used. Falls back
    to the default calibration (and stores nothing) when fewer than 5 frames qualify.
    """
    from ..io.landmarks import read_landmarks_csv
    from ..io.video import VideoReader

    det = detector or FaceDetector()
    frames, pts = read_landmarks_csv(landmarks, allow_missing=True)
    by_frame = {int(f): i for i, f in enumerate(frames)}
    i0, i1 = model.scheme.inter_ocular
    rows = []
    for f, image in enumerate(VideoReader(video)):
        if f % every or f not in by_frame:
            continue
        eyes = pts[by_frame[f]][[i0, i1]]
        if not np.isfinite(eyes).all():
            continue
        boxes = det.detect(image, max_faces=2)
        if len(boxes) != 1:
            continue
        x, y, w, h = boxes[0]
        if not all(x <= e[0] <= x + w and y <= e[1] <= y + h for e in eyes):
            continue
        rows.append(BoxCalibration.measure(boxes[0], eyes))
        if len(rows) >= max_frames:
            break
    if len(rows) < 5:
        return BoxCalibration()
    dx, dy, k = (float(v) for v in np.median(np.array(rows), axis=0))
    cal = BoxCalibration(dx, dy, k, len(rows), "model")
    model.info["detector"] = cal.to_json()
    return cal


def model_calibration(model: AppearanceModel) -> BoxCalibration:
    """The model's stored calibration, or the default one."""
    return BoxCalibration.from_json(getattr(model, "info", {}).get("detector"))


__all__ = ["BoxCalibration", "DEFAULT_CALIBRATION", "FaceDetector", "calibrate_detector", "model_calibration"]
