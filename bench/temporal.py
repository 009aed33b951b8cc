"""Temporal benchmark: does each heading filter beat the raw per-frame estimate, per phase of motion?

    python -m bench.temporal --model model.onnx [--clips DIR] [--seeds 0-5] [--no-demo] [--json out.json]

1. render: held-out clips (bench/worlds/heading_clips.py: seeded scripts of walks, turns at 45-360 deg/s, spins,
   stops, approach and leave, partial views, the pillar; at 10, 15 and 30 FPS) and the demo clip
   (export.synthetic.render_video), each with per-frame ground truth and boxes; kept in --clips and reused;
2. record: each clip through the real pipeline (runtime.pipeline.Pipeline on the video file, persons from
   the boxes file: what ``hoe-infer --boxes`` runs), keeping per frame and person the estimate (official
   deg, deg_continuous, confidence, the model's distribution), the pipeline's own outputs and the tracker's
   removed ids;
3. replay: every filter of runtime/heading/temporal_filters.py on the recorded estimates, and ``grid+walk``, the
   grid filter with the walking cue (runtime/robot/walking.py; the clips' camera stands still, so the cue's
   assumption holds: the ground positions come from the recorded boxes through the clips' camera, 0.6 m up,
   focal 380 px, level), with the pipeline's own smoothing step (create a smoother when a track is first
   reported, update it with the frame's estimate or coast it, coast the unreported ones, drop the removed
   ones). Replaying the pipeline's own filter must reproduce its smoothed_deg exactly (a second run with
   ``walk_cue`` on checks the grid+walk replay the same way): checked on every clip recorded with the current
   filter code (records are cached per model file and keep the code's hash), so the replayed numbers are the
   pipeline's;
4. score: on frames where the figure is visible and reported (the demo's rule: the first person), MAE per
   phase and overall of raw (deg_continuous), gated (the paper's pick) and each filter's smoothed heading
   (``runtime.metrics.phase_mae_table``), and the calibration of each filter's 1-sigma: the share of frames
   whose error is within 1 and within 2 sigma (a Gaussian would give 68 % and 95 %). ``--oracle S`` adds a
   column that is not a filter: the raw errors averaged over the last S seconds with the true motion known
   (``oracle_headings``), a yardstick for how much of the raw error any causal filter could average away.

The HOE-rate experiment (which person gets HOE on which frame) is bench/temporal_rate.py.
"""
from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

from runtime.errors import CommandParser, guarded_main
from runtime.heading.temporal_filters import DEFAULT_TEMPORAL, TEMPORAL_FILTERS, make_smoother
from runtime.metrics import angular_error_deg, format_phase_table, phase_mae_table
from runtime.robot.walking import WalkingDirections

DEFAULT_SEEDS = (0, 1, 2, 3, 4, 5)
FPS_CYCLE = (10.0, 15.0, 30.0)
WALK = "grid+walk"  # the grid filter with the walking cue (module docstring, step 3)
REPORTED = (*TEMPORAL_FILTERS, WALK)
RAW_FILTER_COLUMN = "raw filter"  # the ``raw`` filter's column (held over frames without an estimate)
# the synthetic clips' camera (export/synthetic/video.py, bench/worlds/heading_clips.py)
CLIP_FOCAL_PX, CLIP_CAMERA_HEIGHT_M = 380.0, 0.6


def clip_robot(frame_hw):
    """The robot-frame stage of the clips' camera (level, 0.6 m up, focal 380 px, principal point centred)."""
    from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount
    from runtime.robot.frame import RobotFrame

    h, w = frame_hw
    intr = CameraIntrinsics(int(w), int(h), CLIP_FOCAL_PX, CLIP_FOCAL_PX, w / 2, h / 2)
    return RobotFrame(CameraGeometry(intr, CameraMount.from_height_pitch(CLIP_CAMERA_HEIGHT_M)))


def clip_dirs(root: Path, seeds, demo: bool) -> list[tuple[str, Path]]:
    """(name, folder) of every clip, rendered into ``root`` when not there yet."""
    from bench.worlds.heading_clips import render_clip

    out = []
    for k, seed in enumerate(seeds):
        fps = FPS_CYCLE[k % len(FPS_CYCLE)]
        out.append((f"s{seed}_{int(fps)}fps", render_clip(root / f"s{seed}_{int(fps)}fps", seed, fps)))
    if demo:
        d = root / "demo"
        if not (d / "gt.json").exists():
            from export.synthetic import render_video
            render_video(d)
        out.append(("demo", d))
    return out


