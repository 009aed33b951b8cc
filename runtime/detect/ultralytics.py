"""Person detector for ultralytics YOLO detect models exported to ONNX (YOLOv8, YOLO11, ...; docs/detectors.md).

The files are what ``yolo export model=yolo11n.pt format=onnx`` writes (``ultralytics/engine/exporter.py``):

- input ``images`` float32 [1, 3, H, W], H x W = the export's ``imgsz`` (640 x 640 by default; strings when
  exported with ``dynamic=True``);
- one output ``output0``, either raw [1, 4 + nc, N] (per anchor cx, cy, w, h in input pixels, then the nc
  class scores already through a sigmoid; no objectness), or, exported with ``nms=True`` (and for the
  end-to-end heads of YOLOv10 / YOLO26), [1, max_det, 6] rows x1, y1, x2, y2, score, class in input pixels,
  zero rows after the last detection;
- metadata_props, each the ``str()`` of a Python value: ``author`` "Ultralytics", ``task`` ("detect",
  "segment", "pose", "obb", "classify"), ``names`` (a dict repr ``{0: 'person', 1: 'bicycle', ...}``),
  ``imgsz`` ("[640, 640]", height then width), ``stride``, ``batch``, ``args`` (a dict repr holding ``nms``).
  The metadata is read with ``ast.literal_eval`` (literals only, nothing is executed).

Every step follows ultralytics' own code; where this file departs, the line says why:

- Letterbox (``ultralytics/data/augment.py::LetterBox``, as the predictor builds it for an ONNX file:
  ``auto=False``, ``center=True``, ``scaleup=True``, padding 114, INTER_LINEAR): r = min(H/h, W/w); the content
  is resized to (max(round(w r), 1), max(round(h r), 1)) with Python's ``round``; dw, dh = (W - new_w) / 2,
  (H - new_h) / 2; top = round(dh - 0.1), bottom = round(dh + 0.1), left = round(dw - 0.1), right =
  round(dw + 0.1), so an odd pixel of padding goes to the bottom / right.
- Tensor (``ultralytics/engine/predictor.py::BasePredictor.preprocess``): BGR -> RGB, HWC -> CHW, float32 / 255.
- Raw output (``ultralytics/utils/ops.py::non_max_suppression``): boxes xywh -> xyxy (``xywh2xyxy``),
  candidates with score > ``score_thr``, NMS (torchvision's, as ``runtime.detect.base.nms``), at most
  ``MAX_DET`` = 300 boxes. Departure: the person score is the person column itself; ultralytics keeps each
  anchor's best class (``cls.max``) and filters by class afterwards, so a chair outscoring a person on the
  same anchor would hide the person (the YOLOX detector reads its person column for the same reason).
- ``nms=True`` output (the end-to-end branch of ``non_max_suppression``): rows with score > ``score_thr`` and
  class == person. The export has already run its own per-class NMS (IoU ``iou``, 0.7 by default) over each
  anchor's best class; the project's NMS is run again on the person rows so ``nms_thr`` means the same for
  every kind (a no-op when the export's IoU is at or below ``nms_thr``).
- Back to the frame (``ultralytics/utils/ops.py::scale_boxes`` with ``ratio_pad``, as ultralytics' validator
  calls it): subtract (left, top) of the letterbox, divide by r. The predictor instead recomputes the pad
  from the unrounded content size, round((W - w r) / 2 - 0.1), which for some frame sizes is one pixel off
  the pad the letterbox placed (e.g. 1000 x 751 into 640: top 79, recomputed 80); this file undoes the
  letterbox it applied.
- Clip: to the project's ``[0, w-1] x [0, h-1]`` (``clip_boxes`` clips to [0, w] x [0, h]; one contract for
  every kind, ``runtime/detect/base.py``).

Person = the class named ``person`` in ``names`` (class 0 of COCO); a model without one is refused, and so
is a segmentation, pose, OBB or classification model (its ``task`` says so). A dynamic-shape export is run at
its ``imgsz`` with the same full letterbox (ultralytics would pad such a file only to a multiple of
``stride``); a file exported with a fixed batch above 1 is refused.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass

import cv2
import numpy as np

from runtime.detect.base import PAD_VALUE, PersonDetector, check_image, finish, planes_to_tensor
from runtime.engine import Session
from runtime.errors import HoeError

MAX_DET = 300  # non_max_suppression's max_det (the predictor's default)
PERSON = "person"
UNIT_TABLES = np.tile(np.arange(256, dtype=np.float32) / np.float32(255), (3, 1))  # float32 v / 255 per level
EXPORT_HINT = "export a detect model with: yolo export model=yolo11n.pt format=onnx"


@dataclass(frozen=True)
class Letterbox:
    """Where a frame lands in the model input: scale r, content size and the padding on each side."""

    r: float
    new_hw: tuple[int, int]
    top: int
    bottom: int
    left: int
    right: int


def letterbox_geometry(frame_hw: tuple[int, int], input_hw: tuple[int, int]) -> Letterbox:
    """``LetterBox(auto=False, center=True)`` for a frame of (h, w) into an (H, W) input (module docstring)."""
    h, w = frame_hw
    in_h, in_w = input_hw
    r = min(in_h / h, in_w / w)
    new_w, new_h = max(round(w * r), 1), max(round(h * r), 1)
    dw, dh = (in_w - new_w) / 2, (in_h - new_h) / 2
    return Letterbox(r, (new_h, new_w), round(dh - 0.1), round(dh + 0.1), round(dw - 0.1), round(dw + 0.1))


def letterbox(image: np.ndarray, input_hw: tuple[int, int]) -> tuple[np.ndarray, Letterbox]:
    """BGR uint8 (h, w, 3) -> (float32 [1, 3, H, W] RGB / 255, its Letterbox)."""
    check_image(image)
    g = letterbox_geometry(image.shape[:2], input_hw)
    new_h, new_w = g.new_hw
    content = image if (new_h, new_w) == image.shape[:2] else cv2.resize(image, (new_w, new_h),
                                                                          interpolation=cv2.INTER_LINEAR)
    canvas = cv2.copyMakeBorder(content, g.top, g.bottom, g.left, g.right, cv2.BORDER_CONSTANT,
                                value=(PAD_VALUE,) * 3)
    return planes_to_tensor(canvas, UNIT_TABLES, to_rgb=True), g  # BGR -> RGB, HWC -> CHW, float32 / 255


def to_frame(boxes_xyxy: np.ndarray, g: Letterbox) -> np.ndarray:
    """Input-pixel xyxy boxes -> frame pixels: minus the letterbox's (left, top), divided by r (unclipped)."""
    out = np.asarray(boxes_xyxy, dtype=np.float32).reshape(-1, 4).copy()
    out[:, [0, 2]] -= g.left
    out[:, [1, 3]] -= g.top
    return out / np.float32(g.r)


