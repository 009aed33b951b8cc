"""The live node ``hoe`` (runtime/ros/node.py) in its own process, on this test's own ROS_DOMAIN_ID over shared
memory; a client node in the test process publishes a rendered clip and records what comes back.

References: ``hoe-infer --bag`` on a bag of the very same frames (written by rosbags; its JSON lines and its
bag, read back by rosbags), the frames' own stamps, and the documented exit codes and log lines.
"""
from __future__ import annotations

import json
import subprocess
import sys
import time

import numpy as np
import pytest
from ros2_helpers import (
    Client,
    interfaces_or_skip,
    log_text,
    new_domain,
    ros2_or_skip,
    start_node,
    stop_node,
    wait_until,
)

from conftest import REPO, small_video_box, small_video_frame, write_small_video_boxes

rclpy = ros2_or_skip()
from rclpy.serialization import serialize_message  # noqa: E402

from runtime.errors import EXIT_ERROR, EXIT_INTERRUPTED  # noqa: E402
from runtime.ros import messages as rm  # noqa: E402

T0 = 1_734_200_000_123_456_789  # the first frame's stamp (test_bag_source.T0_NS: its CameraInfo stamp too)
PERIOD = 100_000_000  # 10 Hz
K = [250.0, 0.0, 160.0, 0.0, 250.0, 120.0, 0.0, 0.0, 1.0]
GEOMETRY = {"camera_height": 1.5, "camera_pitch_deg": 10.0, "follow": "behind", "fps": 10.0}
N = 12
RESEND_S = 5.0  # publish_lockstep: an image without a result after this long is sent again


def stamp_of(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def as_rosbags(msg, msgtype: str):
    """An rclpy message decoded by messages.py's layout (test_ros2_cdr.py shows the layouts agree)."""
    return rm.deserialize(bytes(serialize_message(msg)), msgtype)


def publish_lockstep(client: Client, frames, stamps, timeout: float = 15.0, before=None) -> None:
    """Each image, then wait for its results line (so the node drops nothing). ``before(image, stamp)``: called
    ahead of each image (e.g. to publish its boxes)."""
    for image, stamp in zip(frames, stamps):
        n = client.count("results")
        deadline = time.monotonic() + timeout
        got = False
        while not got and time.monotonic() < deadline:
            # best effort (sensor-data QoS): a message sent the moment the publisher has matched the node can be
            # lost while the node's side of discovery is still under way; sent again after RESEND_S without a
            # result (never sooner, so a slow frame is not processed twice)
            if before is not None:
                before(image, stamp)
            client.image_pub.publish(client.image_msg(image, stamp))
            got = wait_until(lambda n=n: client.count("results") > n, min(RESEND_S, deadline - time.monotonic()))
        assert got, "no results for an image"


def send_camera_info(client: Client, k=K, n: int = 3) -> None:
    for _ in range(n):
        client.info_pub.publish(client.camera_info_msg(T0, k, 320, 240))
        time.sleep(0.1)


@pytest.fixture
def client_factory():
    made = []

    def make(domain, **kw):
        c = Client(domain, **kw)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def bag_reference(tmp_path, model, boxes):
    """hoe-infer --bag on a bag of the N frames and the CameraInfo: (process, json path, output bag path)."""
    from test_bag_source import Bag

    bag = Bag(tmp_path / "in", "mcap")
    bag.camera_info("/camera_info", K, [0.0] * 5, 320, 240)
    for i in range(N):
        bag.image("/image", small_video_frame(i), "bgr8", T0 + i * PERIOD)
    path = bag.close()
    out_json, out_bag = tmp_path / "ref.jsonl", tmp_path / "ref_bag"
    cmd = [sys.executable, "-m", "runtime.cli", "--bag", str(path), "--camera-info-topic", "/camera_info",
           "--boxes", str(boxes), "--model", str(model), "--output-json", str(out_json), "--output-bag", str(out_bag),
           "--camera-height", "1.5", "--camera-pitch-deg", "10", "--follow", "behind", "--fps", "10", "--quiet"]
    return subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), out_json, out_bag


