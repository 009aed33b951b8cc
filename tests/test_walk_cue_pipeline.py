"""The walking cue through the whole ``Pipeline`` (``PipelineConfig(walk_cue=True)`` with the robot stage): a
person walking across a level camera, 4 m ahead, to the robot's left at 1.2 m/s; a scripted HOE session answers
the true heading, then for 10 frames (1 s) a front/back flip, then the truth again.

By hand: walking along robot +y, the person faces +y; seen along the ray at bearing b = atan2(y, 4), the MEBOW
heading is 90 - b degrees (runtime/robot/walking.py, step 3). The flip answers 80 % of its distribution at the
opposite bin and keeps 20 % at the true one (what the model's flips look like: a second mode, not certainty), at
confidence 0.9: the grid's likelihood ratio for the flip is 1 / (0.01 + 0.99 * 0.25^2.25) = 18.5 a frame; the walk
cue at 1.2 m/s (kappa 4) weighs the flipped heading by 0.02 + 0.98 e^-8 = 0.0203 against 1, 49 to 1 against it.
So with the cue the heading stays; without it the filter follows the flip within the second."""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.hoe.estimator import HoeEstimator
from runtime.pipeline import Pipeline, PipelineConfig
from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount
from runtime.robot.frame import RobotFrame
from runtime.types import Detections, Frame

from tiny_models import AnsweringSession

W, H, F, CAM_H = 320, 240, 200.0, 1.0
X_AHEAD, Y0, SPEED, FPS = 4.0, -1.5, 1.2, 10.0
FLIP = range(15, 25)


def y_at(k):
    return Y0 + SPEED * k / FPS


def true_heading(k):
    return (90.0 - math.degrees(math.atan2(y_at(k), X_AHEAD))) % 360.0


class Walker:
    """The person's box on frame k: feet on the ground at (4, y_k), 1.7 m tall, 0.5 m wide."""

    def __call__(self, frame):
        u = W / 2 - F * y_at(frame.index) / X_AHEAD
        v_feet = H / 2 + F * CAM_H / X_AHEAD
        v_top = H / 2 - F * (1.7 - CAM_H) / X_AHEAD
        half = 0.5 * F * 0.5 / X_AHEAD
        return Detections(np.array([[u - half, v_top, u + half, v_feet]], np.float32), np.array([0.9], np.float32))

    def warmup(self, frame_hw, runs=2):
        pass


class FlipSession(AnsweringSession):
    """Answers, per call (one person, one call a frame from the track's first report), the true heading as a
    one-hot, or on the flip frames 0.8 at the opposite bin and 0.2 at the true one; confidence 0.9."""

    def __init__(self, inner, frames):
        super().__init__(inner)
        self.frames = frames

    def answer(self, n):
        k = self.frames[0]
        true_bin = int(round(true_heading(k) / 5.0)) % 72
        probs = np.zeros((n, 72), np.float32)
        if k in FLIP:
            probs[:, (true_bin + 36) % 72], probs[:, true_bin] = 0.8, 0.2
        else:
            probs[:, true_bin] = 1.0
        return probs, np.full(n, 0.9)


def robot():
    return RobotFrame(CameraGeometry(CameraIntrinsics(W, H, F, F, W / 2, H / 2),
                                     CameraMount.from_height_pitch(CAM_H)))


def run(model, walk_cue):
    from runtime.engine.session import make_session

    current = [0]
    est = HoeEstimator(model, session=FlipSession(make_session(model), current), warn_untrained=False)
    pipe = Pipeline(est, Walker(), robot=robot(), config=PipelineConfig(fps=FPS, walk_cue=walk_cue,
                                                                        shared_pool=False))
    img = np.full((H, W, 3), 90, np.uint8)
    errors = {}
    for k in range(30):
        current[0] = k
        r = pipe.process(Frame(image=img, index=k, time_s=k / FPS))
        if r.persons and r.persons[0].smoothed_deg is not None:
            errors[k] = abs((r.persons[0].smoothed_deg - true_heading(k) + 180.0) % 360.0 - 180.0)
    return errors


