"""``hoe-infer``: per-person orientation for a video, a stream, a camera, an image folder or a ROS bag.

    hoe-infer --video walk.mp4 --detector yolox_nano.onnx --model parthoe_s.onnx \\
              --output-json out.jsonl --output-video out.mp4

A thin shell: it opens the source (runtime/io/sources.py), the Pipeline (runtime/pipeline.py) and the outputs
(runtime/io/writers.py), runs the stream loop (runtime/stream.py, the same loop the benchmarks run), shows a
progress line with live FPS on stderr and a closing summary (frames, unique persons, mean ms per stage, FPS).

Exit status (runtime/errors.py): 0 done; 1 an expected failure (one ``error: ...`` line on stderr, no
traceback: bad source, wrong model kind, unwritable output, ...), checked before any frame is processed
wherever possible; 2 bad command-line usage (an unknown option, a malformed value, a value out of range, options
that do not go together); 3 the stream broke mid-way (every frame before it
was written: the JSON lines are complete, the video readable); 130 interrupted by Ctrl-C or SIGTERM (the frame in
progress is finished and written, writers are closed, the summary is printed).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys

from runtime.engine.session import DEVICES
from runtime.errors import EXIT_INTERRUPTED, EXIT_OK, CommandParser, HoeError, UsageError, guarded_main
from runtime.heading.temporal_filters import DEFAULT_TEMPORAL, TEMPORAL_FILTERS
from runtime.hoe.schedule import DEFAULT_HOE_SCHEDULE

MAX_IMAGE_PIXELS = 1 << 27  # 134 megapixels: larger images (or headers claiming them) are refused by OpenCV

# hoe-infer option (argparse dest) -> the PipelineConfig setting it feeds, unchanged; tests/test_cli_conventions.py
# checks that each option's default is the setting's default
PIPELINE_OPTIONS = {"detect_every": "detect_every", "max_crops": "max_crops", "min_confidence": "min_confidence",
                    "score_thr": "score_thr", "threads": "threads", "detect_ahead": "detect_ahead",
                    "temporal": "temporal", "hoe_schedule": "hoe_schedule", "target_fps": "target_fps",
                    "walk_cue": "walk_cue"}


def build_parser() -> argparse.ArgumentParser:
    """hoe-infer's options, in the order ``--help`` lists them (one function per kind of option)."""
    p = CommandParser(
        prog="hoe-infer",
        description="Per-person human orientation (Part-HOE, MEBOW convention: 0 = facing away from the camera, "
                    "90 = facing image-left, 180 = facing the camera) for a video, camera or image folder.")
    _source_options(p)
    _model_options(p)
    _schedule_options(p)
    _run_options(p)
    _robot_options(p)
    _robot_output_options(p)
    return p


def _source_options(p: argparse.ArgumentParser) -> None:
    """Where the frames come from: a video, a camera, an image folder or a bag, and the bag's topics."""
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--video", metavar="PATH|URL",
                     help="video file (.mp4, .avi, ...) or network stream (rtsp://..., http(s)://...)")
    src.add_argument("--camera", type=int, metavar="N", help="camera device index (OpenCV)")
    src.add_argument("--images", metavar="DIR", help="folder of images, processed in file-name order")
    src.add_argument("--bag", metavar="PATH", help="ROS bag: ROS 1 .bag, ROS 2 bag folder or .mcap (extra [ros])")
    p.add_argument("--topic", metavar="NAME", help="--bag: the image topic (Image or CompressedImage); may be "
                                                   "left out when the bag has one")
    p.add_argument("--camera-info-topic", metavar="NAME", help="--bag: a sensor_msgs/CameraInfo topic (its first "
                                                               "message calibrates the camera)")
    p.add_argument("--depth-topic", metavar="NAME", help="--bag: depth aligned to the colour image (sensor_msgs/Image "
                                                     "16UC1 mm or 32FC1 m): positions from depth, docs/depth.md")
    p.add_argument("--depth-camera-info-topic", metavar="NAME",
                   help="--bag: the depth image's CameraInfo (default: the colour camera's, scaled to its size)")
    p.add_argument("--odom-topic", metavar="NAME",
                   help="--bag with --walk-cue: the robot's nav_msgs/Odometry, which takes its own motion out of the "
                        "walking cue (docs/robot_frame.md)")
    p.add_argument("--depth-noise", type=float, default=0.01, metavar="K",
                   help="the depth sensor's 1-sigma is K * depth^2 (1/m; default 0.01: 4 cm at 2 m)")
    p.add_argument("--stream-timeout", type=float, default=10.0, metavar="S",
                   help="network stream: seconds allowed to open it and for each frame; camera: for each frame "
                        "(default 10); then the broken-stream exit code")


