"""A stand-in for an official YOLOX ONNX detector, built with onnx.helper (no torch, no download).

``build_yolox_stub(path, input_size=416, persons=[(x1, y1, x2, y2, score)])`` writes a valid ONNX model with
the official interface: input ``images`` float32 [1, 3, S, S] and output ``output`` float32 [1, N, 85],
N = sum((S//s)^2 for s in 8, 16, 32) (3549 at 416, 8400 at 640). The output is *undecoded*, exactly the
layout the YOLOX head exports (4 raw box values, objectness, 80 class scores per anchor, anchors row-major
per stride 8, 16, 32), so a correct detector decodes the requested person boxes back.

The raw output is a constant tensor plus ``0 * mean(images)``: the graph reads its input (the input shape is
checked by onnxruntime on every call) but the answer does not depend on the image, so every frame gives the
same boxes. Each requested box is written into one anchor: the stride is chosen from the box size, the
cell is the one holding the box centre, raw_xy = centre/stride - cell, raw_wh = log(size/stride),
objectness = the requested score and the person class = 1.0, so objectness * person = score. Every other
anchor has objectness ``background`` (0 by default).

Boxes are in letterboxed-input pixels, or in the pixels of a frame of size ``frame_hw`` (the YOLOX ratio
r = min(S/h, S/w) is then applied for you), so a test can place a person at a known frame position:

    build_yolox_stub(tmp_path / "det.onnx", 416, persons=[(100, 50, 180, 290, 0.9)], frame_hw=(240, 320))
    YoloxDetector(tmp_path / "det.onnx").detect_array(frame)   # -> [[100, 50, 180, 290, 0.9]] (to float precision)

``raw_output(...)`` gives the same tensor as a NumPy array, and ``encode_anchor`` writes one anchor, for
tests that want to feed the post-processing directly.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
from onnx import TensorProto, helper, numpy_helper

from bench.detector_standins import save_graph

STRIDES = (8, 16, 32)


def num_anchors(input_size: int) -> int:
    return sum((input_size // s) ** 2 for s in STRIDES)


def anchor_index(input_size: int, stride: int, gx: int, gy: int) -> int:
    """Row of the YOLOX output for cell (gx, gy) of the level with this stride."""
    offset = 0
    for s in STRIDES:
        n = input_size // s
        if s == stride:
            if not (0 <= gx < n and 0 <= gy < n):
                raise ValueError(f"cell ({gx}, {gy}) outside the {n}x{n} grid of stride {s}")
            return offset + gy * n + gx
        offset += n * n
    raise ValueError(f"stride {stride} not in {STRIDES}")


def stride_for(w: float, h: float) -> int:
    """The level a box of this size is written to (only affects which anchor holds it)."""
    m = max(w, h)
    return 8 if m < 64 else 16 if m < 128 else 32


def encode_anchor(raw: np.ndarray, input_size: int, box_xyxy: Sequence[float], obj: float,
                  cls_scores: dict[int, float], stride: int | None = None) -> int:
    """Write one box (input pixels) into the anchor holding its centre. Returns the anchor row.

    ``cls_scores`` maps class index -> class probability (class 0 is the person); classes not given are 0.
    An earlier box in the same anchor is overwritten.
    """
    x1, y1, x2, y2 = (float(v) for v in box_xyxy)
    w, h = x2 - x1, y2 - y1
    if w <= 0 or h <= 0:
        raise ValueError(f"box {box_xyxy} has no area")
    cx, cy = 0.5 * (x1 + x2), 0.5 * (y1 + y2)
    s = stride or stride_for(w, h)
    gx, gy = int(np.floor(cx / s)), int(np.floor(cy / s))
    row = anchor_index(input_size, s, gx, gy)
    raw[row, 0] = cx / s - gx
    raw[row, 1] = cy / s - gy
    raw[row, 2] = np.log(w / s)
    raw[row, 3] = np.log(h / s)
    raw[row, 4] = obj
    raw[row, 5:] = 0.0
    for c, p in cls_scores.items():
        raw[row, 5 + c] = p
    return row


def raw_output(input_size: int = 416, persons: Iterable[Sequence[float]] = (),
               others: Iterable[Sequence[float]] = (), frame_hw: tuple[int, int] | None = None,
               num_classes: int = 80, background: float = 0.0) -> np.ndarray:
    """The stub's output tensor [N, 5 + num_classes] (see the module docstring).

    persons: (x1, y1, x2, y2, score); others: (x1, y1, x2, y2, score, class) for non-person anchors.
    """
    raw = np.zeros((num_anchors(input_size), 5 + num_classes), dtype=np.float32)
    raw[:, 4] = background
    r = 1.0 if frame_hw is None else min(input_size / frame_hw[0], input_size / frame_hw[1])
    used: set[int] = set()
    items = [(p[:4], p[4], {0: 1.0}) for p in persons] + [(o[:4], o[4], {int(o[5]): 1.0}) for o in others]
    for box, score, cls in items:
        scaled = [float(v) * r for v in box]
        s = _free_stride(input_size, scaled, used)
        used.add(encode_anchor(raw, input_size, scaled, float(score), cls, stride=s))
    return raw


def _cell(box, s):
    return int(np.floor(0.5 * (box[0] + box[2]) / s)), int(np.floor(0.5 * (box[1] + box[3]) / s))


def _free_stride(input_size, box, used) -> int:
    """A stride whose anchor for this box centre is still free (the size-based one first)."""
    first = stride_for(box[2] - box[0], box[3] - box[1])
    for s in (first,) + tuple(x for x in STRIDES if x != first):
        if anchor_index(input_size, s, *_cell(box, s)) not in used:
            return s
    raise ValueError(f"no free anchor for box {box}: boxes too close together")


def build_yolox_stub(path, input_size: int = 416, persons: Iterable[Sequence[float]] = (),
                     others: Iterable[Sequence[float]] = (), frame_hw: tuple[int, int] | None = None,
                     num_classes: int = 80, background: float = 0.0, dynamic_batch: bool = False,
                     metadata: dict[str, str] | None = None, opset: int = 11) -> Path:
    """Write the stub YOLOX model to ``path`` and return the path (arguments as in ``raw_output``)."""
    raw = raw_output(input_size, persons, others, frame_hw, num_classes, background)
    n = len(raw)
    batch = "batch" if dynamic_batch else 1
    nodes = [
        helper.make_node("ReduceMean", ["images"], ["m_hw"], axes=[2, 3], keepdims=0),  # [B, 3]
        helper.make_node("ReduceMean", ["m_hw"], ["m"], axes=[1], keepdims=1),  # [B, 1]
        helper.make_node("Unsqueeze", ["m"], ["m3"], axes=[2]),  # [B, 1, 1]
        helper.make_node("Mul", ["m3", "zero"], ["z"]),
        helper.make_node("Add", ["z", "raw"], ["output"]),  # [B, N, 5+C]
    ]
    graph = helper.make_graph(
        nodes, "yolox_stub",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [batch, 3, input_size, input_size])],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, [batch, n, 5 + num_classes])],
        initializer=[numpy_helper.from_array(raw[None], "raw"),
                     numpy_helper.from_array(np.zeros((), np.float32), "zero")])
    return save_graph(graph, path, opset, metadata, producer="parthoe-edge tests (yolox stub)", ir_version=7)
