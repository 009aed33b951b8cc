"""Export Part-HOE to a self-describing ONNX file for the torch-free runtime.

    python -m export.to_onnx --checkpoint parthoe_s.pth --output parthoe_s.onnx [--keypoints] [--int8] [--int8-7bit]
                             [--fp16]
                             [--int8-static [--calibration-video V --calibration-boxes B] [--calibration-count N]]
                             [--check-video V | --check-images DIR | --check-bag BAG] [--check-boxes B | --detector D]
                             [--check-data LABELLED_DIR] [--check-device cpu|openvino|cpu,openvino]
    python -m export.to_onnx --check-only --output parthoe_s.onnx --check-video V --detector D   # judge again
    python -m export.to_onnx --random-init --output untrained.onnx          # tests and benchmarks only

The graph is the ONNX contract of runtime/contract/model_file.py (names, shapes and metadata; in words:
docs/onnx_contract.md): ``images`` float32 [N,3,256,192] (dynamic N) in, ``orientation`` [N,72] (softmax)
and ``confidence`` [N,1] out; with ``--keypoints`` also ``heatmaps`` [N,23,64,48]. Without ``--keypoints``
the heatmap branch is not in the graph at all (a fifth of the compute). After export the file is run with
onnxruntime and compared with PyTorch on the same random batch (N=1 and N=3); if any output differs by
more than 1e-4 the command exits 4 (a failed check; exit codes: runtime/errors.py). The metadata lets the
runtime configure itself from the file.

With ``--check-video`` (or ``--check-images``, ``--check-bag``; the people given by ``--check-boxes`` or found by
``--detector``) every reduced-precision file written is judged against the fp32 file on person crops of that
footage, no labels needed (export/variant_check.py, ``export.fidelity.LabelFreeTolerance``: heading change, flips,
confidence order; docs/cpu_paths.md, "The label-free check"); ``--int8-static`` then calibrates on the same
footage's other frames unless ``--calibration-video`` is given.
With ``--check-data`` (a labelled set, e.g. a folder ``python -m export.synthetic`` wrote) every reduced-precision
file written is run against the fp32 file on its crops and one line says whether it is within
``export.fidelity.Tolerance`` (at most 0.5 deg MAE lost on either angle, argmax equal to fp32's on 99 % of the
crops, the confidence's AUROC at most 0.02 lower), with the numbers, and the verdict is written into the file's
``fidelity`` metadata (``cpu=pass``, ...), which ``--device auto`` requires before it picks a reduced-precision
file on that engine (docs/cpu_paths.md). ``--check-device cpu,openvino`` judges on both engines (the fp32 file
too on OpenVINO bf16 where the CPU has native bf16). A file outside tolerance makes the command exit 4 after
everything is written.
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from export.checkpoint import build_from_checkpoint
from export.model import CONFIGS, PartHOE, part_hoe
from export.variant_check import FidelityCheck, check_devices, check_footage, check_only
from runtime.contract import INPUT_HW, INPUT_NAME, LABEL_ROUNDINGS, RANDOM_INIT, build_meta, output_names
from runtime.errors import EXIT_CHECK_FAILED, CommandParser, HoeError, guarded_main

EXPORTER = "parthoe-edge export.to_onnx 0.1.0"
PARITY_TOL = 1e-4
# --int8-static without a video calibrates on rendered figures of this export.synthetic style
DEFAULT_CALIBRATION_STYLE = "varied"
log = logging.getLogger("export.to_onnx")


class ExportGraph(nn.Module):
    """The inference graph: (orientation, confidence[, heatmaps]) in that order."""

    def __init__(self, model: PartHOE, keypoints: bool):
        super().__init__()
        self.model = model
        self.keypoints = keypoints

    def forward(self, images: torch.Tensor):
        if self.keypoints:
            heatmaps, probs, conf = self.model(images)
            return probs, conf, heatmaps
        return self.model.forward_orientation(images)


def checkpoint_label_rounding(path: Path) -> str:
    """How the checkpoint's labels were binned: recorded by export.train, else the official floor."""
    from export.checkpoint import read_checkpoint

    cfg = read_checkpoint(path).get("train_config")
    rule = cfg.get("label_rounding") if isinstance(cfg, dict) else None
    return rule if rule in LABEL_ROUNDINGS else "floor"


