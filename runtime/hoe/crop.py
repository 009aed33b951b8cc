"""Person crops for the HOE model, exactly as the reference test-time preprocessing
(docs/preprocessing_and_angles.md, "The crop").

box -> (center, scale): center = box middle; the box is widened or heightened to the model's aspect
(w/h = 192/256 = 0.75 at the official input size; always the model's own output_hw);
scale = [w, h] / 200 (HRNet's pixel_std) times a padding factor (1.25 for a
full-body box, 1.5 for the reference's lower-body crop). The affine is a pure scale + translation,
k = 192 / (200 * scale[0]); x' = 96 + k (x - cx); y' = 128 + k (y - cy) (HRNet/MEBOW, not UDP), warped
with INTER_LINEAR and a black border, then BGR -> RGB, /255, ImageNet mean/std, CHW float32.

Boxes that reach past the frame are the normal partial-observation case: the crop simply contains black
where the frame ends, and the pipeline flags the box ``cut_by_edge`` (``cut_by_edge_mask``). Degenerate boxes
(non-finite, zero or negative size) are dropped with a counted warning.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from runtime.contract import IMAGENET_MEAN_RGB, IMAGENET_STD_RGB, INPUT_HW

log = logging.getLogger(__name__)

PIXEL_STD = 200.0
FULL_BODY_PADDING = 1.25
LOWER_BODY_PADDING = 1.5
EDGE_MARGIN_PX = 2.0  # a box within this distance of the frame border counts as cut by the edge


@dataclass
class CropBatch:
    """Crops of the valid boxes of one frame, in the order of ``kept``."""

    images: np.ndarray  # (N, 3, H, W) float32, normalised model input
    kept: np.ndarray  # (N,) int, index of each crop's box in the input boxes
    dropped: int = 0  # degenerate boxes that were skipped


def center_scale_from_xywh(x: float, y: float, w: float, h: float, padding: float = FULL_BODY_PADDING,
                           aspect: float = INPUT_HW[1] / INPUT_HW[0]) -> tuple[np.ndarray, np.ndarray]:
    """The reference ``_xywh2cs``: box (top-left x, y, width, height) -> center, scale (in units of 200 px)."""
    center = np.array([x + 0.5 * w, y + 0.5 * h], dtype=np.float64)
    if w > aspect * h:
        h = w / aspect
    elif w < aspect * h:
        w = h * aspect
    scale = np.array([w / PIXEL_STD, h / PIXEL_STD], dtype=np.float64) * padding
    return center, scale


def center_scale_from_box(box_xyxy, padding: float = FULL_BODY_PADDING,
                          aspect: float = INPUT_HW[1] / INPUT_HW[0]) -> tuple[np.ndarray, np.ndarray]:
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    return center_scale_from_xywh(x1, y1, x2 - x1, y2 - y1, padding, aspect)


def lower_body_center_scale(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The reference's lower-body ("partial") crop from 23 annotated joints (x, y, v), or None if ineligible.

    Eligible when more than 8 of the 17 COCO body joints are labeled (v > 0) and at least 3 of the leg
    joints 11-16 are. Center = mean of the labeled leg joints 11-16; extent = bounding box of the labeled
    joints 11-22 (legs and feet), aspect-corrected; padding 1.5.
    """
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, 3)
    labeled = joints[:, 2] > 0
    if labeled[:17].sum() <= 8 or labeled[11:17].sum() < 3:
        return None
    legs = joints[11:17][labeled[11:17], :2]
    center = legs.mean(axis=0)
    lower = joints[11:23][labeled[11:23], :2]
    w = float(lower[:, 0].max() - lower[:, 0].min())
    h = float(lower[:, 1].max() - lower[:, 1].min())
    _, scale = center_scale_from_xywh(0.0, 0.0, w, h, LOWER_BODY_PADDING)
    return center, scale


def affine_matrix(center, scale, output_hw: tuple[int, int] = INPUT_HW) -> np.ndarray:
    """2x3 matrix mapping frame pixels to crop pixels (rotation 0, only scale[0] is used, as the reference)."""
    out_h, out_w = output_hw
    k = out_w / (PIXEL_STD * float(scale[0]))
    return np.array([[k, 0.0, out_w * 0.5 - k * float(center[0])],
                     [0.0, k, out_h * 0.5 - k * float(center[1])]], dtype=np.float64)


