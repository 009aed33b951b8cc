"""HOE rate as a knob: heading MAE against how often each person gets HOE, and the frame rate each schedule gives.

    python -m bench.temporal_rate --model model.onnx [--clips DIR] [--fps-model vits.onnx --video vtest.avi
                                  --boxes vtest_boxes.jsonl --frames 150]

1. MAE against rate: the held-out clips of bench.temporal (recorded through the pipeline once) are replayed
   together as one crowd: on tick t each clip shows its frame t, so the crowd is the clips' persons (six,
   about vtest.avi's five a frame). Each schedule of runtime/hoe/schedule.py (``parse_schedule``) picks, per tick,
   whose recorded estimate is used; the others are predicted by their filter (the pipeline's smoothing step,
   as bench.temporal replays it). Reported: the MAE of the smoothed heading over every visible frame, the
   crops a frame, and for ``follow:N`` the target's MAE (the first clip's person) beside the others'. The
   schedule ``all`` must reproduce bench.temporal's per-clip replay exactly (checked).
2. FPS: the real pipeline on a video with its boxes file (vtest.avi with bench.bg_boxes boxes: about five
   walkers a frame, up to eight) for each schedule, with the given model (speed does not depend on the
   weights: a random-init ViT-S file gives the trained one's speed), and in the same run PyTorch eager's
   time for one crop of the same configuration, and the CPU, its ISA and the load.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from bench.temporal import DEFAULT_SEEDS, clip_dirs, record, replay, scored_frames
from runtime.errors import CommandParser, guarded_main
from runtime.heading.temporal_filters import DEFAULT_TEMPORAL, make_smoother
from runtime.hoe.schedule import ScheduleState, parse_schedule
from runtime.metrics import angular_error_deg

RATE_SCHEDULES = ("all", "every:2", "every:3", "every:4", "rr:3", "rr:2", "uncertain:3", "uncertain:2", "follow:2",
                  "follow:1")
FPS_SCHEDULES = ("all", "every:2", "every:3", "rr:2", "uncertain:2", "follow:1", "follow:0")


def replay_crowd(recs: list[dict], kind: str, schedule: str, **filter_kw) -> list[list[dict]]:
    """The clips' persons as one crowd under ``schedule`` (module docstring, step 1); per clip, replay()'s
    per-frame rows. Virtual ids: clip index * 100000 + track id; the target is clip 0's current person."""
    sched = parse_schedule(schedule)
    smoothers: dict[int, object] = {}
    last: dict[int, int] = {}
    out: list[list[dict]] = [[] for _ in recs]
    ticks = max(len(r["frames"]) for r in recs)
    for t in range(ticks):
        present = []  # (clip, virtual id, recorded person)
        for c, rec in enumerate(recs):
            if t >= len(rec["frames"]):
                continue
            fr = rec["frames"][t]
            for tid in fr["removed"]:
                smoothers.pop(c * 100000 + tid, None)
                last.pop(c * 100000 + tid, None)
            for q in fr["persons"]:
                vid = c * 100000 + q["id"]
                if vid not in smoothers:
                    smoothers[vid] = make_smoother(kind, dt=1.0 / rec["fps"], bins=rec["bins"],
                                                   bin_offset_deg=rec["bin_offset_deg"], **filter_kw)
                present.append((c, vid, q))
        ids = [v for _, v, _ in present]
        target = next((v for c, v, _ in present if c == 0), None)
        chosen = set(sched.choose(ids, ScheduleState(t, last, {v: smoothers[v].std_deg for v in ids}, target)))
        rows = [{} for _ in recs]
        for c, vid, q in present:
            sm = smoothers[vid]
            if vid in chosen and q["cont"] is not None:
                last[vid] = t
            if q["cont"] is None or vid not in chosen:
                rows[c][q["id"]] = (None, None, sm.coast(), sm.std_deg)
            else:
                probs = None if q["probs"] is None else np.asarray(q["probs"], np.float64)
                gated, smoothed = sm.update(q["cont"], q["conf"], probs)
                rows[c][q["id"]] = (q["cont"], gated, smoothed, sm.std_deg if smoothed is not None else None)
        seen = set(ids)
        for vid, sm in smoothers.items():
            if vid not in seen:
                sm.coast()
        for c, rec in enumerate(recs):
            if t < len(rec["frames"]):
                out[c].append(rows[c])
    return out


