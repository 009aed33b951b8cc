"""Reduced-precision variants of an exported Part-HOE ONNX file, and their drift against fp32.

- int8 (dynamic): onnxruntime dynamic quantization of MatMul/Gemm only (weights int8 per tensor,
  activations quantized on the fly). Quantizing the convolutions dynamically too (ConvInteger) was measured
  slower on this CPU (bench/README.md, section Latency), so they stay fp32. The fastest int8 file for
  onnxruntime's CPU provider.
- int8 (static, ``quantize_static_int8``): per-channel int8 weights and int8 activations with scales
  calibrated on real-looking person crops, for MatMul/Gemm and the convolutions, in QDQ format by default.
  The attention products (Q.K^T and softmax.V, MatMuls of two activations) stay fp32 by default: quantizing
  the softmax output costs accuracy and, on OpenVINO, speed. This is the file for the OpenVINO backend
  (runtime/engine/openvino.py), which runs QDQ int8 on the CPU's AMX/VNNI units; onnxruntime's CPU provider
  runs it slower than the dynamic file (docs/history/latency.md).
- fp16: all weights and activations in float16 with float32 graph inputs/outputs; for GPU providers (no gain
  on the CPU provider).
- ``optimize_offline``: onnxruntime's graph optimisations done once and saved, so a session skips them.
The metadata of the fp32 file is carried over with ``precision`` updated (and ``quantization`` saying how).

    python -m export.quantize --model parthoe.onnx --output parthoe.qdq.onnx --video clip.mp4 --boxes b.jsonl
    python -m export.quantize --model parthoe.onnx --output parthoe.qdq.onnx --synthetic 64

Exit codes: runtime/errors.py (0 done, 1 a user error, 2 bad usage).
"""
from __future__ import annotations

import logging
import sys
import tempfile
from pathlib import Path

import numpy as np
import onnx

from runtime.contract import BIN_WIDTH_DEG, CONFIDENCE, INPUT_NAME, ORIENTATION
from runtime.errors import CommandParser, HoeError, guarded_main

log = logging.getLogger(__name__)

QUANT_FORMATS = ("qdq", "qoperator")
ACTIVATION_TYPES = ("s8", "u8")


def save_with_metadata(model: onnx.ModelProto, props: dict[str, str], path: str | Path) -> None:
    """Write ``model`` to ``path`` with exactly ``props`` as its metadata, written beside it and renamed: the file
    is never left half written (every writer of a file's metadata in ``export`` goes through here)."""
    import os

    del model.metadata_props[:]
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        onnx.save(model, str(tmp))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def update_metadata(path: str | Path, entries: dict[str, str]) -> None:
    """Add (or replace) metadata entries of an ONNX file in place."""
    model = onnx.load(str(path))
    save_with_metadata(model, {**{p.key: p.value for p in model.metadata_props}, **entries}, path)


def copy_metadata(src: onnx.ModelProto, dst_path: str | Path, **updates: str) -> None:
    """The variant at ``dst_path`` gets ``src``'s metadata, with ``updates``."""
    save_with_metadata(onnx.load(str(dst_path)), {**{p.key: p.value for p in src.metadata_props}, **updates},
                       dst_path)


