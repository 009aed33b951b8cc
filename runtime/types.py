"""Data types shared by every stage of the runtime, so each stage speaks the same words.

Conventions used throughout:
- images are OpenCV BGR uint8 arrays of shape (H, W, 3);
- boxes are float32 pixel coordinates ``x1, y1, x2, y2`` in the frame;
- angles are degrees in [0, 360), MEBOW convention: 0 = the person faces away from the camera,
  90 = faces image-left, 180 = faces the camera, 270 = faces image-right (counter-clockwise seen
  from above).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class IoInfo:
    """One input or output of a model file: dynamic dimensions are strings (as onnxruntime shows them)."""

    name: str
    shape: list
    type: str  # "tensor(float)", "tensor(float16)", ...


@dataclass(frozen=True)
class Frame:
    """One decoded frame of a source."""

    image: np.ndarray  # (H, W, 3) BGR uint8
    index: int  # 0-based position in the source
    time_s: float  # timestamp in seconds from the start of the source
    stamp_ns: int | None = None  # the source's own timestamp (a ROS header stamp), nanoseconds since the epoch
    frame_id: str = ""  # the source's coordinate frame name (a ROS header frame_id), kept for the outputs
    # the aligned depth image matched to this frame (RGB-D bags), if any: a runtime.robot.DepthImage (typed Any
    # here so that the hall never imports a wing)
    depth: Any = None
    # the robot base's pose in its odometry frame at this frame's stamp (bags with --odom-topic), if any: what
    # takes the robot's own motion out of the walking cue (runtime/robot/walking.py)
    odom: PlanarPose | None = None


@dataclass(frozen=True)
class PlanarPose:
    """A pose on the ground plane: x, y (metres) and yaw (radians, counter-clockwise), REP-103."""

    x: float
    y: float
    yaw: float


@dataclass
class Detections:
    """Person boxes of one frame, highest score first."""

    boxes: np.ndarray  # (N, 4) float32 x1, y1, x2, y2
    scores: np.ndarray  # (N,) float32

    def __post_init__(self) -> None:
        self.boxes = np.asarray(self.boxes, dtype=np.float32).reshape(-1, 4)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        if len(self.boxes) != len(self.scores):
            raise ValueError(f"{len(self.boxes)} boxes but {len(self.scores)} scores")

    def __len__(self) -> int:
        return len(self.boxes)

    @classmethod
    def empty(cls) -> Detections:
        return cls(np.zeros((0, 4), np.float32), np.zeros((0,), np.float32))

    @classmethod
    def from_array(cls, dets: np.ndarray) -> Detections:
        """From an (N, 5) array ``x1, y1, x2, y2, score`` (the detector's output)."""
        dets = np.asarray(dets, dtype=np.float32).reshape(-1, 5)
        return cls(dets[:, :4], dets[:, 4])

    def to_array(self) -> np.ndarray:
        """(N, 5) float32 ``x1, y1, x2, y2, score``."""
        return np.concatenate([self.boxes, self.scores[:, None]], axis=1)

    def __getitem__(self, index) -> Detections:
        """A subset by mask, index array or slice (as supervision's Detections)."""
        return Detections(self.boxes[index], self.scores[index])


@dataclass
class Track:
    """A person followed across frames. ``id`` is never reused within a stream."""

    id: int
    box: np.ndarray  # (4,) float32 x1, y1, x2, y2: the matched detection, or the prediction when coasting
    score: float  # detector score of the last matched detection
    age: int = 1  # frames since birth
    hits: int = 1  # frames with a matched detection
    misses: int = 0  # consecutive frames without a matched detection (0 = matched this frame)


@dataclass(frozen=True)
class Estimate:
    """The HOE model's answer for one crop."""

    deg: float  # official value: 5 * argmax (bin lower edge as in the official code)
    deg_continuous: float  # circular mean of the probabilities around the peak, in [0, 360)
    confidence: float  # the model's confidence in (0, 1)
    # the model's orientation distribution (bins,) as it gave it, for the temporal filters; None when unknown
    probs: np.ndarray | None = field(default=None, compare=False, repr=False)


@dataclass
class PersonInRobot:
    """One person in the robot's frame (REP-103: x forward, y left, z up, radians; runtime/robot/frame.py).
    None where undefined: no ground point (feet not visible, at or above the horizon), no heading yet."""

    position_m: tuple[float, float] | None = None  # on the ground plane, robot frame
    position_source: str | None = None  # "ground" (feet pixel), "depth" (aligned depth), or None
    position_std_m: float | None = None  # 1-sigma of the position, when its source gives one
    bearing_rad: float | None = None  # direction of the person from the robot origin, counter-clockwise
    yaw_rad: float | None = None  # the person's heading in the robot frame, (-pi, pi]
    yaw_std_rad: float | None = None  # 1-sigma of yaw_rad, from the heading filter's variance
    follow_pose: tuple[float, float, float] | None = None  # the paper's target pose (x, y, yaw) for this person

    def to_json(self, follow: bool) -> dict:
        def r(v, nd=4):
            return None if v is None else round(float(v), nd)

        out = {"position_m": None if self.position_m is None else [r(v) for v in self.position_m],
               "bearing_rad": r(self.bearing_rad), "yaw_rad": r(self.yaw_rad), "yaw_std_rad": r(self.yaw_std_rad),
               "position_source": self.position_source, "position_std_m": r(self.position_std_m)}
        if follow:
            out["follow_pose"] = None if self.follow_pose is None else [r(v) for v in self.follow_pose]
        return out


@dataclass
class PersonResult:
    """Everything the runtime reports for one person in one frame (one entry of the JSON line)."""

    id: int
    box: tuple[float, float, float, float]
    score: float
    cut_by_edge: bool
    deg: float | None = None
    deg_continuous: float | None = None
    confidence: float | None = None
    gated_deg: float | None = None
    smoothed_deg: float | None = None
    flags: list[str] = field(default_factory=list)
    smoothed_std_deg: float | None = None  # the heading filter's 1-sigma of smoothed_deg (calibration: bench.temporal)
    # not in the JSON line by themselves: what the robot-frame stage and the robot outputs read
    gated_confidence: float | None = None  # confidence of the estimate the gate picked
    gated_age: int | None = None  # frames since the estimate the gate picked (0 = this frame)
    robot: PersonInRobot | None = None  # set when the pipeline has camera geometry

    def to_json(self, follow: bool = False) -> dict:
        def r(v: float | None, nd: int = 2) -> float | None:
            return None if v is None else round(float(v), nd)

        return {
            "id": int(self.id),
            "box": [round(float(v), 1) for v in self.box],
            "score": r(self.score, 3),
            "cut_by_edge": bool(self.cut_by_edge),
            "deg": r(self.deg),
            "deg_continuous": r(self.deg_continuous),
            "confidence": r(self.confidence, 4),
            "gated_deg": r(self.gated_deg),
            "smoothed_deg": r(self.smoothed_deg),
            "smoothed_std_deg": r(self.smoothed_std_deg),
            "flags": list(self.flags),
        } | ({} if self.robot is None else self.robot.to_json(follow))


@dataclass
class FrameResult:
    """One output record: a frame and the persons in it (an empty list is valid)."""

    frame: int
    time_s: float
    persons: list[PersonResult] = field(default_factory=list)
    stamp_ns: int | None = None  # the source frame's own stamp (Frame.stamp_ns)
    frame_id: str = ""  # the source frame's coordinate frame (Frame.frame_id)
    robot_frame: bool = False  # persons carry robot-frame fields (camera geometry given)
    follow: bool = False  # persons carry follow poses and the frame a target id (--follow)
    target_id: int | None = None  # the person being followed, when following
    ran: dict | None = None  # --target-fps: what ran this frame (detector, crops, the budget's plan); else None

    def to_json(self) -> dict:
        out = {
            "frame": int(self.frame),
            "time_s": round(float(self.time_s), 4),
            "persons": [p.to_json(self.follow) for p in self.persons],
        }
        if self.follow:
            out["target_id"] = None if self.target_id is None else int(self.target_id)
        if self.ran is not None:
            out["ran"] = dict(self.ran)
        return out


@runtime_checkable
class PersonSource(Protocol):
    """Where a frame's persons come from: a detector model, a boxes file, a robot's own perception.

    ``source(frame)`` returns the frame's person boxes in frame pixels with a score in [0, 1] (the tracker's
    thresholds apply to it), highest first. ``warmup(frame_hw, runs)`` does ahead of the stream what the first
    calls would pay for (a source with nothing to warm does nothing)."""

    def __call__(self, frame: Frame) -> Detections: ...

    def warmup(self, frame_hw: tuple[int, int], runs: int = 2) -> None: ...


@runtime_checkable
class ResultWriter(Protocol):
    """An output of the stream loop (JSON lines, annotated video, a bag, a live server, ...).

    ``write(frame, result)`` is called once per processed frame, in order; ``close()`` once at the end, also
    after an error or an interruption, so everything written so far stays readable. ``stage`` names the
    writer in the per-stage timing."""

    stage: str

    def write(self, frame: Frame, result: FrameResult) -> None: ...

    def close(self) -> None: ...