def motion_dirs(root: Path, seeds, tuning: bool, demo: bool) -> list[tuple[str, Path]]:
    """(name, folder) of the motion clips (bench/worlds/motion_clips.py) of ``seeds``, the tuning set (no
    held-out family) or the report set, and the demo clip; rendered into ``root`` when not there yet."""
    from bench.worlds.motion_clips import render_motion_clip

    out = [render_motion_clip(root, seed, tuning) for seed in seeds]
    return out + [c for c in clip_dirs(root, (), demo)]


def _video_of(clip: Path) -> Path:
    return clip / json.loads((clip / "gt.json").read_text())["video"]


def model_key(model: Path) -> str:
    """The records' cache key of a model file: the hash of its graph and weights without the metadata (the
    filter settings stored there do not change what the model outputs)."""
    import onnx

    proto = onnx.load(str(model))
    del proto.metadata_props[:]
    return hashlib.sha256(proto.SerializeToString(deterministic=True)).hexdigest()[:12]


def model_grid_settings(model: Path) -> dict:
    """The grid filter settings the model's metadata asks for (runtime.heading.temporal_filters.grid_settings)."""
    import onnx

    from runtime.heading.temporal_filters import grid_settings

    return grid_settings({p.key: p.value for p in onnx.load(str(model)).metadata_props})


def record(clip: Path, model: Path, temporal: str = DEFAULT_TEMPORAL, **config_kw) -> dict:
    """Run the real pipeline on one clip (see the module docstring, step 2); cached next to the clip per model
    file and filter."""
    from runtime.detect.boxes import ExternalBoxes
    from runtime.io.sources import VideoFileSource
    from runtime.pipeline import Pipeline, PipelineConfig

    key = model_key(model)
    code = hashlib.sha256(b"".join((Path(__file__).parent.parent / "runtime" / f).read_bytes()
                                   for f in ("heading/temporal.py", "heading/temporal_filters.py",
                                             "heading/grid_filter.py", "robot/walking.py"))).hexdigest()[:8]
    walk = bool(config_kw.get("walk_cue"))
    cache = clip / f"record-{key}-{temporal}{'-walk' if walk else ''}.json"
    if cache.exists():
        rec = json.loads(cache.read_text())
        rec["same_code"] = rec.get("code") == code  # the pipeline's own smoothing is comparable only then
        return rec
    fps = float(json.loads((clip / "gt.json").read_text())["fps"])
    source = VideoFileSource(_video_of(clip))
    first = next(iter(source), None)
    source.close()
    frame_hw = [int(v) for v in first.image.shape[:2]] if first is not None else [0, 0]
    pipe = Pipeline(model, ExternalBoxes(clip / "boxes.jsonl"), warn_untrained=False,
                    robot=clip_robot(frame_hw) if walk else None,
                    config=PipelineConfig(fps=fps, temporal=temporal, shared_pool=False, threads=1,
                                          **{"hoe_schedule": "all", **config_kw}))
    meta = pipe.estimator.meta
    frames = []
    t0 = time.perf_counter()
    source = VideoFileSource(_video_of(clip))
    try:
        for frame in source:
            result = pipe.process(frame)
            persons = []
            for p in result.persons:
                e = pipe.last_estimates.get(p.id)
                persons.append({"id": p.id, "deg": p.deg, "cont": p.deg_continuous, "conf": p.confidence,
                                "gated": p.gated_deg, "smoothed": p.smoothed_deg, "std": p.smoothed_std_deg,
                                "box": [float(v) for v in p.box], "predicted": "box_predicted" in p.flags,
                                "probs": None if e is None or e.probs is None else
                                [float(v) for v in e.probs]})
            frames.append({"frame": frame.index, "removed": sorted(int(i) for i in pipe.tracker.removed_ids),
                           "persons": persons})
    finally:
        source.close()
    rec = {"code": code, "fps": fps, "filter_kw": model_grid_settings(model), "bins": meta.bins,
           "bin_offset_deg": meta.bin_offset_deg, "temporal": temporal, "walk_cue": walk,
           "frame_hw": frame_hw, "frames": frames, "hoe_s": round(time.perf_counter() - t0, 1)}
    cache.write_text(json.dumps(rec))
    return {**rec, "same_code": True}


