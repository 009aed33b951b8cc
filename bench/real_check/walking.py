"""The walking-direction reference: where each steady walker goes, as the MEBOW heading they would have if they
faced that way (docs/real_check.md).

Per track, the positions p of the frames where the tracker matched a detection (a predicted box gives none),
at frame times t = index / fps. With h = ``half_window_s`` * fps frames (at least 1), frame f has a reference
when frames f - h, f and f + h all have a position:

1. velocity v: the least-squares slope of p against t over the frames of [f - h, f + h] that have a position
   (centred: no lag in either direction; the slope uses every position, so foot-point jitter averages out);
2. speed: |v| in metres a second on the ground, or |v| / (box height at f) in box heights a second in the
   image; the frame counts when the speed is at least the ``min_speed_*`` of its kind;
3. straightness: the turn between the two halves, the angle between the slopes over [f - h, f] and [f, f + h],
   is at most ``max_turn_deg`` (a person turning, stopping or starting is no steady walker); and the box keeps its
   size: the largest of the three box heights is at most ``max_height_ratio`` times the smallest (a box cut
   by an occluder or merged with another person's moves its foot point without the person moving);
4. heading, MEBOW (0 = back to the camera, 90 = facing image-left, 180 = facing the camera):
   - **ground** (camera geometry known; positions in the robot frame, x forward, y left, or in the odometry
     frame with the robot's yaw ``yaw_o`` at f): psi = atan2(v_y, v_x) - yaw_o is the walking direction in the
     robot frame and heading = psi - ray_yaw, with ray_yaw the yaw of the viewing ray through the box centre
     (the inverse of the robot stage's yaw = ray_yaw + heading, docs/robot_frame.md);
   - **image** (no geometry; p = the box's foot point, bottom centre, u right, v down): heading =
     atan2(-v_u, -v_v). Moving left (v_u < 0) gives 90, up the image (away) 0, down (towards) 180.
     Perspective is ignored: on a camera that looks down, motion in depth is foreshortened in the image, which
     pulls diagonal walkers towards the side views.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.errors import HoeError


@dataclass(frozen=True)
class WalkSettings:
    """Who counts as a steady walker (thresholds and why: docs/real_check.md, section "Steady walkers")."""

    half_window_s: float = 0.4  # the slope spans 2 x this: 0.8 s is about one gait cycle (two steps)
    min_speed_mps: float = 0.5  # ground: a slow walk is 0.8-1 m/s, standing sway and foot jitter stay below
    min_speed_hps: float = 0.2  # image: box heights a second (0.02 a frame at 10 fps, about 0.35 m/s across)
    max_turn_deg: float = 30.0  # straightness: the two halves of the window turn by at most this
    # the box heights over the window, largest / smallest, at most this (walking at 1.4 m/s straight at the
    # camera from 3 m for 0.8 s grows the box 1.46x)
    max_height_ratio: float = 1.5

    def __post_init__(self) -> None:
        if not (self.half_window_s > 0 and self.min_speed_mps >= 0 and self.min_speed_hps >= 0
                and 0 <= self.max_turn_deg <= 180 and self.max_height_ratio >= 1):
            raise HoeError(f"walker thresholds out of range: half window {self.half_window_s} s (> 0), speeds "
                           f"{self.min_speed_mps} m/s and {self.min_speed_hps} heights/s (>= 0), turn "
                           f"{self.max_turn_deg} deg (0-180), height ratio {self.max_height_ratio} (>= 1)")

    def describe(self, ground: bool, fps: float) -> str:
        speed = (f"{self.min_speed_mps:g} m/s on the ground" if ground else
                 f"{self.min_speed_hps:g} box heights/s in the image ({self.min_speed_hps / fps:.3g} a frame)")
        return (f"speed >= {speed}, turn <= {self.max_turn_deg:g} deg and box heights within "
                f"{self.max_height_ratio:g}x over {2 * self.half_window_s:g} s windows ({self.half_frames(fps)} "
                "frames each side)")

    def half_frames(self, fps: float) -> int:
        return max(1, int(round(self.half_window_s * fps)))


@dataclass
class TrackPoint:
    """One observed frame of one track: its position (metres on the ground, or the foot pixel), the box height
    (px), the viewing ray's yaw (radians, ground only) and the robot's odometry yaw (radians, 0 without)."""

    position: tuple[float, float]
    box_h: float
    ray_yaw: float = 0.0
    frame_yaw: float = 0.0


def image_heading(du: float, dv: float) -> float:
    """MEBOW heading of image motion (du right, dv down), perspective ignored (module docstring, step 4)."""
    return math.degrees(math.atan2(-du, -dv)) % 360.0


def ground_heading(vx: float, vy: float, ray_yaw: float, frame_yaw: float = 0.0) -> float:
    """MEBOW heading of ground motion (vx, vy) in a fixed frame whose robot yaw is ``frame_yaw`` (radians), seen
    along a ray of yaw ``ray_yaw`` in the robot frame (module docstring, step 4)."""
    return math.degrees(math.atan2(vy, vx) - frame_yaw - ray_yaw) % 360.0


def walking_references(tracks: dict[int, dict[int, TrackPoint]], fps: float, ground: bool,
                       settings: WalkSettings) -> dict[tuple[int, int], float]:
    """{(frame, track id): reference heading} for every steady-walker frame of ``tracks`` ({id: {frame:
    TrackPoint}}), by the module docstring's steps."""
    h = settings.half_frames(fps)
    out: dict[tuple[int, int], float] = {}
    for tid, points in tracks.items():
        for f, here in points.items():
            if f - h not in points or f + h not in points:
                continue
            window = [(g, points[g]) for g in range(f - h, f + h + 1) if g in points]
            v = slope(window, fps)
            speed = float(np.hypot(*v))
            if speed == 0.0 or speed < (settings.min_speed_mps if ground else settings.min_speed_hps * here.box_h):
                continue
            first, second = slope([w for w in window if w[0] <= f], fps), slope([w for w in window if w[0] >= f], fps)
            if turn_deg(first, second) > settings.max_turn_deg:
                continue
            heights = [q.box_h for _, q in window]
            if max(heights) > settings.max_height_ratio * min(heights):
                continue
            out[(f, tid)] = (ground_heading(v[0], v[1], here.ray_yaw, here.frame_yaw) if ground
                             else image_heading(v[0], v[1]))
    return out


def slope(window, fps: float) -> np.ndarray:
    """Least-squares velocity (per second) of [(frame, TrackPoint)], at least two frames."""
    t = np.array([g for g, _ in window], np.float64) / fps
    p = np.array([q.position for _, q in window], np.float64)
    tc = t - t.mean()
    return (tc[:, None] * (p - p.mean(axis=0))).sum(axis=0) / (tc * tc).sum()


def turn_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle between two steps, degrees; 180 when either is zero (no direction to keep)."""
    na, nb = float(np.hypot(*a)), float(np.hypot(*b))
    if na == 0.0 or nb == 0.0:
        return 180.0
    c = float(np.dot(a, b)) / (na * nb)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