def _model_options(p: argparse.ArgumentParser) -> None:
    """The HOE model, the persons (a detector or boxes from outside), the engine and the outputs."""
    p.add_argument("--model", required=True, help="Part-HOE ONNX model (python -m export.to_onnx)")
    people = p.add_mutually_exclusive_group(required=True)
    people.add_argument("--detector", metavar="PATH",
                        help="person detector ONNX file: YOLOX, ultralytics YOLO (v8/11) or RTMDet (MMDeploy); the "
                             "kind is recognised from the file (docs/detectors.md)")
    people.add_argument("--boxes", metavar="FILE",
                        help='person boxes from outside: JSON lines {"frame": i, "boxes": [[x1,y1,x2,y2,score?]]}')
    device_default = os.environ.get("PARTHOE_DEVICE", "auto")
    p.add_argument("--device", choices=DEVICES, default=device_default,
                   help="auto (default; the environment variable PARTHOE_DEVICE sets another): the fastest "
                        "(file, engine) among --model and the variants export.to_onnx wrote beside it that passed "
                        "its fidelity check, probed once per machine and cached, said in one line. Or name one: "
                        "cpu / cuda (onnxruntime), openvino / openvino-f32 (optional extra). Which is fastest on "
                        "which CPU: docs/cpu_paths.md")
    p.add_argument("--output-json", metavar="PATH|-", help="JSON lines, one object per frame ('-' = stdout)")
    p.add_argument("--output-video", metavar="PATH",
                   help="annotated video (mp4v) in the container its name asks for: .mp4, .m4v, .mov, .mkv or .avi; "
                        "every frame on disk as it is written, readable however the run ends (what each container "
                        "keeps: docs/runtime.md)")
    p.add_argument("--max-frames", type=int, metavar="N", help="stop after N frames")


def _schedule_options(p: argparse.ArgumentParser) -> None:
    """What runs on which frame, the heading filter and the tracker's thresholds."""
    from runtime.track.tracker import TrackerConfig

    birth = TrackerConfig.birth_margin
    p.add_argument("--detect-every", type=int, default=1, metavar="K",
                   help="run the detector on every K-th frame and propagate tracks in between (default 1; what "
                        "it saves: bench/README.md)")
    p.add_argument("--max-crops", type=int, metavar="N",
                   help="HOE budget: at most N persons estimated per frame, round-robin (default: all)")
    p.add_argument("--hoe-schedule", default=DEFAULT_HOE_SCHEDULE, metavar="S",
                   help=f"which persons get HOE on a frame (default {DEFAULT_HOE_SCHEDULE}: every person, every "
                        "frame); every:K (each person on every K-th frame: a third of the crops for every:3, but it "
                        "lags fast turns), rr:N, uncertain:N or follow:N (the followed "
                        "person every frame, N others round-robin); the rest are predicted by their filter "
                        "(bench/README.md, section HOE rate)")
    p.add_argument("--target-fps", type=float, metavar="N",
                   help="frame budget: the detector's rate, the persons with HOE a frame (follow target "
                        "first, others round-robin) and, when one crop a frame does not fit, HOE on one frame in E, "
                        "chosen from measured stage times while running; each JSON line says what ran "
                        "(runtime/hoe/schedule.py FrameBudget)")
    p.add_argument("--temporal", choices=TEMPORAL_FILTERS, default=DEFAULT_TEMPORAL,
                   help=f"heading filter behind the confidence gate (default {DEFAULT_TEMPORAL}: the model's 72-bin "
                        "distribution every frame; 'paper': the paper's gate pick as if current; "
                        "docs/runtime.md, section Temporal)")
    p.add_argument("--min-confidence", type=float, default=0.0,
                   help="estimates below this confidence are never used by the gate (default 0)")
    p.add_argument("--score-thr", type=float, default=0.5,
                   help="detections scoring at least this continue tracks first (ByteTrack's high set; default "
                        f"0.5); a new track needs this + {birth:g} (0.7 by default), docs/tracking.md")
    p.add_argument("--track-recovery", action="store_true",
                   help="the tracker's recovery stage, 1 s, gate 0.4 box heights (off by default: among real "
                        "walkers it hands ids to neighbours): for background-subtraction boxes and sparse scenes "
                        "with pillars, docs/tracking.md")


