"""The HOE stage: run a Part-HOE ONNX model on a batch of crops and decode each row into an Estimate.

The ONNX contract (written by ``python -m export.to_onnx``):
- input ``images``: float32 [N, 3, 256, 192], dynamic N, normalised as the metadata says;
- outputs ``orientation`` [N, 72] softmax probabilities, ``confidence`` [N, 1] in (0, 1), and optionally
  ``heatmaps`` [N, 23, 64, 48] (raw joint heatmaps);
- ``metadata_props``: ``model_kind`` = ``part-hoe``, ``input_size`` "256,192" (H,W), ``mean`` / ``std``
  (three floats, in ``color_order``), ``color_order`` (RGB), ``bins`` (72), ``bin_width_deg`` (5),
  ``bin_offset_deg`` (where bin i's centre lies: 5*i + offset; 2.5 for the official checkpoint, whose labels
  floor the angle to the bin's lower edge, 0 for models trained with rounded labels), ``angle_convention``, ``outputs`` (comma-separated names), ``weights`` (``sha256:<hex>`` of the checkpoint,
  or ``random-init``), ``precision`` (fp32 / int8 / fp16), ``exporter`` (name and version).

Decoding: ``deg`` = 5 * argmax, the official value (used by the official metrics);
``deg_continuous`` = the circular mean of the probabilities within +-30 degrees of the peak, with bin i at
5*i + bin_offset_deg degrees, which keeps the value stable between bins and across 355/0, and removes the
-2.5 degree bias of the official floor labels (spec §7.15) when the metadata says the model has it.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort

from runtime.crop import Normalizer
from runtime.errors import HoeError
from runtime.session import active_provider, make_session
from runtime.types import Estimate

log = logging.getLogger(__name__)

MODEL_KIND = "part-hoe"
REQUIRED_META = ("model_kind", "input_size", "mean", "std", "color_order", "bins", "bin_width_deg", "outputs",
                 "weights")
CONTINUOUS_HALF_WINDOW_DEG = 30.0


@dataclass(frozen=True)
class ModelMeta:
    input_hw: tuple[int, int]
    mean: tuple[float, float, float]
    std: tuple[float, float, float]
    color_order: str
    bins: int
    bin_width_deg: float
    outputs: tuple[str, ...]
    weights: str
    precision: str = "fp32"
    bin_offset_deg: float = 0.0
    exporter: str = ""
    angle_convention: str = ""

    @property
    def trained(self) -> bool:
        return self.weights != "random-init"


def _floats(text: str, n: int, key: str, path) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise HoeError(f"{path}: metadata '{key}' should be {n} comma-separated numbers, got {text!r}; "
                       "re-export the model with python -m export.to_onnx")
    return vals


def parse_meta(props: dict[str, str], path) -> ModelMeta:
    """Validate the metadata map of a session; a file without Part-HOE metadata is refused."""
    if props.get("model_kind") != MODEL_KIND:
        raise HoeError(f"{path} is not a Part-HOE orientation model (no model_kind=part-hoe metadata; a YOLOX "
                       "detector goes to --detector). Export one with python -m export.to_onnx")
    missing = [k for k in REQUIRED_META if k not in props]
    if missing:
        raise HoeError(f"{path}: Part-HOE metadata lacks {', '.join(missing)}; re-export it with "
                       "python -m export.to_onnx")
    h, w = (int(v) for v in _floats(props["input_size"], 2, "input_size", path))
    meta = ModelMeta(
        input_hw=(h, w), mean=_floats(props["mean"], 3, "mean", path), std=_floats(props["std"], 3, "std", path),
        color_order=props["color_order"], bins=int(props["bins"]), bin_width_deg=float(props["bin_width_deg"]),
        outputs=tuple(props["outputs"].split(",")), weights=props["weights"],
        precision=props.get("precision", "fp32"), exporter=props.get("exporter", ""),
        bin_offset_deg=_floats(props.get("bin_offset_deg", "0"), 1, "bin_offset_deg", path)[0],
        angle_convention=props.get("angle_convention", ""))
    if meta.color_order not in ("RGB", "BGR"):
        raise HoeError(f"{path}: metadata color_order must be RGB or BGR, got {meta.color_order!r}")
    if abs(meta.bins * meta.bin_width_deg - 360.0) > 1e-6:
        raise HoeError(f"{path}: {meta.bins} bins of {meta.bin_width_deg} degrees do not cover 360 degrees")
    return meta


def read_model_meta(path: str | Path) -> ModelMeta:
    """Read and validate the metadata of a Part-HOE ONNX file without running it."""
    sess = make_session(path)
    return parse_meta(sess.get_modelmeta().custom_metadata_map, path)


def decode_orientation(probs: np.ndarray, bin_width_deg: float = 5.0,
                       bin_offset_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities [N, B] (or [B]) -> (official deg = width*argmax, continuous deg), both [N] in [0, 360).

    The continuous value puts bin i at width*i + bin_offset_deg (see the module docstring)."""
    p = np.atleast_2d(np.asarray(probs, dtype=np.float64))
    n, bins = p.shape
    peak = p.argmax(axis=1)
    deg = peak * bin_width_deg
    half = int(round(CONTINUOUS_HALF_WINDOW_DEG / bin_width_deg))
    offsets = np.arange(-half, half + 1)
    idx = (peak[:, None] + offsets[None, :]) % bins  # [N, 2*half+1]
    w = np.take_along_axis(p, idx, axis=1)
    ang = np.deg2rad((peak[:, None] + offsets[None, :]) * bin_width_deg)
    cont = (np.rad2deg(np.arctan2((w * np.sin(ang)).sum(1), (w * np.cos(ang)).sum(1))) + bin_offset_deg) % 360.0
    cont = np.where(np.isclose(cont, 360.0), 0.0, cont)
    return deg.astype(np.float64), cont