def rate_table(clips: list[tuple[str, Path, dict]], kind: str = DEFAULT_TEMPORAL, schedules=RATE_SCHEDULES) -> dict:
    recs = [r for _, _, r in clips]
    base = [replay(r, kind) for r in recs]
    results = {}
    for schedule in schedules:
        rows = replay_crowd(recs, kind, schedule)
        if schedule == "all":
            for a, b in zip(rows, base):
                if a != b:
                    raise RuntimeError("the crowd replay of 'all' differs from bench.temporal's replay")
        errs, target_errs, crops, frames = [], [], 0, 0
        for c, ((_, clip, rec), r) in enumerate(zip(clips, rows)):
            for f in scored_frames(clip, rec, r):
                if f[4] is not None:
                    e = float(angular_error_deg([f[4]], [f[1]])[0])
                    errs.append(e)
                    if c == 0:
                        target_errs.append(e)
            crops += sum(1 for fr in r for v in fr.values() if v[0] is not None)
            frames += len(r)
        ticks = max(len(r["frames"]) for r in recs)
        results[schedule] = {"mae": float(np.mean(errs)), "target_mae": float(np.mean(target_errs)),
                             "others_mae": float(np.mean(errs[len(target_errs):])) if len(errs) > len(target_errs)
                             else None, "crops_per_tick": crops / ticks, "hoe_share": crops / max(frames, 1)}
    return results


CADENCE_SCHEDULES = ("all", "every:2", "every:3", "every:4")


def cadence_by_phase(clips: list[tuple[str, Path, dict]], kind: str = DEFAULT_TEMPORAL,
                     schedules=CADENCE_SCHEDULES) -> dict:
    """Per phase kind, the smoothed heading's MAE under each fixed cadence, each clip's person alone (its own
    crowd of one: the schedule's stagger is its own); ``phase_mae_table``'s layout with one column per
    schedule and the raw estimate of every frame as ``raw``."""
    from runtime.metrics import phase_mae_table

    phases, gts, cols = [], [], {"raw": [], **{s: [] for s in schedules}}
    for i, schedule in enumerate(schedules):
        for _name, clip, rec in clips:
            frames = scored_frames(clip, rec, replay_crowd([rec], kind, schedule)[0])
            if i == 0:
                phases += [f[0] for f in frames]
                gts += [f[1] for f in frames]
                cols["raw"] += [f[2] for f in frames]
            cols[schedule] += [f[4] for f in frames]
    return phase_mae_table(phases, gts, cols)


def measure_fps(model: Path, video: Path, boxes: Path, frames: int, schedules, kind: str = DEFAULT_TEMPORAL) -> dict:
    """Frames per second of the real pipeline per schedule (module docstring, step 2)."""
    from runtime.detect.boxes import ExternalBoxes
    from runtime.io.sources import VideoFileSource
    from runtime.pipeline import Pipeline, PipelineConfig

    images = []
    src = VideoFileSource(video)
    try:
        for f in src:
            images.append(f)
            if len(images) >= frames:
                break
    finally:
        src.close()
    out = {}
    for schedule in schedules:
        pipe = Pipeline(model, ExternalBoxes(boxes), warn_untrained=False,
                        config=PipelineConfig(fps=src.info.fps, temporal=kind, hoe_schedule=schedule))
        pipe.warmup(images[0].image.shape[:2])
        persons = 0
        t0 = time.perf_counter()
        for f in images:
            persons += len(pipe.process(f).persons)
        wall = time.perf_counter() - t0
        out[schedule] = {"fps": len(images) / wall, "persons_per_frame": persons / len(images),
                         "crops_per_frame": pipe.crops / len(images), "hoe_ms": pipe.timer.mean_ms("hoe")}
    return out