def quantize_int8(fp32_path: str | Path, out_path: str | Path, *, weight_type: str = "s8", per_channel: bool = False,
                  reduce_range: bool = False, fuse_first: bool = False, quantize_attention: bool = False) -> Path:
    """Dynamic int8 of the MatMul/Gemm layers, the heads' Gemms included: a dynamic layer's output stays
    float (int32 accumulators times the scales), so the logits are not rounded to int8 levels as they are in
    a static file, and its fidelity needs no exception for the heads (bench/README.md, section Fidelity).

    The defaults are the file ``--int8`` writes. The other knobs exist to be measured (bench/README.md, "AVX2
    host"): ``weight_type`` "u8" (uint8 weights: onnxruntime's U8U8 kernels instead of U8S8), ``per_channel``
    weight scales, ``reduce_range`` (7-bit weights: on CPUs without VNNI the U8S8 kernel's 16-bit pairwise
    sums can saturate, which 7 bits rule out), ``fuse_first`` (onnxruntime's portable graph fusions,
    LayerNorm/GELU/bias, applied before quantizing: ``optimize_offline`` "extended"), ``quantize_attention``
    (the attention products Q.K^T and softmax.V, MatMuls of two activations, dynamically quantized too:
    onnxruntime's MatMulConstBOnly off)."""
    from onnxruntime.quantization import QuantType, quantize_dynamic

    if weight_type not in ACTIVATION_TYPES:
        raise ValueError(f"weight_type must be one of {ACTIVATION_TYPES}, got {weight_type!r}")
    src = onnx.load(str(fp32_path), load_external_data=False)
    with tempfile.TemporaryDirectory() as tmp:
        pre = _pre_process(Path(fp32_path), Path(tmp))
        if fuse_first:
            pre = optimize_offline(pre, Path(tmp) / "fused.onnx", level="extended")
        quantize_dynamic(str(pre), str(out_path), weight_type=QuantType.QInt8 if weight_type == "s8"
                         else QuantType.QUInt8, op_types_to_quantize=["MatMul", "Gemm"], per_channel=per_channel,
                         reduce_range=reduce_range, extra_options={"MatMulConstBOnly": not quantize_attention})
    how = (f"dynamic u8 activations, {'int8' if weight_type == 's8' else 'uint8'} weights "
           f"{'per channel' if per_channel else 'per tensor'}{', 7-bit (reduce_range)' if reduce_range else ''}, "
           f"ops MatMul/Gemm{', attention products too' if quantize_attention else ''}"
           f"{', onnxruntime extended fusions first' if fuse_first else ''}")
    copy_metadata(src, out_path, precision="int8", quantization=how)
    return Path(out_path)


def _pre_process(fp32_path: Path, tmp: Path) -> Path:
    """Shape inference + graph cleanup, as onnxruntime recommends before quantizing (skipped if it fails)."""
    pre = tmp / "pre.onnx"
    try:
        from onnxruntime.quantization.shape_inference import quant_pre_process
        quant_pre_process(str(fp32_path), str(pre), skip_symbolic_shape=True)
        return pre
    except Exception as e:  # pre-processing is an optimisation; quantize the plain graph if it fails
        log.info("quant_pre_process skipped: %s", e)
        return fp32_path


def attention_matmuls(model: onnx.ModelProto) -> list[str]:
    """Names of the MatMul nodes that multiply two activations (no weight input): Q.K^T and softmax.V."""
    weights = {i.name for i in model.graph.initializer}
    consts = {o for n in model.graph.node if n.op_type == "Constant" for o in n.output}
    return [n.name for n in model.graph.node
            if n.op_type == "MatMul" and not any(i in weights or i in consts for i in n.input)]


def patch_embed_nodes(model: onnx.ModelProto) -> list[str]:
    """The patch-embedding convolution (the first layer: it reads the normalised image)."""
    return [n.name for n in model.graph.node if n.op_type == "Conv" and INPUT_NAME in n.input]


class CropReader:
    """onnxruntime CalibrationDataReader over an array of model inputs [N,3,H,W], one crop per call."""

    def __init__(self, images: np.ndarray, input_name: str = INPUT_NAME):
        self.images = np.ascontiguousarray(images, dtype=np.float32)
        self.input_name = input_name
        self.pos = 0

    def get_next(self):
        if self.pos >= len(self.images):
            return None
        self.pos += 1
        return {self.input_name: self.images[self.pos - 1:self.pos]}

    def rewind(self) -> None:
        self.pos = 0


# No "entropy": through quantize_static, onnxruntime 1.32's entropy calibrator gets as many histogram bins as
# quantized bins (128), so its only candidate threshold is the full range, i.e. the min-max ranges (measured:
# identical scales in every layer, bench/README.md section Fidelity).
CALIBRATION_METHODS = ("minmax", "minmax-average", "percentile")


