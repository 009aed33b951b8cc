"""Camera geometry and the robot-frame stage against hand-worked cases: a pinhole with known intrinsics,
height and pitch; feet on known ground points (straight ahead, to the left, beyond the horizon), with and
without distortion (OpenCV's own forward projection as the second formulation); the bearing added to the
heading; the paper's follow poses (eq. 7 and 8); the target choice; camera_info YAML errors."""
from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount, rotation_rpy
from runtime.robot.frame import FollowConfig, RobotFrame
from runtime.types import FrameResult, PersonResult

from conftest import REPO

PI = math.pi
K = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)


def geo(height=1.0, pitch_deg=0.0, yaw_deg=0.0, intr=K):
    return CameraGeometry(intr, CameraMount.from_height_pitch(height, pitch_deg, yaw_deg))


def person(pid, box, smoothed=None, gated=None, conf=0.9, std=4.0):
    return PersonResult(id=pid, box=box, score=0.9, cut_by_edge=False, smoothed_deg=smoothed,
                        gated_deg=gated if gated is not None else smoothed, smoothed_std_deg=std,
                        gated_confidence=conf if smoothed is not None else None, gated_age=0)


def box_with_feet(u, v, w=40.0, h=120.0):
    return (u - w / 2, v - h, u + w / 2, v)


# ---------------------------------------------------------------- pure geometry


def test_level_camera_ground_points_by_hand():
    g = geo(1.0)
    # 100 px below the centre looks down by atan(100/500): the ground is at 1 / 0.2 = 5 m
    # 100 px to the right is 0.2 * 5 = 1 m to the right (robot -y); 125 px left at 4 m ahead: +1 m
    pts = g.ground_points([(320, 340), (420, 340), (195, 365), (320, 240), (320, 200)])
    assert pts[0] == pytest.approx([5.0, 0.0]) and pts[1] == pytest.approx([5.0, -1.0])
    assert pts[2] == pytest.approx([4.0, 1.0])
    assert np.isnan(pts[3]).all() and np.isnan(pts[4]).all()  # on and above the horizon


def test_pitched_camera_ground_points_by_hand():
    g = geo(1.2, pitch_deg=30.0)
    # the image centre looks 30 degrees down: x = h / tan 30; 15 degrees lower: 45 degrees, x = h
    v15 = 240 + 500 * math.tan(math.radians(15))
    pts = g.ground_points([(320, 240), (320, v15)])
    assert pts[0] == pytest.approx([1.2 / math.tan(math.radians(30)), 0.0])
    assert pts[1] == pytest.approx([1.2, 0.0], abs=1e-9)
    horizon_v = 240 - 500 * math.tan(math.radians(30))  # 288.7 px above the centre
    assert np.isnan(g.ground_points([(320, horizon_v - 1)])).all()
    assert np.isfinite(g.ground_points([(320, horizon_v + 5)])).all()


