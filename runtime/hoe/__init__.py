"""The hoe wing: tracks -> crops -> Part-HOE estimates -> the temporal filter.

contract.py is the ONNX file's contract (names, sizes, metadata) shared with ``export``; session.py is the
one place an engine is chosen (onnxruntime, and OpenVINO in openvino.py); crop.py cuts and normalises the
person crops; estimator.py runs the model and decodes its outputs; temporal.py filters the heading per
track. Details: docs/onnx_contract.md, docs/preprocessing_and_angles.md, docs/runtime.md.

Exports to the other wings: the engine seam (``Session``, ``make_session``, ``DEVICES``: the detectors run
on it too), the contract's ``ORIENTATION`` / ``is_part_hoe`` (a detector refuses a HOE file) and the crop's
``EDGE_MARGIN_PX`` (the robot frame uses the same edge rule); the default filter and HOE cadence
(``DEFAULT_TEMPORAL``, ``DEFAULT_HOE_SCHEDULE``: the live node's parameters default to them).
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing: runtime.metrics reads the contract without OpenCV or onnxruntime.
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "DEFAULT_HOE_SCHEDULE": "runtime.hoe.temporal_filters",
    "DEFAULT_TEMPORAL": "runtime.hoe.temporal_filters",
    "DEVICES": "runtime.hoe.session",
    "EDGE_MARGIN_PX": "runtime.hoe.crop",
    "ORIENTATION": "runtime.hoe.contract",
    "Session": "runtime.hoe.session",
    "is_part_hoe": "runtime.hoe.contract",
    "make_session": "runtime.hoe.session",
})
