"""The hoe wing: tracks -> crops -> Part-HOE estimates (the heading filter that follows is the heading wing).

The file's contract (names, sizes, metadata) is the contract wing (runtime/contract/) and the engines the engine wing
(runtime/engine/), both below this wing; crop.py cuts and normalises the person crops; estimator.py runs the
model on an engine session and decodes its outputs; schedule.py decides which persons get HOE on a frame.
Details: docs/onnx_contract.md, docs/preprocessing_and_angles.md, docs/runtime.md.

Exports to the other wings: the crop's ``EDGE_MARGIN_PX`` (the robot frame uses the same edge rule); the
default HOE cadence (``DEFAULT_HOE_SCHEDULE``: the live node's parameter defaults to it).
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing.
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "DEFAULT_HOE_SCHEDULE": "runtime.hoe.schedule",
    "EDGE_MARGIN_PX": "runtime.hoe.crop",
})
