"""``hoe-ros2``: the live ROS 2 node ``hoe``, publishing what ``hoe-infer --output-bag`` writes, per camera image.

    hoe-ros2 --ros-args -p model:=parthoe_s.onnx -p detector:=yolox_s.onnx -p camera_height:=1.2 \\
             -p follow:=behind -r image:=/camera/color/image_raw -r camera_info:=/camera/color/camera_info
    hoe-ros2 --build-interfaces     # once: vision_msgs + foxglove_msgs type support (detections, annotations)

Needs the ``[ros2]`` extra (ROS 2 Jazzy's rclpy and messages as CPython 3.11 wheels); without it the command
says in one line what to install and exits 1. No other module of the runtime imports rclpy.

Threads: the main thread spins rclpy (the subscriptions' callbacks only store the message and the time it came
in, and the 1 Hz diagnostics timer); ONE worker thread takes the newest stored image, decodes it, runs the
Pipeline and publishes. Images that arrive while the worker is busy replace the stored one (``queue_depth``
1, or the oldest of ``queue_depth``) and are counted as dropped: latency stays bounded under overload, and
nothing queues without bound. Topics, parameters, diagnostics and endings: docs/robot_outputs.md.

Endings. SIGINT (Ctrl-C) and SIGTERM: the frame in progress is finished and published, the node destroyed,
exit 130 (a second signal stops at once). A bad parameter: one ``error:`` line naming it, exit 1. Bad input (an
image that cannot be decoded, a wrong size or encoding, no image for ``ERROR_NO_IMAGE_S``, no or a bad
camera_info): one warning per cause (then at most one per 10 s), the node keeps running, and says once when
good input returns.
"""
from __future__ import annotations

import signal
import sys
import threading
import time
from collections import deque

from runtime.errors import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK, EXIT_USAGE, CommandParser, HoeError
from runtime.ros import interfaces
from runtime.ros import messages as rm
from runtime.ros import node_io as io
from runtime.ros.node_params import declare, read_parameters, robot_stage
from runtime.stream import StopFlag

NODE_NAME = "hoe"
INSTALL = "pip install 'parthoe-edge[ros2]' (ROS 2 Jazzy wheels, CPython 3.11 only)"
# rclpy's sensor-data profile (best effort, keep last 5): the middleware hands every image to the callback,
# which only stores it, so the latest-frame rule below drops, and counts, what the worker had no time for;
# with a middleware depth of 1 images overwritten there, unseen, would be dropped uncounted
IMAGE_QOS_DEPTH = 5
ODOM_QOS_DEPTH = 50  # odometry is small and fast (50-100 Hz): keep what comes in between two callbacks
ODOM_KEEP = 400  # the newest odometry messages kept for matching images (4-8 s at 50-100 Hz)
# output topic -> (module, class) of its rclpy message; detections/annotations: runtime.ros.interfaces
OUTPUT_TYPES = {
    "people": ("geometry_msgs.msg", "PoseArray"),
    "follow_target": ("geometry_msgs.msg", "PoseStamped"),
    "follow_target_with_covariance": ("geometry_msgs.msg", "PoseWithCovarianceStamped"),
    "markers": ("visualization_msgs.msg", "MarkerArray"),
    "results": ("std_msgs.msg", "String"),
    **interfaces.TOPIC_TYPES,
}


def _class(module: str, name: str):
    import importlib

    return getattr(importlib.import_module(module), name)


