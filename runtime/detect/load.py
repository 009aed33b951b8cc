"""Detector files -> detectors: ``load_detector`` (file -> detector of its kind), for every kind.

``load_detector(path, score_thr, nms_thr, device)`` is the one place that turns a detector file into a
detector. It opens the file and recognises its kind from what the file says about itself (docs/detectors.md):

1. a Part-HOE orientation model (``model_kind=part-hoe`` metadata or an ``orientation`` output) is refused
   with a message saying it goes to ``--model``;
2. ultralytics metadata (``author`` Ultralytics, or ``task`` + ``names`` + ``imgsz``) -> ``UltralyticsDetector``
   (runtime/detect/ultralytics.py; segmentation / pose / classification models and models without a person
   class are refused there);
3. MMDeploy's detection outputs ``dets`` [1, N, 5] + ``labels`` [1, N] -> ``RtmdetDetector``
   (runtime/detect/rtmdet.py);
4. ``model_kind=yolox`` metadata, or one 4-D input and one output [1, N, 5+C] with N the YOLOX anchor count of
   the input size -> ``YoloxDetector`` (runtime/detect/yolox.py);
5. anything else is refused with one line naming the file's inputs and outputs and the kinds known.

Every kind returns the same ``Detections``: frame pixels, a person score in [0, 1], highest first, after the
project's NMS and the clip to the frame (runtime/detect/base.py), so the tracker's thresholds mean the same
thing whichever file is given.
"""
from __future__ import annotations

from pathlib import Path

from runtime.contract import ORIENTATION, is_part_hoe
from runtime.detect.base import PersonDetector
from runtime.detect.rtmdet import RtmdetDetector, is_mmdeploy_end2end
from runtime.detect.ultralytics import UltralyticsDetector, is_ultralytics
from runtime.detect.yolox import YoloxDetector, num_anchors
from runtime.engine import Session, check_onnx_file, make_session, read_metadata
from runtime.errors import HoeError
from runtime.types import IoInfo

__all__ = ["KNOWN_KINDS", "check_detector_file", "detector_kind", "load_detector"]

KNOWN_KINDS = ("YOLOX (official release .onnx, output [1,N,85])",
               "ultralytics YOLO detect (yolo export format=onnx, with or without nms=True)",
               "RTMDet end2end.onnx (MMDeploy / rtmlib, outputs dets + labels)")


def load_detector(path, score_thr: float = 0.3, nms_thr: float = 0.45, device: str = "cpu",
                  shared_pool: bool = False, threads: int | None = None, auto_run=None) -> PersonDetector:
    """The detector for a detector file, opened on ``device``: its kind is recognised from the file (module
    docstring), or the file is refused with a HoeError saying what it is and which kinds are known.
    ``auto_run``: under ``device="auto"``, the pipeline's choices (``runtime.engine.session.make_session``)."""
    path = Path(path)
    check_detector_file(path)
    session = make_session(path, device, shared_pool=shared_pool, threads=threads, auto_run=auto_run)
    kind = detector_kind(session, path)
    cls = {"ultralytics": UltralyticsDetector, "rtmdet": RtmdetDetector}.get(kind)
    if cls is not None:
        return cls(path, score_thr=score_thr, nms_thr=nms_thr, session=session)
    return YoloxDetector(path, score_thr=score_thr, nms_thr=nms_thr, session=session)


def check_detector_file(path) -> None:
    """Refuse, before any engine sees it, a detector path that is missing, not an ONNX file, or a Part-HOE
    model (its metadata says so): one HoeError line each."""
    path = Path(path)
    if not path.is_file() and not path.is_dir():
        raise HoeError(f"detector model not found: {path} (expected one of: {'; '.join(KNOWN_KINDS)})")
    if path.is_file():
        check_onnx_file(path, "person detector")
        if is_part_hoe(read_metadata(path)):
            raise HoeError(f"{path} is a Part-HOE orientation model (model_kind=part-hoe), not a person detector; "
                           f"pass it as --model, and a detector as --detector (known kinds: {'; '.join(KNOWN_KINDS)})")


def detector_kind(session: Session, path) -> str:
    """``ultralytics``, ``rtmdet`` or ``yolox`` for a session's model (HoeError for any other file)."""
    meta = session.metadata()
    inputs, outputs = session.get_inputs(), session.get_outputs()
    out_names = [o.name for o in outputs]
    known = f"known kinds: {'; '.join(KNOWN_KINDS)}"
    if is_part_hoe(meta) or ORIENTATION in out_names:
        raise HoeError(f"{path} is a Part-HOE orientation model (outputs {out_names}), not a person detector; "
                       f"pass it as --model, and a detector as --detector ({known})")
    if is_ultralytics(meta):
        return "ultralytics"
    if is_mmdeploy_end2end(inputs, outputs):
        return "rtmdet"
    kind = meta.get("model_kind")
    if kind == "yolox" or (kind is None and _looks_like_yolox(inputs, outputs)):
        return "yolox"
    what = f"a {kind!r} model (metadata model_kind)" if kind else "not a detector this runtime knows"
    raise HoeError(f"{path} is {what}: inputs {_io(inputs)}, outputs {_io(outputs)}; {known}")


def _looks_like_yolox(inputs: list[IoInfo], outputs: list[IoInfo]) -> bool:
    """One image input and one output [1, N, 5+C] with N the YOLOX anchor count (or dynamic)."""
    if len(inputs) != 1 or len(outputs) != 1 or len(inputs[0].shape) != 4 or len(outputs[0].shape) != 3:
        return False
    ishape, oshape = list(inputs[0].shape), list(outputs[0].shape)
    if not (isinstance(oshape[2], int) and oshape[2] >= 6):
        return False
    if not isinstance(oshape[1], int) or not all(isinstance(d, int) for d in ishape[2:]):
        return True
    return oshape[1] == num_anchors((ishape[2], ishape[3]))


def _io(infos: list[IoInfo]) -> str:
    return ", ".join(f"{i.name} {list(i.shape)}" for i in infos) or "none"