def test_walk_cue_holds_a_one_second_flip_that_the_plain_grid_follows(hoe_model_tiny):
    plain, cued = run(hoe_model_tiny, False), run(hoe_model_tiny, True)
    assert max(plain[k] for k in FLIP) > 150.0  # the plain grid filter takes the flip
    assert max(cued[k] for k in FLIP) < 10.0  # the cue holds the walker's heading (bins are 5 deg wide)
    assert max(cued[k] for k in range(5, 15)) < 5.0  # and does not disturb the true heading before


def test_walk_cue_needs_the_robot_stage_and_the_grid(hoe_model_tiny):
    with pytest.raises(HoeError, match="geometry"):
        Pipeline(hoe_model_tiny, Walker(), warn_untrained=False,
                 config=PipelineConfig(walk_cue=True, shared_pool=False))
    with pytest.raises(HoeError, match="grid"):
        PipelineConfig(walk_cue=True, temporal="paper")


# ------------------------------------------------------------------ odometry: a robot that turns

OMEGA = 0.5  # rad/s, the robot turning in place (counter-clockwise)


class SeenFromTurningRobot:
    """Boxes of a person at a fixed world point (or walking), seen from a robot at the origin turning at OMEGA:
    in the robot frame p_r = R(-yaw) p_world, yaw = OMEGA t."""

    def __init__(self, world_at):
        self.world_at = world_at

    def __call__(self, frame):
        yaw = OMEGA * frame.index / FPS
        wx, wy = self.world_at(frame.index)
        x = math.cos(yaw) * wx + math.sin(yaw) * wy
        y = -math.sin(yaw) * wx + math.cos(yaw) * wy
        u = W / 2 - F * y / x
        half = 0.5 * F * 0.5 / x
        box = [u - half, H / 2 - F * (1.7 - CAM_H) / x, u + half, H / 2 + F * CAM_H / x]
        return Detections(np.array([box], np.float32), np.array([0.9], np.float32))

    def warmup(self, frame_hw, runs=2):
        pass


def record_cues(pipe) -> list:
    """The list that receives track 1's walking cue (or None) on every frame the pipeline processes."""
    seen, observe = [], pipe.walking.observe

    def spy(*a, **kw):
        out = observe(*a, **kw)
        seen.append(out.get(1))
        return out

    pipe.walking.observe = spy
    return seen


def cues_seen(model, world_at, with_odom):
    from runtime.types import PlanarPose

    pipe = Pipeline(model, SeenFromTurningRobot(world_at), robot=robot(), warn_untrained=False,
                    config=PipelineConfig(fps=FPS, walk_cue=True, shared_pool=False))
    seen = record_cues(pipe)
    img = np.full((H, W, 3), 90, np.uint8)
    for k in range(20):
        odom = PlanarPose(0.0, 0.0, OMEGA * k / FPS) if with_odom else None
        pipe.process(Frame(image=img, index=k, time_s=k / FPS, odom=odom))
    return seen


def test_odometry_keeps_a_turning_robot_from_inventing_a_walk(hoe_model_tiny):
    # a person standing 3 m ahead: turning at 0.5 rad/s the robot sees them sweep sideways at 1.5 m/s
    still = lambda k: (3.0, 0.0)  # noqa: E731
    assert sum(c is not None for c in cues_seen(hoe_model_tiny, still, False)) > 5
    assert all(c is None for c in cues_seen(hoe_model_tiny, still, True))


def test_odometry_gives_a_walkers_true_heading_from_a_turning_robot(hoe_model_tiny):
    # a person walking along world +y at 1.2 m/s, 4 m ahead of the start: faces world yaw 90 deg. In the robot
    # frame at yaw r their yaw is 90 - r, their bearing b = atan2(y_r, x_r): MEBOW heading = 90 - r - b
    walker = lambda k: (4.0, -1.0 + SPEED * k / FPS)  # noqa: E731
    seen = cues_seen(hoe_model_tiny, walker, True)
    k = 19
    r = OMEGA * k / FPS
    wx, wy = walker(k)
    b = math.atan2(-math.sin(r) * wx + math.cos(r) * wy, math.cos(r) * wx + math.sin(r) * wy)
    want = (90.0 - math.degrees(r) - math.degrees(b)) % 360.0
    assert seen[k] is not None and abs((seen[k].heading_deg - want + 180.0) % 360.0 - 180.0) < 1.0
    assert seen[k].speed_mps == pytest.approx(SPEED, abs=0.05)


