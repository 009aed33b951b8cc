"""The HOE stage: crop persons out of a frame, run a Part-HOE model on the batch, decode each row.

The estimator owns its input: ``estimate_boxes(image, boxes)`` crops every box at the model's own input size
and normalisation (both read from the file's metadata, runtime/contract/model_file.py), runs ONE model call for the
whole batch and decodes it. The file contract (names, shapes, metadata) is docs/onnx_contract.md; the crop
is docs/preprocessing_and_angles.md.

Decoding (``decode_orientation``):
- ``deg`` = width * argmax, the official value (the one the official metrics use);
- ``deg_continuous`` = the circular mean of the probabilities within +-30 degrees of the peak, with bin i at
  width * i + bin_offset_deg: stable between bins and across 355/0, and without the half-bin bias of labels
  floored to the bin's lower edge when the metadata says the model was trained with them.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.contract import (
    CONFIDENCE,
    HEATMAP_HW,
    HEATMAPS,
    INPUT_NAME,
    NUM_JOINTS,
    ORIENTATION,
    REQUIRED_OUTPUTS,
    ModelMeta,
    parse_meta,
)
from runtime.engine import Session, check_onnx_file, make_session, read_metadata
from runtime.errors import HoeError
from runtime.hoe.crop import CropBatch, Normalizer, crop_batch
from runtime.types import Estimate

log = logging.getLogger(__name__)

CONTINUOUS_HALF_WINDOW_DEG = 30.0
DEFAULT_WARMUP_BATCHES = (1, 2, 3)  # person counts prepared ahead when nothing else is known


def read_model_meta(path: str | Path) -> ModelMeta:
    """Read and validate the metadata of a Part-HOE ONNX file without running it."""
    return parse_meta(make_session(path).metadata(), path)


def valid_rows(probs: np.ndarray) -> np.ndarray:
    """(N,) bool: the row is a usable distribution (all finite, none negative, a positive sum). A model that
    yields NaN for some input, or an all-zero row, has no orientation there."""
    p = np.atleast_2d(np.asarray(probs, dtype=np.float64))
    with np.errstate(invalid="ignore"):
        return np.isfinite(p).all(axis=1) & (p >= 0).all(axis=1) & (p.sum(axis=1) > 0)


def decode_orientation(probs: np.ndarray, bin_width_deg: float = 5.0,
                       bin_offset_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Probabilities [N, B] (or [B]) -> (official deg = width*argmax, continuous deg), both [N] in [0, 360).

    The continuous value puts bin i at width*i + bin_offset_deg (see the module docstring). Rows that are not
    a usable distribution (``valid_rows``) decode to NaN in both: an explicit "no angle", never an error.
    Unnormalised rows are fine (the circular mean does not need a sum of 1)."""
    p = np.atleast_2d(np.asarray(probs, dtype=np.float64))
    ok = valid_rows(p)
    p = np.where(ok[:, None], p, 0.0)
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
    return np.where(ok, deg, np.nan).astype(np.float64), np.where(ok, cont, np.nan)


@dataclass
class HoeOutput:
    """The model's raw outputs for a batch of N crops."""

    orientation: np.ndarray  # [N, bins] float32 probabilities
    confidence: np.ndarray  # [N] float32
    heatmaps: np.ndarray | None = None  # [N, 23, 64, 48] float32 when asked for and the model has them


