"""runtime/robot/walking.py: the walking direction as a MEBOW heading, against hand-computed cases and against the
synthetic renderer's own label function (export.synthetic.figure.apparent_yaw, a second formulation of "the
heading seen along the viewing ray")."""
from __future__ import annotations

import math

import numpy as np
import pytest

from export.synthetic.figure import apparent_yaw
from runtime.robot.walking import WalkingDirections

DT = 0.1


def walk(wd, start, velocity, frames, tid=1, first=0):
    """Feed a straight walk (robot frame, metres, m/s); returns the cue of every frame (None where none)."""
    out = []
    for k in range(frames):
        p = np.array(start) + np.array(velocity) * DT * k
        ray = math.atan2(p[1], p[0])
        out.append(wd.observe(first + k, [tid], p[None, :], [ray]).get(tid))
    return out


@pytest.mark.parametrize("velocity, expected", [
    ((1.2, 0.0), 0.0),     # straight away from the camera: the back is seen
    ((0.0, 1.2), 90.0),    # to the robot's left: faces image-left
    ((-1.2, 0.0), 180.0),  # toward the camera
    ((0.0, -1.2), 270.0),  # to the robot's right: faces image-right
])
def test_heading_of_a_walk_straight_ahead(velocity, expected):
    cues = walk(WalkingDirections(DT), (4.0, 0.0), velocity, 8)
    last = cues[-1]
    assert last is not None
    # the ray turns a little as the person moves sideways: at frame 7 the person is 0.84 m off the axis at 4 m
    ray = math.degrees(math.atan2(velocity[1] * DT * 7, 4.0 + velocity[0] * DT * 7))
    assert abs((last.heading_deg - (expected - ray) + 180.0) % 360.0 - 180.0) < 1e-6
    assert last.speed_mps == pytest.approx(1.2, abs=1e-9)


def test_heading_off_axis_matches_the_renderers_label():
    # a person at (3, 3) in the robot frame (45 deg to the left) walking along robot +x: the renderer's label
    # for that facing and position, in its camera coordinates (x right = -y robot, z forward = x robot)
    wd = WalkingDirections(DT)
    for k in range(6):
        p = np.array([3.0 + 1.0 * DT * (k - 5), 3.0])
        cue = wd.observe(k, [7], p[None, :], [math.atan2(p[1], p[0])]).get(7)
    ref = apparent_yaw(np.array([0.0, 0.0, 1.0]), np.array([-3.0, 0.0, 3.0]))
    assert ref == pytest.approx(315.0, abs=1e-9)  # hand: the ray is at +45 deg, the walk at 0: 0 - 45
    assert cue.heading_deg == pytest.approx(ref, abs=1e-6)


def test_a_stop_ends_the_cue_on_the_first_still_frame():
    wd = WalkingDirections(DT)  # short window: 2 frames at 10 FPS
    cues = walk(wd, (3.0, 0.0), (1.0, 0.0), 10)
    assert cues[-1] is not None
    still = np.array([[3.0 + 1.0 * DT * 9, 0.0]])
    assert wd.observe(10, [1], still, [0.0]) == {}  # the last two positions are the same: no motion now
    # a slow walk (0.5 m/s, under the 0.7 m/s threshold) never gives one
    assert all(c is None for c in walk(WalkingDirections(DT), (3.0, 0.0), (0.5, 0.0), 12, tid=2))


def test_box_jitter_of_a_standing_person_is_not_a_walk():
    # feet jitter of 0.15 m (a few pixels at 5 m): over a 6-frame window the slope's standard error is
    # 0.15 / sqrt(sum (t - t_m)^2 = 0.175) = 0.36 m/s per axis; the 3-sigma test refuses what the 0.7 m/s
    # threshold alone lets through
    rng = np.random.default_rng(0)
    pos = np.array([5.0, 0.5]) + rng.normal(0.0, 0.15, (200, 2))
    strict, loose = WalkingDirections(DT), WalkingDirections(DT, min_z=0.0)
    n_strict = sum(bool(strict.observe(k, [1], pos[k:k + 1], [0.1])) for k in range(200))
    n_loose = sum(bool(loose.observe(k, [1], pos[k:k + 1], [0.1])) for k in range(200))
    assert n_loose > 10
    assert n_strict <= 2


def test_needs_half_a_window_of_seen_feet_and_this_frames_own():
    wd = WalkingDirections(DT)  # window 6 frames: needs 3 positions in the last 6, the newest this frame's
    nan = np.array([[np.nan, np.nan]])

    def at(k):
        return np.array([[3.0 + 0.12 * k, 0.0]])  # 1.2 m/s along x

    for k in range(6):
        assert wd.observe(k, [1], at(k) if k in (3, 5) else nan, [0.0]) == {}  # at most two positions
    cue = wd.observe(6, [1], at(6), [0.0])[1]  # frames 3, 5, 6
    assert cue.speed_mps == pytest.approx(1.2, abs=1e-9) and cue.heading_deg == pytest.approx(0.0, abs=1e-9)
    assert wd.observe(7, [1], nan, [0.0]) == {}  # no feet this frame: no cue, however good the history
    # frames 5, 6 and 9 are in the window, but the last 0.2 s (frames 8, 9) holds one position: no speed now
    assert wd.observe(9, [1], at(9), [0.0]) == {}


def test_drop_forgets_a_track():
    wd = WalkingDirections(DT)
    walk(wd, (3.0, 0.0), (1.2, 0.0), 5, tid=4)
    assert len(wd) == 1
    wd.drop([4])
    assert len(wd) == 0


def test_bad_settings_are_refused():
    with pytest.raises(ValueError):
        WalkingDirections(0.0)
    with pytest.raises(ValueError):
        WalkingDirections(DT, min_speed_mps=0.0)
