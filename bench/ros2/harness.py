"""The live node in its own process and a client node that publishes a clip's images and camera_info and records
what the node publishes: what the live-node tests (tests/ros/test_ros2_*.py, through tests/ros/ros2_helpers.py)
and bench.ros2_latency drive the node with.

Every run gets its own ROS_DOMAIN_ID (from the pytest process id and a counter) with Fast DDS's shared-memory
transport only and discovery on this host only, so parallel runs and other engineers' nodes never meet.
``rclpy`` comes from the optional ``[ros2]`` extra; it is imported only where a client is made.
"""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
ROS_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "SHM", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "RCUTILS_COLORIZED_OUTPUT": "0", "RCUTILS_CONSOLE_OUTPUT_FORMAT": "[{severity}] {message}"}
_domains = itertools.count()


def new_domain() -> int:
    """A ROS_DOMAIN_ID of this test only (0..101 is the range that works with default ports; 1..100 used)."""
    return 1 + (os.getpid() * 7 + next(_domains)) % 100


def start_node(domain: int, params: dict, remaps: dict | None = None, extra_env: dict | None = None):
    """``python -m runtime.ros.node --ros-args -p k:=v ...`` in its own process (stdout+stderr to a pipe)."""
    args = [sys.executable, "-m", "runtime.ros.node", "--ros-args"]
    for k, v in params.items():
        args += ["-p", f"{k}:={_ros_value(v)}"]
    for k, v in (remaps or {}).items():
        args += ["-r", f"{k}:={v}"]
    env = dict(os.environ, **ROS_ENV, ROS_DOMAIN_ID=str(domain), PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1",
               **(extra_env or {}))
    proc = subprocess.Popen(args, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    proc.lines = []
    t = threading.Thread(target=lambda: [proc.lines.append(ln.rstrip("\n")) for ln in proc.stdout], daemon=True)
    t.start()
    proc.reader = t
    return proc


def _ros_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(repr(float(x)) for x in v) + "]"
    return str(v)


def stop_node(proc, sig=signal.SIGINT, timeout: float = 30.0) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        rc = proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        rc = proc.wait()
    proc.reader.join(timeout=5)
    return rc


def log_text(proc) -> str:
    return "\n".join(proc.lines)


def wait_until(pred, timeout: float, step: float = 0.02) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


class Client:
    """A node in the test process: publishes ``image`` (or ``image/compressed``) and ``camera_info``, records every
    output topic of the node (messages kept as rclpy objects, with their arrival time)."""

    OUTPUTS = {"results": ("std_msgs.msg", "String"), "people": ("geometry_msgs.msg", "PoseArray"),
               "follow_target": ("geometry_msgs.msg", "PoseStamped"),
               "follow_target_with_covariance": ("geometry_msgs.msg", "PoseWithCovarianceStamped"),
               "markers": ("visualization_msgs.msg", "MarkerArray"),
               "/diagnostics": ("diagnostic_msgs.msg", "DiagnosticArray"),
               "detections": ("vision_msgs.msg", "Detection2DArray"),
               "annotations": ("foxglove_msgs.msg", "ImageAnnotations")}

    def __init__(self, domain: int, compressed: bool = False, outputs=None):
        import importlib

        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, CompressedImage, Image

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("hoe_test_client", context=self.ctx)
        self.compressed = compressed
        self.image_pub = self.node.create_publisher(CompressedImage if compressed else Image,
                                                    "image/compressed" if compressed else "image", 10)
        self.info_pub = self.node.create_publisher(CameraInfo, "camera_info", 10)
        self.depth_pub = self.node.create_publisher(Image, "depth", 10)
        self.got: dict[str, list] = {}
        self._lock = threading.Lock()
        for topic, (module, cls) in self.OUTPUTS.items():
            if outputs is not None and topic not in outputs:
                continue
            try:
                klass = getattr(importlib.import_module(module), cls)
            except ImportError:
                continue
            self.got[topic] = []
            self.node.create_subscription(klass, topic, self._recorder(topic), 100)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self._spin = threading.Thread(target=self._spinner, daemon=True)
        self._running = True
        self._spin.start()

    def _spinner(self):
        while self._running:
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down while spinning
                return

    def _recorder(self, topic):
        def rec(msg):
            with self._lock:
                self.got[topic].append((time.time_ns(), msg))
        return rec

    def count(self, topic: str) -> int:
        with self._lock:
            return len(self.got.get(topic, []))

    def messages(self, topic: str) -> list:
        with self._lock:
            return [m for _, m in self.got.get(topic, [])]

    def wait_connected(self, timeout: float = 20.0) -> bool:
        """Until the node subscribes to the image and publishes results (discovery done both ways)."""
        return wait_until(lambda: self.image_pub.get_subscription_count() > 0
                          and self.node.count_publishers("/results") > 0 and self._matched("results"), timeout)

    def _matched(self, topic: str) -> bool:
        subs = [s for s in self.node.subscriptions if s.topic_name == "/" + topic.lstrip("/")]
        return bool(subs) and subs[0].get_publisher_count() > 0

    def header(self, stamp_ns: int, frame_id: str = "camera_optical"):
        from std_msgs.msg import Header

        h = Header(frame_id=frame_id)
        h.stamp.sec, h.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
        return h

    def image_msg(self, bgr: np.ndarray, stamp_ns: int, encoding: str = "bgr8", data: bytes | None = None,
                  width: int | None = None, height: int | None = None, step: int | None = None):
        import cv2
        from sensor_msgs.msg import CompressedImage, Image

        if self.compressed:
            ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])
            return CompressedImage(header=self.header(stamp_ns), format="jpeg",
                                   data=buf.tobytes() if data is None else data)
        h, w = bgr.shape[:2]
        img = bgr if encoding == "bgr8" else bgr[:, :, ::-1].copy()
        return Image(header=self.header(stamp_ns), height=h if height is None else height,
                     width=w if width is None else width, encoding=encoding, is_bigendian=0,
                     step=(w * 3 if step is None else step), data=img.tobytes() if data is None else data)

    def camera_info_msg(self, stamp_ns: int, k, width: int, height: int):
        from sensor_msgs.msg import CameraInfo

        return CameraInfo(header=self.header(stamp_ns), width=width, height=height, distortion_model="plumb_bob",
                          d=[0.0] * 5, k=[float(v) for v in k], r=[1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
                          p=[float(k[0]), 0, float(k[2]), 0, 0, float(k[4]), float(k[5]), 0, 0, 0, 1.0, 0])

    def close(self):
        self._running = False
        self._spin.join(timeout=5)
        self.node.destroy_node()
        self.ctx.try_shutdown()