class Normalizer:
    """uint8 crops (N, H, W, 3) BGR -> float32 (N, 3, H, W) in the model's colour order and mean/std."""

    def __init__(self, mean=IMAGENET_MEAN_RGB, std=IMAGENET_STD_RGB, color_order: str = "RGB"):
        if color_order not in ("RGB", "BGR"):
            raise ValueError(f"color_order must be RGB or BGR, got {color_order!r}")
        mean = np.asarray(mean, dtype=np.float64)
        std = np.asarray(std, dtype=np.float64)
        # channel c of the output reads BGR channel src[c]
        self._src = [2, 1, 0] if color_order == "RGB" else [0, 1, 2]
        self._mul = (1.0 / (255.0 * std)).astype(np.float32)
        self._add = (-mean / std).astype(np.float32)

    def __call__(self, crops_bgr: np.ndarray) -> np.ndarray:
        n, h, w, _ = crops_bgr.shape
        out = np.empty((n, 3, h, w), dtype=np.float32)
        for c, src in enumerate(self._src):
            np.multiply(crops_bgr[..., src], self._mul[c], out=out[:, c])
            out[:, c] += self._add[c]
        return out


def valid_box_mask(boxes_xyxy: np.ndarray) -> np.ndarray:
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    finite = np.isfinite(b).all(axis=1)
    with np.errstate(invalid="ignore"):
        return finite & (b[:, 2] > b[:, 0]) & (b[:, 3] > b[:, 1])


def cut_by_edge_mask(boxes_xyxy, frame_hw: tuple[int, int], margin: float = EDGE_MARGIN_PX) -> np.ndarray:
    """(N,) bool: the box touches or crosses the frame border (within ``margin`` px): partial observation."""
    b = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    h, w = frame_hw
    return (b[:, 0] <= margin) | (b[:, 1] <= margin) | (b[:, 2] >= w - 1 - margin) | (b[:, 3] >= h - 1 - margin)


def warp_crops(image_bgr: np.ndarray, centers, scales, output_hw: tuple[int, int] = INPUT_HW):
    """Warp one uint8 crop per (center, scale). Returns crops (N, H, W, 3) uint8 and affines (N, 2, 3)."""
    out_h, out_w = output_hw
    n = len(centers)
    crops = np.empty((n, out_h, out_w, 3), dtype=np.uint8)
    affines = np.empty((n, 2, 3), dtype=np.float64)
    for i in range(n):
        m = affine_matrix(centers[i], scales[i], output_hw)
        affines[i] = m
        cv2.warpAffine(image_bgr, m, (out_w, out_h), dst=crops[i], flags=cv2.INTER_LINEAR,
                       borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0))
    return crops, affines


def crop_batch(image_bgr: np.ndarray, boxes_xyxy, normalizer: Normalizer | None = None,
               padding: float = FULL_BODY_PADDING, output_hw: tuple[int, int] = INPUT_HW) -> CropBatch:
    """Crop every valid box of a BGR frame into one normalised model batch (see the module docstring)."""
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3 or image_bgr.dtype != np.uint8:
        raise ValueError(f"expected a BGR uint8 image (H, W, 3), got {image_bgr.dtype} {image_bgr.shape}")
    boxes = np.asarray(boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    ok = valid_box_mask(boxes)
    dropped = int((~ok).sum())
    if dropped:
        log.warning("dropped %d degenerate box(es) (non-finite or zero/negative size)", dropped)
    kept = np.flatnonzero(ok)
    aspect = output_hw[1] / output_hw[0]
    centers, scales = [], []
    for b in boxes[kept]:
        c, s = center_scale_from_box(b, padding, aspect)
        centers.append(c)
        scales.append(s)
    crops, _ = warp_crops(image_bgr, centers, scales, output_hw)
    images = (normalizer or Normalizer())(crops)
    return CropBatch(images=images, kept=kept, dropped=dropped)
