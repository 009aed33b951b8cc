"""What every person-detector kind shares: the one NMS, the clip to the frame, and the PersonSource plumbing.

The kinds (``runtime/detect/yolox.py`` YOLOX, ``runtime/detect/ultralytics.py``, ``runtime/detect/rtmdet.py``)
each turn a BGR uint8 frame into person rows ``x1, y1, x2, y2, score`` in frame pixels (``detect_array``); the
rest is the same for all of them and lives here, so the tracker's thresholds mean the same thing whatever
file the user gives:

- ``nms``: greedy single-class NMS with plain IoU (``runtime.geometry.box_iou_batch``, no "+1" pixel
  convention), as torchvision's ``nms`` which YOLOX, ultralytics and rtmlib all call: a box is dropped when
  its IoU with a kept, higher-scoring box exceeds the threshold; the kept indices come highest score first.
- ``finish``: NMS, then the clip of every corner to the frame's pixel centres ``[0, w-1] x [0, h-1]`` (the
  project's box contract, ``runtime/hoe/crop.py``'s edge flag reads it), rows highest score first.
- ``PersonDetector``: ``detector(frame)`` -> ``Detections`` (a ``runtime.types.PersonSource``; a BGR image is
  accepted too), ``detect``, ``warmup``. A kind writes ``prepare`` (frame -> feeds) and ``decode``.

``runtime.detect.yolox.nms`` is this function (re-exported there).
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from runtime.engine import Session, make_session
from runtime.geometry import box_iou_batch
from runtime.types import Detections, Frame

PAD_VALUE = 114  # the grey every one of these letterboxes pads with (YOLOX, ultralytics, rtmlib)


def nms(boxes: np.ndarray, scores: np.ndarray, thr: float) -> np.ndarray:
    """Greedy single-class NMS. Returns the kept indices, highest score first."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    keep = []
    while order.size:
        i = order[0]
        keep.append(i)
        rest = order[1:]
        order = rest[box_iou_batch(boxes[i], boxes[rest])[0] <= thr]
    return np.asarray(keep, dtype=np.int64)


def finish(boxes: np.ndarray, scores: np.ndarray, frame_hw: tuple[int, int], nms_thr: float) -> np.ndarray:
    """Frame-pixel person boxes (K, 4) and scores (K,) -> (M, 5) float32 rows after NMS and the clip to
    ``[0, w-1] x [0, h-1]``, highest score first."""
    boxes = np.asarray(boxes, dtype=np.float32).reshape(-1, 4)
    scores = np.asarray(scores, dtype=np.float32).reshape(-1)
    keep = nms(boxes, scores, nms_thr)
    h, w = frame_hw
    out = np.empty((len(keep), 5), dtype=np.float32)
    out[:, [0, 2]] = np.clip(boxes[keep][:, [0, 2]], 0, w - 1)
    out[:, [1, 3]] = np.clip(boxes[keep][:, [1, 3]], 0, h - 1)
    out[:, 4] = scores[keep]
    return out


def planes_to_tensor(canvas: np.ndarray, tables: np.ndarray, to_rgb: bool = False) -> np.ndarray:
    """Letterboxed uint8 (H, W, 3) -> float32 [1, 3, H, W] with ``tables[c][v]`` the value of level v of fed
    channel c (BGR -> RGB first when ``to_rgb``). A table computes each level once, exactly as the upstream
    formula does for a pixel (e.g. float32 v / 255, or float64 (v - mean) / std cast to float32)."""
    planes = cv2.split(canvas)
    if to_rgb:
        planes = planes[::-1]
    out = np.empty((1, 3, *canvas.shape[:2]), dtype=np.float32)
    for c in range(3):
        cv2.LUT(planes[c], tables[c], dst=out[0, c])
    return out


def check_image(image: np.ndarray) -> None:
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected a BGR image (H, W, 3), got shape {image.shape}")


class PersonDetector:
    """The PersonSource side of a detector kind. A kind sets ``session`` and ``output_names`` and writes
    ``prepare`` (frame -> model feeds + what decoding needs to know) and ``decode`` (model outputs -> person
    rows); ``detect_array`` runs the three steps, so a benchmark can time each one alone."""

    kind = "detector"  # the kind's name in messages and benchmarks
    session: Session
    output_names: list[str] | None = None  # None: every output, in the graph's order

    def _open(self, model_path, score_thr: float, nms_thr: float, device: str, session: Session | None,
              shared_pool: bool) -> None:
        """What every kind's constructor does first: the path, the thresholds, the session (made here on
        ``device`` unless one is given)."""
        self.model_path = Path(model_path)
        self.score_thr = float(score_thr)
        self.nms_thr = float(nms_thr)
        self.session = session or make_session(self.model_path, device, shared_pool=shared_pool)

    def prepare(self, image_bgr: np.ndarray) -> tuple[dict[str, np.ndarray], object]:
        raise NotImplementedError

    def decode(self, outputs: list[np.ndarray], ctx, frame_hw: tuple[int, int]) -> np.ndarray:
        raise NotImplementedError

    def detect_array(self, image_bgr: np.ndarray) -> np.ndarray:
        """The persons of a BGR uint8 image as an (N, 5) array x1, y1, x2, y2, score, highest score first."""
        feeds, ctx = self.prepare(image_bgr)
        return self.decode(self.session.run(self.output_names, feeds), ctx, image_bgr.shape[:2])

    def detect(self, image_bgr: np.ndarray) -> Detections:
        return Detections.from_array(self.detect_array(image_bgr))

    def __call__(self, frame: Frame | np.ndarray) -> Detections:
        return self.detect(frame.image if isinstance(frame, Frame) else frame)

    def warmup(self, frame_hw: tuple[int, int], runs: int = 2) -> None:
        self.session.prepare([1])
        for _ in range(runs):
            self.detect_array(np.zeros((*frame_hw, 3), np.uint8))