def head_nodes(model: onnx.ModelProto, op_types=("MatMul", "Gemm", "Conv")) -> list[str]:
    """The decoder's matrix layers: nodes of ``op_types`` that some graph output does not depend on.

    Every backbone layer feeds every output (orientation, confidence, heatmaps), while a head layer feeds
    only its own branch: the orientation Gemm (logits -> softmax), the confidence branch (two convolutions
    and a Gemm -> sigmoid) and, with --keypoints, the heatmap convolution. Found by walking back from each
    output, so it needs no node names."""
    producer = {o: i for i, n in enumerate(model.graph.node) for o in n.output}
    ancestors = []
    for out in model.graph.output:
        seen, todo = set(), [producer[out.name]] if out.name in producer else []
        while todo:
            i = todo.pop()
            if i in seen:
                continue
            seen.add(i)
            todo.extend(producer[t] for t in model.graph.node[i].input if t in producer)
        ancestors.append(seen)
    if len(ancestors) < 2:
        return []
    branch_only = set.union(*ancestors) - set.intersection(*ancestors)
    return [model.graph.node[i].name for i in sorted(branch_only) if model.graph.node[i].op_type in op_types]


def quantize_static_int8(fp32_path: str | Path, out_path: str | Path, calibration: np.ndarray, *,
                         quant_format: str = "qdq", activation: str = "s8", per_channel: bool = True,
                         exclude_attention: bool = True, exclude_patch_embed: bool = False,
                         keep_heads_fp32: bool = True, calibrate_method: str = "minmax",
                         keep_fp32: tuple[str, ...] = (),
                         op_types: tuple[str, ...] = ("MatMul", "Gemm", "Conv")) -> Path:
    """Static int8 with activation ranges calibrated on ``calibration`` crops [N,3,H,W].

    Use crops that look like the deployment's (person crops of real video, or at least rendered figures):
    random noise gives ranges the real activations do not have. ``activation`` "s8" (symmetric int8) suits
    OpenVINO and VNNI/AMX; "u8" (asymmetric uint8) suits onnxruntime's U8S8 kernels.

    ``keep_heads_fp32`` (default) leaves the decoder's layers (``head_nodes``) unquantized. Quantized, the
    orientation Gemm's output (the softmax's logits) and the confidence Gemm's output (the sigmoid's input)
    are rounded to 255 levels spread over the calibration range, so the confidence takes a few dozen values
    and the probabilities tie (measured on trained models: bench/README.md, section Fidelity). The heads are
    about 2 % of the ViT-S's multiply-adds. ``calibrate_method``: onnxruntime's min-max (default) or
    percentile (99.999 %) ranges, or "minmax-average" (each range the running mean of the per-crop minima and
    maxima: narrower, clips more; measured worse). ``keep_fp32``: names of further nodes left unquantized.
    """
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static

    if quant_format not in QUANT_FORMATS:
        raise ValueError(f"quant_format must be one of {QUANT_FORMATS}, got {quant_format!r}")
    if activation not in ACTIVATION_TYPES:
        raise ValueError(f"activation must be one of {ACTIVATION_TYPES}, got {activation!r}")
    if calibrate_method not in CALIBRATION_METHODS:
        raise ValueError(f"calibrate_method must be one of {CALIBRATION_METHODS}, got {calibrate_method!r}")
    calibration = np.asarray(calibration, dtype=np.float32)
    if calibration.ndim != 4 or len(calibration) == 0:
        raise HoeError(f"calibration crops must be a non-empty [N,3,H,W] array, got shape {calibration.shape}")
    fp32_path = Path(fp32_path)
    src = onnx.load(str(fp32_path), load_external_data=False)
    method = CalibrationMethod.Percentile if calibrate_method == "percentile" else CalibrationMethod.MinMax
    with tempfile.TemporaryDirectory() as tmp:
        pre = _pre_process(fp32_path, Path(tmp))
        graph = onnx.load(str(pre), load_external_data=False)
        exclude = (attention_matmuls(graph) if exclude_attention else []) + \
            (patch_embed_nodes(graph) if exclude_patch_embed else []) + \
            (head_nodes(graph, op_types) if keep_heads_fp32 else []) + list(keep_fp32)
        symmetric = activation == "s8"
        quantize_static(
            str(pre), str(out_path), CropReader(calibration),
            quant_format=QuantFormat.QDQ if quant_format == "qdq" else QuantFormat.QOperator,
            per_channel=per_channel, weight_type=QuantType.QInt8,
            activation_type=QuantType.QInt8 if symmetric else QuantType.QUInt8,
            op_types_to_quantize=list(op_types), nodes_to_exclude=exclude,
            calibrate_method=method,
            # not CalibMaxIntermediateOutputs: onnxruntime 1.32 discards the outputs it collected at each
            # limit instead of merging their ranges (calibrate.py, MinMaxCalibrater.collect_data)
            extra_options={"ActivationSymmetric": symmetric,
                           "CalibMovingAverage": calibrate_method == "minmax-average"})
    how = (f"static {quant_format} {activation} activations, int8 weights "
           f"{'per channel' if per_channel else 'per tensor'}, ops {'/'.join(op_types)}, "
           f"{calibrate_method} calibration on {len(calibration)} crops"
           + (", attention matmuls fp32" if exclude_attention else "")
           + (", patch embed fp32" if exclude_patch_embed else "")
           + (", heads fp32" if keep_heads_fp32 else "")
           + (f", {len(keep_fp32)} more nodes fp32" if keep_fp32 else ""))
    copy_metadata(src, out_path, precision="int8", quantization=how)
    return Path(out_path)


