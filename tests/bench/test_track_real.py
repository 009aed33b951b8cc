"""The real-motion tracking bench (issue 26): HOTA against hand-computed cases, the crowd scenes' camera
projection against the project's own ray code, occlusion and frame-edge cuts on hand-placed people, the
ETH/UCY file reader, the boxmot peers' settings (boxmot itself is not needed), and the moving camera: a yawed
camera's pixels by the pinhole formula, its path's stated motion, the fixed camera's scene as it was."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bench.tracking import boxmot_peers
from bench.tracking.hota import ALPHAS, hota
from bench.worlds.crowd import (
    CAMERA,
    IMG_H,
    crowd_scene,
    crowd_walkers,
    load_trajectories,
    moving_camera_path,
    world_to_pixel,
)
from runtime.errors import HoeError
from runtime.robot.camera import CameraGeometry, CameraMount

B = np.array([[0.0, 0.0, 10.0, 20.0]])


def seq(gt_ids, hyp_ids, hyp_box=B):
    n = len(gt_ids)
    return (gt_ids, [B] * n, hyp_ids, [hyp_box if h else np.zeros((0, 4)) for h in hyp_ids])


def test_hota_perfect_and_split_identity():
    assert hota([seq([[1]] * 4, [[1]] * 4)]) == {"hota": 1.0, "deta": 1.0, "assa": 1.0}
    # one person, ids 1 then 2 for two frames each: every TP has A = 2 / (4 + 2 - 2) = 0.5
    got = hota([seq([[1]] * 4, [[1], [1], [2], [2]])])
    assert got["deta"] == 1.0 and got["assa"] == 0.5 and got["hota"] == pytest.approx(math.sqrt(0.5), abs=1e-4)


def test_hota_localisation_thresholds():
    # IoU 0.6 everywhere: matched for the 12 thresholds 0.05 ... 0.60, nothing above: HOTA = 12 / 19
    assert int(np.sum(ALPHAS <= 0.6 + 1e-9)) == 12
    got = hota([seq([[1]] * 4, [[1]] * 4, hyp_box=np.array([[0.0, 0.0, 6.0, 20.0]]))])
    assert got["hota"] == pytest.approx(12 / 19, abs=1e-4)


def test_hota_misses_and_false_positives():
    # 4 frames, found in 2 (DetA = 2 / (2 + 2 + 0)), association perfect among the TPs (A = 2 / (4 + 2 - 2))
    got = hota([seq([[1]] * 4, [[1], [1], [], []])])
    assert got["deta"] == 0.5 and got["assa"] == 0.5 and got["hota"] == 0.5
    # pooling two sequences sums the counts: 6 TP of 8; AssA over the 6 TPs: 4 with A = 1, 2 with A = 0.5
    both = hota([seq([[1]] * 4, [[1]] * 4), seq([[1]] * 4, [[1], [1], [], []])])
    assert both["deta"] == pytest.approx(6 / 8, abs=1e-4)
    assert both["assa"] == pytest.approx((4 * 1.0 + 2 * 0.5) / 6, abs=1e-4)


def test_projection_inverts_the_cameras_rays():
    pts = np.array([[5.0, 1.0, 0.0], [12.0, -3.0, 0.0], [2.5, 0.4, 0.0]])
    uv, depth = world_to_pixel(pts)
    assert (depth > 0).all()
    np.testing.assert_allclose(CAMERA.ground_points(uv), pts[:, :2], atol=1e-9)
    # a point on the optical axis lands on the principal point
    axis = np.array(CAMERA.mount.position) + 7.0 * CAMERA.mount.rotation[:, 0]
    np.testing.assert_allclose(world_to_pixel(axis[None])[0], [[480.0, 270.0]], atol=1e-9)


def _walker(t0, t1, x0, x1, y0=0.0, y1=0.0):
    return np.array([[t0, x0, y0], [t1, x1, y1]])


def test_near_person_is_cut_at_the_bottom_and_hides_the_one_behind():
    near = _walker(0.0, 2.0, 2.0, 2.0)  # 2 m ahead: the feet are below the frame
    far = _walker(0.0, 2.0, 6.0, 6.0)  # straight behind it
    side = _walker(0.0, 2.0, 6.0, 6.0, 2.5, 2.5)  # 2.5 m to the left: in plain view
    scene = crowd_scene(0, fps=10.0, walkers=[near, far, side], duration_s=2.0)
    for f in range(len(scene.gt_ids)):
        gt = dict(zip(scene.gt_ids[f], scene.gt_boxes[f]))
        assert 1 not in gt  # hidden behind person 0
        assert gt[0][3] == IMG_H - 1  # cut by the frame's bottom edge
        assert gt[2][3] < IMG_H - 1 and gt[2][1] > 0


def test_crowd_walkers_move_at_pedestrian_speeds():
    walkers = crowd_walkers(0, n=8, duration_s=20.0)
    speeds = [np.linalg.norm(np.diff(w[:, 1:], axis=0), axis=1).sum() / (w[-1, 0] - w[0, 0]) for w in walkers]
    assert len(walkers) >= 6 and 0.3 < np.median(speeds) < 2.0


def test_eth_layout_reader(tmp_path):
    p = tmp_path / "traj.txt"
    p.write_text("0 1 1.0 2.0\n10 1 1.5 2.0\n10 2 3.0 3.0\n20 2 3.0 3.5\n20 1 2.0 2.0\n")
    walkers = load_trajectories(p)
    assert len(walkers) == 2
    np.testing.assert_allclose(walkers[0][:, 0], [0.0, 0.4, 0.8])  # 10 frame ids = 0.4 s
    np.testing.assert_allclose(np.diff(walkers[0][:, 1]), [0.5, 0.5])  # shifted, not scaled
    with pytest.raises(HoeError, match="not found"):
        load_trajectories(tmp_path / "missing.txt")


def test_boxmot_peer_settings():
    base, s = boxmot_peers.settings_for("boxmot-bytetrack-tuned", 15.0)
    assert base == "bytetrack" and s["frame_rate"] == 15 and s["track_thresh"] == boxmot_peers.TUNED["bytetrack"][
        "track_thresh"]
    base, s = boxmot_peers.settings_for("boxmot-ocsort", 30.0)
    assert base == "ocsort" and "frame_rate" not in s and s == boxmot_peers.DEFAULTS["ocsort"]
    with pytest.raises(HoeError, match="unknown boxmot peer"):
        boxmot_peers.settings_for("boxmot-deepocsort", 10.0)


# the moving camera (bench.worlds.crowd.moving_camera_path, the movingF sets)


def _yawed(yaw_deg, position=(0.0, 0.0, 1.2), pitch_deg=0.0):
    return CameraGeometry(CAMERA.intrinsics, CameraMount(position, 0.0, math.radians(pitch_deg), math.radians(yaw_deg)))


def test_a_yawed_camera_projects_by_the_pinhole_formula():
    # yaw 90 degrees: the camera looks along +y, so body (x, y, z) = (p_y, -p_x, p_z - 1.2) = (5, -1, -1);
    # xn = -d_y / d_x = 0.2, yn = -d_z / d_x = 0.2: pixel (700 0.2 + 480, 700 0.2 + 270)
    uv, depth = world_to_pixel([[1.0, 5.0, 0.2]], _yawed(90.0))
    np.testing.assert_allclose(uv, [[620.0, 410.0]], atol=1e-9)
    assert depth[0] == pytest.approx(5.0)
    # yaw 30 degrees at (2, 1): 10 m along the heading, 1 m to its left, 0.5 m below the lens: body (10, 1, -0.5),
    # xn = -0.1, yn = 0.05: pixel (480 - 70, 270 + 35)
    c, s = math.cos(math.radians(30.0)), math.sin(math.radians(30.0))
    p = [2.0 + 10 * c - s, 1.0 + 10 * s + c, 0.7]
    np.testing.assert_allclose(world_to_pixel([p], _yawed(30.0, (2.0, 1.0, 1.2)))[0], [[410.0, 305.0]], atol=1e-9)


def test_crowd_scene_sees_each_frame_through_its_cameras_pose():
    # a person standing 6 m along a heading of 20 degrees: straight ahead for a camera yawed 20 degrees (their
    # box centred on u = cx = 480), far to the right of the fixed camera (u = 480 - 700 tan 20 deg ~ 225)
    h = math.radians(20.0)
    person = _walker(0.0, 1.0, 6 * math.cos(h), 6 * math.cos(h), 6 * math.sin(h), 6 * math.sin(h))
    yawed = _yawed(20.0, pitch_deg=8.0)
    moving = crowd_scene(0, walkers=[person], duration_s=1.0, camera_path=lambda n, fps, seed: [yawed] * n)
    fixed = crowd_scene(0, walkers=[person], duration_s=1.0)
    for f in range(len(moving.gt_boxes)):
        b = moving.gt_boxes[f][0]
        assert (b[0] + b[2]) / 2 == pytest.approx(480.0, abs=1e-6)
        b = fixed.gt_boxes[f][0]
        assert (b[0] + b[2]) / 2 == pytest.approx(480 - 700 * math.tan(h), abs=15.0)


def test_moving_camera_path_turns_drives_and_bounces_as_stated():
    fps = 10.0
    path = moving_camera_path(600, fps, 3)
    m = [c.mount for c in path]
    yaw = np.array([0.0] + [c.yaw for c in m])  # from CAMERA's pose, one step a frame
    pos = np.array([CAMERA.mount.position] + [c.position for c in m])
    pitch = np.degrees([c.pitch for c in m])
    assert np.abs(yaw).max() <= math.radians(25.0) + 1e-12 and np.ptp(yaw) > math.radians(20.0)
    step = np.diff(pos[:, :2], axis=0)
    np.testing.assert_allclose(np.linalg.norm(step, axis=1), 0.4 / fps)  # 0.4 m/s
    np.testing.assert_allclose(np.arctan2(step[:, 1], step[:, 0]), yaw[1:], atol=1e-9)  # along the yaw
    assert np.abs(np.diff(yaw)).max() < math.radians(25.0) * 4 / fps  # a turn rate of 4 std at most
    assert (pos[:, 2] == 1.2).all() and 6.9 < pitch.min() < 7.05 and 8.95 < pitch.max() < 9.1
    spectrum = np.abs(np.fft.rfft(pitch - pitch.mean()))
    assert np.fft.rfftfreq(len(pitch), 1 / fps)[spectrum.argmax()] == pytest.approx(1.8, abs=1 / 60)


def test_the_fixed_camera_scene_is_the_one_before_the_moving_camera_came():
    # crowd_scene(1) at 10 fps as generated before crowd_scene took a camera path (values pasted from then)
    s = crowd_scene(1, fps=10.0)
    assert len(s.detections) == 300 and list(s.gt_ids[120]) == [2, 10, 11, 19, 21]
    np.testing.assert_allclose(s.gt_boxes[120], [
        [553.3179, 138.0929, 579.9493, 225.3311], [218.8887, 129.5068, 258.0608, 241.0939],
        [360.962, 130.3737, 394.7586, 239.6278], [458.3288, 106.3021, 507.1709, 274.648],
        [401.5869, 134.7077, 435.1969, 246.9411]], atol=1e-3)
    assert sum(len(d) for d in s.detections) == 1816
    assert float(sum(d.boxes.sum() for d in s.detections)) == pytest.approx(2486237.25, rel=1e-6)