def _run_options(p: argparse.ArgumentParser) -> None:
    """Frame rate, decoding, threads and the console."""
    p.add_argument("--fps", type=float, help="frame rate of an image folder or camera (timestamps, filter dt)")
    p.add_argument("--prefetch", action="store_true",
                   help="decode video frames on a reader thread ahead of inference (a camera always uses one "
                        "that keeps only the newest frame)")
    p.add_argument("--threads", type=int, metavar="N",
                   help="threads per inference engine (default: one per core); 1 is faster on a CPU that other "
                        "programs keep busy (bench/README.md)")
    p.add_argument("--detect-ahead", action="store_true",
                   help="detect the next frame on a worker thread while this frame's persons are estimated (no "
                        "added latency; wins on a busy CPU, bench/README.md)")
    p.add_argument("--quiet", action="store_true", help="no progress line and no summary")


def _robot_options(p: argparse.ArgumentParser) -> None:
    """The robot frame: camera mounting, the walking cue and the follow target."""
    robot = p.add_argument_group("robot frame", "each person's position and heading in the robot's frame "
                                 "(REP-103) and the follow target: docs/robot_frame.md")
    robot.add_argument("--camera-info", metavar="FILE",
                       help="camera_info YAML as ROS camera calibration writes it (intrinsics, distortion)")
    robot.add_argument("--camera-height", type=float, metavar="M", help="camera height above the ground, metres")
    robot.add_argument("--camera-pitch-deg", type=float, default=0.0, metavar="D",
                       help="camera pitch, degrees, down positive (default 0)")
    robot.add_argument("--camera-yaw-deg", type=float, default=0.0, metavar="D",
                       help="camera yaw on the robot, degrees, counter-clockwise (default 0)")
    robot.add_argument("--camera-pose", type=float, nargs="+", metavar="V",
                       help="X Y Z ROLL PITCH YAW: the camera's pose on the robot base (metres, degrees, REP-103; "
                            "pitch positive looks down); the general form of --camera-height/pitch/yaw")
    robot.add_argument("--walk-cue", action="store_true",
                       help="use each person's walking direction on the ground as a heading cue (the grid filter; "
                            "needs the geometry flags, and a camera that does not move or --odom-topic: "
                            "docs/robot_frame.md)")
    robot.add_argument("--follow", choices=("behind", "front"),
                       help="compute the paper's target pose: behind (eq. 7) or in front of (eq. 8) the person")
    robot.add_argument("--follow-distance", type=float, default=1.0, metavar="M",
                       help="distance of the target pose from the person (default 1 m)")
    robot.add_argument("--follow-id", type=int, metavar="N",
                       help="follow this track id (default: the nearest person, kept while its track lives)")