def optimize_offline(src_path: str | Path, out_path: str | Path, level: str = "extended") -> Path:
    """Run onnxruntime's graph optimisations once and save the result (``optimized_model_filepath``).

    "extended" keeps the file portable across CPUs (fusions only); "all" adds layout changes specific to
    this machine's instruction set, which onnxruntime says not to ship. The metadata is kept.
    """
    import onnxruntime as ort

    levels = {"basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
              "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
              "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL}
    so = ort.SessionOptions()
    so.graph_optimization_level = levels[level]
    so.optimized_model_filepath = str(out_path)
    so.log_severity_level = 3
    ort.InferenceSession(str(src_path), so, providers=["CPUExecutionProvider"])
    return Path(out_path)


def convert_fp16(fp32_path: str | Path, out_path: str | Path) -> Path:
    from onnxruntime.transformers.float16 import convert_float_to_float16

    src = onnx.load(str(fp32_path))
    half = convert_float_to_float16(src, keep_io_types=True)
    onnx.save(half, str(out_path))
    copy_metadata(src, out_path, precision="fp16")
    return Path(out_path)


def drift(ref_probs: np.ndarray, probs: np.ndarray, ref_conf: np.ndarray, conf: np.ndarray,
          bin_width_deg: float = BIN_WIDTH_DEG) -> dict[str, float]:
    """How far a variant's outputs are from the reference's on the same crops."""
    from runtime.hoe.estimator import decode_orientation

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
        "max_abs_conf": float(np.abs(np.asarray(conf, np.float64).ravel()
                                     - np.asarray(ref_conf, np.float64).ravel()).max()),
    }


def calibration_crops_from_video(video: str | Path, boxes_path: str | Path, count: int, normalizer=None,
                                 every: int = 1, first_frame: int = 0, stop_frame: int | None = None) -> np.ndarray:
    """Up to ``count`` model inputs cut from a video at the boxes of a ``--boxes`` JSON-lines file
    (runtime/detect/boxes.py format), from frames ``first_frame`` <= i < ``stop_frame`` with i % ``every`` == 0.

    The frames are spread evenly over that span (when the video reports its frame count), so the crops see
    the whole clip's people and lighting rather than its first seconds: with m boxes per frame on average,
    about 1.2 count / m frames at evenly spaced positions among the frames that have boxes."""
    import cv2

    from runtime.detect.boxes import ExternalBoxes
    from runtime.hoe.crop import crop_batch

    boxes = ExternalBoxes(boxes_path)
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise HoeError(f"cannot open the calibration video {video}")
    n_frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    stop = n_frames if stop_frame is None else (min(stop_frame, n_frames) if n_frames > 0 else stop_frame)
    chosen = None  # None: every frame with boxes, in order, until ``count`` crops
    if stop:
        cand = [i for i in range(first_frame, stop) if i % every == 0 and len(boxes.for_frame(i))]
        if cand:
            per_frame = sum(len(boxes.for_frame(i)) for i in cand) / len(cand)
            k = min(len(cand), int(np.ceil(1.2 * count / per_frame)) + 1)  # a margin: boxes per frame vary
            chosen = {cand[j] for j in np.unique(np.linspace(0, len(cand) - 1, k).round().astype(int))}
    out, index = [], 0
    try:
        while len(out) < count and (stop is None or index < stop):
            ok, frame = cap.read()
            if not ok:
                break
            dets = boxes.for_frame(index)
            if index >= first_frame and len(dets) and index % every == 0 and (chosen is None or index in chosen):
                out.extend(crop_batch(frame, dets.boxes, normalizer).images)
            index += 1
    finally:
        cap.release()
    if not out:
        raise HoeError(f"no calibration crops: {boxes_path} has no boxes for the frames of {video}")
    return np.stack(out[:count])


