"""The ways of running the HOE model that the benchmark compares: the table, the files, the runners.

A ``Variant`` is one engine (PyTorch eager, onnxruntime, OpenVINO) on one model file (fp32, dynamic or static
int8, fp16, with or without the heatmap branch) at one precision. ``build_models`` exports the random-init
model and makes each file the chosen variants need (export/to_onnx.py, export/quantize.py) into the cache;
``make_runner`` opens a variant through ``runtime.engine.session.make_session`` (the one place that picks the
engine) and returns a callable ``images -> (orientation, confidence)``.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench.latency.machine import cpu_count
from runtime.contract import CONFIDENCE, HEATMAPS, INPUT_NAME, ORIENTATION
from runtime.engine.session import OPENVINO_DEVICES

# OpenVINO inference precision -> the make_session device that runs it
OPENVINO_DEVICE_FOR = {precision: device for device, precision in OPENVINO_DEVICES.items()}
REFERENCES = ("torch_fp32", "torch_fp32_1t")  # PyTorch eager fp32 on every CPU and on one: the reference


@dataclass(frozen=True)
class Variant:
    """One way of running the HOE model."""

    name: str
    backend: str  # "torch" | "onnxruntime" | "openvino"
    file: str  # key of the model file ("fp32", "int8_dyn", ...) or "" for torch
    heatmaps: bool = False
    device: str = "cpu"
    precision: str | None = None  # OpenVINO inference precision for the non-quantized layers
    quick: bool = False  # part of --quick
    note: str = ""
    threads: int | None = None  # PyTorch threads (None: every CPU of this process)

    @property
    def session_device(self) -> str:
        """The ``runtime.engine.session.make_session`` device for this variant (not for torch)."""
        return OPENVINO_DEVICE_FOR[self.precision] if self.backend == "openvino" else self.device


VARIANTS = [
    Variant("torch_fp32", "torch", "", quick=True, note="PyTorch eager fp32, the reference"),
    # under foreign load a 2-thread PyTorch waits at every op's barrier for a thread that lost its core (measured:
    # 2.0 s a crop against 88 ms on one thread), so the reference is the faster of the two (timing.py)
    Variant("torch_fp32_1t", "torch", "", quick=True, threads=1, note="PyTorch eager fp32 on one thread"),
    Variant("torch_fp32_kp", "torch", "", heatmaps=True, note="PyTorch eager fp32 with the heatmap branch"),
    Variant("ort_fp32", "onnxruntime", "fp32", quick=True),
    Variant("ort_fp32_kp", "onnxruntime", "fp32_kp", heatmaps=True, quick=True),
    Variant("ort_fp32_opt", "onnxruntime", "fp32_opt", note="graph optimisation saved offline (extended)"),
    Variant("ort_int8_dyn", "onnxruntime", "int8_dyn", quick=True, note="dynamic int8 MatMul/Gemm"),
    Variant("ort_int8_dyn_kp", "onnxruntime", "int8_dyn_kp", heatmaps=True),
    # the AVX2 knobs of dynamic int8 (export.quantize.quantize_int8): each one change from ort_int8_dyn
    Variant("ort_int8_dyn_pc", "onnxruntime", "int8_dyn_pc", note="dynamic int8, weights per channel"),
    Variant("ort_int8_dyn_rr", "onnxruntime", "int8_dyn_rr", note="dynamic int8, 7-bit weights (reduce_range)"),
    Variant("ort_int8_dyn_u8", "onnxruntime", "int8_dyn_u8", note="dynamic int8, uint8 weights (U8U8 kernels)"),
    Variant("ort_int8_dyn_fused", "onnxruntime", "int8_dyn_fused",
            note="dynamic int8 of the graph after onnxruntime's extended fusions (saved offline)"),
    Variant("ort_int8_dyn_attn", "onnxruntime", "int8_dyn_attn", note="dynamic int8, attention products int8 too"),
    Variant("ort_int8_qdq_s8", "onnxruntime", "qdq_s8", quick=True, note="static QDQ s8, attention fp32"),
    Variant("ort_int8_qdq_u8", "onnxruntime", "qdq_u8", note="static QDQ u8, attention fp32"),
    Variant("ort_int8_qop_u8", "onnxruntime", "qop_u8", note="static QOperator u8, attention fp32"),
    Variant("ort_fp16", "onnxruntime", "fp16"),
    Variant("ov_fp32", "openvino", "fp32", precision="f32"),
    Variant("ov_bf16", "openvino", "fp32", precision="bf16", note="fp32 file run in bf16 (AMX)"),
    Variant("ov_int8", "openvino", "qdq_s8", precision="f32", quick=True,
            note="static QDQ s8 (attention fp32), other layers f32"),
    Variant("ov_int8_bf16", "openvino", "qdq_s8", precision="bf16", quick=True,
            note="static QDQ s8, other layers bf16"),
    Variant("ov_int8_u8", "openvino", "qdq_u8", precision="f32", note="static QDQ u8 activations on OpenVINO"),
    Variant("ov_int8_attn", "openvino", "qdq_s8_attn", precision="f32", note="attention products int8 too"),
    Variant("ov_int8_nope", "openvino", "qdq_s8_nope", precision="f32", note="patch embedding fp32"),
    Variant("ov_bf16_kp", "openvino", "fp32_kp", heatmaps=True, precision="bf16"),
    Variant("ov_int8_kp", "openvino", "qdq_s8_kp", heatmaps=True, precision="f32",
            note="static QDQ s8 incl. the deconvolutions"),
    Variant("ort_cuda_fp32", "onnxruntime", "fp32", device="cuda"),
    Variant("ort_cuda_fp16", "onnxruntime", "fp16", device="cuda"),
]


def available_variants(quick: bool, names: list[str] | None) -> list[Variant]:
    """The variants to time: ``names`` (the PyTorch references always), else the --quick set or all;
    minus those this machine cannot run. OpenVINO variants without the openvino package are skipped with ONE
    line on stderr naming them; CUDA variants without onnxruntime's CUDA provider are skipped silently (most
    machines have none)."""
    import onnxruntime as ort

    from runtime.engine.openvino import openvino_available

    have_ov = openvino_available()
    have_cuda = "CUDAExecutionProvider" in ort.get_available_providers()
    out, skipped_ov = [], []
    for v in VARIANTS:
        if names is not None:
            if v.name not in names and v.name not in REFERENCES:
                continue
        elif quick and not v.quick:
            continue
        if v.backend == "openvino" and not have_ov:
            skipped_ov.append(v.name)
            continue
        if v.device == "cuda" and not have_cuda:
            continue
        out.append(v)
    if skipped_ov:
        print(f"bench.latency: openvino is not installed (pip install openvino), skipping {', '.join(skipped_ov)}",
              file=sys.stderr, flush=True)
    return out


def build_models(cache: Path, config: str, seed: int, keys: set[str], calib: np.ndarray, log) -> tuple:
    """Export the random-init model and the variant files named by ``keys`` (kept in ``cache`` and reused).
    Returns (torch model, {file key: path})."""
    import torch

    from export.model import part_hoe
    from export.quantize import convert_fp16, optimize_offline, quantize_int8, quantize_static_int8
    from export.to_onnx import export_onnx, metadata, output_names

    torch.manual_seed(seed)
    model = part_hoe(config).eval()
    d = cache / f"{config}-seed{seed}"
    d.mkdir(parents=True, exist_ok=True)
    files = {"fp32": d / "fp32.onnx", "fp32_kp": d / "fp32_kp.onnx"}
    for key, kp in (("fp32", False), ("fp32_kp", True)):
        if not files[key].is_file():
            log(f"export {config} {'with' if kp else 'without'} heatmaps")
            export_onnx(model, files[key], kp, metadata("random-init", output_names(kp), config))
    makers = {
        "fp32_opt": lambda p: optimize_offline(files["fp32"], p),
        "int8_dyn": lambda p: quantize_int8(files["fp32"], p),
        "int8_dyn_kp": lambda p: quantize_int8(files["fp32_kp"], p),
        "int8_dyn_pc": lambda p: quantize_int8(files["fp32"], p, per_channel=True),
        "int8_dyn_rr": lambda p: quantize_int8(files["fp32"], p, reduce_range=True),
        "int8_dyn_u8": lambda p: quantize_int8(files["fp32"], p, weight_type="u8"),
        "int8_dyn_fused": lambda p: quantize_int8(files["fp32"], p, fuse_first=True),
        "int8_dyn_attn": lambda p: quantize_int8(files["fp32"], p, quantize_attention=True),
        "qdq_s8": lambda p: quantize_static_int8(files["fp32"], p, calib),
        "qdq_u8": lambda p: quantize_static_int8(files["fp32"], p, calib, activation="u8"),
        "qop_u8": lambda p: quantize_static_int8(files["fp32"], p, calib, activation="u8", quant_format="qoperator"),
        "qdq_s8_attn": lambda p: quantize_static_int8(files["fp32"], p, calib, exclude_attention=False),
        "qdq_s8_nope": lambda p: quantize_static_int8(files["fp32"], p, calib, exclude_patch_embed=True),
        "qdq_s8_kp": lambda p: quantize_static_int8(files["fp32_kp"], p, calib,
                                                    op_types=("MatMul", "Gemm", "Conv", "ConvTranspose")),
        "fp16": lambda p: convert_fp16(files["fp32"], p),
    }
    for key in sorted(keys - {"fp32", "fp32_kp", ""}):
        path = d / f"{key}.onnx"
        if not path.is_file():
            log(f"make {key}")
            t0 = time.perf_counter()
            makers[key](path)
            log(f"  {key}: {time.perf_counter() - t0:.1f} s, {path.stat().st_size / 1e6:.1f} MB")
        files[key] = path
    return model, files


def make_runner(v: Variant, model, files: dict[str, Path]):
    """A callable images -> (orientation [N, bins], confidence [N, 1]) for the variant. onnxruntime gets its
    own thread pool of every CPU (no other session shares the process's CPUs while it is timed)."""
    if v.backend == "torch":
        import torch

        threads = v.threads or cpu_count()
        if v.heatmaps:
            def run(x):
                torch.set_num_threads(threads)
                with torch.inference_mode():
                    _, probs, conf = model(torch.from_numpy(x))
                return probs.numpy(), conf.numpy()
        else:
            def run(x):
                torch.set_num_threads(threads)
                with torch.inference_mode():
                    probs, conf = model.forward_orientation(torch.from_numpy(x))
                return probs.numpy(), conf.numpy()
        return run
    from runtime.engine.session import make_session, session_options

    so = None
    if v.backend == "onnxruntime" and v.device != "cuda":
        so = session_options(shared_pool=False, intra_threads=cpu_count())
    sess = make_session(files[v.file], v.session_device, sess_options=so)
    names = [ORIENTATION, CONFIDENCE] + ([HEATMAPS] if v.heatmaps else [])

    def run(x):
        out = sess.run(names, {INPUT_NAME: x})
        return out[0], out[1]
    return run
