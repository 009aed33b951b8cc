"""The pipeline runs: the runtime's own Pipeline and stream loop in a fresh worker process, and hoe-infer itself.

Each run is a fresh process (``python -m bench.latency --pipeline-worker SPEC``) that imports the runtime
only, no torch and no export/, so its peak RSS is what a deployment pays. The worker builds the stages the
way a robot's code would and hands them to ``runtime.pipeline.Pipeline``:

- HOE: ``HoeEstimator(path, session=make_session(path, device, max_static_batches=...))``, with the device
  (cpu / openvino / openvino-f32) and the OpenVINO static-shape budget the run asks for;
- person source: ``StandInPersons``, a ``runtime.types.PersonSource`` that runs the YOLOX-nano-shaped stand-in
  (bench/latency/standin.py) on the frame for its real cost and then returns the frame's boxes from the
  slots file (``runtime.detect.boxes.ExternalBoxes``), so the tracker follows real walkers;
- the loop: ``runtime.stream.run_stream`` with a ``runtime.io.writers.JsonLinesWriter``, the loop hoe-infer runs.
  The per-stage times are the pipeline's own ``timer`` (decode and write timed by the loop).

The hoe-infer runs call ``runtime.cli.main`` in a fresh process (``--cli-worker``) and read its closing
summary, for the command's own FPS and peak RSS.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.latency.clip import REPO
from bench.latency.machine import LoadMeter, loadavg, peak_rss_mb
from runtime.io.writers import JsonLinesWriter
from runtime.pipeline import STAGES as PIPELINE_STAGES
from runtime.types import Detections, Frame

STAGES = ("decode", *PIPELINE_STAGES, JsonLinesWriter.stage)  # stream loop: decode, pipeline stages, writer
STANDIN_SCORE_THR = 0.1  # the stand-in detector's floor (the pipeline's low score threshold)
# (backend, OpenVINO precision) of a spec -> runtime.engine.session.make_session device
DEVICES = {("onnxruntime", None): "cpu", ("openvino", "f32"): "openvino-f32", ("openvino", "bf16"): "openvino"}


class StandInPersons:
    """A PersonSource: the stand-in detector's full cost on the frame, then the frame's boxes from a file.

    ``own_detections`` counts what the stand-in network itself found (it is built to find nothing)."""

    def __init__(self, detector, boxes):
        self.detector = detector  # a runtime.detect.yolox.YoloxDetector on the stand-in network
        self.boxes = boxes  # a runtime.detect.boxes.ExternalBoxes
        self.own_detections = 0

    def __call__(self, frame: Frame) -> Detections:
        self.own_detections += len(self.detector(frame))
        return self.boxes(frame)

    def warmup(self, frame_hw: tuple[int, int], runs: int = 2) -> None:
        self.detector.warmup(frame_hw, runs)


FAITHFUL_PROB = 0.005  # a fast file is faithful when no class probability moves by more than this


def fastest_faithful(hoe: dict) -> str | None:
    """The variant ``--device auto`` should pick on this host, from this run: the fastest at batch 1 (median) among
    the CPU variants without heatmaps whose largest probability change against PyTorch stays within
    ``FAITHFUL_PROB`` at batch 1 and 3. The bench's models are random-init, whose 72 probabilities are nearly
    flat, so the argmax flips on any change and measures nothing; a probability change does: on this AVX2 host
    the full-range int8 files move probabilities by 0.009-0.018 (int16 saturation without VNNI,
    docs/cpu_paths.md), the 7-bit and uint8-weight ones by 0.0004-0.0012, fp32 by 0; on a trained model the same
    split shows as argmax agreement (bench/README.md, Fidelity). None when no variant was timed."""
    ok = []
    for k, e in hoe.items():
        if "@" in k or e["heatmaps"] or e["device"] != "cpu" or e["backend"] == "torch":
            continue
        drifts = [e.get("drift"), (hoe.get(f"{k}@b3") or {}).get("drift")]
        if all(d is not None and d["max_abs_prob"] <= FAITHFUL_PROB for d in drifts):
            ok.append(k)
    return min(ok, key=lambda k: hoe[k]["median_ms"]) if ok else None


def fast_specs(hoe: dict, variants_by_name: dict, files, det_model, video, slot_boxes, frame_hw, frames,
               cache, quick: bool = False) -> list[dict]:
    """The pipeline on this host's fastest faithful variant (``fastest_faithful``): every frame at 1 and 3
    persons and every walker, and the frame budget (``--target-fps``) with the nearest person followed: 25 FPS
    on every walker and 15 FPS at 3 persons (--quick: the first and the 25 FPS budget only)."""
    name = fastest_faithful(hoe)
    if name is None:
        return []
    v = variants_by_name[name]
    spec = dict(detector="standin", detector_model=str(det_model), video=str(video), frames=frames,
                frame_hw=list(frame_hw), mode="every-frame", detect_every=1, prefetch=False, static_batches=None,
                detect_ahead=False, threads=None, variant=name, hoe_backend=v.backend,
                hoe_precision=v.precision if v.backend == "openvino" else None, model=str(files[v.file]),
                # the detector on the HOE's engine: two engines' thread pools on 2 cores fight (ortdet-3p)
                detector_backend=v.backend, detector_precision=v.precision if v.backend == "openvino" else None)
    runs = [("fast-1p", spec, 1), ("fast-3p", spec, 3), ("fast-all", spec, "all"),
            ("fast-budget25-all", dict(spec, mode="budget", target_fps=25.0, follow=True), "all"),
            ("fast-budget15-3p", dict(spec, mode="budget", target_fps=15.0, follow=True), 3)]
    if quick:
        runs = [runs[0], runs[3]]
    return [dict(sp, tag=tag, persons=persons, boxes=str(slot_boxes[persons]),
                 output_json=str(cache / f"pipe-{tag}.jsonl")) for tag, sp, persons in runs]


def pipeline_specs(quick: bool, variant_names: set[str], files, det_model, video, slot_boxes, frame_hw,
                   frames, cache) -> list[dict]:
    """The pipeline runs (each a fresh worker process).

    Full run: the onnxruntime-only pipeline (dynamic int8 HOE + onnxruntime detector) and the OpenVINO
    pipeline (static int8 HOE with bf16 elsewhere + OpenVINO bf16 detector), 1 and 3 persons; then, for
    3 persons, what each choice is worth: OpenVINO HOE next to an onnxruntime detector (two thread pools),
    all-static shapes (speed) and dynamic-only shapes (memory) against the backend's default (batch 1 static,
    one dynamic compilation for the rest), the reader thread, detection every 2nd frame, detect-ahead (the
    next frame read and detected in a worker thread during this frame's HOE, 3 and all persons), and the round-robin
    fallback (1 crop per frame); and the best pipeline on every walker of the clip (persons "all": the
    bg_boxes file itself, any number a frame). --quick: the best pipeline at 1, 3 and all persons. Without
    the OpenVINO variants, the onnxruntime runs only.
    """
    common = dict(detector="standin", detector_model=str(det_model), video=str(video), frames=frames,
                  frame_hw=list(frame_hw), mode="every-frame", detect_every=1, prefetch=False, static_batches=None,
                  detect_ahead=False, threads=None)
    ort_run = dict(common, variant="ort_int8_dyn", hoe_backend="onnxruntime", hoe_precision=None,
                   model=str(files["int8_dyn"]), detector_backend="onnxruntime", detector_precision=None)
    if "ov_int8" in variant_names:
        ov_variant = "ov_int8_bf16" if "ov_int8_bf16" in variant_names or quick else "ov_int8"
        best = dict(common, variant=ov_variant, hoe_backend="openvino",
                    hoe_precision="bf16" if ov_variant == "ov_int8_bf16" else "f32", model=str(files["qdq_s8"]),
                    detector_backend="openvino", detector_precision="bf16")
        if quick:
            runs = [("best-1p", best, 1), ("best-3p", best, 3), ("best-all", best, "all")]
        else:
            runs = [("ort-1p", ort_run, 1), ("ort-3p", ort_run, 3), ("best-1p", best, 1), ("best-3p", best, 3),
                    ("best-all", best, "all"),
                    ("ahead-3p", dict(best, detect_ahead=True), 3), ("ahead-all", dict(best, detect_ahead=True), "all"),
                    ("ortdet-3p", dict(best, detector_backend="onnxruntime", detector_precision=None), 3),
                    ("static-3p", dict(best, static_batches=3), 3),
                    ("dynamic-3p", dict(best, static_batches=0), 3),
                    ("prefetch-3p", dict(best, prefetch=True), 3),
                    ("detect2-3p", dict(best, detect_every=2), 3), ("detect2-all", dict(best, detect_every=2), "all"),
                    ("rr-3p", dict(best, mode="round-robin", max_crops=1), 3)]
    else:
        runs = [("ort-1p", ort_run, 1), ("ort-3p", ort_run, 3)]
        if not quick:
            runs += [("ort-all", ort_run, "all"), ("rr-3p", dict(ort_run, mode="round-robin", max_crops=1), 3)]
    return [dict(spec, tag=tag, persons=persons, boxes=str(slot_boxes[persons]),
                 output_json=str(cache / f"pipe-{tag}.jsonl")) for tag, spec, persons in runs]


def cli_runs(files: dict, have_openvino: bool) -> list[tuple[str, str, str, str]]:
    """(tag, variant, file key, --device) of the hoe-infer runs: onnxruntime dynamic int8 always, OpenVINO on
    the static int8 file when openvino is installed and the file was made."""
    runs = [("hoe-infer-3p", "ort_int8_dyn", "int8_dyn", "cpu")]
    if have_openvino and "qdq_s8" in files:
        runs.append(("hoe-infer-ov-3p", "ov_int8_bf16", "qdq_s8", "openvino"))
    return runs


def measure_pipelines(specs: list[dict], cache: Path, log) -> list[dict]:
    """Each spec in its own worker process, with the load meanwhile: the JSON ``pipeline`` entries."""
    out = []
    for spec in specs:
        log(f"pipeline {spec['tag']} ({spec['frames']} frames), load {loadavg()}")
        with LoadMeter() as meter:
            r = run_pipeline_subprocess(spec, cache)
        det_prec = f" {spec['detector_precision']}" if spec["detector_precision"] else ""
        r.update(tag=spec["tag"], persons=spec["persons"], variant=spec["variant"], mode=spec["mode"],
                 detect_every=spec["detect_every"], prefetch=spec["prefetch"], detect_ahead=spec["detect_ahead"],
                 threads=spec["threads"], target_fps=spec.get("target_fps"),
                 static_batches=spec["static_batches"] if spec["hoe_backend"] == "openvino" else None,
                 detector=f"yolox-nano stand-in@416 ({spec['detector_backend']}{det_prec}) + bg boxes",
                 runner="bench worker", load=meter.summary())
        out.append(r)
    return out


def measure_hoe_infer(files: dict, have_openvino: bool, video: Path, boxes: Path, frames: int, cache: Path,
                      log) -> list[dict]:
    """The real CLI on 3 persons from a boxes file (so its detect stage costs next to nothing), for its own
    FPS and peak RSS: the JSON ``pipeline`` entries with runner "hoe-infer"."""
    out = []
    for tag, variant, key, device in cli_runs(files, have_openvino):
        args = ["--video", str(video), "--model", str(files[key]), "--device", device, "--boxes", str(boxes),
                "--output-json", str(cache / f"cli-{tag}.jsonl"), "--max-frames", str(frames)]
        log(f"hoe-infer (3 persons, --boxes, --device {device})")
        with LoadMeter() as meter:
            r = run_hoe_infer(args, cache / f"cli-{tag}.result.json")
        r.update(tag=tag, persons=3, variant=variant, mode="every-frame", detect_every=1, prefetch=False,
                 detector="--boxes file (no detector)", runner="hoe-infer", load=meter.summary())
        out.append(r)
    return out


def run_pipeline_subprocess(spec: dict, cache: Path, timeout: float = 900) -> dict:
    """Run ``spec`` in a fresh worker process (runtime only), which reports its own peak RSS."""
    spec_path = cache / f"pipeline-{spec['tag']}.json"
    spec_path.write_text(json.dumps(spec))
    out_path = spec_path.with_suffix(".result.json")
    cmd = [sys.executable, "-m", "bench.latency", "--pipeline-worker", str(spec_path), "--worker-output", str(out_path)]
    return run_measured(cmd, out_path=out_path, timeout=timeout)


def run_hoe_infer(cli_args: list[str], out_path: Path, timeout: float = 900) -> dict:
    """hoe-infer with ``cli_args`` in a fresh process (``--cli-worker``); its summary and peak RSS."""
    cmd = [sys.executable, "-m", "bench.latency", "--cli-worker", str(out_path), "--", *cli_args]
    return run_measured(cmd, out_path, timeout)


def run_measured(cmd: list[str], out_path: Path, timeout: float = 900) -> dict:
    """Run a worker command; it writes its result (with its own peak RSS) to ``out_path`` as JSON. A failing
    worker is a bug of the benchmark or the runtime: RuntimeError with the tail of its stderr."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          timeout=timeout, env={**os.environ, "PYTHONPATH": str(REPO)})
    if proc.returncode != 0 or not out_path.is_file():
        raise RuntimeError(f"{' '.join(cmd[:4])} ... failed ({proc.returncode}): {proc.stderr[-800:]}")
    result = json.loads(out_path.read_text())
    result["process_wall_s"] = round(time.perf_counter() - t0, 1)
    return result


def cli_worker(cli_args: list[str], out_path: Path) -> int:
    """Inside a fresh process: run hoe-infer (runtime.cli.main) as a user would, then record its exit
    status, its closing summary (stderr) and this process's peak RSS."""
    import contextlib
    import io

    from runtime import cli

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(cli_args)
    text = err.getvalue()
    sys.stderr.write(text)
    out = {"exit": code, **parse_hoe_infer_summary(text), "peak_rss_mb": peak_rss_mb(),
           "torch_loaded": "torch" in sys.modules}
    out_path.write_text(json.dumps(out))
    return code


def parse_hoe_infer_summary(stderr: str) -> dict:
    """FPS and mean ms per stage from hoe-infer's closing summary."""
    out = {}
    m = re.search(r"hoe-infer: (\d+) frames.*?([\d.]+) FPS", stderr)
    if m:
        out["frames"], out["fps"] = int(m.group(1)), float(m.group(2))
    out["stages_ms"] = {s: float(ms) for s, ms in re.findall(r"(\w+) ([\d.]+) ms x\d+", stderr)}
    return out


def follow_stage(frame_hw):
    """A robot stage that follows the nearest person, for the budget runs: a pinhole camera with a 60 degree
    horizontal field of view at the image centre, 3 m up and pitched 20 degrees down (a street camera like
    vtest.avi's; the geometry only decides who is nearest, the costs are the stage's own)."""
    from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount
    from runtime.robot.frame import FollowConfig, RobotFrame

    h, w = int(frame_hw[0]), int(frame_hw[1])
    f = (w / 2.0) / np.tan(np.radians(30.0))
    intr = CameraIntrinsics(w, h, f, f, (w - 1) / 2.0, (h - 1) / 2.0)
    return RobotFrame(CameraGeometry(intr, CameraMount.from_height_pitch(3.0, 20.0)), FollowConfig(mode="behind"))


def target_rates(jsonl: str) -> dict:
    """From a budget run's JSON lines: the share of frames with a follow target whose target got HOE that frame
    (its "deg" is there), and its HOE rate in Hz at the run's FPS is that share times the FPS (done by the
    caller); the share of frames the detector ran on."""
    frames = with_target = target_hoe = detect = 0
    for line in Path(jsonl).read_text().splitlines():
        rec = json.loads(line)
        frames += 1
        detect += bool((rec.get("ran") or {}).get("detect"))
        tid = rec.get("target_id")
        if tid is None:
            continue
        with_target += 1
        target_hoe += any(p["id"] == tid and p.get("deg") is not None for p in rec["persons"])
    return {"target_frames": with_target, "target_hoe_share": round(target_hoe / max(with_target, 1), 4),
            "detect_share": round(detect / max(frames, 1), 4)}


def pipeline_worker(spec: dict) -> dict:
    """Inside the worker process: build the stages, warm up, run the stream loop, report (runtime only)."""
    from runtime.detect.boxes import ExternalBoxes
    from runtime.detect.yolox import YoloxDetector
    from runtime.engine.session import make_session
    from runtime.hoe.estimator import HoeEstimator
    from runtime.io.sources import open_source
    from runtime.pipeline import Pipeline, PipelineConfig
    from runtime.stream import run_stream

    boxes = ExternalBoxes(spec["boxes"])
    source = boxes
    if spec["detector"] == "standin":
        path = spec["detector_model"]
        device = DEVICES[spec["detector_backend"], spec.get("detector_precision")]
        detector = YoloxDetector(path, score_thr=STANDIN_SCORE_THR, session=make_session(
            path, device, shared_pool=True, threads=spec.get("threads")))
        source = StandInPersons(detector, boxes)
    device = DEVICES[spec["hoe_backend"], spec.get("hoe_precision")]
    session = make_session(spec["model"], device, shared_pool=True, max_static_batches=spec["static_batches"],
                           threads=spec.get("threads"))
    estimator = HoeEstimator(spec["model"], session=session, warn_untrained=False)
    config = PipelineConfig(max_crops=spec.get("max_crops"), fps=10.0, detect_every=spec["detect_every"],
                            detect_ahead=spec.get("detect_ahead", False), target_fps=spec.get("target_fps"),
                            hoe_schedule="all")  # "every-frame" and "round-robin" runs: HOE on every frame
    pipe = Pipeline(estimator, source, config=config, robot=follow_stage(spec["frame_hw"]) if spec.get("follow")
                    else None)
    pipe.warmup(tuple(spec["frame_hw"]), runs=3)  # compiles the person counts 1..3 (OpenVINO) as hoe-infer does
    ih, iw = estimator.input_hw
    if spec["persons"] != "all":
        batch = min(spec["persons"], spec.get("max_crops") or spec["persons"])
        for _ in range(2):  # and the batch size this run will see
            estimator.infer(np.zeros((batch, 3, ih, iw), np.float32))
    pipe.timer.reset()
    with open_source(video=spec["video"], prefetch=spec.get("prefetch", False)) as frames, \
            JsonLinesWriter(spec["output_json"]) as writer:
        run = run_stream(frames, pipe, [writer], max_frames=spec["frames"])
    if run.broken is not None:
        raise RuntimeError(f"the video broke after {run.frames} frames: {run.broken}")
    n = max(run.frames, 1)
    follow = target_rates(spec["output_json"]) if spec.get("follow") else {}
    return {**follow, "frames": run.frames, "wall_s": round(run.wall_s, 2), "fps": round(run.fps, 2),
            "ms_per_frame": round(1000 * run.wall_s / n, 2),
            "stages_ms": {s: round(pipe.timer.mean_ms(s), 2) for s in STAGES},
            "persons_per_frame": round(run.persons / n, 3),
            "orientation_coverage": round(run.estimated / max(run.persons, 1), 4),
            "hoe_calls": pipe.hoe_calls, "crops": pipe.crops, "hoe_provider": estimator.provider,
            "hoe_precision": estimator.meta.precision,
            "standin_own_detections": getattr(source, "own_detections", None),
            "torch_loaded": "torch" in sys.modules,
            "peak_rss_mb": peak_rss_mb()}
