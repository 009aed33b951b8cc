"""The YOLOX person detector (``load_detector`` in runtime/detect/load.py recognises the kind of a file).

YOLOX. The official files (Megvii-BaseDetection/YOLOX release 0.1.1rc0, and ``tools/export_onnx.py``
exports) take ``images`` float32 [1,3,S,S] (S = 416 for nano/tiny, 640 for s/m/l/x/darknet) and give
``output`` [1,N,85] *undecoded*: per anchor 4 raw box values, objectness (sigmoid), 80 class scores (sigmoid),
N = sum((S//s)^2 for s in 8, 16, 32). Everything below follows the YOLOX code, except the person-only
scoring (see ``postprocess``):

- Letterbox (``yolox/data/data_augment.py::preproc``): r = min(H/h, W/w); resize the frame to
  (int(w*r), int(h*r)) with INTER_LINEAR; paste it at the top-left of an H x W canvas filled with 114;
  keep OpenCV's BGR order and the raw 0..255 values (no /255, no mean/std); HWC -> CHW float32.
- Decode (``demo_utils.py::demo_postprocess``): anchors per stride s in (8, 16, 32), row-major within a
  level (y outer, x inner), levels in stride order; cx, cy = (raw_xy + (gx, gy)) * s; w, h = exp(raw_wh) * s.
- Person score = objectness * class-0 score. The demo's class-agnostic NMS takes the argmax class of each
  anchor, so a chair scoring a little above the person on the same anchor would hide the person; reading
  the person column directly cannot be beaten by another class.
- Single-class greedy NMS (``runtime.detect.base.nms``: plain IoU, no "+1" pixel convention, as
  torchvision's nms in the YOLOX torch path): a box is dropped when its IoU with a kept, higher-scoring box
  exceeds ``nms_thr``.
- Back to the frame: xyxy / r (no offset: the padding is only right and bottom), clipped to
  [0, w-1] x [0, h-1] (the demo does not clip).

Models with a class dimension other than 80 (e.g. 1-class person models: 5+1 channels) are accepted; the
person must be class 0. Pre- and post-processing are pure functions, separate from the session, so they can
be tested alone.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from runtime.contract import ORIENTATION, is_part_hoe
from runtime.detect.base import PAD_VALUE, PersonDetector, check_image, finish, nms
from runtime.engine import Session, make_session
from runtime.errors import HoeError

__all__ = ["PersonDetector", "YoloxDetector", "nms"]

STRIDES = (8, 16, 32)
PERSON_CLASS = 0


def letterbox(image: np.ndarray, input_hw: tuple[int, int]) -> tuple[np.ndarray, float]:
    """YOLOX ``preproc``: BGR uint8 (h, w, 3) -> (float32 [1, 3, H, W] raw 0..255 BGR, ratio r)."""
    check_image(image)
    in_h, in_w = input_hw
    h, w = image.shape[:2]
    r = min(in_h / h, in_w / w)
    new_w, new_h = int(w * r), int(h * r)
    canvas = np.full((in_h, in_w, 3), PAD_VALUE, dtype=np.uint8)
    resized = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR).astype(np.uint8)
    canvas[:new_h, :new_w] = resized
    tensor = np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], dtype=np.float32)
    return tensor, r


def num_anchors(input_hw: tuple[int, int]) -> int:
    """Number of anchors YOLOX produces for this input size (3549 at 416, 8400 at 640)."""
    return sum((input_hw[0] // s) * (input_hw[1] // s) for s in STRIDES)


def anchor_grid(input_hw: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(grid [N, 2] cell x, y; stride [N, 1]) in the YOLOX anchor order."""
    grids, strides = [], []
    for s in STRIDES:
        hs, ws = input_hw[0] // s, input_hw[1] // s
        ys, xs = np.meshgrid(np.arange(hs), np.arange(ws), indexing="ij")  # row-major: y outer, x inner
        grids.append(np.stack([xs.ravel(), ys.ravel()], axis=1))
        strides.append(np.full((hs * ws, 1), s))
    return np.concatenate(grids).astype(np.float32), np.concatenate(strides).astype(np.float32)


def decode_raw(raw: np.ndarray, input_hw: tuple[int, int]) -> np.ndarray:
    """Raw box channels [N, >=4] -> boxes cx, cy, w, h [N, 4] in letterboxed-input pixels (input untouched)."""
    raw = np.asarray(raw, dtype=np.float32).reshape(-1, raw.shape[-1])
    grid, stride = anchor_grid(input_hw)
    if len(raw) != len(grid):
        raise ValueError(f"raw output has {len(raw)} anchors, input size {input_hw} gives {len(grid)}")
    out = np.empty((len(raw), 4), dtype=np.float32)
    out[:, :2] = (raw[:, :2] + grid) * stride
    with np.errstate(over="ignore"):
        out[:, 2:4] = np.exp(raw[:, 2:4]) * stride
    return out


