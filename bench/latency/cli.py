"""``python -m bench.latency``: the options, and the steps of a run in order (package docstring).

Exit status (runtime/errors.py): 0 done; 1 an expected failure (one ``error: ...`` line: a missing video, a
clip that never shows 3 persons, ...); 2 bad usage (argparse). A worker that fails is a bug and keeps its
traceback. The two hidden options run inside the worker processes the run starts: ``--pipeline-worker SPEC
--worker-output OUT`` (one pipeline run, bench/latency/pipeline_runs.py) and ``--cli-worker OUT -- ARGS``
(hoe-infer with ARGS).
"""
from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

import bench.latency as package
from bench.latency.clip import DEFAULT_VIDEO, open_clip, person_slots, timing_crops, write_boxes
from bench.latency.floor import GEMM_SIZE, GEMM_SIZE_QUICK, attach_floors, floor_section, gemm_runners, model_flops
from bench.latency.machine import cpu_count, loadavg, machine_info
from bench.latency.pipeline_runs import (
    cli_worker,
    fast_specs,
    measure_hoe_infer,
    measure_pipelines,
    pipeline_specs,
    pipeline_worker,
)
from bench.latency.report import markdown, print_table, target_checks
from bench.latency.timing import bench_detector, bench_hoe, reference_key
from bench.latency.variants import available_variants, build_models
from runtime.engine.openvino import openvino_available
from runtime.errors import CommandParser

SCHEMA = "parthoe-edge bench.latency 1"
PERSON_COUNTS = (1, 3)  # persons per frame in the pipeline runs


