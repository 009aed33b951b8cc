"""The detect wing: frames -> person boxes (``Detections``).

Every kind implements the ``PersonSource`` protocol (runtime/types.py): ``load_detector`` (load.py) opens an
ONNX detector file and recognises its kind (YOLOX, ultralytics in ultralytics.py, RTMDet/MMDeploy in
rtmdet.py; shared letterbox, NMS and clip in base.py); ``ExternalBoxes`` (boxes.py) reads boxes made outside
(``--boxes``). Details: docs/detectors.md.

Exports ``ExternalBoxes`` (the live ROS node reads a robot's own boxes with it); the hall (pipeline.py, cli.py)
uses load_detector (load.py) and ExternalBoxes.
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing: runtime.metrics reads the contract without OpenCV or onnxruntime.
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "ExternalBoxes": "runtime.detect.boxes",
})
