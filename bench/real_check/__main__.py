"""The command: ``python -m bench.real_check`` (docs/real_check.md)."""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

from bench.real_check import pose as pose_ref
from bench.real_check.collect import collect
from bench.real_check.report import Comparison, plot, table
from bench.real_check.walking import WalkSettings, walking_references
from runtime.errors import EXIT_BROKEN, EXIT_INTERRUPTED, CommandParser, HoeError, UsageError, guarded_main
from runtime.pipeline import Pipeline, PipelineConfig

DEFAULTS = WalkSettings()


def build_parser() -> argparse.ArgumentParser:
    ap = CommandParser(prog="python -m bench.real_check",
                       description="How well a Part-HOE model agrees, on real footage without labels, with where "
                                   "people walk and with a real pose model (docs/real_check.md).")
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--video", metavar="PATH", help="a video file")
    src.add_argument("--bag", metavar="PATH", help="a ROS bag (extra [ros]); camera_info and odometry from its topics")
    ap.add_argument("--topic", help="--bag: the image topic")
    ap.add_argument("--camera-info-topic", help="--bag: a sensor_msgs/CameraInfo topic")
    ap.add_argument("--odom-topic", help="--bag: nav_msgs/Odometry: positions in the odometry frame (a moving robot)")
    people = ap.add_mutually_exclusive_group(required=True)
    people.add_argument("--boxes", metavar="FILE", help="person boxes, JSON lines (the hoe-infer --boxes format)")
    people.add_argument("--detector", metavar="PATH", help="a person detector model (docs/detectors.md)")
    ap.add_argument("--model", required=True, help="the Part-HOE ONNX model to check")
    geo = ap.add_argument_group("camera geometry (walking direction on the ground; without it, image motion)")
    geo.add_argument("--camera-info", metavar="FILE", help="camera_info YAML (intrinsics)")
    geo.add_argument("--camera-height", type=float, metavar="M", help="camera height above the ground, metres")
    geo.add_argument("--camera-pitch-deg", type=float, default=0.0, metavar="D", help="down-tilt, degrees")
    geo.add_argument("--camera-yaw-deg", type=float, default=0.0, metavar="D")
    geo.add_argument("--camera-pose", type=float, nargs="+", metavar="V", help="X Y Z ROLL PITCH YAW (m, deg)")
    ap.add_argument("--pose", choices=("auto", "on", "off"), default="auto",
                    help="the BlazePose reference (its own environment, bench/real_check/setup_pose_env.sh); "
                         "auto: when that environment exists")
    ap.add_argument("--pose-complexity", type=int, choices=(0, 1), default=1, help="BlazePose lite (0) or full (1)")
    w = ap.add_argument_group("steady walkers (docs/real_check.md)")
    w.add_argument("--half-window-s", type=float, default=DEFAULTS.half_window_s)
    w.add_argument("--min-speed-mps", type=float, default=DEFAULTS.min_speed_mps, help="ground speed, m/s")
    w.add_argument("--min-speed-hps", type=float, default=DEFAULTS.min_speed_hps,
                   help="image speed, box heights a second")
    w.add_argument("--max-turn-deg", type=float, default=DEFAULTS.max_turn_deg, help="180 = no straightness check")
    w.add_argument("--max-height-ratio", type=float, default=DEFAULTS.max_height_ratio,
                   help="box heights over the window, largest / smallest; a large value turns the check off")
    ap.add_argument("--max-frames", type=int, metavar="N")
    ap.add_argument("--threads", type=int, metavar="N", help="onnxruntime threads (default one per core)")
    ap.add_argument("--markdown", metavar="PATH", help="write the table here too")
    ap.add_argument("--plot", metavar="PATH", help="PNG: error curves and MAE per seen-from sector")
    ap.add_argument("--json", metavar="PATH", help="JSON lines, one per person-frame with its headings and references")
    return ap


def _geometry_args(args) -> argparse.Namespace:
    """What ``runtime.cli._robot_stage`` reads, from this command's flags (no follow, depth or walking cue)."""
    return argparse.Namespace(camera_info=args.camera_info, camera_height=args.camera_height,
                              camera_pitch_deg=args.camera_pitch_deg, camera_yaw_deg=args.camera_yaw_deg,
                              camera_pose=args.camera_pose, depth_topic=None, depth_noise=0.01, follow=None,
                              follow_id=None, follow_distance=1.0, walk_cue=False, bag=args.bag)