def postprocess(raw: np.ndarray, r: float, frame_hw: tuple[int, int], score_thr: float, nms_thr: float,
                input_hw: tuple[int, int] | None = None) -> np.ndarray:
    """Raw YOLOX output ([1, N, 5+C] or [N, 5+C]) -> persons (K, 5) x1, y1, x2, y2, score in frame pixels.

    ``input_hw`` is the model input size; when omitted it is taken as the square size whose anchor count
    equals N (416 -> 3549, 640 -> 8400). Rows are sorted by score, highest first.
    """
    raw = np.asarray(raw, dtype=np.float32)
    raw = raw.reshape(-1, raw.shape[-1])
    if raw.shape[1] < 6:
        raise ValueError(f"expected 5 + classes channels per anchor, got {raw.shape[1]}")
    if input_hw is None:
        input_hw = _square_size_for(len(raw))
    scores = raw[:, 4] * raw[:, 5 + PERSON_CLASS]
    cand = np.flatnonzero(scores >= score_thr)
    if cand.size == 0:
        return np.zeros((0, 5), dtype=np.float32)
    cxcywh = decode_raw(raw, input_hw)[cand]
    boxes = np.empty_like(cxcywh)
    boxes[:, :2] = cxcywh[:, :2] - 0.5 * cxcywh[:, 2:]
    boxes[:, 2:] = cxcywh[:, :2] + 0.5 * cxcywh[:, 2:]
    boxes /= r
    return finish(boxes, scores[cand], frame_hw, nms_thr)


def _square_size_for(n: int) -> tuple[int, int]:
    for size in range(32, 4096 + 1, 32):
        if num_anchors((size, size)) == n:
            return size, size
    raise ValueError(f"{n} anchors match no square YOLOX input size; pass input_hw")


class YoloxDetector(PersonDetector):
    """Person boxes from a YOLOX ONNX model (a PersonSource): ``detector(frame)`` -> Detections."""

    kind = "yolox"

    def __init__(self, model_path, score_thr: float = 0.3, nms_thr: float = 0.45, device: str = "cpu",
                 session: Session | None = None, shared_pool: bool = False):
        self.model_path = Path(model_path)
        self.score_thr = float(score_thr)
        self.nms_thr = float(nms_thr)
        if session is None:
            if not self.model_path.is_file():
                raise HoeError(f"detector model not found: {self.model_path} "
                               "(expected a YOLOX ONNX file such as yolox_nano.onnx)")
            session = make_session(self.model_path, device, shared_pool=shared_pool)
        self.session = session
        self.input_name, self.output_name, self.input_size = check_yolox_session(session, self.model_path)
        self.output_names = [self.output_name]

    def prepare(self, image_bgr: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        tensor, r = letterbox(image_bgr, self.input_size)
        return {self.input_name: tensor}, r

    def decode(self, outputs: list[np.ndarray], r: float, frame_hw: tuple[int, int]) -> np.ndarray:
        raw = outputs[0]
        n = num_anchors(self.input_size)
        if raw.ndim != 3 or raw.shape[1] != n:
            raise HoeError(f"{self.model_path}: the model returned output {list(raw.shape)}, "
                           f"expected [1, {n}, 85] for a YOLOX model at {self.input_size}")
        return postprocess(raw[0], r, frame_hw, self.score_thr, self.nms_thr, self.input_size)


def check_yolox_session(session: Session, path) -> tuple[str, str, tuple[int, int]]:
    """Check that a session holds a raw YOLOX detector. Returns (input name, output name, (H, W)).

    Raises HoeError saying what the file is and what was expected (e.g. a Part-HOE model given as detector).
    """
    expected = "expected a YOLOX detector: input [1,3,S,S] and output [1,N,85] (yolox_nano/tiny/s... .onnx)"
    meta = session.metadata()
    kind = meta.get("model_kind")
    inputs, outputs = session.get_inputs(), session.get_outputs()
    out_names = [o.name for o in outputs]
    if is_part_hoe(meta) or ORIENTATION in out_names:
        raise HoeError(f"{path} is a Part-HOE orientation model (outputs {out_names}); {expected}. "
                       "Pass it as --model, and a YOLOX file as --detector")
    if kind is not None and kind != "yolox":
        raise HoeError(f"{path} is a {kind!r} model (metadata model_kind); {expected}")
    if len(inputs) != 1 or len(outputs) != 1:
        raise HoeError(f"{path} has {len(inputs)} input(s) {[i.name for i in inputs]} and {len(outputs)} "
                       f"output(s) {out_names}; {expected}")
    ishape, oshape = list(inputs[0].shape), list(outputs[0].shape)
    ok_in = (len(ishape) == 4 and ishape[1] == 3 and all(isinstance(d, int) for d in ishape[2:])
             and ishape[2] % 32 == 0 and ishape[3] % 32 == 0 and ishape[2] > 0 and ishape[3] > 0
             and (ishape[0] == 1 or not isinstance(ishape[0], int)))
    if not ok_in:
        raise HoeError(f"{path} has input {inputs[0].name} {ishape}; {expected} with S a multiple of 32")
    input_hw = (int(ishape[2]), int(ishape[3]))
    n = num_anchors(input_hw)
    if len(oshape) == 3 and oshape[-1] == 5:
        raise HoeError(f"{path} has output {oshape} (detections with NMS inside, e.g. an MMDeploy end2end "
                       f"model, which load_detector reads as RTMDet when it has dets and labels); {expected}, "
                       "undecoded (the default of YOLOX tools/export_onnx.py)")
    ok_out = (len(oshape) == 3 and isinstance(oshape[-1], int) and oshape[-1] >= 6
              and (oshape[1] == n or not isinstance(oshape[1], int)))
    if not ok_out:
        raise HoeError(f"{path} has output {outputs[0].name} {oshape}; {expected} with N = {n} "
                       f"for input {input_hw[0]}x{input_hw[1]}")
    return inputs[0].name, outputs[0].name, input_hw
