"""The robot wing: image-space persons -> positions and headings in the robot's frame.

camera.py is the camera model (intrinsics, mount); depth.py reads a person's distance from an aligned depth
image; follow.py holds the follow pose (the paper's eqs. 7 and 8); frame.py puts it together per frame
(``RobotFrame``). Details: docs/robot_frame.md, docs/depth.md.

Exports to the other wings (the bag reader carries calibration and depth): ``CameraIntrinsics``,
``DepthImage``, and the depth stamp matching ``StampMatcher``, ``any_match``, ``check_scalable``; and the stage
from a user's settings (options.py: ``RobotOptions``, ``build_robot_stage``; the live node builds it too).
"""


# The exports load their module on first use (PEP 562), so importing one name does not import the whole
# wing: runtime.metrics reads the contract without OpenCV or onnxruntime.
from runtime import lazy_exports  # noqa: E402

__getattr__, __all__ = lazy_exports(__name__, {
    "CameraIntrinsics": "runtime.robot.camera",
    "DepthImage": "runtime.robot.depth",
    "RobotOptions": "runtime.robot.options",
    "StampMatcher": "runtime.robot.depth",
    "any_match": "runtime.robot.depth",
    "build_robot_stage": "runtime.robot.options",
    "check_scalable": "runtime.robot.depth",
})