def calibration_crops_synthetic(count: int, seed: int = 0, normalizer=None, style: str = "varied") -> np.ndarray:
    """``count`` crops of rendered figures (export/synthetic/, in ``style``) at their annotated boxes."""
    from export.synthetic import render_sample
    from runtime.hoe.crop import crop_batch

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        r = render_sample(rng, style=style)
        x, y, w, h = (float(v) for v in r.bbox_xywh)
        out.append(crop_batch(r.image, [[x, y, x + w, y + h]], normalizer).images[0])
    return np.stack(out)


def _main(argv) -> int:
    p = CommandParser(prog="python -m export.quantize",
                                description="Static int8 (QDQ, per channel) Part-HOE file calibrated on crops")
    p.add_argument("--model", type=Path, required=True, help="fp32 Part-HOE ONNX (python -m export.to_onnx)")
    p.add_argument("--output", type=Path, required=True)
    p.add_argument("--video", type=Path, help="calibration video (with --boxes)")
    p.add_argument("--boxes", type=Path, help="person boxes of --video, JSON lines (bench.bg_boxes, hoe-infer)")
    p.add_argument("--synthetic", type=int, metavar="N", help="calibrate on N rendered figures instead")
    p.add_argument("--count", type=int, default=64, help="calibration crops taken from --video (default 64)")
    p.add_argument("--format", choices=QUANT_FORMATS, default="qdq")
    p.add_argument("--activation", choices=ACTIVATION_TYPES, default="s8")
    p.add_argument("--quantize-attention", action="store_true", help="also quantize Q.K^T and softmax.V")
    args = p.parse_args(argv)
    if args.video and args.boxes:
        crops = calibration_crops_from_video(args.video, args.boxes, args.count)
    elif args.synthetic:
        crops = calibration_crops_synthetic(args.synthetic)
    else:
        raise HoeError("give calibration crops: --video with --boxes, or --synthetic N")
    if not args.model.is_file():
        raise HoeError(f"model not found: {args.model}")
    out = quantize_static_int8(args.model, args.output, crops, quant_format=args.format,
                               activation=args.activation, exclude_attention=not args.quantize_attention)
    d = file_drift(args.model, out, crops[:16])
    print(f"wrote {out} ({out.stat().st_size / 1e6:.1f} MB), calibrated on {len(crops)} crops; drift vs the "
          f"fp32 file on {min(len(crops), 16)} of them: max abs prob {d['max_abs_prob']:.2g}, argmax within 1 bin "
          f"{d['argmax_within_1_bin']:.3f}, continuous angle max {d['continuous_deg_max']:.2f} deg")
    return 0


def file_drift(fp32_path: str | Path, variant_path: str | Path, crops: np.ndarray) -> dict[str, float]:
    """``drift`` of a variant file against its fp32 file on the same crops, both run by onnxruntime (CPU)."""
    from runtime.engine.session import make_session

    ref, var = (make_session(path).run([ORIENTATION, CONFIDENCE], {INPUT_NAME: crops})
                for path in (fp32_path, variant_path))
    return drift(ref[0], var[0], ref[1], var[1])


def main(argv=None) -> int:
    return guarded_main(_main, argv)


if __name__ == "__main__":
    sys.exit(main())