class HoeNode:
    """The node: parameters, subscriptions, publishers, the worker thread, diagnostics (module docstring)."""

    def __init__(self, stop: StopFlag):
        import rclpy
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        from runtime.robot import CameraIntrinsics

        self.stop = stop
        self.node = rclpy.create_node(NODE_NAME)
        self.log = self.node.get_logger()
        self.warnings = io.Warnings(self.log.warning)
        declare(self.node)
        s = self.settings = read_parameters(self.node)
        self.intrinsics = CameraIntrinsics.from_yaml(s.camera_info_file) if s.camera_info_file else None
        robot_stage(s, self.intrinsics or CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0))  # checks now
        self._pending_info = None  # a new CameraIntrinsics from the topic, applied by the worker between frames
        self._lock = threading.Condition()
        self._queue: deque = deque(maxlen=s.queue_depth)
        self._depths: deque = deque(maxlen=8)
        self._odoms: deque = deque(maxlen=ODOM_KEEP)  # (stamp ns, PlanarPose) of the newest odometry messages
        self.received = self.processed = self.dropped = self.bad_images = 0
        self._t0_ns: int | None = None
        self._last_image_t: float | None = None
        self._first_image_t: float | None = None
        self.rates = {k: io.RateWindow() for k in ("in", "out", "dropped")}
        self.latency, self.age = io.LatencyWindow(), io.LatencyWindow()
        self._closing = False

        missing = interfaces.missing_topics()
        self.publishers, cannot = {}, []
        for topic, (module, name) in OUTPUT_TYPES.items():
            if topic in missing:
                cannot.append(topic)
                continue
            self.publishers[topic] = (self.node.create_publisher(_class(module, name), topic, 10), _class(module, name))
        self.diag_pub = self.node.create_publisher(_class("diagnostic_msgs.msg", "DiagnosticArray"), "/diagnostics",
                                                   10)
        qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                         depth=IMAGE_QOS_DEPTH)
        self.compressed = s.image_transport == "compressed"
        image_topic = "image/compressed" if self.compressed else "image"
        image_cls = _class("sensor_msgs.msg", "CompressedImage" if self.compressed else "Image")
        self.subs = [self.node.create_subscription(image_cls, image_topic, self._on_image, qos)]
        self.image_topic = self.subs[0].topic_name
        self.info_topic = None
        if not s.camera_info_file:
            self.subs.append(self.node.create_subscription(_class("sensor_msgs.msg", "CameraInfo"), "camera_info",
                                                           self._on_camera_info, qos))
            self.info_topic = self.subs[-1].topic_name
        if s.values["boxes_topic"]:  # best effort matches a reliable detector too; 10 deep: it may run ahead
            boxes_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=10)
            if "detections" in missing:
                raise HoeError(f"parameter boxes_topic needs vision_msgs: {missing['detections']}")
            self.subs.append(self.node.create_subscription(_class("vision_msgs.msg", "Detection2DArray"),
                                                           s.values["boxes_topic"], s.people.add, boxes_qos))
        if s.use_depth:
            self.subs.append(self.node.create_subscription(_class("sensor_msgs.msg", "Image"), "depth",
                                                           self._on_depth, qos))
        self.odom_topic = None
        if s.values["use_odom"]:
            try:
                odom_cls = _class("nav_msgs.msg", "Odometry")
            except ImportError:
                raise HoeError(f"parameter use_odom needs nav_msgs: {INSTALL}") from None
            odom_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                                  depth=ODOM_QOS_DEPTH)  # best effort matches a reliable odometry publisher too
            self.subs.append(self.node.create_subscription(odom_cls, "odom", self._on_odom, odom_qos))
            self.odom_topic = self.subs[-1].topic_name
        offered = ", ".join(self.publishers[t][0].topic_name for t in self.publishers)
        self.log.info(f"model {s.model} on {s.device}; reading {self.image_topic}; publishing {offered}, /diagnostics")
        if cannot:
            self.log.warning(f"cannot offer {', '.join(cannot)}: {'; '.join(missing[t] for t in cannot)}")
        if not s.mount_given:
            self.log.info("no camera mounting given (camera_height or camera_pose): people, follow_target and "
                          "markers are not published")
        # the model last: discovery of the topics above runs in the middleware's threads meanwhile, and an image
        # that comes in waits in the queue for the worker
        from runtime.pipeline import Pipeline

        self.pipe = Pipeline(s.model, s.people, device=s.device, config=s.config, warn_untrained=False,
                             robot_later=True)
        if not self.pipe.trained:
            self.log.warning(f"{s.model} is an UNTRAINED (random-init) model: its orientations are meaningless")
        self.pipe.warmup((480, 640))
        if self.intrinsics is not None:
            self.pipe.robot = robot_stage(s, self.intrinsics)
        self._ready_t = time.monotonic()
        self.timer = self.node.create_timer(1.0, self._diagnostics)
        self.worker = threading.Thread(target=self._work, name="hoe-worker", daemon=True)
        self.worker.start()

    # ------------------------------------------------------------------ callbacks (main thread: store only)

    def _on_image(self, msg) -> None:
        now = time.monotonic()
        with self._lock:
            if self._t0_ns is None:
                self._t0_ns = io.stamp_ns(msg)
                self._first_image_t = now
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
                self.rates["dropped"].add(now)
            self._queue.append((msg, now, self.received))
            self.received += 1
            self._last_image_t = now
            self._lock.notify()
        self.rates["in"].add(now)

    def _on_camera_info(self, msg) -> None:
        try:
            intr = io.camera_info_intrinsics(msg, self.info_topic)
        except HoeError as e:
            self.warnings.warn("camera_info_bad", f"{e}; the previous calibration (if any) stays in use")
            return
        self.warnings.recovered("camera_info_bad", "camera_info readable again", self.log.info)
        if intr != self.intrinsics:
            with self._lock:
                self._pending_info = intr

    def _on_depth(self, msg) -> None:
        with self._lock:
            self._depths.append((io.stamp_ns(msg), msg))

    def _on_odom(self, msg) -> None:
        from runtime.ros.bag_odometry import odometry_pose

        pose = odometry_pose(msg)
        if pose is None:
            self.warnings.warn("odom_bad", f"an odometry message on {self.odom_topic} has a broken pose; skipped")
            return
        with self._lock:
            self._odoms.append((io.stamp_ns(msg), pose))

    # ------------------------------------------------------------------ the worker

    def _work(self) -> None:
        while True:
            with self._lock:
                while not self._queue and not self._closing:
                    self._lock.wait(0.5)
                if not self._queue:  # closing, nothing left
                    return
                item = self._queue.popleft()
                info, self._pending_info = self._pending_info, None
                t0 = self._t0_ns
            try:
                if info is not None:
                    self._apply_camera_info(info)
                self._process(*item, t0)
            except Exception as e:  # a bug must not stop a robot's node: say it, go on with the next image
                self.warnings.warn("internal", f"frame {item[2]} failed: {type(e).__name__}: {e}")
            if self._closing:  # the frame in progress is finished; the rest is not started
                return

    def _apply_camera_info(self, intr) -> None:
        first = self.intrinsics is None
        self.intrinsics = intr
        try:
            robot = robot_stage(self.settings, intr)
        except HoeError as e:
            self.warnings.warn("camera_info_bad", f"camera_info refused: {e}")
            return
        if robot is not None and self.pipe.robot is not None:
            robot._target = self.pipe.robot._target  # keep following the same person across a recalibration
        self.pipe.robot = robot
        self.warnings.recovered("camera_info", "camera_info received: robot-frame outputs start", self.log.info)
        if first:
            self.log.info(f"camera_info: {intr.width} x {intr.height}, fx {intr.fx:.1f}, fy {intr.fy:.1f}")
        else:
            self.log.info(f"camera_info changed: now {intr.width} x {intr.height}, fx {intr.fx:.1f}; applied")

    def _depth_for(self, stamp: int):
        from runtime.robot import DepthImage

        with self._lock:
            depths = list(self._depths)
        if not depths:
            return None
        tol = 0.5e9 / self.settings.config.fps
        d_stamp, msg = min(depths, key=lambda d: abs(d[0] - stamp))
        if abs(d_stamp - stamp) > tol:
            return None
        try:
            metres = io.depth_to_metres(msg, "depth")
        except HoeError as e:
            self.warnings.warn("depth", f"{e}; this frame's positions come from the ground plane")
            return None
        self.warnings.recovered("depth", "depth images readable again", self.log.info)
        return DepthImage(metres, None, d_stamp)

    def _odom_for(self, stamp: int):
        """The robot's pose at the image's stamp from the newest odometry (runtime/ros/bag_odometry.py's
        interpolation); None, with a warning, when the odometry does not reach it."""
        from runtime.ros.bag_odometry import OdometryTrack

        with self._lock:
            odoms = list(self._odoms)
        pose = None
        if odoms:
            pose = OdometryTrack([t for t, _ in odoms], [p.x for _, p in odoms], [p.y for _, p in odoms],
                                 [p.yaw for _, p in odoms]).pose_at(stamp)
        if pose is None:
            self.warnings.warn("odom", f"no odometry on {self.odom_topic} near this image's stamp: the walking cue "
                               "pauses (is the odometry running, on the images' clock?)")
        else:
            self.warnings.recovered("odom", f"odometry on {self.odom_topic} again", self.log.info)
        return pose

    def _process(self, msg, recv_t: float, index: int, t0_ns: int) -> None:
        from dataclasses import replace

        from runtime.ros.bag_source import ImageMessageError

        try:
            frame = io.image_to_frame(msg, self.compressed, index, t0_ns, f"{self.image_topic} image {index}")
        except ImageMessageError as e:
            self.bad_images += 1
            self.warnings.warn("image", f"skipped: {e}")
            return
        self.warnings.recovered("image", f"images on {self.image_topic} readable again", self.log.info)
        if self.settings.use_depth:
            frame = replace(frame, depth=self._depth_for(frame.stamp_ns))
        if self.odom_topic is not None:
            frame = replace(frame, odom=self._odom_for(frame.stamp_ns))
        result = self.pipe.process(frame)
        first_pub_ns = None
        robot_frame_id = self.node.get_parameter("robot_frame_id").value  # may change at run time
        wanted = {t for t, (pub, _) in self.publishers.items() if pub.get_subscription_count() > 0}
        for topic, m in io.outputs(result, robot_frame_id, wanted):  # nobody listening: not even built
            pub = self.publishers[topic][0]
            pub.publish(rm.serialize(m))  # the bag's bytes (node_io's docstring: why not message objects)
            if first_pub_ns is None:
                first_pub_ns = time.time_ns()
        done = time.monotonic()
        self.processed += 1
        self.rates["out"].add(done)
        self.latency.add(done - recv_t)
        if first_pub_ns is not None and frame.stamp_ns:
            self.age.add((first_pub_ns - frame.stamp_ns) / 1e9)

    # ------------------------------------------------------------------ diagnostics (1 Hz, main thread)

    def _diagnostics(self) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        now = time.monotonic()
        since = None if self._last_image_t is None else now - self._last_image_t
        started = self._first_image_t or now
        if since is not None and since > io.ERROR_NO_IMAGE_S:
            self.warnings.warn("no_image", f"no image on {self.image_topic} for {since:.1f} s: is the camera running?")
        elif since is None and now - self._ready_t > io.ERROR_NO_IMAGE_S:
            self.warnings.warn("no_image", f"no image on {self.image_topic} yet ({now - self._ready_t:.0f} s since "
                               "start): is the camera running, and the topic remapped (-r image:=...)?")
        elif since is not None:
            self.warnings.recovered("no_image", f"images on {self.image_topic} again", self.log.info)
        if (self.settings.mount_given and self.pipe.robot is None and since is not None
                and now - started > io.ERROR_NO_IMAGE_S):
            self.warnings.warn("camera_info", f"no camera_info on {self.info_topic} yet: people, "
                               "follow_target and markers wait for it")
        rate_in, rate_out, rate_drop = (self.rates[k].rate(now) for k in ("in", "out", "dropped"))
        level, text = io.diagnostic_level(self.received, rate_drop, rate_in, since)
        lat, age = self.latency.percentiles_ms(), self.age.percentiles_ms()
        values = {"input_rate_hz": f"{rate_in:.2f}", "output_rate_hz": f"{rate_out:.2f}",
                  "frames_received": self.received, "frames_processed": self.processed,
                  "frames_dropped": self.dropped, "bad_images": self.bad_images,
                  "latency_p50_ms": "-" if lat is None else f"{lat[0]:.1f}",
                  "latency_p99_ms": "-" if lat is None else f"{lat[1]:.1f}",
                  "stamp_to_publish_p50_ms": "-" if age is None else f"{age[0]:.1f}",
                  "stamp_to_publish_p99_ms": "-" if age is None else f"{age[1]:.1f}",
                  "model": self.settings.model, "device": self.settings.device}
        st = DiagnosticStatus(level=bytes([level]), name=f"{self.node.get_fully_qualified_name()}: person orientation",
                              message=text, hardware_id=self.settings.device,
                              values=[KeyValue(key=k, value=str(v)) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.node.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # ------------------------------------------------------------------ ending

    def close(self) -> None:
        """Finish the frame in progress (the worker publishes it), then destroy the node."""
        with self._lock:
            self._closing = True
            self._queue.clear()
            self._lock.notify_all()
        self.worker.join(timeout=60)
        self.log.info(f"stopped: {self.received} images received, {self.processed} processed, {self.dropped} "
                      f"dropped, {self.bad_images} unreadable")
        self.node.destroy_node()


def _parse_own(argv: list[str]):
    p = CommandParser(prog="hoe-ros2", description="The live ROS 2 node 'hoe' (docs/robot_outputs.md). "
                                "Parameters and remaps follow --ros-args: -p model:=FILE -r image:=/camera/image")
    p.add_argument("--build-interfaces", action="store_true",
                   help="build the vision_msgs and foxglove_msgs type support into this environment (once, cached)")
    p.add_argument("--force", action="store_true", help="with --build-interfaces: rebuild even when cached")
    return p.parse_args(argv)


def run_node(ros_argv: list[str]) -> int:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    stop = StopFlag()

    def handler(signum, _frame):
        stop.request(signal.Signals(signum).name)

    try:
        rclpy.init(args=["hoe-ros2", *ros_argv], signal_handler_options=SignalHandlerOptions.NO)
    except Exception as e:  # rcl's own parser refused the --ros-args (its message names the bad rule)
        text = str(e).split(", at ")[0].replace("failed to initialize rcl: ", "")
        print(f"error: hoe-ros2 --ros-args: {text[:200]} (ROS 2 syntax: -p name:=value -r from:=to)", file=sys.stderr)
        return EXIT_USAGE
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    hoe = None
    try:
        hoe = HoeNode(stop)
        executor = SingleThreadedExecutor()
        executor.add_node(hoe.node)
        while not stop.requested and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        return EXIT_INTERRUPTED if stop.requested else EXIT_OK
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED
    finally:
        try:
            if hoe is not None:
                hoe.close()
        finally:
            rclpy.try_shutdown()
            for s, h in old.items():
                signal.signal(s, h)
            if stop.requested:
                print(f"hoe-ros2: interrupted ({stop.signal_name}); the frame in progress was published, the node "
                      "destroyed", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = (argv[:argv.index("--ros-args")], argv[argv.index("--ros-args"):]) if "--ros-args" in argv \
        else (argv, [])
    args = _parse_own(own)
    if sys.version_info[:2] != (3, 11):
        print(f"error: hoe-ros2 needs CPython 3.11 (ROS 2 Jazzy's wheels are cp311 only), this is "
              f"{sys.version_info[0]}.{sys.version_info[1]}: install the project into a 3.11 venv, then {INSTALL}",
              file=sys.stderr)
        return EXIT_ERROR
    try:
        import rclpy  # noqa: F401
    except ImportError as e:
        print(f"error: hoe-ros2 needs ROS 2's rclpy ({e.name or 'rclpy'} is not importable): {INSTALL}",
              file=sys.stderr)
        return EXIT_ERROR
    try:
        if args.build_interfaces:
            interfaces.build_interfaces(force=args.force)
            return EXIT_OK
        return run_node(ros)
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:  # a second Ctrl-C / SIGTERM while the node was closing: stop at once
        print("hoe-ros2: interrupted again; stopped at once", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