def has_boxes(rec: dict) -> bool:
    """Whether a record keeps the boxes the walking cue is measured from (records of older code do not)."""
    return "frame_hw" in rec and all("box" in q for fr in rec["frames"] for q in fr["persons"])


def replay(rec: dict, kind: str, use=None, **filter_kw) -> list[dict[int, tuple]]:
    """The pipeline's smoothing step (module docstring, step 3) with filter ``kind`` (or ``WALK``) on a recorded
    run. Per frame {track id: (raw, gated, smoothed, std)}. ``use(ordinal, track_id)`` -> bool drops the
    estimates it refuses (a HOE schedule: that person gets no HOE on that frame and coasts)."""
    dt = 1.0 / rec["fps"]
    walking = robot = None
    if kind == WALK:
        kind, walking, robot = "grid", WalkingDirections(dt=dt), clip_robot(rec["frame_hw"])
    smoothers: dict = {}
    out = []
    for k, fr in enumerate(rec["frames"]):
        for tid in fr["removed"]:
            smoothers.pop(tid, None)
        walks = {}
        if walking is not None:
            walking.drop(fr["removed"])
            if fr["persons"]:
                ground, ray_yaw = robot.walk_positions([q["box"] for q in fr["persons"]], rec["frame_hw"])
                ground[[q["predicted"] for q in fr["persons"]]] = np.nan
                walks = walking.observe(k, [q["id"] for q in fr["persons"]], ground, ray_yaw)
        row = {}
        for q in fr["persons"]:
            sm = smoothers.get(q["id"])
            if sm is None:
                sm = smoothers[q["id"]] = make_smoother(kind, dt=dt, bins=rec["bins"],
                                                        bin_offset_deg=rec["bin_offset_deg"], **filter_kw)
            walk = walks.get(q["id"])
            if q["cont"] is None or (use is not None and not use(k, q["id"])):
                row[q["id"]] = (None, None, sm.coast(walk), sm.std_deg)
            else:
                probs = None if q["probs"] is None else np.asarray(q["probs"], np.float64)
                gated, smoothed = sm.update(q["cont"], q["conf"], probs, walk)
                row[q["id"]] = (q["cont"], gated, smoothed, sm.std_deg if smoothed is not None else None)
        reported = {q["id"] for q in fr["persons"]}
        for tid, sm in smoothers.items():
            if tid not in reported:
                sm.coast()
        out.append(row)
    return out


def check_replay(rec: dict) -> float:
    """Largest difference between the pipeline's smoothed_deg and the replay of its own filter (0 expected)."""
    kind = WALK if rec.get("walk_cue") else rec["temporal"]
    rows = replay(rec, kind, **(rec.get("filter_kw", {}) if kind in ("grid", WALK) else {}))
    worst = 0.0
    for fr, row in zip(rec["frames"], rows):
        for q in fr["persons"]:
            a, b = q["smoothed"], row[q["id"]][2]
            if (a is None) != (b is None):
                return float("inf")
            if a is not None:
                worst = max(worst, float(angular_error_deg([a], [round(b, 2)])[0]))
    return worst


def scored_frames(clip: Path, rec: dict, rows: list[dict]):
    """(phase, gt, raw, gated, smoothed, std) of every frame where the figure is visible and reported."""
    gt = {g["frame"]: g for g in json.loads((clip / "gt.json").read_text())["frames"]}
    out = []
    for fr, row in zip(rec["frames"], rows):
        g = gt.get(fr["frame"])
        if g is None or g["box"] is None or not fr["persons"]:
            continue
        raw, gated, smoothed, std = row[fr["persons"][0]["id"]]
        out.append((g["phase"], g["deg"], raw, gated, smoothed, std))
    return out