def test_rotation_convention_pitch_down_and_yaw_left():
    # REP-103 right-hand rule: a positive pitch takes the x axis towards -z (looking down), yaw towards +y
    assert rotation_rpy(0, math.radians(30), 0) @ [1, 0, 0] == pytest.approx([math.cos(PI / 6), 0, -0.5])
    assert rotation_rpy(0, 0, PI / 2) @ [1, 0, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    # a camera turned 90 degrees left sees a person "straight ahead of it" at robot (0, 4)
    assert geo(1.0, yaw_deg=90).ground_points([(320, 365)])[0] == pytest.approx([0.0, 4.0], abs=1e-9)


def test_general_pose_against_a_projection_written_out():
    """Second formulation: put known ground points through an independent projection (camera centre t,
    rotation R built from its columns), then back through the geometry."""
    t = np.array([0.3, -0.2, 0.9])
    roll, pitch, yaw = math.radians(4), math.radians(12), math.radians(-20)
    g = CameraGeometry(K, CameraMount(tuple(t), roll, pitch, yaw))
    R = rotation_rpy(roll, pitch, yaw)
    forward, left, up = R[:, 0], R[:, 1], R[:, 2]  # camera body axes in the robot frame
    for X, Y in [(2.0, 0.5), (4.0, -1.5), (1.5, -0.6), (7.0, 1.0)]:
        rel = np.array([X, Y, 0.0]) - t
        z_c, x_c, y_c = rel @ forward, -(rel @ left), -(rel @ up)  # optical: z forward, x right, y down
        uv = (K.cx + K.fx * x_c / z_c, K.cy + K.fy * y_c / z_c)
        assert g.ground_points([uv])[0] == pytest.approx([X, Y], abs=1e-9)
        assert g.ray_yaw([uv])[0] == pytest.approx(math.atan2(Y - t[1], X - t[0]))


@pytest.mark.parametrize("model, coeffs", [("plumb_bob", (-0.28, 0.09, 0.001, -0.0005, 0.0)),
                                           ("rational_polynomial", (-0.2, 0.05, 0.001, 0.0, 0.0, 0.01, 0.0, 0.0))])
def test_distorted_feet_land_on_the_true_ground_point(model, coeffs):
    intr = CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0, coeffs, model)
    g = geo(1.0, pitch_deg=10.0, intr=intr)
    R = rotation_rpy(0, math.radians(10), 0)
    for X, Y in [(3.0, 1.2), (2.0, -1.0), (5.0, 2.0)]:  # off-centre, where distortion shows
        rel = np.array([X, Y, -1.0])
        cam = np.array([-(rel @ R[:, 1]), -(rel @ R[:, 2]), rel @ R[:, 0]])  # optical x, y, z
        uv, _ = cv2.projectPoints(cam.reshape(1, 1, 3), np.zeros(3), np.zeros(3), intr.matrix, np.array(coeffs))
        uv = uv.reshape(2)
        assert g.ground_points([uv])[0] == pytest.approx([X, Y], abs=2e-3)  # undistortion is iterative
        undistorted_guess = geo(1.0, pitch_deg=10.0).ground_points([uv])[0]  # ignoring the distortion
        assert np.hypot(*(undistorted_guess - [X, Y])) > 0.02  # the distortion really matters here


def test_intrinsics_scale_with_the_image():
    half = K.scaled_to(320, 240)
    assert (half.fx, half.fy) == (250.0, 250.0) and half.cx == pytest.approx(159.75)
    g = geo(1.0)
    full = g.ground_points([(320, 340)])[0]
    small = g.for_image(320, 240).ground_points([((320 + 0.5) / 2 - 0.5, (340 + 0.5) / 2 - 0.5)])[0]
    assert small == pytest.approx(full)


# ---------------------------------------------------------------- the stage


def test_stage_position_bearing_yaw_and_follow_poses():
    stage = RobotFrame(geo(1.0), FollowConfig(mode="behind", distance_m=1.0))
    # feet at (195, 365): 4 m ahead, 1 m left; heading 90 (facing image-left) seen along the ray
    r = FrameResult(frame=0, time_s=0.0, persons=[person(1, box_with_feet(195, 365), smoothed=90.0)])
    stage.apply(r, (480, 640), alive_ids=[1])
    p = r.persons[0].robot
    b = math.atan2(1.0, 4.0)
    assert p.position_m == pytest.approx((4.0, 1.0)) and p.position_source == "ground"
    assert p.bearing_rad == pytest.approx(b)
    yaw = b + PI / 2  # the bearing of the ray to the box centre equals the feet's here (same column, level)
    assert p.yaw_rad == pytest.approx(yaw) and p.yaw_std_rad == pytest.approx(math.radians(4.0))
    assert p.follow_pose == pytest.approx((4.0 - math.cos(yaw), 1.0 - math.sin(yaw), yaw))  # eq. 7
    assert r.target_id == 1 and r.to_json()["target_id"] == 1
    front = RobotFrame(geo(1.0), FollowConfig(mode="front", distance_m=2.0))
    r2 = FrameResult(frame=0, time_s=0.0, persons=[person(1, box_with_feet(320, 340), smoothed=180.0)])
    front.apply(r2, (480, 640), [1])
    # facing the camera at (5, 0): yaw pi; eq. 8: (5 + 2 cos pi, 0, pi + pi) = (3, 0, 0)
    assert r2.persons[0].robot.follow_pose == pytest.approx((3.0, 0.0, 0.0), abs=1e-9)
    js = r2.persons[0].to_json(follow=True)
    assert js["position_m"] == [5.0, 0.0] and js["follow_pose"] == [3.0, 0.0, 0.0]


