"""bench.real_check: the sign conventions by hand, the references on generated data where the truth is known (a
walker projected through a camera model, the synthetic demo clip against its renderer's labels), the figures by
hand, and the command's bad inputs (one line each)."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bench.real_check import pose as pose_ref
from bench.real_check.__main__ import main
from bench.real_check.pose import pose_crop, torso_heading
from bench.real_check.report import Figures, band_of, sector_of, wrapped
from bench.real_check.walking import TrackPoint, WalkSettings, ground_heading, image_heading, walking_references
from export.synthetic import apparent_yaw, facing_vector, render_video
from runtime.errors import guarded_main
from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount
from tests.conftest import SMALL_VIDEO_FRAMES, small_video_box, write_small_video_boxes


def test_image_motion_signs_by_hand():
    # MEBOW: a person walking image-left faces image-left (90); right 270; up the image (away) shows the back (0)
    assert image_heading(-3.0, 0.0) == pytest.approx(90.0)
    assert image_heading(3.0, 0.0) == pytest.approx(270.0)
    assert image_heading(0.0, -3.0) == pytest.approx(0.0)
    assert image_heading(0.0, 3.0) == pytest.approx(180.0)
    assert image_heading(-1.0, 1.0) == pytest.approx(135.0)  # left and towards the camera


def test_ground_motion_signs_by_hand():
    # robot frame x forward, y left: a person straight ahead walking to the robot's left moves image-left: 90
    assert ground_heading(0.0, 1.0, 0.0) == pytest.approx(90.0)
    assert ground_heading(-1.0, 0.0, 0.0) == pytest.approx(180.0)  # towards the camera
    assert ground_heading(1.0, 0.0, 0.0) == pytest.approx(0.0)  # away
    # a person 30 deg to the left walking away along the ray: their back is seen (0)
    r = math.radians(30.0)
    assert ground_heading(math.cos(r), math.sin(r), r) % 360.0 == pytest.approx(0.0, abs=1e-9)
    # odometry frame turned 90 deg from the robot's: odometry +y is the robot's forward, so away again
    assert ground_heading(0.0, 1.0, 0.0, math.pi / 2) % 360.0 == pytest.approx(0.0, abs=1e-9)


def _landmarks(t_deg: float) -> np.ndarray:
    """33 world landmarks of an upright torso facing MEBOW t (facing (-sin t, 0, cos t) in camera coordinates);
    the person's left is up x forward (up = -y): for a person facing the camera, their left is image-right."""
    f = facing_vector(t_deg)
    up = np.array([0.0, -1.0, 0.0])
    left = np.cross(up, f)
    w = np.full((33, 4), 0.9)
    w[:, :3] = 0.0
    w[11, :3], w[12, :3] = 0.5 * up + 0.2 * left, 0.5 * up - 0.2 * left
    w[23, :3], w[24, :3] = 0.1 * left, -0.1 * left
    return w


def test_torso_heading_by_hand_and_round_the_circle():
    w = np.zeros((33, 4))  # facing the camera: left shoulder and hip at image-right (+x), shoulders above (-y)
    w[11, :3], w[12, :3], w[23, :3], w[24, :3] = (0.2, -0.5, 0.0), (-0.2, -0.5, 0.0), (0.1, 0, 0), (-0.1, 0, 0)
    assert torso_heading(w) == pytest.approx(180.0)
    w[11, 2], w[12, 2], w[23, 2], w[24, 2] = -0.3, 0.3, -0.3, 0.3  # turned: left side nearer the camera
    assert 90.0 < torso_heading(w) < 180.0
    for t in range(0, 360, 30):
        assert abs(wrapped(torso_heading(_landmarks(t)), t)) < 1e-6
    missing = _landmarks(90.0)
    missing[23] = np.nan
    assert math.isnan(torso_heading(missing))