def oracle_headings(gt_deg, raw_deg, fps: float, seconds: float) -> list:
    """The ``oracle`` column (not a filter: it reads the truth): at each scored frame of one clip, the true
    heading plus the circular mean of the raw estimate's errors over the last ``seconds`` of scored frames
    (round(seconds * fps) of them, this one included; frames without an estimate are skipped; None when none
    is left). It is what a causal filter that knew every turn exactly could reach by averaging the model's
    errors over that window: the part of the raw error that lasts longer than the window stays."""
    gt = np.asarray(gt_deg, np.float64)
    err = np.array([np.nan if r is None else (float(r) - g + 180.0) % 360.0 - 180.0 for r, g in zip(raw_deg, gt)])
    n = max(1, int(round(seconds * fps)))
    out = []
    for i in range(len(gt)):
        seg = np.deg2rad(err[max(0, i - n + 1): i + 1])
        seg = seg[np.isfinite(seg)]
        if not len(seg):
            out.append(None)
            continue
        h = float(gt[i] + np.rad2deg(np.arctan2(np.sin(seg).mean(), np.cos(seg).mean()))) % 360.0
        out.append(0.0 if h >= 360.0 else h)  # -1e-15 % 360 is 360.0 in floats
    return out


def evaluate(clips: list[tuple[str, Path, dict]], filters=REPORTED, filter_kw=None,
             oracle_s: float | None = None) -> dict:
    """Per-phase tables and calibration for a set of recorded clips (all clips pooled). ``WALK`` is left out
    when a record has no boxes. With ``oracle_s`` the table gains the ``oracle`` column (``oracle_headings``)."""
    filter_kw = filter_kw or {}
    if not all(has_boxes(rec) for _n, _c, rec in clips):
        filters = [f for f in filters if f != WALK]
    cols: dict[str, list] = {"raw": [], "gated": []}
    oracle: list = []
    phases, gts, calib = [], [], {}
    for i, kind in enumerate(filters):
        col = RAW_FILTER_COLUMN if kind == "raw" else kind  # the raw estimate keeps the column "raw"
        cols[col] = []
        errs, stds = [], []
        for _name, clip, rec in clips:
            frames = scored_frames(clip, rec, replay(rec, kind, **filter_kw.get("grid" if kind == WALK else kind, {})))
            if i == 0:
                phases += [f[0] for f in frames]
                gts += [f[1] for f in frames]
                cols["raw"] += [f[2] for f in frames]
                cols["gated"] += [f[3] for f in frames]
                if oracle_s is not None:
                    oracle += oracle_headings([f[1] for f in frames], [f[2] for f in frames], rec["fps"], oracle_s)
            cols[col] += [f[4] for f in frames]
            for f in frames:
                if f[4] is not None and f[5] is not None:
                    errs.append(float(angular_error_deg([f[4]], [f[1]])[0]))
                    stds.append(f[5])
        e, s = np.array(errs), np.array(stds)
        calib[col] = {"within_1sigma": float(np.mean(e <= s)) if len(e) else None,
                       "within_2sigma": float(np.mean(e <= 2 * s)) if len(e) else None,
                       "median_std_deg": float(np.median(s)) if len(s) else None}
    if oracle_s is not None:
        cols["oracle"] = oracle
    return {"table": phase_mae_table(phases, gts, cols), "calibration": calib}


def format_report(title: str, result: dict) -> str:
    lines = [f"### {title}", "", format_phase_table(result["table"]), "",
             "| filter | within 1 sigma | within 2 sigma | median sigma (deg) |", "|---|---:|---:|---:|"]
    for kind, c in result["calibration"].items():
        if c["within_1sigma"] is not None:
            lines.append(f"| {kind} | {100 * c['within_1sigma']:.0f} % | {100 * c['within_2sigma']:.0f} % | "
                         f"{c['median_std_deg']:.1f} |")
    return "\n".join(lines)


