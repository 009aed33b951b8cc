"""Each person's walking direction on the ground: a cue for the heading filter (``PipelineConfig.walk_cue``,
``hoe-infer --walk-cue``; why and what it gives: docs/robot_frame.md, section "The walking cue").

People walking at a normal pace face the way they go; the model's typical failure, a front/back flip that
lasts a second or two, is then the one error the walk direction rules out. This module measures that
direction; the grid filter (runtime/heading/grid_filter.py, its walking cue) multiplies it in.

Per track, the ground positions p_i = (x_i, y_i) of its observed boxes (the robot frame of
runtime/robot/camera.py, ``RobotFrame.walk_positions``: from aligned depth where the robot stage reads it,
else the feet; a box the tracker only predicted gives none, nor do feet cut by the image's bottom edge or at
or above the horizon), at frame times t_i = ordinal_i * dt, over the last ``window_s`` seconds:

1. velocity: the least-squares slope v = sum (t_i - t_m) p_i / sum (t_i - t_m)^2 (t_m the mean time), per
   axis, and its standard error se^2 = (sum |p_i - p_fit(t_i)|^2 / (2 (n - 2))) * 2 / sum (t_i - t_m)^2
   (the residual variance per axis, both axes pooled, times the slope's variance factor);
2. the cue exists when this frame gave a position, the window holds at least half its frames (and at
   least 3), |v| >= ``min_speed_mps``, |v| >= ``min_z`` * se (a velocity the box jitter cannot explain), and
   the slope over the last ``short_s`` seconds (at least 2 positions) is also >= ``min_speed_mps``: a person
   who stops loses the cue within ``short_s`` instead of half the window;
3. direction psi = atan2(v_y, v_x) in the robot frame; as a MEBOW angle (the model's, measured from the
   viewing ray through the box centre, docs/robot_frame.md), heading = degrees(psi - ray_yaw) mod 360, the
   inverse of the robot-frame stage's yaw = ray_yaw + radians(heading).

The positions must be in a frame that does not move. Without odometry they are the robot frame's, so the
velocity is the person's motion relative to the camera: right for a camera that does not move, wrong on a
moving robot (turning in place makes a standing person sweep sideways). With the robot's odometry pose
(x_o, y_o, yaw_o) on each frame (``Frame.odom``) the pipeline hands in p_odom = R(yaw_o) p + (x_o, y_o) and
``frame_yaw`` = yaw_o, and the direction comes back into this frame's robot frame as psi - yaw_o before step 3.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class WalkCue:
    """One person's walking direction on this frame: the heading (MEBOW degrees, [0, 360)) they would have if
    they face the way they walk, and the ground speed it was measured at."""

    heading_deg: float
    speed_mps: float


class WalkingDirections:
    """Per-track walking directions (see the module docstring). ``observe`` once per frame; ``drop`` the
    tracker's removed ids."""

    def __init__(self, dt: float, window_s: float = 0.6, short_s: float = 0.2, min_speed_mps: float = 0.7,
                 min_z: float = 3.0):
        if not (dt > 0 and window_s > 0 and short_s > 0 and min_speed_mps > 0 and min_z >= 0):
            raise ValueError(f"need dt, window_s, short_s, min_speed_mps > 0 and min_z >= 0; got {dt}, {window_s}, "
                             f"{short_s}, {min_speed_mps}, {min_z}")
        self.dt = float(dt)
        self.window = max(3, int(round(window_s / dt)))  # frames
        self.short = max(2, int(round(short_s / dt)))
        self.min_speed, self.min_z = float(min_speed_mps), float(min_z)
        self._hist: dict[int, deque] = {}

    def observe(self, ordinal: int, ids, positions, ray_yaw, frame_yaw: float = 0.0) -> dict[int, WalkCue]:
        """This frame's tracks: ``ids``, their ground positions (N, 2) in a frame that does not move, NaN where
        there is none, the yaw of the ray through each box centre (N,) in the robot frame, and the robot frame's
        yaw in the positions' frame (radians; 0 when the positions are the robot frame's own). Returns the cue
        of every track that has one."""
        pos = np.asarray(positions, np.float64).reshape(-1, 2)
        out: dict[int, WalkCue] = {}
        for k, tid in enumerate(ids):
            hist = self._hist.setdefault(int(tid), deque())
            if np.isfinite(pos[k]).all():
                hist.append((int(ordinal), float(pos[k, 0]), float(pos[k, 1])))
            while hist and hist[0][0] <= ordinal - self.window:
                hist.popleft()
            cue = self._cue(hist, ordinal, float(ray_yaw[k]) + float(frame_yaw))
            if cue is not None:
                out[int(tid)] = cue
        return out

    def __len__(self) -> int:
        """Tracks with a position history (bounded by the tracker's alive tracks when ``drop`` is called)."""
        return len(self._hist)

    def clear(self) -> None:
        """Forget every history (the positions' frame changed)."""
        self._hist.clear()

    def drop(self, ids) -> None:
        for tid in ids:
            self._hist.pop(int(tid), None)

    def _cue(self, hist, ordinal: int, ray_yaw: float) -> WalkCue | None:
        n = len(hist)
        if n < max(3, (self.window + 1) // 2) or hist[-1][0] != ordinal:
            return None
        vx, vy, se = _slope(hist, self.dt)
        speed = math.hypot(vx, vy)
        if speed < self.min_speed or speed < self.min_z * se:
            return None
        recent = [h for h in hist if h[0] > ordinal - self.short]
        if len(recent) < 2 or math.hypot(*_slope(recent, self.dt)[:2]) < self.min_speed:
            return None
        heading = math.degrees(math.atan2(vy, vx) - ray_yaw) % 360.0
        return WalkCue(0.0 if heading >= 360.0 else heading, speed)


def _slope(points, dt: float) -> tuple[float, float, float]:
    """Least-squares slope (v_x, v_y) of the points' (ordinal, x, y) against t = ordinal * dt, and its standard
    error (module docstring, step 1; 0 for two points). Plain floats: a window holds at most a few tens of
    points, where numpy's per-call cost would be most of the time."""
    n = len(points)
    tm = sum(p[0] for p in points) * dt / n
    xm = sum(p[1] for p in points) / n
    ym = sum(p[2] for p in points) / n
    stt = sxt = syt = 0.0
    for o, x, y in points:
        tc = o * dt - tm
        stt += tc * tc
        sxt += tc * (x - xm)
        syt += tc * (y - ym)
    vx, vy = sxt / stt, syt / stt
    if n <= 2:
        return vx, vy, 0.0
    sse = 0.0
    for o, x, y in points:
        tc = o * dt - tm
        sse += (x - xm - vx * tc) ** 2 + (y - ym - vy * tc) ** 2
    var_axis = sse / (2 * (n - 2))
    return vx, vy, math.sqrt(2.0 * var_axis / stt)