def test_nulls_where_undefined_and_heading_flags():
    stage = RobotFrame(geo(1.0), FollowConfig(mode="behind", min_confidence=0.5))
    persons = [person(1, box_with_feet(320, 200)),  # feet above the horizon, no heading yet
               person(2, box_with_feet(320, 479.5), smoothed=10.0),  # bottom cut: the feet are not seen
               person(3, box_with_feet(320, 340), smoothed=20.0, conf=0.3),  # a low-confidence heading
               person(4, box_with_feet(420, 340), smoothed=30.0, gated=None)]  # no estimate in the window
    persons[3].gated_deg = None
    r = FrameResult(frame=0, time_s=0.0, persons=persons)
    stage.apply(r, (480, 640), [1, 2, 3, 4])
    p1, p2, p3, p4 = (p.robot for p in persons)
    assert p1.position_m is None and p1.yaw_rad is None and p1.follow_pose is None
    assert "beyond_horizon" in persons[0].flags and p1.bearing_rad == pytest.approx(0.0)
    assert p2.position_m is None and p2.position_source is None and "feet_not_visible" in persons[1].flags
    assert p2.yaw_rad is not None and p2.follow_pose is None
    assert "heading_low_confidence" in persons[2].flags and p3.follow_pose is not None
    assert "heading_stale" in persons[3].flags
    line = json.loads(json.dumps(r.to_json()))
    assert line["persons"][0]["position_m"] is None and line["persons"][0]["follow_pose"] is None


def test_target_nearest_then_kept_while_alive_then_nearest_again():
    stage = RobotFrame(geo(1.0), FollowConfig(mode="behind"))
    near, far, nearer = box_with_feet(320, 340), box_with_feet(100, 300), box_with_feet(320, 400)  # 5, 8.3, 3.1 m

    def frame(*ps):
        return FrameResult(frame=0, time_s=0.0, persons=[person(i, b, 0.0) for i, b in ps])

    assert stage.apply(frame((1, far), (2, near)), (480, 640), [1, 2]).target_id == 2
    assert stage.apply(frame((1, far), (2, near), (3, nearer)), (480, 640), [1, 2, 3]).target_id == 2  # kept
    assert stage.apply(frame((1, far), (3, nearer)), (480, 640), [1, 2, 3]).target_id == 2  # unseen, alive
    assert stage.apply(frame((1, far), (3, nearer)), (480, 640), [1, 3]).target_id == 3  # 2 died: nearest
    chosen = RobotFrame(geo(1.0), FollowConfig(mode="front", target_id=1))
    assert chosen.apply(frame((1, far), (2, near)), (480, 640), [1, 2]).target_id == 1
    assert chosen.apply(frame((2, near)), (480, 640), [2]).target_id is None
    plain = RobotFrame(geo(1.0))  # no follow mode: no target, no follow fields
    r = plain.apply(frame((2, near)), (480, 640), [2])
    assert r.target_id is None and "target_id" not in r.to_json() and "follow_pose" not in r.to_json()["persons"][0]


# ---------------------------------------------------------------- inputs