def test_pose_crop_pads_scales_and_fills_beyond_the_frame():
    img = np.zeros((100, 200, 3), np.uint8)
    img[:, :, 2] = 255  # red in BGR
    crop = pose_crop(img, (0.0, 20.0, 40.0, 100.0))  # 40 x 80 box, 15 % each side: 52 x 104, at the frame edges
    assert crop.shape == (256, round(52 * 256 / 104), 3)
    assert crop[128, -5].tolist() == [255, 0, 0]  # inside the frame, now RGB
    assert crop[128, 2].tolist() == [0, 0, 0] and crop[-2, 128 // 2].tolist() == [0, 0, 0]  # beyond: black


def _walker_tracks(geo: CameraGeometry, start, velocity, n: int, fps: float, jitter_px: float, seed: int = 0):
    """A 1.7 m person on the ground at start + velocity t (robot frame, metres), seen through ``geo``: the foot
    pixel with noise, the box height from the head's projection; returned as TrackPoints of ground positions."""
    rng = np.random.default_rng(seed)
    k = geo.intrinsics
    points, truth = {}, {}
    for i in range(n):
        x, y = np.asarray(start) + np.asarray(velocity) * i / fps
        cam = np.array(geo.mount.position)
        uv = []
        for z in (0.0, 1.7):  # robot frame -> camera optical frame (level camera: x_opt = -y, y_opt = -(z - h))
            xo, yo, zo = -(y - cam[1]), -(z - cam[2]), x - cam[0]
            uv.append((k.cx + k.fx * xo / zo, k.cy + k.fy * yo / zo))
        foot = np.array(uv[0]) + rng.normal(0.0, jitter_px, 2)
        box_h = uv[0][1] - uv[1][1]
        g = geo.ground_points(foot[None])[0]
        ray = float(geo.ray_yaw(np.array([[foot[0], foot[1] - box_h / 2]]))[0])
        points[i] = TrackPoint((float(g[0]), float(g[1])), box_h, ray)
        # the label: the facing along the velocity, relative to the line of sight (export.synthetic's own formula)
        v = np.array([-velocity[1], 0.0, velocity[0]])  # robot (x fwd, y left) -> camera (x right, z forward)
        if np.linalg.norm(v) > 0:
            truth[i] = apparent_yaw(v / np.linalg.norm(v), np.array([-y, 0.0, x]))
    return points, truth


GEO = CameraGeometry(CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0), CameraMount.from_height_pitch(1.2, 0.0))


@pytest.mark.parametrize("velocity", [(0.0, 1.2), (0.0, -1.2), (-1.0, 0.6), (1.1, -0.5)])
def test_ground_reference_matches_a_projected_walker(velocity):
    points, truth = _walker_tracks(GEO, (5.0, -1.0 if velocity[1] > 0 else 1.0), velocity, 30, 10.0, 0.7)
    refs = walking_references({7: points}, 10.0, True, WalkSettings())
    assert len(refs) >= 15
    err = np.abs([wrapped(refs[(f, 7)], truth[f]) for f, _ in refs])
    assert err.mean() < 5.0 and err.max() < 12.0


def test_standing_and_turning_people_have_no_reference():
    still, _ = _walker_tracks(GEO, (4.0, 0.0), (0.0, 0.0), 30, 10.0, 0.7)
    assert walking_references({1: still}, 10.0, True, WalkSettings()) == {}
    # a tight circle (1.2 m/s on a 0.5 m radius: 137 deg a second, 110 deg over the 0.8 s window) is not steady
    circle = {i: TrackPoint((4.0 + 0.5 * math.cos(2.4 * i / 10), 0.5 * math.sin(2.4 * i / 10)), 100.0)
              for i in range(30)}
    assert walking_references({1: circle}, 10.0, True, WalkSettings()) == {}
    assert walking_references({1: circle}, 10.0, True, WalkSettings(max_turn_deg=180.0))  # the check is what stops it


def test_box_height_jump_has_no_reference():
    pts = {i: TrackPoint((100.0 + 10 * i, 300.0), 100.0 if i < 15 else 40.0) for i in range(30)}  # cut at 15
    refs = walking_references({1: pts}, 10.0, False, WalkSettings())
    frames = {f for f, _ in refs}
    assert frames == set(range(4, 11)) | set(range(19, 26))  # no window of +-4 frames that spans frame 15
    assert all(v == pytest.approx(270.0) for v in refs.values())  # moving right


def test_synthetic_clip_walking_reference_against_the_renderer_labels(tmp_path):
    render_video(tmp_path, seed=0)
    gt = json.loads((tmp_path / "gt.json").read_text())
    # the renderer's camera (export/synthetic/video.py): 480 x 360, focal 380, centre (240, 180), 0.6 m high, level
    geo = CameraGeometry(CameraIntrinsics(480, 360, 380.0, 380.0, 240.0, 180.0), CameraMount.from_height_pitch(0.6))
    points, by_frame = {}, {}
    for g in gt["frames"]:
        by_frame[g["frame"]] = g
        if g["box"] is None:
            continue
        x1, y1, x2, y2 = g["box"]
        ground = geo.ground_points(np.array([[0.5 * (x1 + x2), y2]]))[0]
        if np.isfinite(ground).all():
            ray = float(geo.ray_yaw(np.array([[0.5 * (x1 + x2), 0.5 * (y1 + y2)]]))[0])
            points[g["frame"]] = TrackPoint((float(ground[0]), float(ground[1])), y2 - y1, ray)
    refs = walking_references({1: points}, gt["fps"], True, WalkSettings())
    phases = [by_frame[f]["phase"] for f, _ in refs]
    assert len(refs) >= 30 and set(phases) <= {"walk", "approach", "leave"}  # no turn, no spin in place
    err = np.abs([wrapped(refs[k], by_frame[k[0]]["deg"]) for k in refs])
    # the labels are where the figure faces: it crabs 10-14 deg off its path in "approach" and "leave"
    assert err.mean() < 10.0


