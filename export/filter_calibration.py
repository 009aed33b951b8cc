"""How sharp a model's orientation distribution is against its real error: the grid heading filter's tempering,
measured per model and stored in the ONNX file's metadata.

    python -m export.filter_calibration --model model.onnx --data DIR [--write]

The grid filter (runtime/heading/grid_filter.py) turns the model's 72-bin distribution p and confidence c into a
likelihood L_j = floor + (1 - floor) (p_j / max p)^(beta c') with c' = max(c, min_conf) and beta = ``temper``.
For one frame on a flat prior its posterior is L / sum L, so a beta that fits the model is the one that gives
the true heading's bin the most probability on labelled crops (a temperature fit, as in Guo et al.'s
temperature scaling, on the filter's own likelihood form):

    beta* = argmax_beta  mean_i log( L_{i, t_i}(beta) / sum_j L_{i, j}(beta) ),

t_i the bin nearest crop i's label, beta over a log grid (``TEMPER_GRID``). A model whose distribution is
sharper than its errors (confident and wrong) gets a small beta, a blurred one a large beta.

beta* alone does not say how much of the model's error lasts from frame to frame: a weak model is wrong the
same way for many frames, and a filter that multiplies its frames as independent evidence grows sure of the
wrong heading. What the filter uses is a rule on the information one frame gives at beta*,
I = mean_i log(N L_{i, t_i} / sum_j L_{i, j}) nats (0 for a model that knows nothing): the shipped demo model
gives I_ref = 1.6 nats and is served best by beta 2.5 (the grid filter's default), and on the motion tuning clips
weaker models of the same recipe (I = 0.36 and 0.67) were served best near 2.5 (I / I_ref)^2 (0.12 and 0.42;
bench.temporal --tuning), so

    heading_temper = 2.5 min(1, I / I_ref)^2.

Even so, on those weaker models no filter stayed within 1 deg of the raw estimate in every phase kind of the
motion tuning clips (the smoothing lags the fast turns of a model it cannot trust), so a model with I below
``RAW_BELOW`` = 1 nat is marked ``heading_filter = raw``: the default ``grid`` then passes the raw estimate
through (runtime/heading/temporal_filters.py ``RawSmoother``), with a 1-sigma from the tempered distribution.

Stored as metadata keys ``heading_temper`` (``METADATA_KEY``), ``heading_filter`` (``grid`` or ``raw``) and
``heading_temper_source`` (how many crops, beta*, I and the MAE). The runtime reads them
(runtime/heading/temporal_filters.py ``grid_settings``); a file without them gets the grid filter with its defaults
(the shipped demo model's setting). The export hook (export/to_onnx.py, after the parity check, given labelled
crops): ``filter_calibration.write_metadata(onnx_path, calibrate(onnx_path, check_set))``.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from runtime.errors import CommandParser, HoeError, guarded_main
from runtime.heading.temporal_filters import HEADING_FILTER_KEY, HEADING_TEMPER_KEY

METADATA_KEY = HEADING_TEMPER_KEY
SOURCE_KEY = "heading_temper_source"
TEMPER_GRID = np.geomspace(0.1, 10.0, 81)
TEMPER_REF, INFO_REF = 2.5, 1.6  # the grid filter's default tempering and the shipped model's I (nats)
RAW_BELOW = 1.0  # nats: a model that gives less per frame gets heading_filter = raw (module docstring)


def filter_kind(info_nats: float) -> str:
    """``heading_filter`` for a model whose frame gives ``info_nats``: "raw" below RAW_BELOW, else "grid"."""
    return "raw" if float(info_nats) < RAW_BELOW else "grid"


def filter_temper(info_nats: float) -> float:
    """The rule of the module docstring: 2.5 min(1, I / I_ref)^2, at least 0.05."""
    return max(0.05, TEMPER_REF * min(1.0, max(float(info_nats), 0.0) / INFO_REF) ** 2)


def fit_temper(probs, conf, true_deg, bin_offset_deg: float = 0.0, floor: float = 0.01, min_conf: float = 0.05,
               grid=TEMPER_GRID) -> tuple[float, np.ndarray]:
    """(beta*, the mean log score of every beta in ``grid``) for N crops: ``probs`` [N, bins] the model's
    distributions, ``conf`` [N], ``true_deg`` [N] the labels (see the module docstring)."""
    p = np.asarray(probs, np.float64)
    n, bins = p.shape
    c = np.maximum(np.asarray(conf, np.float64).reshape(n), min_conf)
    width = 360.0 / bins
    t = np.rint((np.asarray(true_deg, np.float64).reshape(n) - bin_offset_deg) / width).astype(int) % bins
    ratio = p / np.maximum(p.max(axis=1, keepdims=True), 1e-300)
    log_ratio = np.log(np.maximum(ratio, 1e-300))
    scores = np.empty(len(grid))
    for k, beta in enumerate(grid):
        like = floor + (1.0 - floor) * np.exp(beta * c[:, None] * log_ratio)
        scores[k] = float(np.mean(np.log(like[np.arange(n), t]) - np.log(like.sum(axis=1))))
    return float(grid[int(np.argmax(scores))]), scores


def model_outputs(onnx_path, data_dir, protocol: str = "full"):
    """(probs [N, bins], confidence [N], labels [N], bin_offset_deg) of a Part-HOE file on a labelled split
    (export.annotations' layouts), cropped as the runtime crops a box."""
    import cv2

    from export.annotations import load_dataset
    from runtime.hoe.estimator import HoeEstimator

    est = HoeEstimator(onnx_path, warn_untrained=False)
    samples = load_dataset(data_dir, "val")
    if not samples:
        raise HoeError(f"{data_dir} has no labelled samples")
    probs, conf, labels = [], [], []
    for s in samples:
        image = cv2.imread(str(s.image_path))
        if image is None:
            raise HoeError(f"cannot read {s.image_path}")
        x, y, w, h = (float(v) for v in s.bbox_xywh)
        out = est.infer(est.crop(image, np.array([[x, y, x + w, y + h]])).images)
        probs.append(out.orientation[0])
        conf.append(float(out.confidence[0]))
        labels.append(s.deg)
    return np.array(probs), np.array(conf), np.array(labels), est.meta.bin_offset_deg


def calibrate(onnx_path, data_dir) -> dict[str, str]:
    """The metadata entries (``METADATA_KEY``, ``SOURCE_KEY``) for a model measured on ``data_dir``."""
    probs, conf, labels, offset = model_outputs(onnx_path, data_dir)
    beta, scores = fit_temper(probs, conf, labels, offset)
    info = float(scores.max() + np.log(probs.shape[1]))
    width = 360.0 / probs.shape[1]
    top = probs.argmax(axis=1) * width + offset
    mae = float(np.mean(np.abs((top - labels + 180.0) % 360.0 - 180.0)))
    return {METADATA_KEY: f"{filter_temper(info):.3g}", HEADING_FILTER_KEY: filter_kind(info),
            SOURCE_KEY: f"{len(labels)} labelled crops: beta* {beta:.3g}, I {info:.3f} nats, argmax MAE {mae:.1f} deg"}


def write_metadata(onnx_path, entries: dict[str, str]) -> None:
    """Add (or replace) the calibration's metadata entries of an ONNX file in place (export.quantize's writer)."""
    from export.quantize import update_metadata

    update_metadata(onnx_path, entries)


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m export.filter_calibration", description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True, type=Path, help="Part-HOE ONNX model")
    ap.add_argument("--data", required=True, type=Path, help="a labelled split (e.g. the synthetic val folder)")
    ap.add_argument("--write", action="store_true", help="store the result in the model's metadata")
    args = ap.parse_args(argv)
    entries = calibrate(args.model, args.data)
    print(" ".join(f"{k}={v}" for k, v in entries.items()))
    if args.write:
        write_metadata(args.model, entries)
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
