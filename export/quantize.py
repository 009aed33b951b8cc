"""Reduced-precision variants of an exported Part-HOE ONNX file, and their drift against fp32.

- int8: onnxruntime dynamic quantization of MatMul/Gemm only (weights int8 per tensor, activations
  quantized on the fly). Quantizing the convolutions dynamically (ConvInteger) is slower on CPU, see
  cpu_feasibility.md §4-5, so they stay fp32.
- fp16: all weights and activations in float16 with float32 graph inputs/outputs; for GPU providers (no gain
  on the CPU provider).
The metadata of the fp32 file is carried over with ``precision`` updated.
"""
from __future__ import annotations

import logging
import tempfile
from pathlib import Path

import numpy as np
import onnx

log = logging.getLogger(__name__)


def copy_metadata(src: onnx.ModelProto, dst_path: str | Path, **updates: str) -> None:
    model = onnx.load(str(dst_path))
    props = {p.key: p.value for p in src.metadata_props}
    props.update(updates)
    del model.metadata_props[:]
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(dst_path))


def quantize_int8(fp32_path: str | Path, out_path: str | Path) -> Path:
    from onnxruntime.quantization import QuantType, quantize_dynamic

    src = onnx.load(str(fp32_path), load_external_data=False)
    with tempfile.TemporaryDirectory() as tmp:
        # shape inference + graph cleanup first, as onnxruntime recommends before quantizing
        pre = Path(tmp) / "pre.onnx"
        try:
            from onnxruntime.quantization.shape_inference import quant_pre_process
            quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        except Exception as e:  # pre-processing is an optimisation; quantize the plain graph if it fails
            log.info("quant_pre_process skipped: %s", e)
            pre = Path(fp32_path)
        quantize_dynamic(str(pre), str(out_path), weight_type=QuantType.QInt8,
                         op_types_to_quantize=["MatMul", "Gemm"], per_channel=False)
    copy_metadata(src, out_path, precision="int8")
    return Path(out_path)


def convert_fp16(fp32_path: str | Path, out_path: str | Path) -> Path:
    from onnxruntime.transformers.float16 import convert_float_to_float16

    src = onnx.load(str(fp32_path))
    half = convert_float_to_float16(src, keep_io_types=True)
    onnx.save(half, str(out_path))
    copy_metadata(src, out_path, precision="fp16")
    return Path(out_path)


def drift(ref_probs: np.ndarray, probs: np.ndarray, ref_conf: np.ndarray, conf: np.ndarray,
          bin_width_deg: float = 5.0) -> dict[str, float]:
    """How far a variant's outputs are from the reference's on the same crops."""
    from runtime.estimator import decode_orientation

    ref_probs, probs = np.asarray(ref_probs, np.float64), np.asarray(probs, np.float64)
    bins = ref_probs.shape[1]
    a, b = ref_probs.argmax(1), probs.argmax(1)
    bin_diff = np.minimum((a - b) % bins, (b - a) % bins)
    _, c_ref = decode_orientation(ref_probs, bin_width_deg)
    _, c_var = decode_orientation(probs, bin_width_deg)
    d = np.abs((c_var - c_ref + 180.0) % 360.0 - 180.0)
    return {
        "max_abs_prob": float(np.abs(probs - ref_probs).max()),
        "argmax_equal": float((bin_diff == 0).mean()),
        "argmax_within_1_bin": float((bin_diff <= 1).mean()),
        "continuous_deg_max": float(d.max()),
        "continuous_deg_mean": float(d.mean()),
        "max_abs_conf": float(np.abs(np.asarray(conf, np.float64).ravel() - np.asarray(ref_conf, np.float64).ravel()).max()),
    }
