"""The robot-frame stage: each person's ground position, bearing, heading and follow pose in the robot's frame,
and the person being followed.

Runs after the temporal filter, on the FrameResult (docs/robot_frame.md has the derivation). Per person:

1. position. With depth (``depth=DepthConfig(...)`` and a frame that has a matched ``DepthImage``): the
   robust depth of the visible body, back-projected through the box centre's bearing onto the ground
   (runtime/robot/depth.py, ``person_depth``); ``position_source`` ``"depth"``, ``position_std_m`` its 1-sigma.
   Depth is used whenever it gives an estimate; a person without one (a frame without a matched depth
   image, or no dense layer of readings in the box) is flagged ``no_depth`` and falls back to the feet.
   Feet: the bottom-centre pixel of the box, (u, v) = ((x1 + x2) / 2, y2). A box whose bottom touches the
   image's bottom edge has no visible feet (partial observation: the box bottom is the image edge), so it
   never gets a ground position (flag ``feet_not_visible``). Otherwise the feet pixel is undistorted, turned
   into a ray in the robot frame and intersected with the ground z = 0 (runtime/robot/camera.py); a ray at or
   above the horizon has no ground point (flag ``beyond_horizon``). ``position_source`` is then
   ``"ground"`` (``position_std_m`` null: the ground path has no noise model).
2. bearing: ``atan2(y, x)`` of the position when there is one, else the horizontal direction of the ray
   through the box centre.
3. yaw: the model sees the person along its viewing ray (the crop is centred on the box), and its MEBOW
   angle is measured from that ray, counter-clockwise from above. So yaw = ray_yaw(box centre) +
   radians(smoothed_deg), wrapped to (-pi, pi]; ray_yaw includes the camera's own yaw on the robot.
   ``yaw_std_rad`` = radians(the heading filter's 1-sigma).
4. follow pose (with a follow mode): the paper's eq. 7 (behind: (x - d cos yaw, y - d sin yaw, yaw)) or
   eq. 8 (front: (x + d cos yaw, y + d sin yaw, yaw + pi)), runtime/robot/follow.py.
5. heading quality, so the robot is never sent toward a pose built from a poor heading without being told:
   ``heading_stale`` when the confidence gate has no estimate in its window (the smoothed heading is a
   prediction only) and ``heading_low_confidence`` when the gate's pick is under ``min_confidence``.

The target (frame-level ``target_id``): with ``target_id`` given, that track only; otherwise the nearest
person with a position when following starts, kept while that track is alive in the tracker (also through
frames where it is not seen), then the nearest again.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.errors import HoeError
from runtime.hoe import EDGE_MARGIN_PX
from runtime.robot.camera import CameraGeometry
from runtime.robot.depth import DepthConfig, DepthImage, depth_intrinsics, person_depth
from runtime.robot.follow import follow_pose, hoe_to_robot_yaw
from runtime.types import FrameResult, PersonInRobot, PersonResult

FOLLOW_MODES = ("behind", "front")


@dataclass
class FollowConfig:
    """How to follow (see the module docstring)."""

    mode: str | None = None  # "behind" (eq. 7), "front" (eq. 8), or None: positions and headings only
    distance_m: float = 1.0  # the paper's d: the target pose's distance from the person
    target_id: int | None = None  # follow this track id only (None: the nearest, then kept)
    min_confidence: float = 0.5  # a gated heading under this confidence is flagged heading_low_confidence

    def __post_init__(self) -> None:
        if self.mode is not None and self.mode not in FOLLOW_MODES:
            raise HoeError(f"--follow must be behind or front, got {self.mode!r}")
        if not (math.isfinite(self.distance_m) and self.distance_m > 0):
            raise HoeError(f"--follow-distance must be a positive number of metres, got {self.distance_m}")
        if self.target_id is not None and self.target_id < 1:
            raise HoeError(f"--follow-id must be a track id (>= 1), got {self.target_id}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise HoeError(f"the follow confidence threshold must be in [0, 1], got {self.min_confidence}")


class RobotFrame:
    """The stage: ``apply(result, frame_hw, alive_ids)`` fills ``PersonResult.robot`` and the target."""

    def __init__(self, geometry: CameraGeometry, follow: FollowConfig | None = None,
                 depth: DepthConfig | None = None):
        self.geometry = geometry
        self.follow = follow or FollowConfig()
        self.depth = depth  # positions from aligned depth when the frames carry it (None: feet only)
        self._target: int | None = None
        self._sized: dict[tuple[int, int], CameraGeometry] = {}
        self._depth_memo: tuple = (None, {})  # (the depth image, {box: its person_depth}) of the current frame

    @property
    def following(self) -> bool:
        return self.follow.mode is not None

    def _geometry_for(self, frame_hw: tuple[int, int]) -> CameraGeometry:
        h, w = frame_hw
        g = self._sized.get((h, w))
        if g is None:
            g = self._sized[(h, w)] = self.geometry.for_image(w, h)
        return g

    def apply(self, result: FrameResult, frame_hw: tuple[int, int], alive_ids=(),
              depth: DepthImage | None = None) -> FrameResult:
        """``depth``: the frame's aligned depth image (``Frame.depth``), used with a ``DepthConfig``."""
        geo = self._geometry_for(frame_hw)
        result.robot_frame = True
        result.follow = self.following
        if not result.persons:
            result.target_id = self._choose_target(result, set(alive_ids))
            return result
        ground, centre_yaw, bottom_cut = self._feet(geo, [p.box for p in result.persons], frame_hw)
        depth_intr = None if depth is None or self.depth is None else depth_intrinsics(geo.intrinsics, depth)
        for i, p in enumerate(result.persons):
            r = PersonInRobot()
            if self.depth is not None:
                self._from_depth(p, r, depth, geo, frame_hw, depth_intr)
            if bottom_cut[i]:
                p.flags.append("feet_not_visible")
            elif not np.isfinite(ground[i]).all():
                p.flags.append("beyond_horizon")
            elif r.position_m is None:
                r.position_m = (float(ground[i, 0]), float(ground[i, 1]))
                r.position_source = "ground"
            r.bearing_rad = (math.atan2(r.position_m[1], r.position_m[0]) if r.position_m is not None
                             else float(centre_yaw[i]))
            if p.smoothed_deg is not None:
                r.yaw_rad = hoe_to_robot_yaw(p.smoothed_deg, float(centre_yaw[i]))
                if p.smoothed_std_deg is not None:
                    r.yaw_std_rad = math.radians(p.smoothed_std_deg)
            if self.following:
                if p.gated_deg is None:
                    p.flags.append("heading_stale")
                elif p.gated_confidence is not None and p.gated_confidence < self.follow.min_confidence:
                    p.flags.append("heading_low_confidence")
                if r.position_m is not None and r.yaw_rad is not None:
                    r.follow_pose = follow_pose(r.position_m[0], r.position_m[1], r.yaw_rad,
                                                self.follow.distance_m, self.follow.mode)
            p.robot = r
        result.target_id = self._choose_target(result, set(alive_ids))
        return result

    def walk_positions(self, boxes, frame_hw: tuple[int, int], depth: DepthImage | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Boxes (N, 4) -> each person's ground position as step 1 of the module docstring finds it (depth first,
        with a ``DepthConfig`` and this frame's depth image; else the feet), NaN rows where there is none, and
        the yaw of the ray through each box centre (N,), radians: what the walking cue (runtime/robot/walking.py)
        is measured from. The depth estimates are kept for this frame's ``apply``, which then does not repeat
        them."""
        geo = self._geometry_for(frame_hw)
        ground, centre_yaw, bottom_cut = self._feet(geo, boxes, frame_hw)
        ground[bottom_cut] = np.nan
        if self.depth is not None and depth is not None:
            intr = depth_intrinsics(geo.intrinsics, depth)
            for i, box in enumerate(np.array(boxes, np.float64).reshape(-1, 4)):
                est = self._depth_estimate(depth, geo, box, frame_hw, intr)
                if est is not None:
                    ground[i] = est.position_m
        return ground, centre_yaw

    def _depth_estimate(self, depth: DepthImage, geo: CameraGeometry, box, frame_hw, depth_intr):
        """person_depth for one box, computed once per depth image and box (walk_positions, then apply)."""
        if self._depth_memo[0] is not depth:
            self._depth_memo = (depth, {})
        key = tuple(float(v) for v in box)
        memo = self._depth_memo[1]
        if key not in memo:
            memo[key] = person_depth(depth, geo, key, frame_hw, self.depth, depth_intr)
        return memo[key]

    @staticmethod
    def _feet(geo: CameraGeometry, boxes, frame_hw: tuple[int, int]):
        boxes = np.array(boxes, np.float64).reshape(-1, 4)
        feet = np.stack([0.5 * (boxes[:, 0] + boxes[:, 2]), boxes[:, 3]], axis=1)
        centre = np.stack([0.5 * (boxes[:, 0] + boxes[:, 2]), 0.5 * (boxes[:, 1] + boxes[:, 3])], axis=1)
        bottom_cut = boxes[:, 3] >= frame_hw[0] - 1 - EDGE_MARGIN_PX
        return geo.ground_points(feet), geo.ray_yaw(centre), bottom_cut

    def _from_depth(self, p: PersonResult, r: PersonInRobot, depth: DepthImage | None, geo: CameraGeometry,
                    frame_hw: tuple[int, int], depth_intr) -> None:
        est = None if depth is None else self._depth_estimate(depth, geo, p.box, frame_hw, depth_intr)
        if est is None:
            p.flags.append("no_depth")
            return
        r.position_m, r.position_source, r.position_std_m = est.position_m, "depth", est.std_m

    def _choose_target(self, result: FrameResult, alive: set[int]) -> int | None:
        if not self.following:
            return None
        if self.follow.target_id is not None:
            return self.follow.target_id if self.follow.target_id in alive or any(
                p.id == self.follow.target_id for p in result.persons) else None
        if self._target is not None and (self._target in alive or any(p.id == self._target for p in result.persons)):
            return self._target
        placed = [p for p in result.persons if p.robot is not None and p.robot.position_m is not None]
        if not placed:
            self._target = None
            return None
        nearest = min(placed, key=lambda p: (math.hypot(*p.robot.position_m), p.id))
        self._target = nearest.id
        return self._target