@dataclass
class HoeOutput:
    orientation: np.ndarray  # [N, 72] float32 probabilities
    confidence: np.ndarray  # [N] float32
    heatmaps: np.ndarray | None = None  # [N, 23, 64, 48] float32 when the model has them


class HoeEstimator:
    """A Part-HOE ONNX model on CPU or CUDA, configured from its own metadata."""

    def __init__(self, model_path: str | Path, device: str = "cpu", sess_options: ort.SessionOptions | None = None,
                 warn_untrained: bool = True, shared_pool: bool = False, session=None):
        """``session``: an already-open session (onnxruntime, or runtime.backend_openvino.OpenVinoSession);
        by default one is made for ``device`` (cpu, cuda, openvino, openvino-f32)."""
        self.path = Path(model_path)
        self.session = session or make_session(self.path, device, shared_pool=shared_pool,
                                               sess_options=sess_options)
        self.meta = parse_meta(self.session.get_modelmeta().custom_metadata_map, self.path)
        self.provider = active_provider(self.session)
        self._check_io()
        self._input_dtype = np.float16 if self._input_type == "tensor(float16)" else np.float32
        if warn_untrained and not self.meta.trained:
            log.warning("!" * 78)
            log.warning("%s has RANDOM-INIT weights: its orientations and confidences are meaningless. "
                        "Export a trained checkpoint (python -m export.to_onnx --checkpoint parthoe_s.pth).",
                        self.path.name)
            log.warning("!" * 78)

    def _check_io(self) -> None:
        inputs = self.session.get_inputs()
        self._output_names = {o.name for o in self.session.get_outputs()}
        if len(inputs) != 1 or inputs[0].name != "images":
            raise HoeError(f"{self.path}: expected one input named 'images', got {[i.name for i in inputs]}")
        shape = inputs[0].shape
        want = [3, *self.meta.input_hw]
        if len(shape) != 4 or list(shape[1:]) != want:
            raise HoeError(f"{self.path}: input 'images' has shape {shape}, expected [N,{want[0]},{want[1]},"
                           f"{want[2]}] (the Part-HOE crop); is this the right model?")
        self._input_type = inputs[0].type
        for name in ("orientation", "confidence"):
            if name not in self._output_names:
                raise HoeError(f"{self.path}: output '{name}' is missing (outputs: {sorted(self._output_names)})")

    @property
    def input_hw(self) -> tuple[int, int]:
        return self.meta.input_hw

    @property
    def has_heatmaps(self) -> bool:
        return "heatmaps" in self._output_names

    def normalizer(self) -> Normalizer:
        return Normalizer(self.meta.mean, self.meta.std, self.meta.color_order)

    def infer(self, images: np.ndarray, heatmaps: bool = False) -> HoeOutput:
        """Run a batch [N, 3, H, W] (N may be 0) and return the raw outputs. Heatmaps are fetched only when
        asked for (and the model has them); orientation alone skips nothing in the graph, so export without
        --keypoints for speed."""
        if heatmaps and not self.has_heatmaps:
            raise HoeError(f"{self.path} has no heatmaps output; export it with --keypoints")
        names = ["orientation", "confidence"] + (["heatmaps"] if heatmaps else [])
        n = len(images)
        if n == 0:
            return HoeOutput(np.zeros((0, self.meta.bins), np.float32), np.zeros((0,), np.float32),
                             np.zeros((0, 23, 64, 48), np.float32) if heatmaps else None)
        x = np.ascontiguousarray(images, dtype=self._input_dtype)
        res = dict(zip(names, self.session.run(names, {"images": x})))
        heat = res.get("heatmaps")
        return HoeOutput(orientation=res["orientation"].astype(np.float32, copy=False),
                         confidence=res["confidence"].reshape(n).astype(np.float32, copy=False),
                         heatmaps=None if heat is None else heat.astype(np.float32, copy=False))

    def decode(self, probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(official deg, continuous deg) for probabilities of this model, with its bin layout."""
        return decode_orientation(probs, self.meta.bin_width_deg, self.meta.bin_offset_deg)

    def estimate(self, images: np.ndarray) -> list[Estimate]:
        out = self.infer(images)
        deg, cont = self.decode(out.orientation)
        return [Estimate(deg=float(deg[i]), deg_continuous=float(cont[i]), confidence=float(out.confidence[i]),
                         probs=out.orientation[i]) for i in range(len(out.orientation))]