def _robot_output_options(p: argparse.ArgumentParser) -> None:
    """ROS 2 bag, Foxglove live view and MCAP."""
    out = p.add_argument_group("robot outputs", "ROS 2 bag, Foxglove live view and MCAP: docs/robot_outputs.md")
    out.add_argument("--output-bag", metavar="PATH",
                     help="ROS 2 bag (MCAP, zstd): /hoe/detections (vision_msgs), /hoe/annotations (foxglove_msgs), "
                          "with camera geometry /hoe/people and /hoe/follow_target; a new folder, never overwritten")
    out.add_argument("--output-bag-images", action="store_true",
                     help="also copy each source frame into the bag as JPEG (/hoe/image/compressed)")
    out.add_argument("--foxglove", type=int, nargs="?", const=8765, metavar="PORT",
                     help="serve image, annotations and 3D scene live on ws://127.0.0.1:PORT for the Foxglove app "
                          "(default port 8765; 0 = any free port; optional extra [foxglove])")
    out.add_argument("--output-mcap", metavar="PATH", help="the --foxglove channels into an MCAP file")
    out.add_argument("--robot-frame-id", default="base_link", metavar="NAME",
                     help="frame_id of the robot-frame messages in the bag and the 3D scene (default base_link)")



def _robot_writers(args) -> list:
    """The bag and Foxglove writers the flags ask for (checked before any processing)."""
    writers = []
    if args.output_bag:
        from runtime.ros.bag_writer import BagWriter
        writers.append(BagWriter(args.output_bag, images=args.output_bag_images, robot_frame_id=args.robot_frame_id))
    if args.foxglove is not None or args.output_mcap:
        from runtime.ros.foxglove import FoxgloveWriter
        fox = FoxgloveWriter(port=args.foxglove, mcap_path=args.output_mcap, robot_frame_id=args.robot_frame_id)
        writers.append(fox)
        if fox.url:
            print(f"foxglove: live view on {fox.url} (Foxglove app: Open connection, Foxglove WebSocket)",
                  file=sys.stderr)
    return writers


def _check_robot_outputs(args) -> None:
    """Usage errors and existing paths of the robot outputs, before any processing."""
    if args.output_bag_images and not args.output_bag:
        raise UsageError("--output-bag-images needs --output-bag PATH")
    if args.output_bag:
        from runtime.ros.bag_writer import check_bag_path, require_rosbags
        check_bag_path(args.output_bag)
        require_rosbags()
    if args.foxglove is not None or args.output_mcap:
        from runtime.ros.foxglove import check_mcap_path, require_foxglove
        if args.output_mcap:
            check_mcap_path(args.output_mcap)
        require_foxglove("--foxglove" if args.foxglove is not None else "--output-mcap")


def _summary(pipe, frames: int, wall_s: float, trained: bool) -> str:
    stages = pipe.timer.summary()
    order = ["decode", "detect", "track", "crop", "hoe", "smooth", "robot", "write", "draw", "bag", "foxglove"]
    parts = [f"{s} {stages[s][0]:.1f} ms x{stages[s][1]}" for s in order if s in stages]
    fps = frames / wall_s if wall_s > 0 else 0.0
    ms = 1000.0 * wall_s / frames if frames else 0.0
    lines = [f"hoe-infer: {frames} frames, {len(pipe.seen_ids)} persons (unique track ids), "
             f"{pipe.crops} HOE crops in {pipe.hoe_calls} calls, {fps:.1f} FPS ({ms:.1f} ms/frame)",
             "  mean per call: " + (" | ".join(parts) if parts else "-")]
    if pipe.estimator.invalid:
        lines.append(f"  {pipe.estimator.invalid} HOE outputs were not usable (NaN or infinite): reported as no "
                     "estimate, flag invalid_estimate")
    if not trained:
        lines.append("  UNTRAINED MODEL: random-init weights, the orientations above are meaningless")
    return "\n".join(lines)


