"""Inference sessions: one interface for onnxruntime (CPU, CUDA) and OpenVINO, chosen in one place.

``make_session(path, device)`` is the only place that decides which engine runs a model file:

- ``cpu`` / ``cuda``: an ``OrtSession`` (onnxruntime; CUDA through onnxruntime-gpu);
- ``openvino`` (bf16 where the CPU has it, int8 layers in int8) / ``openvino-f32``: an
  ``runtime.engine.openvino.OpenVinoSession`` (the optional extra ``pip install .[openvino]``);
- ``auto`` (hoe-infer's default): the fastest faithful (file, engine) pair of this machine among the files
  export.to_onnx wrote beside ``path``, probed once and cached, said in one line on stderr
  (runtime/engine/auto.py, docs/cpu_paths.md).

Both offer the same small interface (the ``Session`` protocol below): the model's inputs and outputs
(``IoInfo``: name, shape with strings for dynamic dimensions, type), its metadata map, the provider that
really runs it, ``run(output_names, feeds)``, and ``prepare(batch_sizes)``, which does ahead of a stream what
the first calls at those batch sizes would otherwise pay for mid-stream (OpenVINO compiles them; onnxruntime
needs nothing). The detector and the HOE estimator are written against this protocol only, so a test or a
robot can hand them any object that offers it (e.g. a session wrapper that counts calls).

Threads: two onnxruntime sessions with their own 2-thread pools fight over 2 cores (an idle pool keeps
spinning; measured, docs/runtime.md "One thread pool"), so the pipeline asks for onnxruntime's process-wide
pool (``shared_pool=True``) and every session it builds uses it. Caveat (onnxruntime 1.2x-1.3x): once that
pool exists every later session of the process must use it too (onnxruntime refuses per-session threads then),
which ``session_options`` handles by itself.
"""
from __future__ import annotations

import os
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np
import onnxruntime as ort

from runtime.engine.onnx_file import check_onnx_file
from runtime.errors import HoeError, first_line
from runtime.types import IoInfo

CPU = "CPUExecutionProvider"
CUDA = "CUDAExecutionProvider"
DEVICES = ("auto", "cpu", "cuda", "openvino", "openvino-f32")
OPENVINO_DEVICES = {"openvino": "bf16", "openvino-f32": "f32"}  # device name -> OpenVINO inference precision


@runtime_checkable
class Session(Protocol):
    """What the runtime needs of an inference engine (see the module docstring)."""

    path: Path

    def get_inputs(self) -> list[IoInfo]: ...

    def get_outputs(self) -> list[IoInfo]: ...

    def metadata(self) -> dict[str, str]: ...

    @property
    def provider(self) -> str: ...

    def run(self, output_names: list[str] | None, feeds: dict[str, np.ndarray]) -> list[np.ndarray]: ...

    def prepare(self, batch_sizes: Iterable[int]) -> None: ...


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


# onnxruntime's global pool is process state by nature; this object only mirrors whether it exists.
_POOL = SharedThreadPool()


def init_shared_thread_pool(intra_threads: int | None = None) -> int:
    """Create the global pool (once per process; later calls keep the first size). Returns its size."""
    return _POOL.init(intra_threads)


def session_options(shared_pool: bool = False, intra_threads: int | None = None) -> ort.SessionOptions:
    """onnxruntime options for one session. Once the process-wide pool exists, every later session must use
    it, so ``shared_pool=False`` only has an effect before."""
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


def providers_for(device: str) -> list:
    """onnxruntime providers for ``cpu`` or ``cuda`` (HoeError for anything else or a missing CUDA provider)."""
    if device == "cpu":
        return [CPU]
    if device == "cuda":
        if CUDA not in ort.get_available_providers():
            raise HoeError("--device cuda asked for, but this onnxruntime has no CUDA provider "
                           "(install onnxruntime-gpu with a matching CUDA/cuDNN, or use --device cpu)")
        # HEURISTIC: no cuDNN re-benchmark each time a new batch size (person count) appears
        return [(CUDA, {"cudnn_conv_algo_search": "HEURISTIC"}), CPU]
    raise HoeError(f"unknown device {device!r}: use one of {', '.join(DEVICES)}")  # "auto": make_session