def test_odometry_that_starts_mid_stream_does_not_mix_frames(hoe_model_tiny):
    # a walker at 1.2 m/s; frames 0-9 without odometry (robot-frame positions), from frame 10 the robot's pose
    # in its odometry frame is 100 m away: the histories start again there instead of seeing a 100 m jump
    from runtime.types import PlanarPose

    pipe = Pipeline(hoe_model_tiny, Walker(), robot=robot(), warn_untrained=False,
                    config=PipelineConfig(fps=FPS, walk_cue=True, shared_pool=False))
    seen = record_cues(pipe)
    img = np.full((H, W, 3), 90, np.uint8)
    for k in range(20):
        odom = PlanarPose(100.0, 0.0, 0.0) if k >= 10 else None
        pipe.process(Frame(image=img, index=k, time_s=k / FPS, odom=odom))
    assert seen[9] is not None and seen[9].speed_mps == pytest.approx(SPEED, abs=0.05)
    assert seen[10] is None and seen[11] is None  # fewer than 3 positions in the new frame yet
    assert all(c is not None and c.speed_mps == pytest.approx(SPEED, abs=0.05) for c in seen[12:])


# ------------------------------------------------------------------ depth: the paper's camera never sees the feet

def test_walk_cue_from_depth_where_the_feet_are_never_seen(hoe_model_tiny):
    # the paper's mounting (0.17 m up, tilted 30 deg up: no ground in view); a person 3 m ahead walking to the
    # robot's left at 1.2 m/s, seen by a ray-cast depth camera with noise and holes (tests/depth_scene.py).
    # Facing +y: the MEBOW heading is 90 deg minus the bearing (walking.py, step 3)
    from depth_scene import CX, CY, FX, FY, Person, damage, person_box, render
    from depth_scene import H as DH
    from depth_scene import W as DW

    from runtime.robot.depth import DepthConfig, DepthImage

    cam, pitch = (0.0, 0.0, 0.17), -30.0
    rng = np.random.default_rng(1)
    frames, boxes = [], []
    for k in range(12):
        y = -0.7 + SPEED * k / FPS
        depth, label = render([Person(3.0, y)], cam, pitch)
        d = damage(depth, rng)
        frames.append(DepthImage(np.where(d > 0, d, np.nan).astype(np.float32)))
        boxes.append(person_box(label, 0))

    class Boxes:
        def __call__(self, frame):
            return Detections(np.array([boxes[frame.index]], np.float32), np.array([0.9], np.float32))

        def warmup(self, frame_hw, runs=2):
            pass

    geo = CameraGeometry(CameraIntrinsics(DW, DH, FX, FY, CX, CY), CameraMount(cam, 0.0, math.radians(pitch), 0.0))
    got = {}
    for use_depth in (False, True):
        pipe = Pipeline(hoe_model_tiny, Boxes(), warn_untrained=False,
                        robot=RobotFrame(geo, depth=DepthConfig() if use_depth else None),
                        config=PipelineConfig(fps=FPS, walk_cue=True, shared_pool=False))
        seen = record_cues(pipe)
        img = np.zeros((DH, DW, 3), np.uint8)
        for k in range(12):
            r = pipe.process(Frame(image=img, index=k, time_s=k / FPS, depth=frames[k]))
        got[use_depth] = (seen, r)
    assert all(c is None for c in got[False][0])  # no feet in view: no cue from the ground
    seen, last = got[True]
    assert last.persons[0].robot.position_source == "depth"
    assert all(c is not None for c in seen[4:])  # from the track's 3rd reported frame on
    for k in range(4, 12):  # the depth noise (1-sigma 9 cm at 3 m) and the holes leave a few per cent and degrees
        b = math.atan2(-0.7 + SPEED * k / FPS, 3.0)
        assert seen[k].speed_mps == pytest.approx(SPEED, rel=0.1)
        assert abs((seen[k].heading_deg - (90.0 - math.degrees(b)) + 180.0) % 360.0 - 180.0) < 3.0