def run(args, json_stream=None) -> int:
    """Everything after argument parsing. Raises HoeError for expected failures before the loop.
    ``json_stream``: where ``--output-json -`` writes (a private copy of stdout, see ``private_stdout``)."""
    import cv2

    from runtime.detect.boxes import ExternalBoxes
    from runtime.io.writers import AnnotatedVideoWriter, JsonLinesWriter, check_output_path, check_video_output_path
    from runtime.pipeline import Pipeline, PipelineConfig
    from runtime.progress import ProgressLine
    from runtime.stream import StopFlag, StopSignals, run_stream
    from runtime.track.tracker import RECOVERY_ON

    # OpenCV: errors only (its own warnings duplicate the messages below)
    cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    if args.max_frames is not None and args.max_frames < 1:
        raise UsageError(f"--max-frames must be >= 1, got {args.max_frames}")
    if args.device not in DEVICES:  # only a PARTHOE_DEVICE default can get here (argparse checks the option)
        raise UsageError(f"PARTHOE_DEVICE={args.device!r} is not a device: use one of {', '.join(DEVICES)}")
    if args.detect_every < 1:
        raise UsageError(f"--detect-every must be >= 1, got {args.detect_every}")
    if args.max_crops is not None and args.max_crops < 1:
        raise UsageError(f"--max-crops must be >= 1, got {args.max_crops}")
    if not (args.output_json or args.output_video or args.output_bag or args.foxglove is not None
            or args.output_mcap):
        print("warning: neither --output-json nor --output-video given: only the summary will be shown",
              file=sys.stderr)
    inputs = (args.video, args.bag, args.model, args.detector, args.boxes)
    if args.output_json and args.output_json != "-":
        check_output_path(args.output_json, "JSON output", inputs)
    if args.output_video:
        check_video_output_path(args.output_video, inputs)
        if args.output_json and args.output_json != "-" and os.path.abspath(args.output_json) == \
                os.path.abspath(args.output_video):
            raise UsageError("--output-json and --output-video name the same file")
    _check_robot_outputs(args)

    source = _open_input(args)
    writers = []
    try:
        info = source.info
        people = ExternalBoxes(args.boxes) if args.boxes else args.detector
        try:  # a value PipelineConfig refuses came from an option: a usage error
            config = PipelineConfig(**{f: getattr(args, d) for d, f in PIPELINE_OPTIONS.items()},
                                    low_score_thr=min(0.1, args.score_thr), fps=info.fps,
                                    **(RECOVERY_ON if args.track_recovery else {}))
        except UsageError:
            raise
        except HoeError as e:
            raise UsageError(str(e)) from None
        pipe = Pipeline(args.model, people, device=args.device, config=config, warn_untrained=False,
                        robot=_robot_stage(args, source))
        if not pipe.trained:
            print(f"warning: {args.model} is an UNTRAINED (random-init) model: its orientations and confidences "
                  "are meaningless", file=sys.stderr)
        if args.output_json:
            writers.append(JsonLinesWriter(args.output_json, stream=json_stream))
        if args.output_video:
            writers.append(AnnotatedVideoWriter(args.output_video, info.fps, (info.width, info.height),
                                                untrained=not pipe.trained))
        pipe.warmup((max(info.height, 32), max(info.width, 32)))
        writers += _robot_writers(args)
        total = info.frame_count
        if args.max_frames:
            total = min(total, args.max_frames) if total else args.max_frames
        progress = ProgressLine(total, "hoe-infer frame", unit="frames", enabled=not args.quiet)
        stop = StopFlag()
        with StopSignals(stop):
            try:
                summary = run_stream(source, pipe, writers, max_frames=args.max_frames, stop=stop,
                                     on_frame=lambda n, r: progress.update(n, f"persons {len(pipe.seen_ids)}"))
            finally:
                progress.close()
        status = _report(args, pipe, summary, dropped=source.dropped_frames)
    except BaseException:
        close_all(writers, source, raising=False)  # the error on its way out is the one line reported
        raise
    close_all(writers, source)
    return status


def close_all(writers, source, raising: bool = True) -> None:
    """Close every writer, then the source, whatever fails: a writer that cannot finish its file must not
    keep the others from finishing theirs. The first HoeError is raised once all are closed (``raising``)."""
    first = None
    for w in writers:
        try:
            w.close()
        except HoeError as e:
            first = first or e
    source.close()
    if first is not None and raising:
        raise first


