"""The ONNX contract between ``export/`` (which writes Part-HOE files) and ``runtime/`` (which reads them).

Everything both sides must agree on lives here and only here: tensor names, the crop size, the bin layout,
the joint count, the preprocessing constants and the metadata keys with their parsing. ``export.to_onnx``
writes its metadata through ``build_meta``; ``runtime.hoe.estimator`` reads it through ``parse_meta``. The
module is numpy-free and torch-free. The contract in words, with the reasons behind each value, is
docs/onnx_contract.md.

Graph:
- input ``images``: float32 (or float16 for an fp16 file) [N, 3, 256, 192], dynamic N, normalised as the
  metadata says (RGB, /255, ImageNet mean/std for every file this project writes);
- outputs ``orientation`` [N, 72] softmax probabilities, ``confidence`` [N, 1] in (0, 1) and, in files
  exported with ``--keypoints``, ``heatmaps`` [N, 23, 64, 48] (raw joint heatmaps).

Metadata (``metadata_props``, all strings): ``model_kind`` = ``part-hoe``; ``input_size`` "H,W"; ``mean`` /
``std`` three floats in ``color_order``; ``color_order`` RGB or BGR; ``bins``; ``bin_width_deg``;
``bin_offset_deg`` (bin i's centre is at width * i + offset: 2.5 for labels floored to the bin's lower edge
as the official code does, 0 for labels rounded to the nearest bin); ``label_rounding``;
``angle_convention``; ``outputs`` (comma-separated names); ``weights`` (``sha256:<hex>`` of the checkpoint,
or ``random-init``); ``config``; ``precision`` (fp32 / int8 / int8-static / fp16); ``exporter``;
``preprocessing``; ``quantization`` (how a reduced-precision file was made, in words); ``fidelity``, the
verdicts of ``export.fidelity.Tolerance`` by the engine and CPU class the file was judged on,
``device[@class]=verdict`` pairs comma-separated (``cpu@avx2=pass,openvino-f32@avx2=fail``; written by
``export.to_onnx --check-data`` or ``--check-video``, read by the ``--device auto`` choice: a reduced-precision
file is chosen only where it passed, docs/cpu_paths.md); ``fidelity_figures``, JSON by the same keys: the
rule (labelled or label-free), the crops and the figures each verdict was made on.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from runtime.errors import HoeError

MODEL_KIND = "part-hoe"
INPUT_NAME = "images"
ORIENTATION = "orientation"
CONFIDENCE = "confidence"
HEATMAPS = "heatmaps"
REQUIRED_OUTPUTS = (ORIENTATION, CONFIDENCE)

INPUT_HW = (256, 192)  # crop height, width
NUM_BINS = 72
BIN_WIDTH_DEG = 360.0 / NUM_BINS  # 5 degrees
NUM_JOINTS = 23  # 17 COCO body joints + 6 foot joints
HEATMAP_HW = (INPUT_HW[0] // 4, INPUT_HW[1] // 4)  # (64, 48)
IMAGENET_MEAN_RGB = (0.485, 0.456, 0.406)
IMAGENET_STD_RGB = (0.229, 0.224, 0.225)
COLOR_ORDERS = ("RGB", "BGR")
RANDOM_INIT = "random-init"  # the ``weights`` value of an untrained file
ANGLE_CONVENTION = ("MEBOW: body yaw relative to the camera, degrees in [0,360); 0 = facing away from the camera, "
                    "90 = facing image-left, 180 = facing the camera, 270 = facing image-right")
PREPROCESSING = ("box center/scale x1.25 at aspect 0.75, HRNet affine, INTER_LINEAR, black border, RGB/255, "
                 "mean/std")
LABEL_ROUNDINGS = ("round", "floor")
REQUIRED_META = ("model_kind", "input_size", "mean", "std", "color_order", "bins", "bin_width_deg", "outputs",
                 "weights")
FIDELITY = "fidelity"  # metadata key of the fidelity verdicts (see the module docstring)
FIDELITY_FIGURES = "fidelity_figures"  # JSON: per verdict key, the rule, the crops and the figures it was judged on
FIDELITY_VERDICTS = ("pass", "fail")
_REEXPORT = "re-export the model with python -m export.to_onnx"


@dataclass(frozen=True)
class ModelMeta:
    """The parsed metadata of a Part-HOE file (see the module docstring for each field)."""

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
        """False for a random-init file: its orientations are meaningless."""
        return self.weights != RANDOM_INIT


def output_names(keypoints: bool) -> list[str]:
    """The graph's outputs in their fixed order."""
    return [ORIENTATION, CONFIDENCE] + ([HEATMAPS] if keypoints else [])


def bin_offset(label_rounding: str) -> float:
    """Centre of bin i is width * i + offset: floored labels put a [5i, 5i+5) angle in bin i (offset 2.5)."""
    if label_rounding not in LABEL_ROUNDINGS:
        raise ValueError(f"label_rounding must be one of {LABEL_ROUNDINGS}, got {label_rounding!r}")
    return BIN_WIDTH_DEG / 2 if label_rounding == "floor" else 0.0


