"""Odometry from bags (``hoe-infer --bag ... --walk-cue --odom-topic``, runtime/ros/bag_odometry.py): bags written
here by rosbags' writers with a robot turning in place, read back per colour frame. References: the poses
written (the yaw is a known function of the stamp), scipy's rotation maths for the quaternion's yaw, and
hand-worked interpolation."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_bag_cli import run_cli
from test_bag_source import T0_NS, Bag

from runtime.cli import main
from runtime.errors import EXIT_ERROR, EXIT_USAGE
from runtime.ros.bag_odometry import OdometryTrack, quaternion_yaw
from runtime.ros.bag_source import BagSource

H, W = 120, 160
OMEGA = 0.5  # rad/s
PERIOD_NS, ODOM_NS = 100_000_000, 20_000_000  # colour at 10 Hz, odometry at 50 Hz


def odometry(bag: Bag, topic: str, stamp_ns: int, x: float, y: float, yaw: float, log_ns=None) -> None:
    T = bag.ts.types
    q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))
    pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=q)
    zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
    msg = T["nav_msgs/msg/Odometry"](
        header=bag.header(stamp_ns, "odom"), child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                                                         covariance=np.zeros(36)))
    bag.write(topic, "nav_msgs/msg/Odometry", msg, stamp_ns if log_ns is None else log_ns)


def turning_bag(tmp_path, storage="mcap", frames=5, odom_offset_ns=0, name="turn"):
    """``frames`` blank colour frames at 10 Hz and 50 Hz odometry of a robot turning at OMEGA from yaw 3 rad
    (through +-pi) while driving along x at 0.2 m/s; the odometry starts ``odom_offset_ns`` late."""
    bag = Bag(tmp_path / name, storage)
    for i in range(frames):
        bag.image("/cam", np.zeros((H, W, 3), np.uint8), "bgr8", T0_NS + i * PERIOD_NS)
    for j in range(frames * PERIOD_NS // ODOM_NS + 1):
        t = j * ODOM_NS / 1e9
        odometry(bag, "/odom", T0_NS + odom_offset_ns + j * ODOM_NS, 0.2 * t, 0.0, 3.0 + OMEGA * t)
    return bag.close()


def test_quaternion_yaw_matches_scipy():
    rng = np.random.default_rng(3)
    for q in Rotation.random(20, random_state=rng).as_quat():  # x, y, z, w
        want = Rotation.from_quat(q).as_euler("ZYX")[0]
        assert quaternion_yaw(*q) == pytest.approx(want, abs=1e-9)


def test_interpolation_by_hand_across_the_wrap():
    # 170 deg -> -170 deg in 100 ms goes the short way, through 180: halfway is 180 deg, x halfway 0.5
    tr = OdometryTrack([0, 100_000_000, 900_000_000], [0.0, 1.0, 5.0], [0.0, 0.0, 0.0],
                       [math.radians(170), math.radians(-170), 0.0])
    p = tr.pose_at(50_000_000)
    assert p.x == pytest.approx(0.5) and abs(math.cos(p.yaw) - math.cos(math.pi)) < 1e-12
    assert tr.pose_at(130_000_000).x == 1.0  # 0.8 s gap: no interpolation, the nearest within 50 ms
    assert tr.pose_at(500_000_000) is None  # inside the gap, 400 ms from both
    assert tr.pose_at(900_000_000 + 40_000_000).x == 5.0 and tr.pose_at(900_000_000 + 60_000_000) is None


@pytest.mark.parametrize("storage", ["ros1", "mcap"])
def test_each_frame_gets_the_robots_pose_at_its_stamp(tmp_path, storage):
    path = turning_bag(tmp_path, storage, odom_offset_ns=7_000_000)  # odometry 7 ms after the images' clock
    with BagSource(path, topic="/cam", odom_topic="/odom") as src:
        frames = list(src)
        assert src.odom_matched == len(frames) == 5
    for i, f in enumerate(frames):
        t = i * PERIOD_NS / 1e9 - 0.007  # the odometry's own time at this frame's stamp
        if t < 0:  # frame 0 precedes the first odometry message by 7 ms: the nearest pose (within 50 ms)
            t = 0.0
        assert f.odom.x == pytest.approx(0.2 * t, abs=1e-9)
        want = 3.0 + OMEGA * t
        assert math.cos(f.odom.yaw - want) == pytest.approx(1.0, abs=1e-12)


def test_odometry_through_hoe_infer(tmp_path, hoe_model_tiny):
    import json

    path = turning_bag(tmp_path, frames=6)
    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": [[60, 20, 90, 100, 0.9]]}) + "\n" for i in range(6)))
    cam = tmp_path / "cam.yaml"
    cam.write_text("image_width: 160\nimage_height: 120\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                   "  data: [100, 0, 80, 0, 100, 60, 0, 0, 1]\n")
    out = tmp_path / "o.jsonl"
    proc = run_cli("--bag", path, "--topic", "/cam", "--odom-topic", "/odom", "--walk-cue", "--camera-info", cam,
                   "--camera-height", "1.0", "--boxes", boxes, "--model", hoe_model_tiny, "--output-json", out,
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert len(out.read_text().splitlines()) == 6


def test_bad_odometry_input_is_one_line_each(tmp_path, capsys):
    good = turning_bag(tmp_path, name="good")
    late = turning_bag(tmp_path, odom_offset_ns=100 * 10**9, name="late")
    cam = tmp_path / "cam.yaml"
    cam.write_text("image_width: 160\nimage_height: 120\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
                   "  data: [100, 0, 80, 0, 100, 60, 0, 0, 1]\n")
    geo = ["--camera-info", str(cam), "--camera-height", "1.0", "--walk-cue"]
    base = ["--topic", "/cam", "--model", str(tmp_path / "m.onnx"), "--boxes", str(tmp_path / "b.jsonl")]
    cases = [
        (["--bag", good, *base, *geo, "--odom-topic", "/nope"], "has no topic /nope; its Odometry topics: /odom",
         EXIT_ERROR),
        (["--bag", good, *base, *geo, "--odom-topic", "/cam"],
         "carries sensor_msgs/msg/Image, not nav_msgs/msg/Odometry", EXIT_ERROR),
        (["--bag", late, *base, *geo, "--odom-topic", "/odom"], "does not overlap the images", EXIT_ERROR),
        (["--bag", good, *base, "--odom-topic", "/odom"], "--odom-topic is read for the walking cue: add --walk-cue",
         EXIT_USAGE),
        (["--images", tmp_path, *base[2:], *geo, "--odom-topic", "/odom"], "--odom-topic only apply to --bag",
         EXIT_USAGE),
    ]
    for args, fragment, code in cases:
        got = main([*map(str, args)])
        err = capsys.readouterr().err
        errors = [line for line in err.splitlines() if line.startswith("error: ")]
        assert got == code, (args, err)
        assert len(errors) == 1 and fragment in errors[0] and "Traceback" not in err, (args, err)