def test_figures_by_hand():
    f = Figures.of([10.0, -30.0, 170.0, 50.0])
    assert (f.n, f.mae, f.median, f.within_22, f.within_45, f.flips) == (4, 65.0, 40.0, 0.25, 0.5, 0.25)
    assert sector_of([0, 44.9, 45, 134.9, 135, 224.9, 225, 314.9, 315, 359]).tolist() == [0, 0, 1, 1, 2, 2, 3, 3, 0, 0]
    assert band_of([10, 60, 89, 90, 500], ground=False).tolist() == [0, 1, 1, 2, 3]
    assert band_of([1.0, 3.0, 12.0], ground=True).tolist() == [0, 1, 3]


def test_command_on_a_walker_moving_right(tmp_path, small_video, hoe_model_tiny, capsys):
    boxes = write_small_video_boxes(tmp_path / "b.jsonl", SMALL_VIDEO_FRAMES)
    rows = tmp_path / "rows.jsonl"
    rc = guarded_main(main, ["--video", str(small_video), "--boxes", str(boxes), "--model", str(hoe_model_tiny),
                             "--pose", "off", "--json", str(rows), "--plot", str(tmp_path / "p.png")])
    out = capsys.readouterr()
    assert rc == 0, out.err
    assert out.err.count("no camera geometry") == 1
    walk = [r["walking_deg"] for r in map(json.loads, rows.read_text().splitlines()) if r["walking_deg"] is not None]
    assert len(walk) >= 8 and all(w == 270.0 for w in walk)  # the rectangle moves right, 8 px a frame
    assert "| raw vs walking | all |" in out.out and (tmp_path / "p.png").stat().st_size > 1000
    assert small_video_box(1)[3] - small_video_box(1)[1] == 140.0  # 8 / 140 = 0.057 heights a frame >= 0.02