def metadata(weights: str, outputs: list[str], config: str, precision: str = "fp32",
             label_rounding: str = "round") -> dict[str, str]:
    """The contract's metadata map (runtime.contract.build_meta), signed by this exporter."""
    return build_meta(weights, outputs, config, precision=precision, label_rounding=label_rounding,
                      exporter=EXPORTER)


def check_output_path(path: Path) -> None:
    if path.is_dir():
        raise HoeError(f"--output {path} is a directory; give a file name such as {path / 'parthoe.onnx'}")
    parent = path.parent if str(path.parent) else Path(".")
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise HoeError(f"cannot create the output folder {parent}: {e.strerror}") from None
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise HoeError(f"cannot write {path}: permission denied; choose another --output")


def export_onnx(model: PartHOE, path: Path, keypoints: bool, meta: dict[str, str], opset: int = 17) -> None:
    import onnx

    graph = ExportGraph(model.eval(), keypoints).eval()
    names = output_names(keypoints)
    dummy = torch.zeros(2, 3, *INPUT_HW)
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notices
        torch.onnx.export(graph, (dummy,), str(path), input_names=[INPUT_NAME], output_names=names,
                          dynamic_axes={n: {0: "batch"} for n in [INPUT_NAME, *names]},
                          opset_version=opset, do_constant_folding=True, dynamo=False)
    proto = onnx.load(str(path))
    for k, v in meta.items():
        proto.metadata_props.add(key=k, value=v)
    onnx.save(proto, str(path))


def torch_outputs(model: PartHOE, x: np.ndarray, keypoints: bool) -> list[np.ndarray]:
    with torch.no_grad():
        outs = ExportGraph(model.eval(), keypoints)(torch.from_numpy(x))
    return [o.numpy() for o in outs]


def ort_outputs(path: Path, x: np.ndarray, names: list[str]) -> list[np.ndarray]:
    from runtime.engine.session import make_session

    return make_session(path).run(names, {INPUT_NAME: x})


def parity(model: PartHOE, path: Path, keypoints: bool, seed: int = 0) -> dict[str, float]:
    """Max |onnxruntime - PyTorch| per output over random batches of 1 and 3."""
    rng = np.random.default_rng(seed)
    names = output_names(keypoints)
    worst = dict.fromkeys(names, 0.0)
    for n in (1, 3):
        x = rng.standard_normal((n, 3, *INPUT_HW)).astype(np.float32)
        for name, a, b in zip(names, torch_outputs(model, x, keypoints), ort_outputs(path, x, names)):
            worst[name] = max(worst[name], float(np.abs(a - b).max()))
    return worst


def variant_path(out: Path, tag: str) -> Path:
    return out.with_name(f"{out.stem}.{tag}{out.suffix or '.onnx'}")


def report_drift(model: PartHOE, variant: Path, keypoints: bool,
                 x: np.ndarray | None = None) -> dict[str, float]:
    """Drift of an exported variant against PyTorch on ``x`` (default: 16 random inputs)."""
    from export.quantize import drift

    if x is None:
        x = np.random.default_rng(1).standard_normal((16, 3, *INPUT_HW)).astype(np.float32)
    names = output_names(keypoints)
    ref = torch_outputs(model, x, keypoints)
    var = ort_outputs(variant, x, names)
    return drift(ref[0], var[0], ref[1], var[1])