def decode_raw(raw: np.ndarray, person: int, score_thr: float) -> tuple[np.ndarray, np.ndarray]:
    """Raw output [1, 4+nc, N] or [4+nc, N] -> (person boxes xyxy [K, 4] in input pixels, scores [K])."""
    pred = np.asarray(raw, dtype=np.float32)
    pred = pred.reshape(pred.shape[-2], pred.shape[-1])
    scores = pred[4 + person]
    cand = np.flatnonzero(scores > score_thr)
    cx, cy, bw, bh = (pred[i, cand] for i in range(4))
    boxes = np.stack([cx - bw / 2, cy - bh / 2, cx + bw / 2, cy + bh / 2], axis=1)
    return boxes.reshape(-1, 4), scores[cand]


def decode_nms(rows: np.ndarray, person: int, score_thr: float) -> tuple[np.ndarray, np.ndarray]:
    """``nms=True`` output [1, max_det, 6] or [max_det, 6] -> (person boxes xyxy in input pixels, scores)."""
    rows = np.asarray(rows, dtype=np.float32).reshape(-1, 6)
    keep = (rows[:, 4] > score_thr) & (np.rint(rows[:, 5]) == person)
    return rows[keep, :4], rows[keep, 4]


def postprocess(out: np.ndarray, g: Letterbox, frame_hw: tuple[int, int], person: int, score_thr: float,
                nms_thr: float, nms_export: bool) -> np.ndarray:
    """The model's output -> persons (K, 5) x1, y1, x2, y2, score in frame pixels, highest score first."""
    boxes, scores = (decode_nms if nms_export else decode_raw)(out, person, score_thr)
    return finish(to_frame(boxes, g), scores, frame_hw, nms_thr)[:MAX_DET]