def read_bag(path) -> dict[str, dict[int, object]]:
    from rosbags.highlevel import AnyReader

    out: dict[str, dict[int, object]] = {}
    with AnyReader([path]) as r:
        for conn, t, raw in r.messages():
            out.setdefault(conn.topic, {})[t] = r.deserialize(raw, conn.msgtype)
    return out


def test_node_publishes_what_hoe_infer_bag_writes_and_ends_on_sigterm(tmp_path, hoe_model_tiny, client_factory):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from test_ros2_cdr import same

    boxes = write_small_video_boxes(tmp_path / "boxes.jsonl", N + 2)
    ref, ref_json, ref_bag = bag_reference(tmp_path, hoe_model_tiny, boxes)
    domain = new_domain()
    node = start_node(domain, {"model": hoe_model_tiny, "boxes_file": boxes, **GEOMETRY}, {"__node": "hoe_eq"})
    c = client_factory(domain)
    try:
        assert c.wait_connected(60), log_text(node)
        send_camera_info(c)
        stamps = [T0 + i * PERIOD for i in range(N)]
        publish_lockstep(c, [small_video_frame(i) for i in range(N)], stamps)
        assert ref.wait(120) == 0, ref.stderr.read()[-2000:]

        # results: the JSON lines, byte for byte
        lines = ref_json.read_text().splitlines()
        assert [m.data for m in c.messages("results")] == lines
        assert sum(bool(json.loads(ln)["persons"]) for ln in lines) == N - 1  # a track is reported from its 2nd hit
        # the bag's topics, per stamp (= the image's), decoded with one layout
        bag = read_bag(ref_bag)
        for topic, msgtype in (("follow_target", "geometry_msgs/msg/PoseStamped"),
                               ("follow_target_with_covariance", "geometry_msgs/msg/PoseWithCovarianceStamped"),
                               ("people", "geometry_msgs/msg/PoseArray")):
            got = {stamp_of(m): as_rosbags(m, msgtype) for m in c.messages(topic)}
            want = bag[f"/hoe/{topic}"]
            assert sorted(got) == sorted(want) and len(want) >= N - 2, topic
            assert all(same(got[t], want[t]) for t in want), topic
        if "detections" in c.got and c.got["detections"]:
            got = {stamp_of(m): as_rosbags(m, "vision_msgs/msg/Detection2DArray") for m in c.messages("detections")}
            assert sorted(got) == stamps and all(same(got[t], bag["/hoe/detections"][t]) for t in stamps)
        markers = c.messages("markers")[-1].markers
        assert [m.action for m in markers] == [3, 0] and markers[1].id == 1 and markers[1].header.frame_id == \
            "base_link"

        # parameters: a read-only one refused with the reason, the dynamic one applied to the next frame
        pc = AsyncParameterClient(c.node, "hoe_eq")
        assert pc.wait_for_services(20)
        fut = pc.set_parameters([Parameter("model", value="other.onnx"), Parameter("robot_frame_id", value="odom")])
        assert wait_until(fut.done, 10)
        refused, applied = fut.result().results
        assert not refused.successful and "read-only" in refused.reason
        assert applied.successful
        publish_lockstep(c, [small_video_frame(N)], [T0 + N * PERIOD])
        assert wait_until(lambda: c.messages("people") and c.messages("people")[-1].header.frame_id == "odom", 5)

        # diagnostics: OK while images flow, named after the remapped node
        def diag():
            status = c.messages("/diagnostics")[-1].status[0] if c.count("/diagnostics") else None
            return status, {kv.key: kv.value for kv in status.values} if status else {}

        assert wait_until(lambda: diag()[1].get("frames_processed") == str(N + 1), 3)
        status, values = diag()
        assert "/hoe_eq" in status.name and status.level == b"\x00" and status.message == "ok"
        assert values["frames_dropped"] == "0" and values["device"] == "cpu"
    finally:
        rc = stop_node(node, __import__("signal").SIGTERM)
    assert rc == EXIT_INTERRUPTED, log_text(node)
    assert "interrupted (SIGTERM)" in log_text(node) and "Traceback" not in log_text(node)