def eager_ms_per_crop(config: str, runs: int = 10) -> float:
    """PyTorch eager fp32, one crop, the median of ``runs`` calls after two warm-up calls (every CPU)."""
    import torch

    from export.model import part_hoe

    model = part_hoe(config).eval()
    x = torch.zeros(1, 3, 256, 192)
    times = []
    with torch.inference_mode():
        for i in range(runs + 2):
            t0 = time.perf_counter()
            model(x)
            if i >= 2:
                times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.temporal_rate", description=__doc__.split("\n")[0])
    ap.add_argument("--model", type=Path, help="the model whose recorded outputs the MAE part replays")
    ap.add_argument("--clips", type=Path, default=Path(".cache/bench_temporal"))
    ap.add_argument("--world", choices=("clips", "motion"), default="clips",
                    help="clips: the crowd of bench.temporal's six held-out clips; motion: each fixed cadence per "
                         "phase kind on bench/worlds/motion_clips.py's report set (seeds 100-149)")
    ap.add_argument("--fps-model", type=Path, help="the FPS part: this model on --video with --boxes")
    ap.add_argument("--fps-config", default="vits", help="--fps-model's configuration, for PyTorch eager")
    ap.add_argument("--video", type=Path)
    ap.add_argument("--boxes", type=Path)
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    report: dict = {}
    if args.model and args.world == "motion":
        from bench.temporal import motion_dirs
        from runtime.metrics import format_phase_table

        clips = [(n, c, record(c, args.model)) for n, c in motion_dirs(args.clips, range(100, 150), False, False)]
        report["cadence"] = cadence_by_phase(clips)
        print(format_phase_table(report["cadence"]))
    elif args.model:
        clips = [(n, c, record(c, args.model)) for n, c in clip_dirs(args.clips, DEFAULT_SEEDS, False)]
        report["mae"] = rate_table(clips)
        print("| schedule | crops a tick (6 persons) | share of person-frames with HOE | MAE all (deg) | target | "
              "others |\n|---|---:|---:|---:|---:|---:|")
        for s, r in report["mae"].items():
            others = "-" if r["others_mae"] is None else f"{r['others_mae']:.1f}"
            print(f"| {s} | {r['crops_per_tick']:.2f} | {100 * r['hoe_share']:.0f} % | {r['mae']:.1f} | "
                  f"{r['target_mae']:.1f} | {others} |")
    if args.fps_model:
        from bench.latency.machine import loadavg, machine_info

        info = machine_info()
        load0 = loadavg()
        fps = measure_fps(args.fps_model, args.video, args.boxes, args.frames, FPS_SCHEDULES)
        eager = eager_ms_per_crop(args.fps_config)
        report["fps"] = {"schedules": fps, "eager_ms_per_crop": eager, "cpu": info.get("cpu"),
                         "isa": info.get("isa"), "cpus": os.cpu_count(), "load_before": load0,
                         "load_after": loadavg()}
        print(f"\nCPU {info.get('cpu')} ({', '.join(info.get('isa') or [])}), load {load0} -> {loadavg()}; "
              f"PyTorch eager fp32 {args.fps_config}: {eager:.1f} ms per crop (same run)")
        print("| schedule | persons a frame | crops a frame | HOE ms a frame | FPS |\n|---|---:|---:|---:|---:|")
        for s, r in fps.items():
            print(f"| {s} | {r['persons_per_frame']:.1f} | {r['crops_per_frame']:.2f} | {r['hoe_ms']:.1f} | "
                  f"{r['fps']:.1f} |")
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