def write_yaml(path, **over):
    doc = {"image_width": 640, "image_height": 480, "camera_name": "cam",
           "camera_matrix": {"rows": 3, "cols": 3, "data": [500, 0, 320, 0, 500, 240, 0, 0, 1]},
           "distortion_model": "plumb_bob",
           "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0, 0, 0, 0, 0]}}
    doc.update(over)
    for k in [k for k, v in doc.items() if v is None]:
        del doc[k]
    import yaml
    path.write_text(yaml.safe_dump(doc))
    return path


def test_camera_info_yaml_reads_and_refuses_bad_files(tmp_path):
    c = CameraIntrinsics.from_yaml(write_yaml(tmp_path / "ok.yaml"))
    assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (640, 480, 500, 500, 320, 240) and not c.distorted
    with pytest.raises(HoeError, match="lacks camera_matrix"):
        CameraIntrinsics.from_yaml(write_yaml(tmp_path / "a.yaml", camera_matrix=None))
    with pytest.raises(HoeError, match="zero focal length"):
        CameraIntrinsics.from_yaml(write_yaml(tmp_path / "b.yaml", camera_matrix={"data": [0] * 9}))
    with pytest.raises(HoeError, match="9 numbers"):
        CameraIntrinsics.from_yaml(write_yaml(tmp_path / "c.yaml", camera_matrix={"data": [1, 2, 3]}))
    with pytest.raises(HoeError, match="not found"):
        CameraIntrinsics.from_yaml(tmp_path / "missing.yaml")
    (tmp_path / "d.yaml").write_text("image_width: [unclosed")
    with pytest.raises(HoeError, match="not valid YAML"):
        CameraIntrinsics.from_yaml(tmp_path / "d.yaml")
    with pytest.raises(HoeError, match="camera-height"):
        CameraMount.from_height_pitch(-1.0)


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "runtime.cli", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120)


def cli_inputs(tmp_path):
    """The small video's boxes for 5 frames and a camera_info YAML (f 250, centre 160, 120)."""
    from conftest import small_video_box

    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": [list(small_video_box(i))]}) + "\n" for i in range(5)))
    cam = write_yaml(tmp_path / "cam.yaml", image_width=320, image_height=240,
                     camera_matrix={"data": [250, 0, 160, 0, 250, 120, 0, 0, 1]})
    return boxes, cam


def test_cli_writes_robot_fields(tmp_path, small_video, hoe_model_tiny):
    from conftest import small_video_box

    boxes, cam = cli_inputs(tmp_path)
    out = tmp_path / "o.jsonl"
    proc = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--output-json", out,
                   "--max-frames", 5, "--quiet", "--camera-info", cam, "--camera-height", 1.0, "--follow", "behind")
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(lines) == 5 and lines[0]["target_id"] is None  # nobody confirmed yet at frame 0
    assert all(line["target_id"] == 1 for line in lines[1:])
    p = lines[-1]["persons"][0]
    # feet (x1 + 20, 200) of a level camera 1 m up, f 250, cy 120: x = 250 / 80 = 3.125 m; y = -(u - 160) / 250 x
    u = small_video_box(4)[0] + 20
    assert p["position_m"] == pytest.approx([3.125, -(u - 160) / 250 * 3.125], abs=1e-3)
    assert p["follow_pose"] is not None and p["yaw_rad"] is not None and p["position_source"] == "ground"
    bad = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--output-json",
                  tmp_path / "x.jsonl", "--camera-info", cam, "--camera-height", -2)
    assert bad.returncode == 1 and "camera-height" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "x.jsonl").exists()  # refused before anything was written
    missing = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--follow", "front")
    assert missing.returncode == 1 and "--camera-info" in missing.stderr


def test_cli_walk_cue_runs_with_the_geometry_and_is_refused_without(tmp_path, small_video, hoe_model_tiny):
    boxes, cam = cli_inputs(tmp_path)
    out = tmp_path / "o.jsonl"
    ok = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--output-json", out,
                 "--max-frames", 5, "--quiet", "--camera-info", cam, "--camera-height", 1.0, "--walk-cue")
    assert ok.returncode == 0, ok.stderr
    assert len(out.read_text().splitlines()) == 5
    missing = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--output-json",
                      tmp_path / "x.jsonl", "--walk-cue")
    assert missing.returncode == 1 and "--camera-info" in missing.stderr and "Traceback" not in missing.stderr
    assert not (tmp_path / "x.jsonl").exists()
    paper = run_cli("--video", small_video, "--model", hoe_model_tiny, "--boxes", boxes, "--output-json",
                    tmp_path / "y.jsonl", "--camera-info", cam, "--camera-height", 1.0, "--walk-cue",
                    "--temporal", "paper")
    assert paper.returncode == 2 and "grid" in paper.stderr and "Traceback" not in paper.stderr