def parse_args(argv=None) -> argparse.Namespace:
    p = CommandParser(prog="python -m bench.latency", description=package.__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="tiny model, few runs, short clip (for tests)")
    p.add_argument("--json", type=Path, help="write the results as JSON")
    p.add_argument("--markdown", type=Path, help="write the tables as Markdown")
    p.add_argument("--cache", type=Path, help="keep exported models, boxes and clips here (default: a temp folder)")
    p.add_argument("--video", default=None, help=f"video for crops and the pipeline (default {DEFAULT_VIDEO} when "
                   "it exists); 'generated' forces the generated clip")
    p.add_argument("--config", choices=("vits", "tiny"), help="model size (default vits; tiny with --quick)")
    p.add_argument("--variants", help="comma-separated HOE variants to time (the PyTorch references torch_fp32 and "
                   "torch_fp32_1t are always included)")
    p.add_argument("--rounds", type=int, help="timing rounds (default 6; 2 with --quick)")
    p.add_argument("--per-block", type=int, help="timed calls per variant per round (default 3; 2 with --quick)")
    p.add_argument("--frames", type=int, help="pipeline frames per run (default 300; 12 with --quick)")
    p.add_argument("--no-pipeline", action="store_true", help="skip the pipeline runs")
    p.add_argument("--pipeline-runs", help="comma-separated pipeline run tags to keep (e.g. best-1p,best-3p,rr-3p; "
                   "'hoe-infer' for the CLI run); default all")
    p.add_argument("--gemm-size", type=int, help="M = K = N of the GEMM floor probes (default 2048; 512 with --quick)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--pipeline-worker", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--worker-output", type=Path, help=argparse.SUPPRESS)
    p.add_argument("--cli-worker", type=Path, help=argparse.SUPPRESS)
    p.add_argument("cli_args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    return p.parse_args(argv)


def first_frame(video: Path):
    import cv2

    cap = cv2.VideoCapture(str(video))
    _, frame = cap.read()
    cap.release()
    return frame


def run(args) -> dict:
    """Every step of the package docstring; returns the JSON document."""
    quick = args.quick
    config = args.config or ("tiny" if quick else "vits")
    rounds = args.rounds or (2 if quick else 6)
    per_block = args.per_block or (2 if quick else 3)
    frames_wanted = args.frames or (12 if quick else 300)
    t_all = time.perf_counter()

    def log(msg: str) -> None:
        print(f"[{time.perf_counter() - t_all:6.1f} s] {msg}", file=sys.stderr, flush=True)

    tmp = None
    if args.cache:
        cache = args.cache
        cache.mkdir(parents=True, exist_ok=True)
    else:
        tmp = tempfile.mkdtemp(prefix="parthoe-latency-")
        cache = Path(tmp)
    try:
        res = {"schema": SCHEMA, "machine": machine_info()}
        log(f"machine: {res['machine']['cpu']}, load {res['machine']['loadavg_start']}")
        # 1. clip and crops
        clip = open_clip(args.video, cache, frames_wanted, quick, args.seed)
        calib, test_crops = timing_crops(clip, quick)
        log(f"crops: {len(calib)} calibration, {len(test_crops)} drift/timing ({clip.description})")
        # 2. models
        variants = available_variants(quick, args.variants.split(",") if args.variants else None)
        keys = {v.file for v in variants}
        if not args.no_pipeline:  # the pipelines need the dynamic int8 file, and for OpenVINO the static one
            keys |= {"int8_dyn"} | ({"qdq_s8"} if any(v.backend == "openvino" for v in variants) else set())
        model, files = build_models(cache, config, args.seed, keys, calib, log)
        # 3. HOE timing
        res["settings"] = {"quick": quick, "config": config, "rounds": rounds, "per_block": per_block,
                           "crops": clip.description, "calibration_crops": int(len(calib)),
                           "drift_crops": int(len(test_crops)), "threads": cpu_count(),
                           "variants": [v.name for v in variants]}
        gemm_size = args.gemm_size or (GEMM_SIZE_QUICK if quick else GEMM_SIZE)
        res["settings"]["gemm_size"] = gemm_size
        probes = gemm_runners(cache, gemm_size, openvino_available(), log)
        log(f"GEMM floor probes ({gemm_size}^3): {', '.join(probes)}")
        res["hoe"], probe_times = bench_hoe(variants, model, files, test_crops, rounds, per_block, log, probes)
        del probes
        res["floor"] = floor_section(model_flops(config), gemm_size, probe_times)
        attach_floors(res["hoe"], res["floor"])
        # the detector stand-in alone
        from bench.latency.standin import yolox_nano_standin

        det_sizes = (416,) if quick else (416, 320)
        det_paths = {s: yolox_nano_standin(cache / f"yolox_nano_standin_{s}.onnx", s) for s in det_sizes}
        frame = first_frame(clip.video)
        res["detector"] = bench_detector(det_paths, frame, rounds, per_block, log, quick,
                                         kinds_folder=cache / "detector_kinds")
        del model
        # 4. pipeline runs and hoe-infer
        res["pipeline"] = []
        if not args.no_pipeline:
            from runtime.detect.boxes import ExternalBoxes

            n_frames = min(frames_wanted, clip.frames)
            blobs = ExternalBoxes(clip.boxes_path)
            slot_boxes = {p: write_boxes(cache / f"slots{p}.jsonl", person_slots(blobs, n_frames, p))
                          for p in PERSON_COUNTS}
            slot_boxes["all"] = clip.boxes_path  # every walker the clip shows
            specs = pipeline_specs(quick, {v.name for v in variants}, files, det_paths[416], clip.video, slot_boxes,
                                   frame.shape[:2], n_frames, cache)
            keep = set(args.pipeline_runs.split(",")) if args.pipeline_runs else None
            specs += fast_specs(res["hoe"], {v.name: v for v in variants}, files, det_paths[416], clip.video,
                                slot_boxes, frame.shape[:2], n_frames, cache, quick)
            specs = [sp for sp in specs if keep is None or sp["tag"] in keep]
            res["pipeline"] += measure_pipelines(specs, cache, log)
            if keep is None or "hoe-infer" in keep:
                res["pipeline"] += measure_hoe_infer(files, openvino_available(), clip.video, slot_boxes[3],
                                                     n_frames, cache, log)
        torch_ms = res["hoe"][reference_key(res["hoe"])]["median_ms"]
        for r in res["pipeline"]:  # frame time against PyTorch eager's time for one crop, same run
            ms = r.get("ms_per_frame") or (1000.0 / r["fps"] if r.get("fps") else None)
            r["ms_per_frame"] = None if ms is None else round(ms, 2)
            r["torch_crop_ms"] = torch_ms
            r["x_torch_crop"] = None if ms is None else round(ms / torch_ms, 3)
        # 5. targets
        res["machine"]["loadavg_end"] = loadavg()
        res["targets"] = target_checks(res)
        for c in res["targets"]:  # the targets are about the official model size
            c["applies"] = config == "vits"
        res["settings"]["wall_s"] = round(time.perf_counter() - t_all, 1)
        return res
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.cli_worker:
        return cli_worker([a for a in args.cli_args if a != "--"], args.cli_worker)
    if args.pipeline_worker:
        result = pipeline_worker(json.loads(args.pipeline_worker.read_text()))
        args.worker_output.write_text(json.dumps(result))
        return 0
    res = run(args)
    print_table(res)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(markdown(res))
    return 0
