"""The ``hoe`` node's parameters: one per ``hoe-infer`` option that applies to a live camera, same defaults.

A parameter is declared with its type (``rclpy``'s ``ParameterDescriptor``, no dynamic typing), so a value of
another type (``-p threads:=two``) is refused by rclpy; ``read_parameters`` turns that into one line naming
the parameter. Values are checked where ``hoe-infer`` checks them, never here a second time:
``PipelineConfig.__post_init__`` (runtime/pipeline.py) for the pipeline's settings and
``build_robot_stage`` (runtime/robot/options.py) for the camera geometry and the follow target; their messages
name the CLI flag (``--camera-pose``), which ``param_message`` rewrites to the parameter's name (``camera_pose``).

ROS parameters have no "unset": where ``hoe-infer`` leaves an option out, the parameter's "not given" value is
the one that cannot be a valid setting (``threads`` 0, ``max_crops`` 0, ``camera_height`` 0.0,
``camera_pose`` [], ``follow`` "", ``follow_id`` 0, ``kalman_gate_chi2`` 0.0, ``camera_info_file`` "").
Every parameter but ``robot_frame_id`` is read-only: the models, the tracker and the filters are built once at
start, so a change at run time would silently not apply; rclpy refuses setting a read-only parameter with
"parameter 'X' cannot be set because it is read-only", and the descriptor's text says why.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

from runtime.engine import DEVICES
from runtime.errors import HoeError
from runtime.heading import DEFAULT_TEMPORAL
from runtime.hoe import DEFAULT_HOE_SCHEDULE
from runtime.robot import RobotOptions, build_robot_stage
from runtime.track import RECOVERY_ON

# name: (default, description). The type is the default's (bool, int, float, str, list of float).
PARAMETERS: dict[str, tuple[object, str]] = {
    "model": ("", "Part-HOE ONNX model file (python -m export.to_onnx); required"),
    "detector": ("", "YOLOX ONNX person detector file; give it, boxes_file or boxes_topic"),
    "boxes_topic": ("", "person boxes from a robot's own detector: a vision_msgs/Detection2DArray topic whose header "
                        "stamps equal the images' (needs hoe-ros2 --build-interfaces)"),
    "boxes_wait_s": (0.2, "boxes_topic: how long the worker waits for an image's boxes before it has no persons"),
    "boxes_file": ("", "person boxes from outside: JSON lines {\"frame\": i, \"boxes\": [...]} (i = the image's "
                       "position on the topic, from 0)"),
    "device": ("cpu", f"inference device: {' / '.join(DEVICES)}"),
    "threads": (0, "threads per inference engine (0 = one per core)"),
    "score_thr": (0.5, "detection score that starts a track"),
    "min_confidence": (0.0, "estimates below this confidence are never used by the gate"),
    "detect_every": (1, "run the detector on every k-th processed frame, propagate tracks in between"),
    "max_crops": (0, "HOE budget: at most N persons estimated per frame, round-robin (0 = all)"),
    "fps": (15.0, "the camera's frame rate: the heading filters' time step is 1 / fps"),
    "gate_window": (5, "the confidence gate keeps the best of the last N estimates"),
    "temporal": (DEFAULT_TEMPORAL, "heading filter: grid, kalman, delayed or paper (hoe-infer --temporal)"),
    "hoe_schedule": (DEFAULT_HOE_SCHEDULE, "which persons get HOE on a frame: all, every:K, rr:N, uncertain:N, "
                                           "follow:N (hoe-infer --hoe-schedule)"),
    "target_fps": (0.0, "frame budget: detector rate and HOE crops chosen to keep this frame rate (0 = off; "
                        "hoe-infer --target-fps)"),
    "track_recovery": (False, "the tracker's recovery stage, 1 s, gate 0.4 heights: for background-subtraction boxes "
                              "and sparse scenes with pillars (hoe-infer --track-recovery)"),
    "kalman_meas_std_deg": (10.0, "heading measurement noise at confidence 1, degrees"),
    "kalman_accel_std_deg": (200.0, "how fast a person may turn: white angular acceleration, deg/s^2"),
    "kalman_gate_chi2": (0.0, "damp single-frame front/back flips at this chi-square (e.g. 3.84; 0 = off)"),
    "image_transport": ("raw", "raw: subscribe to image (sensor_msgs/Image); compressed: image/compressed"),
    "queue_depth": (1, "frames kept while the worker is busy (1 = only the newest); older ones are dropped"),
    "camera_info_file": ("", "camera_info YAML instead of the camera_info topic"),
    "camera_height": (0.0, "camera height above the ground, metres (0 = not given)"),
    "camera_pitch_deg": (0.0, "camera pitch, degrees, down positive"),
    "camera_yaw_deg": (0.0, "camera yaw on the robot, degrees, counter-clockwise"),
    "camera_pose": ([], "X Y Z ROLL PITCH YAW of the camera on the robot base (metres, degrees; [] = not given)"),
    "use_depth": (False, "positions from the aligned depth image (topic depth, 16UC1 mm or 32FC1 m)"),
    "walk_cue": (False, "each person's walking direction on the ground as a heading cue (grid filter; needs the "
                        "mounting; a camera that does not move, or use_odom; hoe-infer --walk-cue)"),
    "use_odom": (False, "subscribe to odom (nav_msgs/Odometry): takes the robot's own motion out of the walking cue "
                        "(hoe-infer --odom-topic)"),
    "depth_noise": (0.01, "the depth sensor's 1-sigma is K * depth^2 (1/m)"),
    "follow": ("", "behind (eq. 7) or front (eq. 8): publish follow_target; empty = no target"),
    "follow_distance": (1.0, "distance of the target pose from the person, metres"),
    "follow_id": (0, "follow this track id (0 = the nearest person, kept while its track lives)"),
    "robot_frame_id": ("base_link", "frame_id of people, follow_target and markers"),
}
DYNAMIC = {"robot_frame_id"}  # may change at run time; every other parameter is read-only
READ_ONLY_WHY = "read-only: it is applied once at start (restart the node to change it)"
TRANSPORTS = ("raw", "compressed")


@dataclass
class NodeSettings:
    """What the node needs, built from the parameters (``read_parameters``)."""

    model: str
    people: object  # a detector file or an ExternalBoxes
    device: str
    config: object  # PipelineConfig
    robot: RobotOptions  # the camera geometry, follow target, depth and walking cue settings
    image_transport: str
    queue_depth: int
    use_depth: bool
    camera_info_file: str
    robot_frame_id: str
    values: dict  # every parameter's value, for the start-up line and diagnostics

    @property
    def mount_given(self) -> bool:
        return self.robot.mount_given


def param_message(text: str) -> str:
    """A hoe-infer message with its ``--flag-name`` spelled as the parameter ``flag_name``."""
    flags = {"--camera-info": "camera_info_file", "--boxes": "boxes_file", "--depth-topic": "use_depth",
             "--odom-topic": "use_odom"}
    return re.sub(r"--[a-z][a-z-]*", lambda m: flags.get(m.group(0), m.group(0)[2:].replace("-", "_")), text)


def declare(node) -> None:
    """Declare every parameter on an rclpy node (types from the defaults); HoeError naming a wrong one."""
    from rcl_interfaces.msg import ParameterDescriptor, ParameterType
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    kinds = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
             float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
             list: ParameterType.PARAMETER_DOUBLE_ARRAY}
    for name, (default, text) in PARAMETERS.items():
        ro = name not in DYNAMIC
        desc = ParameterDescriptor(name=name, type=kinds[type(default)], read_only=ro,
                                   description=text + (f" ({READ_ONLY_WHY})" if ro else ""))
        try:
            if isinstance(default, list):  # an empty default has no element type: declare by type
                node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY, desc)
            else:
                node.declare_parameter(name, default, desc)
        except (InvalidParameterTypeException, InvalidParameterValueException, TypeError) as e:
            want = type(default).__name__ if not isinstance(default, list) else "list of doubles"
            raise HoeError(f"parameter {name}: wrong type ({str(e).splitlines()[0][:160]}); it takes a {want}, "
                           f"e.g. -p {name}:={_example(default)}") from None


def _example(default) -> str:
    if isinstance(default, bool):
        return "true"
    if isinstance(default, list):
        return "[0.0,0.0,1.2,0.0,10.0,0.0]"
    if isinstance(default, str):
        return default or "NAME"
    return repr(default)


class StaticParameters:
    """A node's parameters as a plain mapping, for building the node's pipeline without rclpy
    (``read_parameters(StaticParameters({"model": ...}))``: bench/ros2_latency.py's baseline, tests)."""

    def __init__(self, values: dict):
        unknown = set(values) - set(PARAMETERS)
        if unknown:
            raise HoeError(f"unknown parameters: {', '.join(sorted(unknown))}")
        self.values = values



def _value(node, name: str):
    if isinstance(node, StaticParameters):
        v = node.values.get(name, PARAMETERS[name][0])
    else:
        from rclpy.exceptions import ParameterUninitializedException

        try:
            v = node.get_parameter(name).value
        except ParameterUninitializedException:  # declared by type only (camera_pose) and not given
            v = None
    default = PARAMETERS[name][0]
    if isinstance(default, list):
        return [] if v is None else [float(x) for x in v]
    return v


def read_parameters(node) -> NodeSettings:
    """The parameters' values as the node's settings; HoeError (one line naming the parameter) when wrong."""
    from runtime.pipeline import PipelineConfig

    v = {name: _value(node, name) for name in PARAMETERS}
    if not v["model"]:
        raise HoeError("parameter model is required: -p model:=PATH.onnx (a Part-HOE ONNX file)")
    if sum(bool(v[k]) for k in ("detector", "boxes_file", "boxes_topic")) != 1:
        raise HoeError("give exactly one person source: parameter detector (a YOLOX ONNX file), boxes_file or "
                       "boxes_topic")
    if v["device"] not in DEVICES:
        raise HoeError(f"parameter device must be one of {', '.join(DEVICES)}, got {v['device']!r}")
    if v["image_transport"] not in TRANSPORTS:
        raise HoeError(f"parameter image_transport must be raw or compressed, got {v['image_transport']!r}")
    if v["queue_depth"] < 1:
        raise HoeError(f"parameter queue_depth must be >= 1, got {v['queue_depth']}")
    if v["gate_window"] < 1:
        raise HoeError(f"parameter gate_window must be >= 1, got {v['gate_window']}")
    for name in ("fps", "score_thr", "min_confidence", "kalman_meas_std_deg", "kalman_accel_std_deg",
                 "kalman_gate_chi2", "depth_noise", "follow_distance", "camera_height"):
        if not math.isfinite(v[name]):
            raise HoeError(f"parameter {name} must be a finite number, got {v[name]}")
    try:
        config = PipelineConfig(detect_every=v["detect_every"], max_crops=v["max_crops"] or None,
                                min_confidence=v["min_confidence"], score_thr=v["score_thr"],
                                low_score_thr=min(0.1, v["score_thr"]), fps=v["fps"], threads=v["threads"] or None,
                                gate_window=v["gate_window"], kalman_meas_std_deg=v["kalman_meas_std_deg"],
                                kalman_accel_std_deg=v["kalman_accel_std_deg"],
                                kalman_gate_chi2=v["kalman_gate_chi2"] or None, temporal=v["temporal"],
                                hoe_schedule=v["hoe_schedule"], target_fps=v["target_fps"] or None,
                                walk_cue=v["walk_cue"], **(RECOVERY_ON if v["track_recovery"] else {}))
    except HoeError as e:
        text = param_message(str(e)).replace("HOE schedule", "hoe_schedule")
        raise HoeError(f"parameter refused: {text}") from None
    if v["threads"] < 0 or v["max_crops"] < 0:
        raise HoeError("parameters threads and max_crops take 0 (all / one per core) or a positive number")
    people = v["detector"] or None
    if v["boxes_topic"]:
        from runtime.ros.node_io import TopicBoxes

        if not (math.isfinite(v["boxes_wait_s"]) and v["boxes_wait_s"] >= 0):
            raise HoeError(f"parameter boxes_wait_s must be >= 0 seconds, got {v['boxes_wait_s']}")
        people = TopicBoxes(wait_s=v["boxes_wait_s"])
    if v["boxes_file"]:
        from runtime.detect import ExternalBoxes

        try:
            people = ExternalBoxes(v["boxes_file"])
        except HoeError as e:
            raise HoeError(f"parameter boxes_file: {e}") from None
    robot = RobotOptions(
        camera_height=v["camera_height"] or None, camera_pitch_deg=v["camera_pitch_deg"],
        camera_yaw_deg=v["camera_yaw_deg"], camera_pose=tuple(v["camera_pose"]) or None, follow=v["follow"] or None,
        follow_distance=v["follow_distance"], follow_id=v["follow_id"] or None,
        depth_noise=v["depth_noise"] if v["use_depth"] else None, walk_cue=v["walk_cue"])
    if v["use_odom"] and not v["walk_cue"]:
        raise HoeError("parameter use_odom is read for the walking cue: add -p walk_cue:=true")
    if robot.camera_height is not None and robot.camera_height < 0:
        raise HoeError(f"parameter camera_height must be above the ground (> 0 m), got {robot.camera_height}")
    return NodeSettings(model=v["model"], people=people, device=v["device"], config=config, robot=robot,
                        image_transport=v["image_transport"], queue_depth=v["queue_depth"],
                        use_depth=v["use_depth"], camera_info_file=v["camera_info_file"],
                        robot_frame_id=v["robot_frame_id"], values=v)


def robot_stage(settings: NodeSettings, intrinsics):
    """The robot-frame stage for these intrinsics (``build_robot_stage``'s rules), or None without a mount;
    HoeError with the parameter's name."""
    options = settings.robot
    if not settings.mount_given:
        if options.follow or options.follow_id is not None or options.depth_noise is not None or options.walk_cue:
            raise HoeError("parameters follow, follow_id, use_depth and walk_cue need the camera's mounting: give "
                           "camera_height (and camera_pitch_deg, camera_yaw_deg) or camera_pose")
        return None
    try:
        return build_robot_stage(options, intrinsics)
    except HoeError as e:
        raise HoeError(f"parameter refused: {param_message(str(e))}") from None


def check_robot_parameters(settings: NodeSettings) -> None:
    """The geometry parameters' checks at start, before any camera_info (with a stand-in calibration)."""
    from runtime.robot import CameraIntrinsics

    robot_stage(settings, CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0))
