"""Person detector for RTMDet exported by MMDeploy, the ``end2end.onnx`` rtmlib ships (docs/detectors.md).

The files: MMDeploy's ``tools/deploy.py`` with a ``detection_onnxruntime_*`` deploy config writes
``end2end.onnx`` with

- input ``input`` float32 [1, 3, H, W] (static, e.g. 640 x 640, or 320 x 320 for rtmdet-nano; or dynamic
  ``batch``, ``height``, ``width``);
- outputs ``dets`` float32 [1, N, 5] (x1, y1, x2, y2, score in input pixels, after the NMS MMDeploy builds
  into the graph: per class, at most ``keep_top_k`` rows, highest score first) and ``labels`` int64 [1, N]
  (the class of each row: 0 = person in COCO and in rtmlib's person-only models);
- no metadata. The SDK files beside it (rtmlib's zips hold ``pipeline.json``, ``deploy.json``,
  ``detail.json``) describe the preprocessing.

Every step follows rtmlib (``rtmlib/tools/object_detection/rtmdet.py`` and ``rtmlib/tools/base.py``); where
this file departs, the line says why:

- Letterbox (``RTMDet.preprocess``): an H x W canvas of 114; ratio = min(H/h, W/w); the frame resized to
  (int(w ratio), int(h ratio)), truncated, with INTER_LINEAR, and pasted at the top-left (padding right and
  bottom only).
- Normalisation (same function; the values of mmdet's RTMDet ``data_preprocessor``): (pixel - mean) / std per
  channel, in the frame's BGR order (``bgr_to_rgb=False``), mean (103.53, 116.28, 123.675), std (57.375,
  57.12, 58.395); the padding is normalised like the image (it is pasted before). Computed in float64 and cast
  to float32 as rtmlib does (here through a 256-entry table per channel, the same numbers). HWC -> CHW
  (``BaseTool.inference``). Departure: when MMDeploy's SDK ``pipeline.json`` lies next to the file, its
  ``Normalize`` step (mean, std, to_rgb; none = raw pixels) and ``Pad`` value are used, because the ONNX file
  says nothing about its normalisation and the MMDeploy YOLOX files rtmlib also ships have the same inputs
  and outputs but take raw pixels.
- Input size: the file's static H x W; for a dynamic input, the ``Resize`` size of ``pipeline.json`` when it
  is square, else 640 x 640 (rtmlib's default ``model_input_size``).
- Decode (``RTMDet.postprocess``, the branch for a model with NMS inside): boxes = dets[:, :4] / ratio,
  score = dets[:, 4], rows kept when score >= ``score_thr``, then NMS (``runtime.detect.base.nms``, as
  rtmlib's ``nms``). Departures: rtmlib ignores ``labels`` (its models are person-only); rows whose label is
  not the person (0) are dropped here, so an 80-class COCO RTMDet gives persons only. Boxes are clipped to
  the frame (rtmlib does not clip), the contract of every kind (``runtime/detect/base.py``).
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from runtime.detect.base import PAD_VALUE, PersonDetector, check_image, finish, planes_to_tensor
from runtime.engine import Session
from runtime.errors import HoeError, first_line
from runtime.types import IoInfo

RTMDET_MEAN_BGR = (103.53, 116.28, 123.675)
RTMDET_STD_BGR = (57.375, 57.12, 58.395)
DEFAULT_INPUT_HW = (640, 640)  # rtmlib's RTMDet model_input_size
PERSON_LABEL = 0
DETS, LABELS = "dets", "labels"
SDK_PIPELINE = "pipeline.json"  # MMDeploy SDK preprocessing description, next to end2end.onnx
MAX_PIPELINE_BYTES = 1 << 20


@dataclass(frozen=True)
class Preprocess:
    """Normalisation and padding of the input (rtmlib's RTMDet defaults, or the SDK pipeline.json)."""

    mean: tuple[float, float, float] = RTMDET_MEAN_BGR  # in the order the channels are fed (see to_rgb)
    std: tuple[float, float, float] = RTMDET_STD_BGR
    to_rgb: bool = False  # swap the frame's BGR to RGB before normalising
    pad: tuple[float, float, float] = (PAD_VALUE,) * 3
    size_hw: tuple[int, int] | None = None  # the SDK Resize size (used for a dynamic input only)
    source: str = "rtmlib RTMDet defaults"

    def tables(self) -> np.ndarray:
        """[3, 256] float32: the normalised value of each uint8 level per fed channel (float64, then cast)."""
        levels = np.arange(256, dtype=np.float64)
        return np.stack([(levels - m) / s for m, s in zip(self.mean, self.std)]).astype(np.float32)


def letterbox(image: np.ndarray, input_hw: tuple[int, int], pre: Preprocess = Preprocess(),
              tables: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """rtmlib ``RTMDet.preprocess``: BGR uint8 (h, w, 3) -> (float32 [1, 3, H, W] normalised, ratio)."""
    check_image(image)
    in_h, in_w = input_hw
    h, w = image.shape[:2]
    ratio = min(in_h / h, in_w / w)
    new_w, new_h = max(int(w * ratio), 1), max(int(h * ratio), 1)  # truncated (>= 1 px for a sliver frame)
    content = image if (new_h, new_w) == (h, w) else cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    pad = tuple(float(v) for v in np.clip(np.round(pre.pad), 0, 255))  # the canvas is uint8, as rtmlib's
    canvas = cv2.copyMakeBorder(content, 0, in_h - new_h, 0, in_w - new_w, cv2.BORDER_CONSTANT, value=pad)
    return planes_to_tensor(canvas, pre.tables() if tables is None else tables, pre.to_rgb), ratio


def postprocess(dets: np.ndarray, labels: np.ndarray, ratio: float, frame_hw: tuple[int, int], score_thr: float,
                nms_thr: float) -> np.ndarray:
    """``dets`` [1, N, 5] / [N, 5] and ``labels`` [1, N] / [N] -> persons (K, 5) in frame pixels, highest first."""
    dets = np.asarray(dets, dtype=np.float32).reshape(-1, 5)
    labels = np.asarray(labels).reshape(-1)
    if len(labels) != len(dets):
        raise ValueError(f"{len(dets)} dets but {len(labels)} labels")
    keep = (labels == PERSON_LABEL) & (dets[:, 4] >= score_thr)
    boxes = dets[keep, :4] / np.float32(ratio)
    return finish(boxes, dets[keep, 4], frame_hw, nms_thr)


def is_mmdeploy_end2end(inputs: list[IoInfo], outputs: list[IoInfo]) -> bool:
    """True for MMDeploy's detection interface: outputs ``dets`` [B, N, 5] and ``labels`` [B, N]."""
    names = [o.name for o in outputs]
    if DETS in names and LABELS in names:
        return True
    shapes = [list(o.shape) for o in outputs]
    return len(shapes) == 2 and len(shapes[0]) == 3 and shapes[0][-1] == 5 and len(shapes[1]) == 2


def _three(v, what: str, path) -> tuple[float, float, float]:
    vals = [v] * 3 if isinstance(v, (int, float)) else list(v) if isinstance(v, (list, tuple)) else []
    if len(vals) != 3 or not all(isinstance(x, (int, float)) and math.isfinite(x) for x in vals):
        raise HoeError(f"{path}: {what} should be three numbers, got {v!r}")
    return float(vals[0]), float(vals[1]), float(vals[2])


def read_sdk_pipeline(model_path: Path) -> Preprocess | None:
    """The preprocessing of MMDeploy's ``pipeline.json`` beside the model, or None when there is none."""
    path = Path(model_path).with_name(SDK_PIPELINE)
    if not path.is_file():
        return None
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read(MAX_PIPELINE_BYTES + 1)
        if len(text) > MAX_PIPELINE_BYTES:
            raise ValueError(f"larger than {MAX_PIPELINE_BYTES} bytes")
        tasks = json.loads(text)["pipeline"]["tasks"]
        transforms = next(t for t in tasks if t.get("module") == "Transform")["transforms"]
        by_type = {}
        for t in transforms:
            by_type.setdefault(t.get("type"), []).append(t)
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError, StopIteration) as e:
        raise HoeError(f"{path} is not an MMDeploy SDK pipeline ({first_line(e)}); fix or remove it to use "
                       "rtmlib's RTMDet preprocessing") from None
    norm = (by_type.get("Normalize") or [None])[0]
    mean, std, to_rgb = (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), False  # no Normalize step: raw pixels
    if norm is not None:
        mean, std = _three(norm.get("mean"), "Normalize mean", path), _three(norm.get("std"), "Normalize std", path)
        to_rgb = bool(norm.get("to_rgb", False))
        if min(std) <= 0:
            raise HoeError(f"{path}: Normalize std must be positive, got {list(std)}")
    pad = (PAD_VALUE,) * 3
    for t in by_type.get("Pad", []):
        if "pad_val" in t:
            val = t["pad_val"].get("img", PAD_VALUE) if isinstance(t["pad_val"], dict) else t["pad_val"]
            pad = _three(val, "Pad pad_val", path)
            break
    size = None
    for t in by_type.get("Resize", []):
        s = t.get("size")
        if isinstance(s, (list, tuple)) and len(s) == 2 and all(isinstance(v, int) and v > 0 for v in s):
            size = (int(s[0]), int(s[1]))
    return Preprocess(mean, std, to_rgb, pad, size, source=str(path))


@dataclass(frozen=True)
class RtmdetFile:
    input_name: str
    input_hw: tuple[int, int]
    pre: Preprocess


def check_rtmdet_session(session: Session, path) -> RtmdetFile:
    """Check that a session holds an MMDeploy end2end detector (HoeError saying what is wrong if not)."""
    inputs, outputs = session.get_inputs(), session.get_outputs()
    names = [o.name for o in outputs]
    expected = "expected MMDeploy's end2end.onnx: input [1, 3, H, W], outputs dets [1, N, 5] and labels [1, N]"
    named = DETS in names and LABELS in names  # further outputs (an instance model's masks) are not read
    if len(inputs) != 1 or not (named or len(outputs) == 2) or not is_mmdeploy_end2end(inputs, outputs):
        raise HoeError(f"{path} has inputs {[i.name for i in inputs]} and outputs {names}; {expected}")
    ishape = list(inputs[0].shape)
    if len(ishape) != 4 or ishape[1] != 3 or (isinstance(ishape[0], int) and ishape[0] != 1):
        raise HoeError(f"{path} has input {inputs[0].name} {ishape}; {expected}")
    pre = read_sdk_pipeline(Path(path)) or Preprocess()
    if all(isinstance(d, int) and d > 0 for d in ishape[2:]):
        input_hw = (int(ishape[2]), int(ishape[3]))
    elif pre.size_hw is not None and pre.size_hw[0] == pre.size_hw[1]:
        input_hw = pre.size_hw
    else:
        input_hw = DEFAULT_INPUT_HW
    return RtmdetFile(inputs[0].name, input_hw, pre)


class RtmdetDetector(PersonDetector):
    """Person boxes from an MMDeploy RTMDet ``end2end.onnx`` (a PersonSource): ``detector(frame)`` -> Detections."""

    kind = "rtmdet"

    def __init__(self, model_path, score_thr: float = 0.3, nms_thr: float = 0.45, device: str = "cpu",
                 session: Session | None = None, shared_pool: bool = False):
        self._open(model_path, score_thr, nms_thr, device, session, shared_pool)
        self.file = check_rtmdet_session(self.session, self.model_path)
        self.input_size = self.file.input_hw
        self._tables = self.file.pre.tables()
        named = {DETS, LABELS} <= {o.name for o in self.session.get_outputs()}
        self.output_names = [DETS, LABELS] if named else None  # unnamed: graph order, dets first (checked)

    def prepare(self, image_bgr: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
        tensor, ratio = letterbox(image_bgr, self.input_size, self.file.pre, self._tables)
        return {self.file.input_name: tensor}, ratio

    def decode(self, outputs: list[np.ndarray], ratio: float, frame_hw: tuple[int, int]) -> np.ndarray:
        dets, labels = outputs
        if dets.ndim != 3 or dets.shape[-1] != 5 or labels.shape[:2] != dets.shape[:2]:
            raise HoeError(f"{self.model_path}: the model returned dets {list(dets.shape)} and labels "
                           f"{list(labels.shape)}, expected [1, N, 5] and [1, N]")
        return postprocess(dets[0], labels[0], ratio, frame_hw, self.score_thr, self.nms_thr)