def _open(args):
    if args.bag:
        from runtime.ros.bag_source import open_bag

        return open_bag(args.bag, topic=args.topic, camera_info_topic=args.camera_info_topic,
                        odom_topic=args.odom_topic)
    if args.topic or args.camera_info_topic or args.odom_topic:
        raise UsageError("--topic, --camera-info-topic and --odom-topic only apply to --bag")
    from runtime.io.sources import open_source

    return open_source(video=args.video)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    from runtime.cli import _robot_stage
    from runtime.detect.boxes import ExternalBoxes

    settings = WalkSettings(args.half_window_s, args.min_speed_mps, args.min_speed_hps, args.max_turn_deg,
                            args.max_height_ratio)
    if args.max_frames is not None and args.max_frames < 1:
        raise UsageError(f"--max-frames must be >= 1, got {args.max_frames}")
    use_pose = args.pose == "on" or (args.pose == "auto" and pose_ref.available())
    pose = pose_ref.PoseReference(args.pose_complexity) if use_pose else None
    people = ExternalBoxes(args.boxes) if args.boxes else args.detector
    with _open(args) as source:
        robot = _robot_stage(_geometry_args(args), source)
        fps = source.info.fps or 10.0
        pipe = Pipeline(args.model, people, config=PipelineConfig(fps=fps, threads=args.threads), robot=robot)
        if robot is None:
            print("note: no camera geometry (--camera-info and --camera-height): the walking direction comes from "
                  "the image motion of each box's foot point, perspective ignored", file=sys.stderr)
        if args.pose == "auto" and pose is None:
            print(f"note: no pose reference (no mediapipe environment at {pose_ref.PYTHON}; "
                  "bash bench/real_check/setup_pose_env.sh)", file=sys.stderr)
        got = collect(source, pipe, pose, args.max_frames)
    if got.stopped:
        print(f"note: stopped after {got.frames} frames ({got.stopped}): the figures are those frames'",
              file=sys.stderr)
    if args.odom_topic and not got.odometry:
        print("note: no odometry was read: positions in the robot frame (right for a still camera only)",
              file=sys.stderr)
    t0 = time.perf_counter()
    walk = walking_references(got.tracks, fps, got.ground, settings)
    ref_s = time.perf_counter() - t0
    poses = pose.finish() if pose is not None else {}
    rule = settings.describe(got.ground, fps)
    if not walk:
        print(f"note: no steady walker found ({rule}): no walking-direction reference", file=sys.stderr)
        if not any(np.isfinite(v) for v in poses.values()):
            raise HoeError(f"no reference on {got.frames} frames: no steady walker ({rule}) and "
                           f"{'no person found by the pose model' if pose else 'no pose reference'}; "
                           "the check needs people walking past the camera")
    _report(args, got, walk, poses, pose, rule, ref_s)
    return 0 if not got.stopped else EXIT_INTERRUPTED if got.stopped == "interrupted" else EXIT_BROKEN


def _report(args, got, walk: dict, poses: dict, pose, rule: str, ref_s: float) -> None:
    """Print the sentence, the table and the time per frame; write the files asked for."""
    comparisons = _comparisons(got, walk, poses)
    source_name = ("ground positions" + (" (odometry frame)" if got.odometry else "")) if got.ground else \
        "image motion (perspective ignored)"
    text = table([c for c in comparisons if len(c.errors)], got.ground)
    n = max(got.frames, 1)
    base_ms, cpu_ms = 1e3 * (got.pipeline_s + ref_s) / n, 1e3 * (got.pipeline_cpu_s + ref_s) / n
    raw = comparisons[0]
    if len(raw.errors):
        print(f"on this footage, {args.model} agrees with where people walk to within {abs(raw.errors).mean():.1f} "
              f"deg (MAE; median {_median(raw.errors):.1f}; {len(raw.errors)} person-frames of steady walkers, "
              f"walking direction from {source_name})")
    print(f"steady walkers: {rule}; {got.frames} frames, {len(got.boxes) / n:.1f} persons a frame")
    print(text)
    print(f"time per frame: {base_ms:.1f} ms without the pose reference ({cpu_ms:.1f} ms CPU)" +
          (f", {base_ms + 1e3 * (got.crop_s + pose.wall_s) / n:.1f} ms with it "
           f"({cpu_ms + 1e3 * (got.crop_s + pose.cpu_s) / n:.1f} ms CPU; BlazePose "
           f"{pose.version}, {1e3 * pose.seconds / max(len(poses), 1):.1f} ms a crop inside it)" if pose else ""))
    if args.markdown:
        with open(args.markdown, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    if args.plot:
        plot([c for c in comparisons if len(c.errors)], args.plot,
             f"{args.model} on {args.video or args.bag}: walking direction from {source_name}")
    if args.json:
        _write_rows(args.json, got, walk, poses)


def _median(e) -> float:
    return float(np.median(np.abs(e)))


def _comparisons(got, walk: dict, poses: dict) -> list[Comparison]:
    walk_posed = {k: v for k, v in walk.items() if np.isfinite(poses.get(k, np.nan))}
    rows = [Comparison.build("raw vs walking", got.raw, walk, got.distance),
            Comparison.build("smoothed vs walking", got.smoothed, walk, got.distance)]
    if poses:
        rows += [Comparison.build("pose vs walking", poses, walk, got.distance),
                 Comparison.build("raw vs walking, posed frames", got.raw, walk_posed, got.distance),
                 Comparison.build("raw vs pose", got.raw, poses, got.distance),
                 Comparison.build("smoothed vs pose", got.smoothed, poses, got.distance)]
    return rows


def _write_rows(path, got, walk: dict, poses: dict) -> None:
    def num(v):
        return None if v is None or not np.isfinite(v) else round(float(v), 2)

    with open(path, "w", encoding="utf-8") as f:
        for key in sorted(got.boxes):
            f.write(json.dumps({"frame": key[0], "id": key[1], "box": [round(float(v), 1) for v in got.boxes[key]],
                                "raw_deg": num(got.raw.get(key)), "smoothed_deg": num(got.smoothed.get(key)),
                                "walking_deg": num(walk.get(key)), "pose_deg": num(poses.get(key)),
                                "distance": num(got.distance.get(key))}) + "\n")


if __name__ == "__main__":
    raise SystemExit(guarded_main(main))