def _open_input(args):
    """The frame source the arguments name (runtime/io/sources.py, runtime/ros/bag_source.py); HoeError if it fails."""
    bag_only = [f for f, v in (("--topic", args.topic), ("--camera-info-topic", args.camera_info_topic),
                               ("--depth-topic", args.depth_topic),
                               ("--depth-camera-info-topic", args.depth_camera_info_topic),
                               ("--odom-topic", args.odom_topic)) if v]
    if bag_only and not args.bag:
        raise UsageError(f"{' and '.join(bag_only)} only apply to --bag")
    if args.odom_topic and not args.walk_cue:
        raise UsageError("--odom-topic is read for the walking cue: add --walk-cue (and the camera geometry)")
    if args.bag:
        from runtime.ros.bag_source import open_bag

        return open_bag(args.bag, topic=args.topic, camera_info_topic=args.camera_info_topic, fps=args.fps,
                        prefetch=args.prefetch, depth_topic=args.depth_topic,
                        depth_camera_info_topic=args.depth_camera_info_topic, odom_topic=args.odom_topic)
    from runtime.io.sources import open_source

    return open_source(video=args.video, camera=args.camera, images=args.images, fps=args.fps,
                       prefetch=True if args.prefetch else None, timeout_s=args.stream_timeout)


def _robot_stage(args, source):
    """The robot-frame stage from the geometry flags (None without them); HoeError for incomplete ones."""
    from runtime.robot.camera import CameraIntrinsics
    from runtime.robot.options import RobotOptions, build_robot_stage

    options = RobotOptions(
        camera_height=args.camera_height, camera_pitch_deg=args.camera_pitch_deg, camera_yaw_deg=args.camera_yaw_deg,
        camera_pose=tuple(args.camera_pose) if args.camera_pose is not None else None, follow=args.follow,
        follow_distance=args.follow_distance, follow_id=args.follow_id,
        depth_noise=args.depth_noise if args.depth_topic else None, walk_cue=args.walk_cue)
    intrinsics = CameraIntrinsics.from_yaml(args.camera_info) if args.camera_info else source.info.camera_info
    hint = "--camera-info FILE (a camera_info YAML)" + (" or --camera-info-topic" if args.bag else "")
    return build_robot_stage(options, intrinsics, hint)


def _report(args, pipe, summary, dropped: int | None = None) -> int:
    """The closing lines on stderr, and the exit status. ``dropped``: a live source's dropped frames."""
    if not args.quiet:
        print(_summary(pipe, summary.frames, summary.wall_s, pipe.trained), file=sys.stderr)
        if dropped is not None:  # a live source: the reader keeps only the newest frame
            print(f"  live source: {dropped} stale frames dropped (inference slower than the source)",
                  file=sys.stderr)
    elif not pipe.trained:
        print("warning: UNTRAINED MODEL (random-init): the orientations are meaningless", file=sys.stderr)
    if summary.status == EXIT_INTERRUPTED:
        by = f" ({summary.stopped_by})" if summary.stopped_by else ""
        print(f"interrupted after {summary.frames} frames{by}; outputs closed", file=sys.stderr)
    if summary.broken is not None:
        print(f"error: {summary.broken}", file=sys.stderr)
    return summary.status


def private_stdout():
    """For ``--output-json -``: a private copy of stdout for the JSON lines, and fd 1 / ``sys.stdout`` pointed at
    stderr, so nothing else (library messages such as onnxruntime's provider fallback text, warnings, prints
    from C code) can reach the JSON stream."""
    sys.stdout.flush()
    fd = os.dup(1)
    os.dup2(2, 1)
    return os.fdopen(fd, "w", encoding="utf-8", buffering=1)


def main(argv: list[str] | None = None) -> int:
    """``hoe-infer``: ``run`` under ``errors.guarded_main`` (one ``error:`` line and its exit code, Ctrl-C and
    SIGTERM while loading as an interruption), and a reader of ``--output-json -`` that goes away (``head``) as a
    quiet end."""
    args = build_parser().parse_args(argv)
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # FFmpeg's own decoder chatter off (quiet)
    # an image file may claim any size in its header: refuse decoding more than this many pixels
    os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
    logging.basicConfig(level=logging.WARNING, format="warning: %(message)s", stream=sys.stderr)
    json_stream = private_stdout() if args.output_json == "-" else None
    try:
        return guarded_main(lambda _: run(args, json_stream))
    except BrokenPipeError:  # --output-json - piped into e.g. head: stop quietly
        if json_stream is not None:  # nothing more can reach the reader; keep interpreter exit quiet
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, json_stream.fileno())
        return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())
