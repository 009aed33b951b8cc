"""Fidelity of every reduced-precision variant against fp32, on a trained model (bench/README.md, "Fidelity").

    python -m bench.fidelity --model run/checkpoint.pth --data syn_val --video vtest.avi --boxes vtest.jsonl \
        --work /tmp/fidelity --json fidelity.json --markdown fidelity.md [--ablation]

Steps:
1. export the checkpoint with export.to_onnx's ``export_model`` and write each file ``to_onnx`` offers: fp32,
   dynamic int8 (``--int8``), static QDQ int8 (``--int8-static``; calibrated without a video, as a user who
   gives none gets, and calibrated on crops of ``--video``) and fp16 (``--fp16``, for GPU providers); the
   files are kept under ``--work``/<checkpoint sha256 prefix>/ and reused;
2. run each runtime variant (a file on a device of ``runtime.engine.session.make_session``: onnxruntime CPU,
   OpenVINO f32 / bf16) over the labelled crops of ``--data`` (ground-truth boxes, full-body protocol) and
   over person crops of ``--video`` at ``--boxes``; the video's crops for calibration come from its first
   ``--split`` part and those for evaluation from the rest, so no crop is calibrated on and judged;
3. compare each with onnxruntime fp32 on the same crops (export/fidelity.py: MAE and Acc-22.5 and their
   change, argmax agreement within 0 and 1 bin, |confidence change|, max recall at 100 % precision and AUROC
   of the confidence) and judge it against ``export.fidelity.Tolerance``;
4. ``--ablation``: static int8 files that each change ONE thing of the previous default (heads quantized,
   rendered "varied" figures, min-max, per channel), to show what costs the accuracy; onnxruntime CPU only.

The fp16 file is for GPU providers; without a GPU it runs here on onnxruntime's CPU provider (its numbers
are the file's, a GPU's kernels may differ in the last bits). Exit codes: runtime/errors.py.
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from runtime.errors import CommandParser, HoeError, guarded_main

# The speed order of the CPU variants is measured per ISA class, not fixed: ``fastest_first`` reads
# runtime.engine.auto's table (AMX and AVX2 hosts measured, bench/README.md "Latency"; the other classes in their
# expected order, docs/cpu_paths.md), the same one ``--device auto`` falls back on without a probe.
FILE_KIND = {"fp32": "fp32", "int8": "int8", "qdq": "qdq", "qdq_video": "qdq", "fp16": "fp16"}  # file -> kind


def fastest_first(isa_class: str | None = None, variants=None) -> tuple[str, ...]:
    """Variant keys fastest first on this CPU's class (or ``isa_class``): each variant's (file kind, device)
    at its place in ``runtime.engine.auto.table_order``; variants the table does not place are left out, and so
    are the video-calibrated static files (a user without a video gets the other)."""
    from runtime.engine.auto import table_order
    from runtime.engine.isa import host_cpu

    order = table_order(isa_class or host_cpu().isa_class)
    ranked = [(order.index((FILE_KIND[v.file], v.device)), i, v.key) for i, v in enumerate(variants or VARIANTS)
              if v.file in FILE_KIND and (FILE_KIND[v.file], v.device) in order and not v.key.endswith("_video")]
    return tuple(k for _, _, k in sorted(ranked))


@dataclass(frozen=True)
class Variant:
    key: str
    label: str
    file: str  # a key of the files dict (fp32, int8, qdq, qdq_video, fp16, or an ablation file)
    device: str  # runtime.engine.session.make_session device


VARIANTS = (
    Variant("ort_fp32", "onnxruntime fp32 (reference)", "fp32", "cpu"),
    Variant("ort_int8_dyn", "onnxruntime dynamic int8 (`--int8`)", "int8", "cpu"),
    Variant("ort_qdq", "onnxruntime static int8 (`--int8-static`, no video)", "qdq", "cpu"),
    Variant("ort_qdq_video", "onnxruntime static int8, calibrated on video crops", "qdq_video", "cpu"),
    Variant("ov_f32", "OpenVINO f32 (fp32 file, `openvino-f32`)", "fp32", "openvino-f32"),
    Variant("ov_bf16", "OpenVINO bf16 (fp32 file, `--device openvino`)", "fp32", "openvino"),
    Variant("ov_int8_bf16", "OpenVINO static int8 + bf16 (no video)", "qdq", "openvino"),
    Variant("ov_int8_bf16_video", "OpenVINO static int8 + bf16, calibrated on video crops", "qdq_video",
            "openvino"),
    Variant("ov_int8_f32", "OpenVINO static int8 + f32 (no video, `--device openvino-f32`)", "qdq", "openvino-f32"),
    Variant("ort_fp16", "fp16 file (`--fp16`, for GPU) on onnxruntime CPU", "fp16", "cpu"),
)


@dataclass(frozen=True)
class Ablation:
    """A static int8 file differing from the previous default by the named change(s)."""

    key: str
    change: str
    calibration: str  # "varied", "plain" (rendered figures in that style) or "video"
    options: dict = field(default_factory=dict)  # quantize_static_int8 keyword arguments


OLD_DEFAULT = dict(keep_heads_fp32=False)
ABLATIONS = (
    Ablation("old_default", "none: the previous default (heads int8, varied figures, min-max, per channel)",
             "varied", OLD_DEFAULT),
    Ablation("heads_fp32", "decoder heads fp32", "varied", {}),
    Ablation("cal_plain", "calibrated on plain-style figures", "plain", OLD_DEFAULT),
    Ablation("cal_video", "calibrated on video crops", "video", OLD_DEFAULT),
    Ablation("percentile", "percentile (99.999 %) ranges", "varied", dict(OLD_DEFAULT, calibrate_method="percentile")),
    Ablation("minmax_average", "min-max averaged over the crops", "varied",
             dict(OLD_DEFAULT, calibrate_method="minmax-average")),
    Ablation("per_tensor", "weights per tensor", "varied", dict(OLD_DEFAULT, per_channel=False)),
    Ablation("patch_embed_fp32", "patch embedding fp32", "varied", dict(OLD_DEFAULT, exclude_patch_embed=True)),
    Ablation("u8", "asymmetric u8 activations", "varied", dict(OLD_DEFAULT, activation="u8")),
    Ablation("heads_fp32_video", "heads fp32 + video crops", "video", {}),
    Ablation("heads_fp32_plain", "heads fp32 + plain figures", "plain", {}),
)


def export_fp32(checkpoint: Path, work: Path) -> Path:
    """The checkpoint's fp32 file (export.to_onnx's export and parity check), reused when present; a .onnx
    ``checkpoint`` is taken as the fp32 file itself."""
    from export.to_onnx import export_model

    path = work / "fp32.onnx"
    if checkpoint.suffix == ".onnx":  # an already exported fp32 file
        if not path.is_file():
            shutil.copyfile(checkpoint, path)
        return path
    if not path.is_file():
        exported = export_model(path, checkpoint)
        if not exported.parity_ok:
            path.unlink()
            raise HoeError(exported.parity_error())
    return path


def prepare_files(args, work: Path, cal: dict) -> dict[str, Path]:
    """Write every variant file of the fp32 file under ``work`` (reused when already there)."""
    from export.quantize import convert_fp16, quantize_int8, quantize_static_int8

    files = {k: work / f"{k}.onnx" for k in ("fp32", "int8", "qdq", "qdq_video", "fp16")}
    makers = {"int8": lambda p: quantize_int8(files["fp32"], p),
              "qdq": lambda p: quantize_static_int8(files["fp32"], p, cal["default"]),
              "qdq_video": lambda p: quantize_static_int8(files["fp32"], p, cal["video"]),
              "fp16": lambda p: convert_fp16(files["fp32"], p)}
    if args.ablation:
        for a in ABLATIONS:
            files[a.key] = work / f"ablation_{a.key}.onnx"
            makers[a.key] = (lambda p, a=a: quantize_static_int8(files["fp32"], p, cal[a.calibration], **a.options))
    for key, make in makers.items():
        if key in files and not files[key].is_file() and (key != "qdq_video" or cal.get("video") is not None):
            t0 = time.perf_counter()
            make(files[key])
            print(f"[fidelity] wrote {files[key].name} in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return {k: p for k, p in files.items() if p.is_file()}


def calibration_sets(args, normalizer) -> dict:
    """The calibration crops: the no-video default (as ``to_onnx`` takes it), each rendered style, and the
    first ``--split`` of the video."""
    from export.quantize import calibration_crops_from_video, calibration_crops_synthetic
    from export.to_onnx import DEFAULT_CALIBRATION_STYLE

    n = args.calibration_count
    cal = {style: calibration_crops_synthetic(n, normalizer=normalizer, style=style) for style in ("varied", "plain")}
    cal["default"] = cal[DEFAULT_CALIBRATION_STYLE]
    cal["video"] = None
    if args.video is not None:
        cal["video"] = calibration_crops_from_video(args.video, args.boxes, n, normalizer,
                                                    stop_frame=split_frame(args))
    return cal


def split_frame(args) -> int:
    import cv2

    cap = cv2.VideoCapture(str(args.video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    cap.release()
    if n <= 1:
        raise HoeError(f"cannot read the frame count of {args.video}")
    return int(n * args.split)


def run_variants(variants, files: dict[str, Path], sets: dict, devices: set[str]) -> dict:
    """Outputs of each (file, device) on each evaluation set, fp32 onnxruntime first."""
    from export.fidelity import run_outputs
    from runtime.hoe.estimator import HoeEstimator

    outs: dict = {}
    for v in variants:
        if v.file not in files or v.device not in devices:
            continue
        t0 = time.perf_counter()
        est = HoeEstimator(files[v.file], device=v.device, warn_untrained=False)
        outs[v.key] = {name: run_outputs(est, images) for name, (images, _) in sets.items()}
        print(f"[fidelity] {v.key}: {sum(len(s[0]) for s in sets.values())} crops in "
              f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return outs


def evaluate(variants, outs: dict, sets: dict, tolerance) -> list[dict]:
    """One row per variant: its comparison with onnxruntime fp32 on each set and its verdict."""
    from export.fidelity import compare

    rows = []
    for v in variants:
        if v.key not in outs:
            continue
        res = {name: compare(outs["ort_fp32"][name], outs[v.key][name], gt) for name, (_, gt) in sets.items()}
        ok, failed = tolerance.check(res["labelled"]) if "labelled" in res else (None, [])
        rows.append({"key": v.key, "label": v.label, "file": v.file, "device": v.device, "sets": res,
                     "within_tolerance": ok, "failed": failed})
    return rows


def recommended(rows: list[dict], isa_class: str | None = None) -> str | None:
    """The fastest variant (``fastest_first`` for this CPU's class) within tolerance."""
    ok = {r["key"] for r in rows if r["within_tolerance"]}
    return next((k for k in fastest_first(isa_class) if k in ok), None)


def _f(v, fmt=".2f", signed=False) -> str:
    if v is None:
        return "–"
    return format(v, ("+" if signed else "") + fmt)


def markdown(rows: list[dict], title: str) -> str:
    """The two tables of bench/README.md's Fidelity section: labelled crops, then video crops."""
    lines = [f"**{title}**", "", "Labelled crops (change against onnxruntime fp32 in brackets):", "",
             "| variant | official MAE | continuous MAE | Acc-22.5 (official) | argmax = / within 1 bin | "
             "mean / max abs conf change | conf distinct | recall@P=1 (conf, official) | AUROC official / "
             "continuous | within tolerance |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["sets"].get("labelled")
        if s is None:
            continue
        a, g = s["accuracy"], s["agreement"]
        o, c = a["official"], a["continuous"]
        lines.append(
            f"| {r['label']} | {_f(o['variant']['mae'])} ({_f(o['change']['mae'], signed=True)}) "
            f"| {_f(c['variant']['mae'])} ({_f(c['change']['mae'], signed=True)}) "
            f"| {_f(o['variant']['acc_22_5'], '.3f')} ({_f(o['change']['acc_22_5'], '.3f', True)}) "
            f"| {g['argmax_equal']:.3f} / {g['argmax_within_1_bin']:.3f} "
            f"| {g['conf_change_mean']:.4f} / {g['conf_change_max']:.4f} | {g['conf_distinct']} "
            f"| {_f(o['variant']['recall_at_p1'], '.3f')} ({_f(o['change']['recall_at_p1'], '.3f', True)}) "
            f"| {_f(o['variant']['auroc'], '.3f')} ({_f(o['change']['auroc'], '.3f', True)}) / "
            f"{_f(c['variant']['auroc'], '.3f')} ({_f(c['change']['auroc'], '.3f', True)}) "
            f"| {'yes' if r['within_tolerance'] else 'no: ' + '; '.join(r['failed'])} |")
    if any("video" in r["sets"] for r in rows):
        lines += ["", "Video crops (no labels; against onnxruntime fp32 on the same crops):", "",
                  "| variant | argmax = / within 1 bin | continuous angle change mean / max deg | "
                  "mean / max abs conf change | conf distinct |", "|---|---|---|---|---|"]
        for r in rows:
            g = r["sets"].get("video", {}).get("agreement")
            if g:
                lines.append(f"| {r['label']} | {g['argmax_equal']:.3f} / {g['argmax_within_1_bin']:.3f} "
                             f"| {g['continuous_change_mean_deg']:.2f} / {g['continuous_change_max_deg']:.1f} "
                             f"| {g['conf_change_mean']:.4f} / {g['conf_change_max']:.4f} | {g['conf_distinct']} |")
    return "\n".join(lines)


def parse_args(argv=None) -> argparse.Namespace:
    p = CommandParser(prog="python -m bench.fidelity", description=__doc__.split("\n\n")[0])
    p.add_argument("--model", type=Path, required=True,
                   help="trained Part-HOE checkpoint (.pth), or its fp32 ONNX file from python -m export.to_onnx")
    p.add_argument("--data", type=Path, required=True,
                   help="labelled set (e.g. a folder python -m export.synthetic wrote; full-body crops)")
    p.add_argument("--limit", type=int, default=None, help="use at most N labelled crops")
    p.add_argument("--video", type=Path, help="real video for calibration and unlabelled crops (with --boxes)")
    p.add_argument("--boxes", type=Path, help="person boxes of --video (JSON lines, e.g. python -m bench.bg_boxes)")
    p.add_argument("--video-crops", type=int, default=200, help="evaluation crops taken from --video (default 200)")
    p.add_argument("--split", type=float, default=0.5,
                   help="calibrate on the video's frames before this fraction, evaluate on the rest (default 0.5)")
    p.add_argument("--calibration-count", type=int, default=64, help="calibration crops (default 64, as to_onnx)")
    p.add_argument("--work", type=Path, default=Path(".cache/fidelity"), help="where the variant files are kept")
    p.add_argument("--devices", default="cpu,openvino,openvino-f32",
                   help="comma-separated make_session devices to run (default cpu,openvino,openvino-f32)")
    p.add_argument("--ablation", action="store_true", help="also the one-change static int8 files (see above)")
    p.add_argument("--json", type=Path, help="write the full report here")
    p.add_argument("--markdown", type=Path, help="write the tables here")
    args = p.parse_args(argv)
    if (args.video is None) != (args.boxes is None):
        p.error("--video and --boxes go together")
    if not 0.0 < args.split < 1.0:
        p.error("--split must be in (0, 1)")
    if args.calibration_count < 1 or args.video_crops < 1:
        p.error("--calibration-count and --video-crops must be positive")
    return args


def run(args) -> dict:
    from export.checkpoint import file_sha256
    from export.fidelity import Tolerance, labelled_crops
    from export.quantize import calibration_crops_from_video
    from runtime.hoe.estimator import HoeEstimator

    for path in [args.model, args.video, args.boxes]:
        if path is not None and not path.is_file():
            raise HoeError(f"file not found: {path}")
    work = args.work / file_sha256(args.model)[:12]
    work.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    fp32 = export_fp32(args.model, work)
    normalizer = HoeEstimator(fp32, warn_untrained=False).normalizer  # the file's own mean/std and colours
    sets = {"labelled": labelled_crops(args.data, normalizer, limit=args.limit)}
    if args.video is not None:
        crops = calibration_crops_from_video(args.video, args.boxes, args.video_crops, normalizer,
                                             first_frame=split_frame(args))
        sets["video"] = (crops, None)
    cal = calibration_sets(args, normalizer)
    files = prepare_files(args, work, cal)
    devices = set(args.devices.split(","))
    if "openvino" in devices or "openvino-f32" in devices:
        try:
            import openvino  # noqa: F401
        except ImportError:
            print("[fidelity] openvino is not installed: its variants are skipped", file=sys.stderr)
            devices -= {"openvino", "openvino-f32"}
    variants = list(VARIANTS)
    if args.ablation:
        variants += [Variant(f"abl_{a.key}", f"ablation: {a.change}", a.key, "cpu") for a in ABLATIONS]
    outs = run_variants(variants, files, sets, devices | {"cpu"})
    rows = evaluate(variants, outs, sets, Tolerance())
    from runtime.engine.isa import host_cpu

    cpu = host_cpu()
    best = recommended(rows, cpu.isa_class)
    report = {"model": str(args.model), "data": str(args.data), "video": str(args.video) if args.video else None,
              "sets": {k: len(v[0]) for k, v in sets.items()}, "calibration_count": args.calibration_count,
              "tolerance": asdict(Tolerance()),
              "rows": rows, "recommended": best, "cpu": cpu.describe(),
              "speed_order": list(fastest_first(cpu.isa_class)), "seconds": round(time.perf_counter() - t0, 1)}
    title = (f"{args.model} on {len(sets['labelled'][0])} labelled crops of {args.data}"
             + (f" and {len(sets['video'][0])} crops of {args.video.name}" if "video" in sets else ""))
    md = markdown(rows, title) + (f"\n\nRecommended (fastest within tolerance on {cpu.describe()}, speed order of "
                                  f"its class): {best or 'none'}\n")
    print(md)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1) + "\n")
    if args.markdown:
        args.markdown.write_text(md)
    return report


def main(argv=None) -> int:
    return guarded_main(lambda a: (run(parse_args(a)), 0)[1], argv)


if __name__ == "__main__":
    sys.exit(main())