def test_command_no_walker_says_the_thresholds(tmp_path, small_video, hoe_model_tiny, capsys):
    boxes = tmp_path / "still.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": [[20, 60, 60, 200, 0.95]]}) + "\n" for i in range(20)))
    rc = guarded_main(main, ["--video", str(small_video), "--boxes", str(boxes), "--model", str(hoe_model_tiny),
                             "--pose", "off"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and err[-1].startswith("error: no reference") and "box heights/s" in err[-1]
    assert "turn <= 30 deg" in err[-1]


def test_command_refuses_a_model_that_is_not_part_hoe(tmp_path, small_video, yolox_stub_model, capsys):
    boxes = write_small_video_boxes(tmp_path / "b.jsonl", SMALL_VIDEO_FRAMES)
    rc = guarded_main(main, ["--video", str(small_video), "--boxes", str(boxes), "--model", str(yolox_stub_model),
                             "--pose", "off"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len([e for e in err if e.startswith("error:")]) == 1
    assert "not a Part-HOE orientation model" in err[-1]


def test_pose_on_without_its_environment_is_one_line(tmp_path, small_video, hoe_model_tiny, capsys, monkeypatch):
    monkeypatch.setattr(pose_ref, "PYTHON", str(tmp_path / "none" / "python"))
    boxes = write_small_video_boxes(tmp_path / "b.jsonl", SMALL_VIDEO_FRAMES)
    rc = guarded_main(main, ["--video", str(small_video), "--boxes", str(boxes), "--model", str(hoe_model_tiny),
                             "--pose", "on"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and "setup_pose_env.sh" in err[-1]


@pytest.mark.skipif(not pose_ref.available(), reason="no mediapipe environment (bench/real_check/setup_pose_env.sh)")
def test_blazepose_reference_against_rendered_labels():
    from export.synthetic import render_sample

    rng = np.random.default_rng(0)
    ref, labels = pose_ref.PoseReference(), {}
    for i in range(48):
        r = render_sample(rng, view="full", deg=7.5 * i, style="varied")
        x, y, w, h = r.bbox_xywh
        labels[i] = r.deg
        ref.add(i, pose_crop(r.image, (x, y, x + w, y + h)))
    got = {i: d for i, d in ref.finish().items() if np.isfinite(d)}
    err = np.abs([wrapped(d, labels[i]) for i, d in got.items()])
    # measured: 22 of 48 rendered figures found, median error 12.7 deg (the stick figure is far from its training set)
    assert len(got) >= 12 and np.median(err) < 25.0
    side = {i: d for i, d in got.items() if 60 <= labels[i] <= 120 or 240 <= labels[i] <= 300}
    assert side and all(abs(wrapped(d, labels[i])) < 90 for i, d in side.items())  # left is left, right is right


def _box(geo: CameraGeometry, x: float, y: float) -> list[float]:
    """The box of a 1.7 m x 0.5 m person standing at (x, y) in the robot frame, seen by a level camera."""
    k, h = geo.intrinsics, geo.mount.position[2]
    u, v_foot, v_head = k.cx - k.fx * y / x, k.cy + k.fy * h / x, k.cy - k.fy * (1.7 - h) / x
    half = 0.25 * k.fx / x
    return [u - half, v_head, u + half, v_foot]


@pytest.mark.parametrize("walking", [False, True])
def test_odometry_keeps_a_turning_robot_from_making_walkers(tmp_path, hoe_model_tiny, walking):
    from bench.real_check.collect import collect
    from runtime.detect.boxes import ExternalBoxes
    from runtime.pipeline import Pipeline, PipelineConfig
    from runtime.robot.frame import RobotFrame
    from runtime.types import Frame, PlanarPose

    fps, n = 10.0, 24
    yaws = [-0.36 + 0.3 * i / fps for i in range(n)]  # turning left in place at 0.3 rad/s
    world = [(4.0, (-0.6 + 1.0 * i / fps) if walking else 0.0) for i in range(n)]  # odometry frame, metres
    lines, frames = [], []
    for i, (yaw, (wx, wy)) in enumerate(zip(yaws, world)):
        c, s = math.cos(yaw), math.sin(yaw)
        rx, ry = c * wx + s * wy, -s * wx + c * wy  # the person in the robot frame
        lines.append(json.dumps({"frame": i, "boxes": [[*_box(GEO, rx, ry), 0.95]]}))
        frames.append(Frame(image=np.zeros((480, 640, 3), np.uint8), index=i, time_s=i / fps,
                            odom=PlanarPose(0.0, 0.0, yaw)))
    (tmp_path / "b.jsonl").write_text("\n".join(lines) + "\n")

    def run(with_odom: bool):
        pipe = Pipeline(hoe_model_tiny, ExternalBoxes(tmp_path / "b.jsonl"), config=PipelineConfig(fps=fps),
                        robot=RobotFrame(GEO), warn_untrained=False)
        src = frames if with_odom else [Frame(f.image, f.index, f.time_s) for f in frames]
        got = collect(src, pipe, None)
        assert got.odometry == with_odom
        return walking_references(got.tracks, fps, True, WalkSettings())

    with_odom, without = run(True), run(False)
    if not walking:  # in the robot's frame the still person sweeps right at about 1.2 m/s: a false walker
        assert with_odom == {} and without and all(abs(wrapped(d, 270.0)) < 20.0 for d in without.values())
    else:  # walking left (+y) at 1 m/s across the view (heading 90), the robot turning with them
        assert len(with_odom) >= 8 and all(abs(wrapped(d, 90.0)) < 20.0 for d in with_odom.values()), with_odom
        assert without == {}  # seen from the turning robot they barely move (1.0 - 1.2 m/s across)


@pytest.mark.parametrize("stop", ["interrupt", "broken"])
def test_a_pass_that_stops_mid_way_keeps_its_finished_frames(tmp_path, hoe_model_tiny, stop):
    from bench.real_check.collect import collect
    from runtime.detect.boxes import ExternalBoxes
    from runtime.io.sources import StreamBrokenError
    from runtime.pipeline import Pipeline, PipelineConfig
    from runtime.types import Frame
    from tests.conftest import small_video_frame

    def frames():
        for i in range(12):
            yield Frame(small_video_frame(i), i, i / 10.0)
        if stop == "interrupt":
            raise KeyboardInterrupt
        raise StreamBrokenError("the stream broke at frame 12", frame_index=12)

    boxes = write_small_video_boxes(tmp_path / "b.jsonl", SMALL_VIDEO_FRAMES)
    pipe = Pipeline(hoe_model_tiny, ExternalBoxes(boxes), config=PipelineConfig(fps=10.0), warn_untrained=False)
    got = collect(frames(), pipe, None)
    assert got.frames == 12 and len(got.raw) >= 10
    assert got.stopped == ("interrupted" if stop == "interrupt" else "the stream broke at frame 12")
