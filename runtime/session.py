"""onnxruntime sessions: provider choice, and one thread pool shared by every session of a process.

Two sessions with their own 2-thread pools fight over 2 cores (an idle pool keeps spinning): the detector +
HOE frame measured 79 ms that way against 45 ms with one shared pool (cpu_feasibility.md §6). So the
pipeline calls ``init_shared_thread_pool`` once, and every session it builds uses the global pool.
"""
from __future__ import annotations

import os
from pathlib import Path

import onnxruntime as ort

from runtime.errors import HoeError

CPU = "CPUExecutionProvider"
CUDA = "CUDAExecutionProvider"


class SharedThreadPool:
    """The process-wide onnxruntime thread pool. It can be set only before the first session is created."""

    def __init__(self) -> None:
        self.threads: int | None = None

    def init(self, intra_threads: int | None = None) -> int:
        if self.threads is None:
            n = intra_threads or len(os.sched_getaffinity(0))
            try:
                ort.set_global_thread_pool_sizes(n, 1)
            except Exception:  # already created by an earlier session in this process: keep it
                pass
            self.threads = n
        return self.threads


_POOL = SharedThreadPool()


def init_shared_thread_pool(intra_threads: int | None = None) -> int:
    """Create the global pool (once per process; later calls keep the first size). Returns its size."""
    return _POOL.init(intra_threads)


def session_options(shared_pool: bool = False, intra_threads: int | None = None) -> ort.SessionOptions:
    """Options for one session. Once the process-wide pool exists, every later session must use it
    (onnxruntime refuses per-session threads then), so ``shared_pool=False`` only has an effect before."""
    so = ort.SessionOptions()
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    so.log_severity_level = 3
    if shared_pool:
        init_shared_thread_pool(intra_threads)
    if _POOL.threads is not None:
        so.use_per_session_threads = False
    elif intra_threads:
        so.intra_op_num_threads = intra_threads
    return so


DEVICES = ("cpu", "cuda", "openvino", "openvino-f32")


def providers_for(device: str) -> list:
    if device == "cpu":
        return [CPU]
    if device == "cuda":
        if CUDA not in ort.get_available_providers():
            raise HoeError("--device cuda asked for, but this onnxruntime has no CUDA provider "
                           "(install onnxruntime-gpu with a matching CUDA/cuDNN, or use --device cpu)")
        # HEURISTIC: no cuDNN re-benchmark each time a new batch size (person count) appears
        return [(CUDA, {"cudnn_conv_algo_search": "HEURISTIC"}), CPU]
    raise HoeError(f"unknown device {device!r}: use one of {', '.join(DEVICES)}")


def make_session(path: str | Path, device: str = "cpu", shared_pool: bool = False,
                 sess_options: ort.SessionOptions | None = None) -> ort.InferenceSession:
    """Open an ONNX model. Missing files, non-ONNX files and an unusable CUDA provider are HoeErrors.

    ``device="openvino"`` (bf16 where the CPU has it, int8 layers in int8) or ``"openvino-f32"`` returns a
    runtime.backend_openvino.OpenVinoSession, which offers the same interface (the optional extra
    ``pip install .[openvino]``; several times faster on CPUs with AMX, see bench/README.md)."""
    path = Path(path)
    if not path.is_file():
        raise HoeError(f"model not found: {path}")
    if device in ("openvino", "openvino-f32"):
        from runtime.backend_openvino import OpenVinoSession
        return OpenVinoSession(path, precision="bf16" if device == "openvino" else "f32")
    providers = providers_for(device)
    so = sess_options or session_options(shared_pool)
    try:
        sess = ort.InferenceSession(str(path), sess_options=so, providers=providers)
    except Exception as e:  # onnxruntime raises its own exception types for invalid / unsupported files
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise HoeError(f"{path} could not be opened as an ONNX model: {msg[:200]}") from None
    if device == "cuda" and active_provider(sess) != CUDA:
        raise HoeError(f"{path}: the CUDA provider failed to start (onnxruntime fell back to "
                       f"{active_provider(sess)}); check the CUDA/cuDNN install or use --device cpu")
    return sess


def active_provider(session: ort.InferenceSession) -> str:
    """The provider that really runs the model (the first one onnxruntime kept)."""
    return session.get_providers()[0]