class OrtSession:
    """An onnxruntime ``InferenceSession`` behind the ``Session`` protocol."""

    def __init__(self, path: str | Path, device: str = "cpu", shared_pool: bool = False,
                 sess_options: ort.SessionOptions | None = None, threads: int | None = None):
        self.path = Path(path)
        providers = providers_for(device)  # first: a refused device must not create the process-wide pool
        so = sess_options or session_options(shared_pool, intra_threads=threads)
        try:
            self.ort = ort.InferenceSession(str(self.path), sess_options=so, providers=providers)
        except Exception as e:  # onnxruntime raises its own exception types for invalid / unsupported files
            raise HoeError(f"{self.path} could not be opened as an ONNX model: {first_line(e)}") from None
        if device == "cuda" and self.provider != CUDA:
            raise HoeError(f"{self.path}: the CUDA provider failed to start (onnxruntime fell back to "
                           f"{self.provider}); check the CUDA/cuDNN install or use --device cpu")

    def get_inputs(self) -> list[IoInfo]:
        return [IoInfo(i.name, list(i.shape), i.type) for i in self.ort.get_inputs()]

    def get_outputs(self) -> list[IoInfo]:
        return [IoInfo(o.name, list(o.shape), o.type) for o in self.ort.get_outputs()]

    def metadata(self) -> dict[str, str]:
        return dict(self.ort.get_modelmeta().custom_metadata_map or {})

    @property
    def provider(self) -> str:
        """The provider that really runs the model (the first one onnxruntime kept)."""
        return self.ort.get_providers()[0]

    def run(self, output_names, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        return self.ort.run(output_names, feeds)

    def prepare(self, batch_sizes: Iterable[int]) -> None:
        """Nothing to do: onnxruntime plans any batch size on the fly."""


class ChunkedSession:
    """A Session that runs a batch as consecutive calls of at most ``chunk`` crops, outputs concatenated.

    For engines whose per-crop time grows with the batch: on the AVX2 host a 3-crop call of the dynamic int8
    ViT-S took longer than three 1-crop calls (the activations of 3 crops no longer fit the core's L2;
    bench/README.md, "AVX2 host"). ``--device auto`` wraps a session in it only where its probe measured that
    (runtime/engine/auto.py); results are the same crops' results, in order."""

    def __init__(self, inner: Session, chunk: int):
        if chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {chunk}")
        self.inner, self.chunk = inner, int(chunk)
        self.path = inner.path

    def get_inputs(self) -> list[IoInfo]:
        return self.inner.get_inputs()

    def get_outputs(self) -> list[IoInfo]:
        return self.inner.get_outputs()

    def metadata(self) -> dict[str, str]:
        return self.inner.metadata()

    @property
    def provider(self) -> str:
        return self.inner.provider

    def run(self, output_names, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        n = len(next(iter(feeds.values())))
        if n <= self.chunk:
            return self.inner.run(output_names, feeds)
        parts = [self.inner.run(output_names, {k: v[i:i + self.chunk] for k, v in feeds.items()})
                 for i in range(0, n, self.chunk)]
        return [np.concatenate([p[j] for p in parts]) for j in range(len(parts[0]))]

    def prepare(self, batch_sizes: Iterable[int]) -> None:
        self.inner.prepare(sorted({min(int(b), self.chunk) for b in batch_sizes}))


def make_session(path: str | Path, device: str = "cpu", shared_pool: bool = False,
                 sess_options: ort.SessionOptions | None = None, threads: int | None = None,
                 max_static_batches: int | None = None, auto_run=None) -> Session:
    """Open a model file on ``device`` (one of DEVICES). Missing files, directories, non-ONNX files and an
    unusable CUDA provider are HoeErrors. ``threads``: the engine's thread count (OpenVINO's
    INFERENCE_NUM_THREADS; for onnxruntime the size of the shared pool when it is first made, or the session's
    own pool); ``max_static_batches`` is an OpenVINO setting (runtime/engine/openvino.py). ``auto_run``: an
    ``auto.AutoRun`` that collects a pipeline's choices under ``auto`` and says them in one line (the caller
    prints ``auto_run.line()``); without it the choice is said here."""
    path = Path(path)
    if path.is_dir():
        raise HoeError(f"{path} is a directory; give the path of an .onnx model file")
    if not path.is_file():
        raise HoeError(f"model not found: {path}")
    check_onnx_file(path)  # before any engine: OpenVINO's parsers print their own errors on stderr
    if device == "auto":
        from runtime.engine.auto import resolve

        def open_one(p, d):
            return make_session(p, d, shared_pool=shared_pool, sess_options=sess_options, threads=threads,
                                max_static_batches=max_static_batches)
        choice = resolve(path, open_one, threads=threads, run=auto_run)
        if auto_run is None:
            print(choice.line, file=sys.stderr, flush=True)
        session = choice.session or open_one(choice.path, choice.device)
        return ChunkedSession(session, choice.chunk) if choice.chunk else session
    if device in OPENVINO_DEVICES:
        from runtime.engine.openvino import DEFAULT_STATIC_BATCHES, OpenVinoSession

        return OpenVinoSession(path, threads=threads, precision=OPENVINO_DEVICES[device],
                               max_static_batches=DEFAULT_STATIC_BATCHES if max_static_batches is None
                               else max_static_batches)
    return OrtSession(path, device, shared_pool=shared_pool, sess_options=sess_options, threads=threads)
