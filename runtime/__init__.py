"""Part-HOE edge runtime: onnxruntime (or OpenVINO) only, never torch.

One frame flows one way through the wings (each a package named for its stage):
frames (io/sources.py, ros/bag_source.py) -> detections (detect/: a detector file or boxes from outside)
-> tracks (track/) -> crops and HOE estimates (hoe/crop.py, hoe/estimator.py) -> the heading filter
(heading/) -> the robot frame (robot/) -> outputs (io/writers.py, ros/).
pipeline.py composes the stages, stream.py runs the frame loop; the engine wing (engine/) runs every ONNX file;
cli.py is ``hoe-infer``, ros/node.py ``hoe-ros2``. The map with the seams: docs/runtime.md.
"""


def lazy_exports(package: str, exports: dict[str, str]):
    """A wing's exports that load their module on first use (PEP 562): ``__getattr__, __all__ =
    lazy_exports(__name__, {name: module})``, so importing one name does not import the whole wing."""
    import importlib

    def __getattr__(name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(exports[name]), name)

    return __getattr__, sorted(exports)