def parse_args(argv=None) -> argparse.Namespace:
    p = CommandParser(prog="python -m export.to_onnx", description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--checkpoint", type=Path, help="Part-HOE checkpoint (.pth), e.g. the official parthoe_s.pth")
    src.add_argument("--random-init", action="store_true", help="untrained weights (tests, benchmarks)")
    src.add_argument("--check-only", action="store_true",
                     help="export nothing: judge the variants an earlier export wrote beside --output (the fp32 "
                          "file) with --check-video/--check-data, and record the verdicts")
    p.add_argument("--output", type=Path, required=True, help="ONNX file to write")
    p.add_argument("--config", choices=sorted(CONFIGS), default=None,
                   help="model configuration (default: as recorded in the checkpoint, else vits)")
    p.add_argument("--keypoints", action="store_true", help="also output the 23 joint heatmaps")
    p.add_argument("--int8", action="store_true", help="also write OUTPUT.int8.onnx (dynamic int8 MatMul/Gemm)")
    p.add_argument("--int8-7bit", action="store_true",
                   help="also write OUTPUT.int8r.onnx: dynamic int8 with 7-bit weights (reduce_range), for CPUs "
                        "without VNNI (AVX2 x86), where the --int8 file's u8 x s8 pair sums saturate "
                        "(docs/cpu_paths.md)")
    p.add_argument("--fp16", action="store_true", help="also write OUTPUT.fp16.onnx (for GPU providers)")
    p.add_argument("--int8-static", action="store_true",
                   help="also write OUTPUT.qdq.onnx: static int8 (QDQ s8, per channel) calibrated on person crops, "
                        "the fastest CPU file with --device openvino (bench/README.md)")
    p.add_argument("--calibration-video", type=Path, help="--int8-static: calibrate on crops of this video ...")
    p.add_argument("--calibration-boxes", type=Path, help="... at these boxes (JSON lines, as hoe-infer --boxes)")
    p.add_argument("--calibration-count", type=int, default=64,
                   help="--int8-static: number of calibration crops (default 64; rendered figures without a video)")
    p.add_argument("--check-data", type=Path,
                   help="labelled set (e.g. python -m export.synthetic's folder, or your own in that layout): judge "
                        "every int8/fp16 file written against the fp32 file on its crops and print whether it is "
                        "within tolerance (export/fidelity.py); exit 4 if one is not")
    p.add_argument("--check-video", type=Path, metavar="V",
                   help="label-free check: judge every int8/fp16 file written against the fp32 file on person crops "
                        "of this video (your own footage), with --check-boxes or --detector; with --int8-static "
                        "and no --calibration-video it also calibrates there, on other frames (export/footage.py)")
    p.add_argument("--check-images", type=Path, metavar="DIR", help="label-free check on an image folder instead")
    p.add_argument("--check-bag", type=Path, metavar="BAG", help="label-free check on a ROS 2 bag instead")
    p.add_argument("--check-topic", metavar="NAME", help="--check-bag: its image topic (default: its only one)")
    p.add_argument("--check-boxes", type=Path, metavar="B.jsonl",
                   help="the people in the check footage: a hoe-infer --boxes JSON-lines file for its frames")
    p.add_argument("--detector", type=Path, metavar="D.onnx",
                   help="... or a person detector file (YOLOX, ultralytics, RTMDet) that finds them")
    p.add_argument("--check-limit", type=int, default=300, help="--check-data / --check-video: at most N crops "
                                                                 "(default 300)")
    p.add_argument("--check-device", default="cpu", metavar="cpu|openvino|cpu,openvino",
                   help="--check-data: judge the variants on onnxruntime (cpu), OpenVINO (bf16 where the CPU has it, "
                        "else f32; int8 layers int8) or both (default cpu); each verdict goes into the file's "
                        "metadata for --device auto")
    p.add_argument("--label-rounding", choices=sorted(LABEL_ROUNDINGS), default=None,
                   help="how the training labels binned angles (sets bin_offset_deg for the continuous angle); "
                        "default: as recorded by export.train, else floor (the official checkpoint)")
    p.add_argument("--opset", type=int, default=17)
    p.add_argument("--seed", type=int, default=0, help="seed of the random init")
    return p.parse_args(argv)


def calibration_crops(args: argparse.Namespace, footage=None) -> tuple[np.ndarray, str]:
    """Crops for --int8-static: from --calibration-video at --calibration-boxes, else from the check footage's
    even blocks (``footage``), else rendered figures."""
    from export.quantize import calibration_crops_from_video, calibration_crops_synthetic

    if args.calibration_count <= 0:
        raise HoeError(f"--calibration-count must be positive, got {args.calibration_count}")
    if (args.calibration_video is None) != (args.calibration_boxes is None):
        raise HoeError("--calibration-video and --calibration-boxes go together (crops of a video at its boxes)")
    if args.calibration_video is None and footage is not None:  # the check footage, its even blocks
        from export.footage import footage_crops
        return footage_crops(footage, args.calibration_count, part=0)
    if args.calibration_video is not None:
        for path in (args.calibration_video, args.calibration_boxes):
            if not path.is_file():
                raise HoeError(f"calibration file not found: {path}")
        crops = calibration_crops_from_video(args.calibration_video, args.calibration_boxes, args.calibration_count)
        return crops, f"{len(crops)} crops of {args.calibration_video}"
    crops = calibration_crops_synthetic(args.calibration_count, style=DEFAULT_CALIBRATION_STYLE)
    return crops, f"{args.calibration_count} rendered figures"


@dataclass
class Exported:
    """What ``export_model`` wrote and how it compared with PyTorch."""

    path: Path
    model: PartHOE
    config: str
    weights: str  # sha256:<hex> of the checkpoint, or random-init
    outputs: list[str]
    parity: dict[str, float]  # max |onnxruntime - PyTorch| per output
    parity_tol: float

    @property
    def parity_ok(self) -> bool:
        return all(v <= self.parity_tol for v in self.parity.values())  # NaN fails too

    def parity_error(self) -> str:
        bad = {k: v for k, v in self.parity.items() if not v <= self.parity_tol}
        return f"export parity failed, max abs difference above {self.parity_tol}: {bad}"


def export_model(output: Path, checkpoint: Path | None = None, *, config: str | None = None,
                 keypoints: bool = False, label_rounding: str | None = None, opset: int = 17, seed: int = 0,
                 parity_tol: float | None = None) -> Exported:
    """Export a checkpoint (or, with ``checkpoint=None``, a random-init model) to ``output`` and check its
    parity with PyTorch; prints what it wrote. A parity above ``parity_tol`` is reported in the result (the
    command exits 4 on it), not raised; ``parity_tol`` None is PARITY_TOL. User errors (bad checkpoint,
    unwritable output) raise HoeError."""
    output = Path(output)
    check_output_path(output)
    if checkpoint is None:
        torch.manual_seed(seed)
        config = config or "vits"
        model, weights = part_hoe(config), RANDOM_INIT
        rounding = label_rounding or "round"
        print(f"WARNING: exporting RANDOM-INIT weights ({config}); the model's outputs are meaningless",
              file=sys.stderr)
    else:
        model, config, weights = build_from_checkpoint(checkpoint, config)
        rounding = label_rounding or checkpoint_label_rounding(checkpoint)
    model.eval()
    names = output_names(keypoints)
    export_onnx(model, output, keypoints, metadata(weights, names, config, label_rounding=rounding), opset)
    diffs = parity(model, output, keypoints, seed)
    size_mb = output.stat().st_size / 1e6
    print(f"wrote {output} ({size_mb:.1f} MB, config {config}, weights {weights[:23]}, outputs {names})")
    print("parity onnxruntime vs PyTorch (max abs, N=1 and N=3): "
          + ", ".join(f"{k} {v:.2e}" for k, v in diffs.items()))
    return Exported(output, model, config, weights, names, diffs, PARITY_TOL if parity_tol is None else parity_tol)


def run(args: argparse.Namespace) -> int:
    if args.check_only:
        return check_only(args)
    check_output_path(args.output)
    footage = check_footage(args)
    crops, crops_text = None, ""
    if args.int8_static:  # read the calibration crops first: a bad calibration input fails before the export
        crops, crops_text = calibration_crops(args, footage)
    if args.check_data is not None:
        from export.annotations import find_dataset
        find_dataset(args.check_data)  # a missing or malformed set fails before the export, too
    if args.check_data is not None or footage is not None:
        check_devices(args.check_device)
    if args.check_limit <= 0:
        raise HoeError(f"--check-limit must be positive, got {args.check_limit}")
    variants = args.int8 or args.int8_7bit or args.int8_static or args.fp16
    check_crops = None
    if footage is not None and variants:  # the check crops, too, before anything is written
        from export.footage import footage_crops
        same = args.int8_static and (args.calibration_video is None or args.calibration_video == args.check_video)
        check_crops = footage_crops(footage, args.check_limit, part=1 if same else None)
    exported = export_model(args.output, None if args.random_init else args.checkpoint, config=args.config,
                            keypoints=args.keypoints, label_rounding=args.label_rounding, opset=args.opset,
                            seed=args.seed)
    if not exported.parity_ok:
        print(f"error: {exported.parity_error()}", file=sys.stderr)
        return EXIT_CHECK_FAILED
    model = exported.model
    if args.check_data is not None:  # the heading filter's settings for this model, before any variant copies the
        # metadata (docs/heading_filter.md, "Per-model tempering")
        from export.filter_calibration import calibrate, write_metadata
        entries = calibrate(args.output, args.check_data)
        write_metadata(args.output, entries)
        print(f"heading filter settings of {args.output.name} from {args.check_data}: "
              + ", ".join(f"{k} = {v}" for k, v in entries.items()))
    check = None
    if args.check_data is not None and variants:
        check = FidelityCheck.labelled(args.output, args.check_data, args.check_limit, args.check_device)
    elif check_crops is not None:
        check = FidelityCheck(args.output, check_crops[0], args.check_device, on=check_crops[1])
    if args.int8:
        from export.quantize import quantize_int8
        q = quantize_int8(args.output, variant_path(args.output, "int8"))
        d = report_drift(model, q, args.keypoints)
        print(f"wrote {q} ({q.stat().st_size / 1e6:.1f} MB); drift vs fp32 PyTorch on 16 random inputs: "
              + ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
        if check:
            print("\n".join(check.judge(q)))
    if args.int8_7bit:
        from export.quantize import quantize_int8
        q = quantize_int8(args.output, variant_path(args.output, "int8r"), reduce_range=True)
        d = report_drift(model, q, args.keypoints)
        print(f"wrote {q} ({q.stat().st_size / 1e6:.1f} MB, 7-bit weights); drift vs fp32 PyTorch on 16 random "
              "inputs: " + ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
        if check:
            print("\n".join(check.judge(q)))
    if args.int8_static:
        from export.quantize import quantize_static_int8
        q = quantize_static_int8(args.output, variant_path(args.output, "qdq"), crops)
        sample = crops[:16]
        d = report_drift(model, q, args.keypoints, sample)
        print(f"wrote {q} ({q.stat().st_size / 1e6:.1f} MB, calibrated on {crops_text}); drift vs fp32 PyTorch "
              f"on {len(sample)} of those crops: " + ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
        if check:
            print("\n".join(check.judge(q)))
    if args.fp16:
        from export.quantize import convert_fp16
        h = convert_fp16(args.output, variant_path(args.output, "fp16"))
        d = report_drift(model, h, args.keypoints)
        print(f"wrote {h} ({h.stat().st_size / 1e6:.1f} MB); drift vs fp32 PyTorch on 16 random inputs: "
              + ", ".join(f"{k} {v:.4g}" for k, v in d.items()))
        if check:  # a GPU file: judged on onnxruntime, which runs fp16 on any CPU
            print("\n".join(check.judge(h, devices=("cpu",))))
    if check and "openvino" in check.devices:
        from runtime.engine.isa import host_cpu
        if host_cpu().bf16:  # the fp32 file in bf16 is a variant too; without native bf16 it runs f32 (reference)
            print("\n".join(check.judge(args.output, devices=("openvino",))))
    if check and check.failed:
        print(f"error: {', '.join(p.name for p in check.failed)} outside the fidelity tolerance (see above); "
              f"use the fp32 file or another variant", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return 0


def main(argv=None) -> int:
    """Exit codes (runtime/errors.py): 0 done, 1 a user error, 2 bad usage, 4 parity above tolerance."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s: %(message)s")
    return guarded_main(lambda a: run(parse_args(a)), argv)


if __name__ == "__main__":
    sys.exit(main())
