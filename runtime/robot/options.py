"""The robot-frame stage from a user's settings: camera mounting, follow target, depth and the walking cue.

Both commands build it here: ``hoe-infer`` from its flags (runtime/cli.py), the ``hoe`` node from its parameters
(runtime/ros/node_params.py). The messages name the ``hoe-infer`` flag (``--camera-pose``); the node rewrites them
to its parameter names (``node_params.param_message``).

    RobotOptions (what the user asked for) + CameraIntrinsics (from a YAML file, a bag or the camera_info topic)
      -> build_robot_stage -> RobotFrame, or None when no geometry was asked for
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from runtime.errors import HoeError, UsageError

if TYPE_CHECKING:  # the stage's modules need OpenCV: loaded when a stage is built, not with the options
    from runtime.robot.camera import CameraIntrinsics, CameraMount
    from runtime.robot.frame import RobotFrame


@dataclass(frozen=True)
class RobotOptions:
    """The robot-frame settings as the user gave them (None: not given). Checked by ``build_robot_stage``."""

    camera_height: float | None = None  # metres above the ground (--camera-height)
    camera_pitch_deg: float = 0.0  # down positive (--camera-pitch-deg)
    camera_yaw_deg: float = 0.0  # counter-clockwise on the robot (--camera-yaw-deg)
    camera_pose: tuple[float, ...] | None = None  # X Y Z ROLL PITCH YAW, metres and degrees (--camera-pose)
    follow: str | None = None  # "behind" (eq. 7), "front" (eq. 8) or None (--follow)
    follow_distance: float = 1.0  # metres from the person (--follow-distance)
    follow_id: int | None = None  # the track to follow; None: the nearest (--follow-id)
    depth_noise: float | None = None  # the depth sensor's 1-sigma K * depth^2; None: no depth stage (--depth-noise)
    walk_cue: bool = False  # the walking cue needs ground positions (--walk-cue)

    @property
    def mount_given(self) -> bool:
        return self.camera_height is not None or self.camera_pose is not None

    @property
    def needs_geometry(self) -> bool:
        """Whether any setting asks for the robot frame."""
        return (self.mount_given or self.follow is not None or self.follow_id is not None
                or self.depth_noise is not None or self.walk_cue)


def build_robot_stage(options: RobotOptions, intrinsics: CameraIntrinsics | None,
                      intrinsics_hint: str = "--camera-info FILE (a camera_info YAML)") -> RobotFrame | None:
    """The robot-frame stage, or None when no setting asks for one. ``intrinsics_hint`` says where intrinsics
    come from in the message when they are missing. HoeError (UsageError for malformed values) otherwise."""
    from runtime.robot.camera import CameraGeometry
    from runtime.robot.depth import DepthConfig
    from runtime.robot.frame import FollowConfig, RobotFrame

    depth = DepthConfig(noise_k=options.depth_noise) if options.depth_noise is not None else None
    if intrinsics is None:
        if options.needs_geometry:
            raise HoeError(f"the robot frame needs the camera's intrinsics: give {intrinsics_hint}")
        return None
    mount = _mount(options)
    follow = FollowConfig(mode=options.follow, distance_m=options.follow_distance, target_id=options.follow_id)
    if options.follow_id is not None and options.follow is None:
        raise UsageError("--follow-id needs --follow behind|front")
    return RobotFrame(CameraGeometry(intrinsics, mount), follow, depth)


def _mount(options: RobotOptions) -> CameraMount:
    """The camera's pose on the robot from either form of the mounting settings."""
    from runtime.robot.camera import CameraMount

    if options.camera_height is not None and options.camera_pose is not None:
        raise UsageError("give either --camera-height/--camera-pitch-deg/--camera-yaw-deg or --camera-pose, not both")
    if options.camera_pose is not None:
        if len(options.camera_pose) != 6:
            raise UsageError(f"--camera-pose takes 6 values (X Y Z ROLL PITCH YAW), got {len(options.camera_pose)}")
        x, y, z, roll, pitch, yaw = options.camera_pose
        if not z > 0:
            raise UsageError(f"--camera-pose: the camera height Z must be above the ground (> 0 m), got {z}")
        return CameraMount((x, y, z), *(math.radians(a) for a in (roll, pitch, yaw)))
    if options.camera_height is not None:
        return CameraMount.from_height_pitch(options.camera_height, options.camera_pitch_deg, options.camera_yaw_deg)
    raise HoeError("the robot frame needs the camera's mounting: give --camera-height M (and --camera-pitch-deg, "
                   "--camera-yaw-deg) or --camera-pose X Y Z ROLL PITCH YAW")