def bad_images(c: Client):
    """(name, message) of images the node must skip with a warning."""
    good = small_video_frame(0)
    short = good.tobytes()[:-10]
    return [("wrong size", c.image_msg(good, T0, data=short)),
            ("bad encoding", c.image_msg(good, T0, encoding="32SC4")),
            ("depth encoding", c.image_msg(good, T0, encoding="16UC1")),
            ("short step", c.image_msg(good, T0, step=100))]


def boxes_publisher(c: Client):
    """A function publishing small_video's box (for frame ``k``) as a Detection2DArray with the image's stamp on
    ``boxes``, as a robot's own detector would; None without the built vision_msgs."""
    try:
        from vision_msgs.msg import BoundingBox2D, Detection2D, Detection2DArray, ObjectHypothesisWithPose
    except ImportError:
        return None
    pub = c.node.create_publisher(Detection2DArray, "boxes", 10)

    def send(k: int, stamp: int) -> None:
        x1, y1, x2, y2 = small_video_box(k)
        box = BoundingBox2D(size_x=x2 - x1, size_y=y2 - y1)
        box.center.position.x, box.center.position.y = (x1 + x2) / 2, (y1 + y2) / 2
        hyp = ObjectHypothesisWithPose()
        hyp.hypothesis.class_id, hyp.hypothesis.score = "person", 0.95
        pub.publish(Detection2DArray(header=c.header(stamp), detections=[Detection2D(bbox=box, results=[hyp])]))
    return send