def build_meta(weights: str, outputs: list[str], config: str, precision: str = "fp32",
               label_rounding: str = "round", exporter: str = "") -> dict[str, str]:
    """The metadata map ``export.to_onnx`` writes into every file (parsed back by ``parse_meta``)."""
    return {
        "model_kind": MODEL_KIND,
        "input_size": f"{INPUT_HW[0]},{INPUT_HW[1]}",
        "mean": ",".join(str(v) for v in IMAGENET_MEAN_RGB),
        "std": ",".join(str(v) for v in IMAGENET_STD_RGB),
        "color_order": "RGB",
        "bins": str(NUM_BINS),
        "bin_width_deg": str(BIN_WIDTH_DEG),
        "bin_offset_deg": str(bin_offset(label_rounding)),
        "label_rounding": label_rounding,
        "angle_convention": ANGLE_CONVENTION,
        "outputs": ",".join(outputs),
        "weights": weights,
        "config": config,
        "precision": precision,
        "exporter": exporter,
        "preprocessing": PREPROCESSING,
    }


def format_fidelity(verdicts: dict[str, str]) -> str:
    """The ``fidelity`` value of a {device: "pass" | "fail"} map (devices sorted, so it is stable)."""
    for device, verdict in verdicts.items():
        if verdict not in FIDELITY_VERDICTS or not device or any(c in device for c in ",="):
            raise ValueError(f"a fidelity verdict is device=pass|fail, got {device!r}={verdict!r}")
    return ",".join(f"{d}={verdicts[d]}" for d in sorted(verdicts))


def parse_fidelity(text: str | None) -> dict[str, str]:
    """{device: "pass" | "fail"} of a ``fidelity`` value; absent, empty or malformed pairs are no verdict
    (never an error: a file without verdicts is still a valid model, only not one ``--device auto`` picks)."""
    out = {}
    for pair in (text or "").split(","):
        device, _, verdict = pair.strip().partition("=")
        if device and verdict.strip() in FIDELITY_VERDICTS:
            out[device.strip()] = verdict.strip()
    return out


def _floats(text: str, n: int, key: str, path) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in str(text).split(","))
    except ValueError:
        vals = ()
    if len(vals) != n or not all(v == v and abs(v) != float("inf") for v in vals):
        raise HoeError(f"{path}: metadata '{key}' should be {n} comma-separated finite numbers, got {text!r}; "
                       f"{_REEXPORT}")
    return vals


def is_part_hoe(props: dict[str, str]) -> bool:
    """True when a metadata map says it is a Part-HOE file."""
    return props.get("model_kind") == MODEL_KIND


def parse_meta(props: dict[str, str], path: str | Path) -> ModelMeta:
    """Validate the metadata map of a session; a file without Part-HOE metadata is refused (HoeError)."""
    if not is_part_hoe(props):
        raise HoeError(f"{path} is not a Part-HOE orientation model (no model_kind=part-hoe metadata; a person "
                       "detector goes to --detector). Export one with python -m export.to_onnx")
    missing = [k for k in REQUIRED_META if k not in props]
    if missing:
        raise HoeError(f"{path}: Part-HOE metadata lacks {', '.join(missing)}; {_REEXPORT}")
    h, w = _floats(props["input_size"], 2, "input_size", path)
    if h != int(h) or w != int(w) or h < 1 or w < 1:
        raise HoeError(f"{path}: metadata 'input_size' should be two positive integers, got "
                       f"{props['input_size']!r}; {_REEXPORT}")
    bins = _floats(props["bins"], 1, "bins", path)[0]
    if bins != int(bins) or bins < 2:
        raise HoeError(f"{path}: metadata 'bins' should be an integer >= 2, got {props['bins']!r}; {_REEXPORT}")
    meta = ModelMeta(
        input_hw=(int(h), int(w)), mean=_floats(props["mean"], 3, "mean", path),
        std=_floats(props["std"], 3, "std", path), color_order=props["color_order"], bins=int(bins),
        bin_width_deg=_floats(props["bin_width_deg"], 1, "bin_width_deg", path)[0],
        outputs=tuple(props["outputs"].split(",")), weights=props["weights"],
        precision=props.get("precision", "fp32"), exporter=props.get("exporter", ""),
        bin_offset_deg=_floats(props.get("bin_offset_deg", "0"), 1, "bin_offset_deg", path)[0],
        angle_convention=props.get("angle_convention", ""))
    if meta.color_order not in COLOR_ORDERS:
        raise HoeError(f"{path}: metadata color_order must be RGB or BGR, got {meta.color_order!r}")
    if any(s <= 0 for s in meta.std):
        raise HoeError(f"{path}: metadata 'std' must be positive, got {props['std']!r}; {_REEXPORT}")
    if abs(meta.bins * meta.bin_width_deg - 360.0) > 1e-6:
        raise HoeError(f"{path}: {meta.bins} bins of {meta.bin_width_deg} degrees do not cover 360 degrees")
    return meta
