"""The engine wing: an ONNX file -> a session that runs it (onnxruntime or OpenVINO), below detect and hoe.

session.py is the one place a session is made (``make_session(path, device)``: onnxruntime CPU/CUDA, OpenVINO
in openvino.py, ``auto`` in auto.py); auto.py chooses the fastest faithful (file, engine) pair for this CPU;
isa.py names the CPU's instruction-set class. The engine knows files only through the file contract
(the contract wing, runtime/contract/, below this one): auto.py reads a variant's fidelity verdicts there. Details:
docs/cpu_paths.md, docs/runtime.md.

Exports to the other wings: the engine seam (``Session``, ``make_session``, ``DEVICES``: the detectors and the
HOE estimator run on it; ``AutoRun``: one pipeline's ``--device auto`` choices, said in one line);
``check_onnx_file`` and ``read_metadata`` (onnx_file.py: a file's kind and metadata
read without an engine, so bad input is refused before any engine sees it); ``cache_dir`` (where the
probe cache lives: hoe-batch points each worker's there).
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing (OpenVINO is imported only when an OpenVINO session is made).
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "AutoRun": "runtime.engine.auto",
    "DEVICES": "runtime.engine.session",
    "cache_dir": "runtime.engine.auto",
    "Session": "runtime.engine.session",
    "check_onnx_file": "runtime.engine.onnx_file",
    "make_session": "runtime.engine.session",
    "read_metadata": "runtime.engine.onnx_file",
})