def literal(meta: dict[str, str], key: str):
    """A metadata value as the Python literal the exporter wrote (None when absent or not a literal)."""
    try:
        return ast.literal_eval(meta[key])
    except (KeyError, ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        return None


def is_ultralytics(meta: dict[str, str]) -> bool:
    """True when a metadata map was written by ultralytics' exporter."""
    return meta.get("author", "").startswith("Ultralytics") or {"task", "names", "imgsz"} <= set(meta)


@dataclass(frozen=True)
class UltralyticsFile:
    """What an ultralytics detect file says about itself (checked by ``check_ultralytics_session``)."""

    input_name: str
    output_name: str
    input_hw: tuple[int, int]
    person: int  # index of the person class
    num_classes: int
    nms_export: bool  # output rows x1, y1, x2, y2, score, class (nms=True / end-to-end head)
    half: bool  # float16 input


def _names(meta: dict[str, str], path) -> dict[int, str]:
    names = literal(meta, "names")
    if isinstance(names, (list, tuple)):
        names = dict(enumerate(names))
    if not isinstance(names, dict) or not names or not all(isinstance(k, int) for k in names):
        raise HoeError(f"{path}: ultralytics metadata 'names' should be a dict of class names, got "
                       f"{meta.get('names', '')[:80]!r}; re-export the model ({EXPORT_HINT})")
    return {int(k): str(v) for k, v in names.items()}


def check_ultralytics_session(session: Session, path) -> UltralyticsFile:
    """Check that a session holds an ultralytics YOLO *detect* model with a person class (HoeError if not)."""
    meta = session.metadata()
    task = meta.get("task", "detect")
    if task != "detect":
        raise HoeError(f"{path} is an ultralytics {task} model (metadata task={task}); the person detector needs "
                       f"a detect model: {EXPORT_HINT}")
    names = _names(meta, path)
    persons = sorted(k for k, v in names.items() if v == PERSON)
    if not persons:
        shown = ", ".join(list(names.values())[:6]) + (", ..." if len(names) > 6 else "")
        raise HoeError(f"{path}: this ultralytics model has no 'person' class (its {len(names)} classes: "
                       f"{shown}); use a model trained with persons, e.g. the COCO yolo11n.pt")
    inputs, outputs = session.get_inputs(), session.get_outputs()
    if len(inputs) != 1 or len(outputs) != 1:
        raise HoeError(f"{path}: an ultralytics detect model has one input and one output, this one has "
                       f"{[i.name for i in inputs]} and {[o.name for o in outputs]}; {EXPORT_HINT}")
    ishape, oshape = list(inputs[0].shape), list(outputs[0].shape)
    if len(ishape) != 4 or ishape[1] != 3:
        raise HoeError(f"{path} has input {inputs[0].name} {ishape}; expected [1, 3, H, W] ({EXPORT_HINT})")
    if isinstance(ishape[0], int) and ishape[0] != 1:
        raise HoeError(f"{path} was exported with batch={ishape[0]}; export it with batch=1")
    input_hw = _input_hw(ishape, literal(meta, "imgsz"), path)
    nc = len(names)
    args = literal(meta, "args")
    declared = (isinstance(args, dict) and args.get("nms") is True) or literal(meta, "end2end") is True
    if len(oshape) != 3:
        raise HoeError(f"{path} has output {outputs[0].name} {oshape}; expected [1, 4+{nc}, N] or "
                       f"[1, max_det, 6] ({EXPORT_HINT})")
    # rows of 6: exported with nms=True, or an end-to-end head (YOLOv10-style), which says nms=False
    nms_export = declared or (oshape[2] == 6 and oshape[1] != 4 + nc)
    if nms_export and oshape[2] != 6:
        raise HoeError(f"{path} has output {oshape} but its metadata says nms=True (rows of 6 expected)")
    if not nms_export and isinstance(oshape[1], int) and oshape[1] != 4 + nc:
        raise HoeError(f"{path} has output {outputs[0].name} {oshape}, which does not fit its {nc} class names "
                       f"(expected [1, {4 + nc}, N])")
    return UltralyticsFile(inputs[0].name, outputs[0].name, input_hw, persons[0], nc, nms_export,
                           inputs[0].type == "tensor(float16)")


def _input_hw(ishape: list, imgsz, path) -> tuple[int, int]:
    """(H, W) from the input shape, or from ``imgsz`` where the export is dynamic."""
    if all(isinstance(d, int) and d > 0 for d in ishape[2:]):
        return int(ishape[2]), int(ishape[3])
    if isinstance(imgsz, int):
        imgsz = [imgsz, imgsz]
    if isinstance(imgsz, (list, tuple)) and len(imgsz) == 2 and all(isinstance(v, int) and v > 0 for v in imgsz):
        return int(imgsz[0]), int(imgsz[1])
    raise HoeError(f"{path} has a dynamic input {ishape} and no usable 'imgsz' metadata; export it without "
                   "dynamic=True or with imgsz=640")


class UltralyticsDetector(PersonDetector):
    """Person boxes from an ultralytics YOLO detect ONNX file (a PersonSource): ``detector(frame)`` -> Detections."""

    kind = "ultralytics"

    def __init__(self, model_path, score_thr: float = 0.3, nms_thr: float = 0.45, device: str = "cpu",
                 session: Session | None = None, shared_pool: bool = False):
        self._open(model_path, score_thr, nms_thr, device, session, shared_pool)
        self.file = check_ultralytics_session(self.session, self.model_path)
        self.input_size = self.file.input_hw
        self.kind = "ultralytics-nms" if self.file.nms_export else "ultralytics"
        self.output_names = [self.file.output_name]

    def prepare(self, image_bgr: np.ndarray) -> tuple[dict[str, np.ndarray], Letterbox]:
        tensor, g = letterbox(image_bgr, self.input_size)
        return {self.file.input_name: tensor.astype(np.float16) if self.file.half else tensor}, g

    def decode(self, outputs: list[np.ndarray], g: Letterbox, frame_hw: tuple[int, int]) -> np.ndarray:
        out = outputs[0]
        want = 6 if self.file.nms_export else 4 + self.file.num_classes
        if out.ndim != 3 or out.shape[-1 if self.file.nms_export else -2] != want:
            raise HoeError(f"{self.model_path}: the model returned output {list(out.shape)}, expected "
                           f"{'[1, max_det, 6]' if self.file.nms_export else f'[1, {want}, N]'}")
        return postprocess(out[0], g, frame_hw, self.file.person, self.score_thr, self.nms_thr, self.file.nms_export)