def test_bad_images_and_a_stopped_camera_warn_once_and_recover(tmp_path, hoe_model_tiny, client_factory):
    """Also the boxes_topic person source (where vision_msgs is built; else boxes_file)."""
    domain = new_domain()
    c = client_factory(domain)
    send_boxes = boxes_publisher(c)
    source = {"boxes_topic": "boxes"} if send_boxes else {"boxes_file": write_small_video_boxes(tmp_path / "b", 60)}
    source = {**source, "boxes_wait_s": 3.0} if send_boxes else source
    node = start_node(domain, {"model": hoe_model_tiny, **source})
    before = None if send_boxes is None else (lambda image, stamp: send_boxes((stamp - T0) // PERIOD, stamp))
    try:
        assert c.wait_connected(60), log_text(node)
        assert wait_until(lambda: "people, follow_target and markers are not published" in log_text(node), 5)
        publish_lockstep(c, [small_video_frame(0)], [T0], before=before)
        stamp = T0
        for name, msg in bad_images(c):  # each bad image: one warning; the next good one: a recovery line
            n_warn = log_text(node).count("skipped:")
            c.image_pub.publish(msg)
            assert wait_until(lambda n=n_warn: log_text(node).count("skipped:") == n + 1, 10), name
            stamp += PERIOD
            publish_lockstep(c, [small_video_frame((stamp - T0) // PERIOD)], [stamp], before=before)
            assert wait_until(lambda n=n_warn: log_text(node).count("readable again") == n + 1, 5), name
        # a burst of bad images: ONE warning, not one per image
        n_warn = log_text(node).count("skipped:")
        for _ in range(5):
            c.image_pub.publish(bad_images(c)[0][1])
            time.sleep(0.05)
        time.sleep(0.5)
        assert log_text(node).count("skipped:") == n_warn + 1
        # the camera stops: one warning and diagnostics ERROR; images again: recovery
        assert wait_until(lambda: "for 2." in log_text(node) or "for 3." in log_text(node), 6)
        assert wait_until(lambda: any(d.status[0].level == b"\x02" and "no image for" in d.status[0].message
                                      for d in c.messages("/diagnostics")), 3)
        stamp += PERIOD
        publish_lockstep(c, [small_video_frame((stamp - T0) // PERIOD)], [stamp], before=before)
        assert wait_until(lambda: "images on /image again" in log_text(node), 3)
        persons = [json.loads(m.data)["persons"] for m in c.messages("results")]
        assert [len(p) for p in persons] == [0] + [1] * (len(persons) - 1)  # a track is reported from its 2nd hit
        assert c.count("people") == 0  # no mounting: no robot-frame outputs
        assert log_text(node).count("no image on /image for") == 1
        if send_boxes:  # an image whose boxes never come: the worker waits 3 s in it; Ctrl-C meanwhile
            n = c.count("results")
            c.image_pub.publish(c.image_msg(small_video_frame(0), stamp + PERIOD))
            time.sleep(1.0)
            node.send_signal(__import__("signal").SIGINT)
            assert wait_until(lambda: c.count("results") == n + 1, 10)  # the frame in progress was finished
            assert node.wait(30) == EXIT_INTERRUPTED
    finally:
        rc = stop_node(node)
    assert rc == EXIT_INTERRUPTED and "interrupted (SIGINT)" in log_text(node)
    assert "Traceback" not in log_text(node)


def test_compressed_late_and_changed_camera_info_overload_and_sigint(tmp_path, hoe_model_tiny, client_factory):
    boxes = write_small_video_boxes(tmp_path / "boxes.jsonl", 400)
    domain = new_domain()
    node = start_node(domain, {"model": hoe_model_tiny, "boxes_file": boxes, "image_transport": "compressed",
                               "use_depth": True, **GEOMETRY})
    c = client_factory(domain, compressed=True)
    try:
        assert c.wait_connected(60), log_text(node)
        publish_lockstep(c, [small_video_frame(i) for i in range(3)], [T0 + i * PERIOD for i in range(3)])
        assert c.count("people") == 0 and c.count("results") == 3  # no camera_info yet: image-space results only
        assert wait_until(lambda: "no camera_info on /camera_info yet" in log_text(node), 5)
        send_camera_info(c)
        publish_lockstep(c, [small_video_frame(3)], [T0 + 3 * PERIOD])
        assert c.count("people") == 1 and "robot-frame outputs start" in log_text(node)
        first = c.messages("people")[-1].poses[0].position.x
        send_camera_info(c, k=[400.0, 0.0, 160.0, 0.0, 400.0, 120.0, 0.0, 0.0, 1.0])
        publish_lockstep(c, [small_video_frame(3)], [T0 + 4 * PERIOD])
        assert "camera_info changed" in log_text(node)
        assert c.messages("people")[-1].poses[0].position.x != pytest.approx(first, abs=0.05)  # longer focal: farther
        assert json.loads(c.messages("results")[-1].data)["persons"][0]["position_source"] == "ground"
        # aligned depth (32FC1, 4 m everywhere) with the colour image's stamp: the position comes from it
        from sensor_msgs.msg import Image

        depth = np.full((240, 320), 4.0, np.float32)
        c.depth_pub.publish(Image(header=c.header(T0 + 5 * PERIOD), height=240, width=320, encoding="32FC1",
                                  is_bigendian=0, step=320 * 4, data=depth.tobytes()))
        time.sleep(0.2)
        publish_lockstep(c, [small_video_frame(3)], [T0 + 5 * PERIOD])
        person = json.loads(c.messages("results")[-1].data)["persons"][0]
        assert person["position_source"] == "depth" and person["position_std_m"] == pytest.approx(0.01 * 16, rel=0.2)
        # a corrupt JPEG: skipped with one warning
        c.image_pub.publish(c.image_msg(small_video_frame(0), T0 + 6 * PERIOD, data=b"\xff\xd8\xff garbage"))
        assert wait_until(lambda: "could not be decoded" in log_text(node), 5)
        # overload: 150 images as fast as they go; the worker keeps only the newest, counts the rest
        sent, before = 150, c.count("results")
        for i in range(sent):
            c.image_pub.publish(c.image_msg(small_video_frame(i % 20), T0 + (7 + i) * PERIOD))
        time.sleep(2.5)
        status = c.messages("/diagnostics")[-1].status[0]
        values = {kv.key: kv.value for kv in status.values}
        received, processed, dropped = (int(values[k]) for k in ("frames_received", "frames_processed",
                                                                 "frames_dropped"))
        assert dropped > 0 and processed + dropped + 1 >= received  # +1: the corrupt JPEG
        assert c.count("results") - before < sent
    finally:
        rc = stop_node(node)
    assert rc == EXIT_INTERRUPTED, log_text(node)
    assert "Traceback" not in log_text(node)


def test_a_wrong_parameter_type_is_refused_at_start_naming_it(tmp_path):
    """rclpy's own type check, in a real node process (the value checks: test_ros2_units.py, in-process)."""
    boxes = write_small_video_boxes(tmp_path / "boxes.jsonl", 2)
    node = start_node(new_domain(), {"model": tmp_path / "missing.onnx", "boxes_file": boxes, "threads": "two"})
    rc = node.wait(90)
    node.reader.join(5)
    errors = [ln for ln in node.lines if ln.startswith("error:")]
    assert rc == EXIT_ERROR and len(errors) == 1 and "parameter threads: wrong type" in errors[0], log_text(node)
    assert "Traceback" not in log_text(node)


def test_malformed_ros_args_are_a_usage_error():
    node = start_node(new_domain(), {"model": ""})  # "-p model:=" is not a parameter rule
    rc = node.wait(60)
    node.reader.join(5)
    errors = [ln for ln in node.lines if ln.startswith("error:")]
    assert rc == 2 and len(errors) == 1 and "model:=" in errors[0], log_text(node)
    assert "Traceback" not in log_text(node)


def test_without_rclpy_one_line_says_what_to_install():
    code = ("import sys, importlib.abc\n"
            "class Block(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'rclpy':\n"
            "            raise ImportError('blocked', name='rclpy')\n"
            "sys.meta_path.insert(0, Block())\n"
            "from runtime.ros.node import main\n"
            "sys.exit(main(['--ros-args', '-p', 'model:=x.onnx']))\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert p.returncode == EXIT_ERROR
    assert p.stderr.strip().splitlines() == [
        "error: hoe-ros2 needs ROS 2's rclpy (rclpy is not importable): pip install 'parthoe-edge[ros2]' "
        "(ROS 2 Jazzy wheels, CPython 3.11 only)"]


def test_build_interfaces_is_cached_and_names_a_missing_tool(tmp_path, monkeypatch):
    from runtime.errors import HoeError
    from runtime.ros import interfaces

    interfaces_or_skip()
    said = []
    if interfaces.stamp_path().is_file():
        assert interfaces.build_interfaces(say=said.append) is False and "cached" in said[0]
    monkeypatch.setenv("PATH", str(tmp_path))  # no cmake, no compiler
    with pytest.raises(HoeError, match="needs cmake"):
        interfaces.build_interfaces(force=True, build_root=tmp_path / "b")
    assert not (tmp_path / "b").exists()  # refused before anything was written


def test_outputs_of_a_frame_without_persons():
    """With geometry and nobody seen: an empty PoseArray and empty detections (the bag writes the same), no
    follow target."""
    from runtime.ros.node_io import outputs
    from runtime.types import FrameResult

    r = FrameResult(frame=0, time_s=0.0, stamp_ns=T0, robot_frame=True, follow=True)
    topics = dict(outputs(r, "base_link", {"detections", "people", "follow_target", "results"}))
    assert list(topics) == ["people", "detections", "results"]
    assert topics["people"].poses == [] and "follow_target" not in topics
    assert topics["detections"].detections == [] and np.array_equal(topics["detections"].header.stamp.sec, T0 // 10**9)


def test_without_the_interfaces_the_node_says_which_topics_it_cannot_offer(tmp_path):
    """vision_msgs and foxglove_msgs made unimportable in the node's process: it names detections and
    annotations at start (here it then stops on the missing model file, one error line, exit 1)."""
    import os

    from ros2_helpers import ROS_ENV

    boxes = write_small_video_boxes(tmp_path / "boxes.jsonl", 2)
    code = ("import sys, importlib.abc\n"
            "class Block(importlib.abc.MetaPathFinder):\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] in ('vision_msgs', 'foxglove_msgs'):\n"
            "            raise ImportError('blocked', name=name)\n"
            "sys.meta_path.insert(0, Block())\n"
            "from runtime.ros.node import main\n"
            f"sys.exit(main(['--ros-args', '-p', 'model:={tmp_path / 'missing.onnx'}', '-p', "
            f"'boxes_file:={boxes}']))\n")
    env = dict(os.environ, **ROS_ENV, ROS_DOMAIN_ID=str(new_domain()), PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=90, env=env)
    out = p.stdout + p.stderr
    assert p.returncode == EXIT_ERROR, out
    assert "cannot offer detections, annotations" in out and "hoe-ros2 --build-interfaces" in out
    assert "publishing /people" in out and "/detections" not in out.split("publishing", 1)[1].split("\n")[0]
    assert len([ln for ln in out.splitlines() if ln.startswith("error:")]) == 1 and "Traceback" not in out


def test_walk_cue_with_odometry_matches_images_to_poses_and_warns_when_it_stops(tmp_path, hoe_model_tiny,
                                                                               client_factory):
    """walk_cue + use_odom: odometry published on odom (50 Hz stamps around each image's) is matched, so no
    warning; images whose stamps the odometry no longer reaches: one warning that the cue pauses, frames still
    published; odometry again: the recovery line."""
    Odometry = pytest.importorskip("nav_msgs.msg").Odometry  # the [ros2] extra's nav_msgs wheel

    domain = new_domain()
    c = client_factory(domain)
    odom_pub = c.node.create_publisher(Odometry, "odom", 50)
    cam = tmp_path / "cam.yaml"
    cam.write_text("image_width: 320\nimage_height: 240\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                   f"  data: {K}\n")
    boxes = write_small_video_boxes(tmp_path / "b.jsonl", 20)
    node = start_node(domain, {"model": hoe_model_tiny, "boxes_file": boxes, "walk_cue": True, "use_odom": True,
                               "camera_height": 1.2, "camera_info_file": cam, "fps": 10.0})

    def odometry(stamps):  # the odometry around these images' stamps, stored by the node before the images come;
        for _ in range(3):  # sent three times: the node subscribes best effort (a repeated pose is harmless)
            for stamp in stamps:
                for dt in (-20_000_000, 0, 20_000_000):
                    m = Odometry()
                    m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp + dt, 1_000_000_000)
                    m.pose.pose.orientation.w = 1.0
                    odom_pub.publish(m)
            time.sleep(0.3)

    try:
        assert c.wait_connected(60), log_text(node)
        # what is sent before the node's subscription has matched is lost
        assert wait_until(lambda: odom_pub.get_subscription_count() > 0, 30)
        stamps = [T0 + k * PERIOD for k in range(12)]
        frames = [small_video_frame(k) for k in range(12)]
        odometry(stamps[:6])
        publish_lockstep(c, frames[:6], stamps[:6])
        assert "no odometry" not in log_text(node)
        publish_lockstep(c, frames[6:9], stamps[6:9])  # the odometry stopped 20 ms after frame 5's stamp
        assert wait_until(lambda: log_text(node).count("no odometry on /odom near this image's stamp") == 1, 5)
        odometry(stamps[9:])
        publish_lockstep(c, frames[9:], stamps[9:])
        assert wait_until(lambda: "odometry on /odom again" in log_text(node), 5)
        assert c.count("results") == 12
    finally:
        rc = stop_node(node)
    assert rc == EXIT_INTERRUPTED and "Traceback" not in log_text(node)