class HoeEstimator:
    """A Part-HOE ONNX model on any ``runtime.engine.session.Session``, configured from its own metadata."""

    def __init__(self, model_path: str | Path, device: str = "cpu", warn_untrained: bool = True,
                 shared_pool: bool = False, session: Session | None = None, max_batch: int | None = None,
                 **session_kw):
        """``session``: an already-open session (any object with the Session protocol); by default
        ``make_session(model_path, device, shared_pool=..., **session_kw)`` makes one. ``max_batch``: the most
        crops one model call takes (more run in several calls, so memory is bounded whatever the crowd);
        None = any number in one call."""
        if max_batch is not None and max_batch < 1:
            raise HoeError(f"max_batch must be >= 1 (or None), got {max_batch}")
        self.max_batch = max_batch
        self.path = Path(model_path)
        if session is None:  # the file's kind and role before any engine sees it (docs/cpu_paths.md, bad input)
            if self.path.is_file():
                check_onnx_file(self.path, "Part-HOE model")
                parse_meta(read_metadata(self.path), self.path)
            session = make_session(self.path, device, shared_pool=shared_pool, **session_kw)
        self.session = session
        self.meta = parse_meta(self.session.metadata(), self.path)
        self._check_io()
        self.normalizer = Normalizer(self.meta.mean, self.meta.std, self.meta.color_order)
        self.invalid = 0  # rows whose output was not usable (NaN, inf, all zero): no estimate for them
        if warn_untrained and not self.meta.trained:
            log.warning("!" * 78)
            log.warning("%s has RANDOM-INIT weights: its orientations and confidences are meaningless. "
                        "Export a trained checkpoint (python -m export.to_onnx --checkpoint parthoe_s.pth).",
                        self.path.name)
            log.warning("!" * 78)

    def _check_io(self) -> None:
        inputs = self.session.get_inputs()
        self._output_names = {o.name for o in self.session.get_outputs()}
        if len(inputs) != 1 or inputs[0].name != INPUT_NAME:
            raise HoeError(f"{self.path}: expected one input named '{INPUT_NAME}', got {[i.name for i in inputs]}")
        shape = inputs[0].shape
        want = [3, *self.meta.input_hw]
        if len(shape) != 4 or list(shape[1:]) != want:
            raise HoeError(f"{self.path}: input '{INPUT_NAME}' has shape {shape}, expected [N,{want[0]},{want[1]},"
                           f"{want[2]}] (the Part-HOE crop); is this the right model?")
        self._input_dtype = np.float16 if inputs[0].type == "tensor(float16)" else np.float32
        for name in REQUIRED_OUTPUTS:
            if name not in self._output_names:
                raise HoeError(f"{self.path}: output '{name}' is missing (outputs: {sorted(self._output_names)})")

    @property
    def input_hw(self) -> tuple[int, int]:
        return self.meta.input_hw

    @property
    def provider(self) -> str:
        return self.session.provider

    @property
    def trained(self) -> bool:
        return self.meta.trained

    @property
    def has_heatmaps(self) -> bool:
        return HEATMAPS in self._output_names

    def crop(self, image_bgr: np.ndarray, boxes_xyxy) -> CropBatch:
        """The model's input for these boxes of a BGR frame, at its own size and normalisation."""
        return crop_batch(image_bgr, boxes_xyxy, self.normalizer, output_hw=self.meta.input_hw)

    def infer(self, images: np.ndarray, heatmaps: bool = False) -> HoeOutput:
        """Run a batch [N, 3, H, W] (N may be 0) and return the raw outputs, in model calls of at most
        ``max_batch`` crops. Heatmaps are fetched only when asked for (and the model has them); orientation
        alone skips nothing in the graph, so export without --keypoints for speed."""
        if heatmaps and not self.has_heatmaps:
            raise HoeError(f"{self.path} has no heatmaps output; export it with --keypoints")
        names = [ORIENTATION, CONFIDENCE] + ([HEATMAPS] if heatmaps else [])
        n = len(images)
        if n == 0:
            return HoeOutput(np.zeros((0, self.meta.bins), np.float32), np.zeros((0,), np.float32),
                             np.zeros((0, NUM_JOINTS, *HEATMAP_HW), np.float32) if heatmaps else None)
        x = np.ascontiguousarray(images, dtype=self._input_dtype)
        step = self.max_batch or n
        parts = [self.session.run(names, {INPUT_NAME: x[i:i + step]}) for i in range(0, n, step)]
        res = {name: (parts[0][k] if len(parts) == 1 else np.concatenate([p[k] for p in parts]))
               for k, name in enumerate(names)}
        heat = res.get(HEATMAPS)
        return HoeOutput(orientation=res[ORIENTATION].astype(np.float32, copy=False),
                         confidence=res[CONFIDENCE].reshape(n).astype(np.float32, copy=False),
                         heatmaps=None if heat is None else heat.astype(np.float32, copy=False))

    def decode(self, probs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(official deg, continuous deg) for probabilities of this model, with its bin layout."""
        return decode_orientation(probs, self.meta.bin_width_deg, self.meta.bin_offset_deg)

    def estimate(self, images: np.ndarray) -> list[Estimate | None]:
        """One Estimate per row of an already cropped and normalised batch; None where the model's output is
        not usable (NaN or infinite probabilities or confidence, an all-zero row), counted in ``invalid``."""
        out = self.infer(images)
        deg, cont = self.decode(out.orientation)
        conf = out.confidence.astype(np.float64)
        ok = np.isfinite(deg) & np.isfinite(conf)
        self.invalid += int((~ok).sum())
        return [Estimate(deg=float(deg[i]), deg_continuous=float(cont[i]), confidence=float(conf[i]),
                         probs=out.orientation[i]) if ok[i] else None for i in range(len(deg))]

    def estimate_boxes(self, image_bgr: np.ndarray, boxes_xyxy) -> list[Estimate | None]:
        """One entry per box: its Estimate, or None for a box that cannot be cropped (non-finite, no area) or
        whose output is not usable. All valid boxes go through ONE model call."""
        batch = self.crop(image_bgr, boxes_xyxy)
        out: list[Estimate | None] = [None] * (len(batch.kept) + batch.dropped)
        if len(batch.kept):
            for k, est in zip(batch.kept, self.estimate(batch.images)):
                out[int(k)] = est
        return out

    def warmup(self, batch_sizes=DEFAULT_WARMUP_BATCHES, runs: int = 2) -> None:
        """Prepare the session for these batch sizes (OpenVINO compiles them now, smallest first, so its static
        compilation goes to batch 1), run a blank batch of one ``runs`` times (the first runs of any engine are
        slow), then one blank batch of each larger size, largest first. An engine's working memory grows to
        the largest batch it has run, and OpenVINO builds kernels once per new shape (~2 MB each): both now,
        not when the first crowd appears (measured in a 10,000-frame soak: bench/README.md, section Soak)."""
        sizes = sorted({int(n) for n in batch_sizes if int(n) >= 1})
        self.session.prepare(sizes)
        h, w = self.input_hw
        for _ in range(runs):
            self.infer(np.zeros((1, 3, h, w), np.float32))
        for n in reversed(sizes):
            if n > 1:
                self.infer(np.zeros((n, 3, h, w), np.float32))