def parse_seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(v) for v in text.split(",") if v]


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.temporal", description=__doc__.split("\n")[0])
    ap.add_argument("--model", required=True, type=Path, help="Part-HOE ONNX model")
    ap.add_argument("--clips", type=Path, default=Path(".cache/bench_temporal"), help="where clips are rendered")
    ap.add_argument("--world", choices=("motion", "clips"), default="motion",
                    help="motion: bench/worlds/motion_clips.py's scripts (the report set, or --tuning's); clips: "
                         "bench/worlds/heading_clips.py's")
    ap.add_argument("--tuning", action="store_true", help="motion world: the tuning set (no held-out family)")
    ap.add_argument("--seeds", help="clip seeds, e.g. 0-5 or 0,3 (default: clips 0-5; motion 100-149, tuning 0-49)")
    ap.add_argument("--no-demo", action="store_true", help="skip the demo clip")
    ap.add_argument("--no-walk-check", action="store_true",
                    help="skip the second pipeline run per clip that checks the grid+walk replay (half the time)")
    ap.add_argument("--json", type=Path, help="write every table as JSON here")
    ap.add_argument("--set", action="append", default=[], metavar="KIND.KEY=VALUE",
                    help="a filter setting for the replay, e.g. grid.floor=0.1 or kalman.gate_chi2=3.84 (repeatable)")
    ap.add_argument("--oracle", type=float, metavar="SECONDS",
                    help="add the oracle column: the raw errors averaged over the last SECONDS with the true "
                         "motion known (what filtering could reach at best over that window; not a filter)")
    args = ap.parse_args(argv)
    if args.oracle is not None and not args.oracle > 0:
        print(f"error: --oracle needs a positive number of seconds, got {args.oracle}", file=sys.stderr)
        return 2
    filter_kw: dict = {}
    for item in args.set:
        try:
            lhs, value = item.split("=", 1)
            kind, key = lhs.split(".", 1)
            filter_kw.setdefault(kind, {})[key] = float(value)
        except ValueError:
            print(f"error: --set {item!r} is not KIND.KEY=VALUE", file=sys.stderr)
            return 2
    model_kw = model_grid_settings(args.model)
    if model_kw:
        print(f"[temporal] {args.model}: grid settings from its metadata {model_kw}", file=sys.stderr)
    filter_kw["grid"] = {**model_kw, **filter_kw.get("grid", {})}
    filter_kw["raw"] = {**{k: v for k, v in model_kw.items() if k == "temper"}, **filter_kw.get("raw", {})}
    t0 = time.time()
    recorded = []
    if args.world == "motion":
        seeds = parse_seeds(args.seeds or ("0-49" if args.tuning else "100-149"))
        clip_list = motion_dirs(args.clips, seeds, args.tuning, not args.no_demo)
    else:
        clip_list = clip_dirs(args.clips, parse_seeds(args.seeds or "0-5"), not args.no_demo)
    for name, clip in clip_list:
        rec = record(clip, args.model)
        for checked in (rec,) if args.no_walk_check else (rec, record(clip, args.model, walk_cue=True)):
            worst = check_replay(checked) if checked["same_code"] else None
            what = WALK if checked.get("walk_cue") else checked["temporal"]
            if worst is None:
                print(f"[temporal] {name}: {what} recorded with other filter code: replay check skipped (delete "
                      f"{clip}/record-*.json to re-record)", file=sys.stderr)
            elif worst > 0.011:  # rounding to 0.01 degree
                print(f"error: replaying {what} on {name} differs from the pipeline by {worst} deg", file=sys.stderr)
                return 1
        recorded.append((name, clip, rec))
        print(f"[temporal] {name}: {len(rec['frames'])} frames, pipeline {rec['hoe_s']} s", file=sys.stderr)
    title = {"clips": "held-out clips", "motion": "motion tuning set" if args.tuning else "motion report set"}
    groups = {title[args.world]: [c for c in recorded if c[0] != "demo"],
              "demo clip": [c for c in recorded if c[0] == "demo"]}
    for fps in FPS_CYCLE:
        groups[f"{title[args.world]} at {int(fps)} FPS"] = [c for c in recorded
                                                            if c[0] != "demo" and c[2]["fps"] == fps]
    results = {}
    for title, clips in groups.items():
        if clips:
            results[title] = evaluate(clips, filter_kw=filter_kw, oracle_s=args.oracle)
            print(format_report(f"{title} (MAE, deg)", results[title]) + "\n")
    if args.json:
        args.json.write_text(json.dumps({"model": str(args.model), "results": results}, indent=1))
    print(f"[temporal] done in {time.time() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
