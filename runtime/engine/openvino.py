"""Optional OpenVINO backend: the same ONNX files on Intel's CPU runtime, which uses AMX / AVX-512 VNNI.

Why: on this project's CPU (Sapphire-Rapids-class, 2 cores) OpenVINO runs the static int8 (QDQ) Part-HOE
file several times faster than onnxruntime runs any variant (docs/history/latency.md), because its CPU
plugin executes int8 and bf16 matrix work on the AMX tiles, which onnxruntime's CPU provider does not.
It is an optional extra (``pip install openvino``); nothing in the runtime needs it.

``OpenVinoSession`` implements ``runtime.engine.session.Session`` (inputs, outputs, metadata, provider, ``run``,
``prepare``), so the detector and the HOE estimator take it like an onnxruntime session; it is chosen by
``runtime.engine.session.make_session(path, "openvino")`` and nowhere else. This module imports openvino only when a
session is made, and imports nothing from the rest of the runtime but its errors and types (no import circle).

Precision: OpenVINO's CPU plugin silently runs fp32 models in bf16 on CPUs with AMX-BF16 unless told
otherwise. Here the default is the file's own precision: ``precision=None`` asks for f32 arithmetic for
the non-quantized parts ("f32"); pass ``precision="bf16"`` to allow bf16 (faster, measured drift in
docs/history/latency.md). Quantized (QDQ) layers run in int8 either way.

Shapes and memory: a model compiled for one fixed batch size runs a little faster than a dynamic one, but
every compilation holds its own repacked weights (tens of MB for the int8 ViT-S file; figures in
bench/README.md, "OpenVINO memory"). With one static compilation per person count, memory grows with the
number of persons ever seen at once. So by default only batch 1 (one person, the latency-critical case) gets a
static compilation, and one dynamic-batch compilation serves every other size: memory stays bounded whatever
the number of persons. ``max_static_batches=k`` compiles the first k sizes seen statically (0: dynamic only).
``prepare(batch_sizes)`` compiles ahead what a stream will need, so no frame pays the compile time.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from runtime.errors import HoeError, first_line
from runtime.types import IoInfo

PROVIDER = "OpenVINO-CPU"
DEFAULT_STATIC_BATCHES = 1  # static compilations kept besides the dynamic one (see "Shapes and memory")
PRECISIONS = (None, "f32", "bf16")
_OV_TYPES = {"f32": "tensor(float)", "f16": "tensor(float16)", "i64": "tensor(int64)", "i32": "tensor(int32)",
             "u8": "tensor(uint8)"}


def openvino_available() -> bool:
    """True when the openvino package can be imported."""
    try:
        import openvino  # noqa: F401
    except ImportError:
        return False
    return True


def _import_openvino():
    try:
        import openvino as ov
    except ImportError:
        raise HoeError("the OpenVINO backend needs the openvino package: pip install openvino "
                       "(or use the default onnxruntime backend)") from None
    return ov


def _io_info(port) -> IoInfo:
    dims = [d.get_length() if d.is_static else "N" for d in port.get_partial_shape()]
    et = port.get_element_type().get_type_name()
    return IoInfo(name=port.get_any_name(), shape=dims, type=_OV_TYPES.get(et, f"tensor({et})"))


def _metadata(model) -> dict[str, str]:
    """The ONNX ``metadata_props``: OpenVINO keeps them in the model's rt_info under ``framework``."""
    info = model.get_rt_info()
    if "framework" not in info:
        return {}
    props = info["framework"]
    props = props.astype(dict) if hasattr(props, "astype") else props
    return {str(k): model.get_rt_info(["framework", str(k)]).astype(str) for k in props}


class OpenVinoSession:
    """An ONNX file compiled by OpenVINO for the CPU, behind onnxruntime's session interface."""

    def __init__(self, path: str | Path, threads: int | None = None, precision: str | None = None,
                 max_static_batches: int = DEFAULT_STATIC_BATCHES):
        if precision not in PRECISIONS:
            raise HoeError(f"OpenVINO precision must be one of f32, bf16 (or None), got {precision!r}")
        ov = _import_openvino()
        self.path = Path(path)
        if not self.path.is_file():
            raise HoeError(f"model not found: {self.path}")
        self._core = ov.Core()
        try:
            self._model = self._core.read_model(str(self.path))
        except Exception as e:  # OpenVINO raises RuntimeError subclasses for unreadable files
            raise HoeError(f"{self.path} could not be opened as an ONNX model by OpenVINO: {first_line(e)}") \
                from None
        self.precision = precision or "f32"
        self.config = {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1,
                       "INFERENCE_PRECISION_HINT": self.precision}
        if threads:
            self.config["INFERENCE_NUM_THREADS"] = int(threads)
        self._inputs = [_io_info(p) for p in self._model.inputs]
        self._outputs = [_io_info(p) for p in self._model.outputs]
        self._meta = _metadata(self._model)
        self.max_static_batches = max_static_batches
        self._requests: dict[int | None, object] = {}  # batch size (None = dynamic) -> infer request
        self._batch_dynamic = len(self._inputs) == 1 and isinstance(self._inputs[0].shape[0], str)
        if not self._batch_dynamic:
            self._request(None)  # a fixed-shape model: compile it now, as onnxruntime would

    # --- runtime.engine.session.Session -------------------------------------------------------------------------
    def get_inputs(self) -> list[IoInfo]:
        return list(self._inputs)

    def get_outputs(self) -> list[IoInfo]:
        return list(self._outputs)

    def metadata(self) -> dict[str, str]:
        return dict(self._meta)

    @property
    def provider(self) -> str:
        return PROVIDER

    def run(self, output_names, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        """Outputs in the order of ``output_names`` (all outputs for None), as new arrays."""
        names = list(output_names) if output_names else [o.name for o in self._outputs]
        key = None
        if self._batch_dynamic:
            n = int(next(iter(feeds.values())).shape[0])
            if n in self._requests or self._static_count() < self.max_static_batches:
                key = n
        req = self._request(key)
        res = req.infer({k: np.ascontiguousarray(v) for k, v in feeds.items()})
        by_name = {port.get_any_name(): val for port, val in res.items()}
        try:
            return [np.array(by_name[n], copy=True) for n in names]  # the request reuses its buffers
        except KeyError as e:
            raise HoeError(f"{self.path}: no output named {e.args[0]!r} "
                           f"(outputs: {[o.name for o in self._outputs]})") from None

    # --- compilation -------------------------------------------------------------------------------------
    def _request(self, batch: int | None):
        req = self._requests.get(batch)
        if req is None:
            model = self._model
            if batch is not None:
                model = self._model.clone()
                name = self._inputs[0].name
                model.reshape({name: [batch, *self._inputs[0].shape[1:]]})
            try:
                compiled = self._core.compile_model(model, "CPU", self.config)
            except Exception as e:
                msg = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                raise HoeError(f"{self.path}: OpenVINO could not compile the model for the CPU: {msg[:200]}") \
                    from None
            req = compiled.create_infer_request()
            self._requests[batch] = req
        return req

    def prepare(self, batch_sizes) -> None:
        """Compile ahead for these batch sizes (e.g. 1..3 persons) so no frame pays the compile time: a static
        compilation while the budget allows, else the shared dynamic one."""
        if self._batch_dynamic:
            for n in batch_sizes:
                if int(n) in self._requests or self._static_count() < self.max_static_batches:
                    self._request(int(n))
                else:
                    self._request(None)

    def _static_count(self) -> int:
        return sum(1 for k in self._requests if k is not None)
