"""One pass over the footage: the pipeline's raw and smoothed headings per person-frame, each track's positions
for the walking reference, and the crops for the pose reference (docs/real_check.md)."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from bench.real_check.pose import PoseReference, pose_crop
from bench.real_check.walking import TrackPoint
from runtime.io.sources import StreamBrokenError
from runtime.pipeline import Pipeline


@dataclass
class Collected:
    """Per person-frame (key (frame, track id)): the model's headings, the distance (metres or box px), the box;
    per track the observed points; how the positions were measured, and the time spent."""

    raw: dict = field(default_factory=dict)
    smoothed: dict = field(default_factory=dict)
    distance: dict = field(default_factory=dict)
    boxes: dict = field(default_factory=dict)
    tracks: dict = field(default_factory=dict)  # {id: {frame: TrackPoint}}
    ground: bool = False  # positions on the ground (camera geometry), else the image's foot points
    odometry: bool = False  # ground positions put into the odometry frame
    frames: int = 0
    fps: float = 10.0
    pipeline_s: float = 0.0  # the pipeline and this bookkeeping, the pose crops excluded (wall)
    pipeline_cpu_s: float = 0.0  # the same, this process's CPU time (all its threads)
    crop_s: float = 0.0  # cutting the pose crops (wall; about the same in CPU time: one thread)
    stopped: str | None = None  # why the pass ended before the source did ("interrupted", or the stream's error)


def collect(source, pipe: Pipeline, pose: PoseReference | None, max_frames: int | None = None) -> Collected:
    """Run ``pipe`` over ``source``'s frames (a ``runtime.io.sources`` source, open), at most ``max_frames``. Ctrl-C
    or a stream that breaks mid-way ends the pass with what was finished (``stopped`` says why)."""
    out = Collected(ground=pipe.robot is not None, fps=pipe.config.fps)
    try:
        _run(source, pipe, pose, max_frames, out)
    except KeyboardInterrupt:
        out.stopped = "interrupted"
    except StreamBrokenError as e:
        out.stopped = str(e)
    return out


def _run(source, pipe: Pipeline, pose: PoseReference | None, max_frames: int | None, out: Collected) -> None:
    for frame in source:
        if max_frames is not None and out.frames >= max_frames:
            break
        t0, c0 = time.perf_counter(), time.process_time()
        result = pipe.process(frame)
        hw = frame.image.shape[:2]
        persons = result.persons
        seen = [p for p in persons if "box_predicted" not in p.flags]
        if out.ground and seen:
            ground, ray_yaw = pipe.robot.walk_positions([p.box for p in seen], hw, frame.depth)
            if frame.odom is not None:
                out.odometry = True
                c, s = math.cos(frame.odom.yaw), math.sin(frame.odom.yaw)
                ground = np.stack([c * ground[:, 0] - s * ground[:, 1] + frame.odom.x,
                                   s * ground[:, 0] + c * ground[:, 1] + frame.odom.y], axis=1)
        for p in persons:
            key = (frame.index, p.id)
            out.boxes[key] = p.box
            if p.deg_continuous is not None:
                out.raw[key] = float(p.deg_continuous)
            if p.smoothed_deg is not None:
                out.smoothed[key] = float(p.smoothed_deg)
            box_h = float(p.box[3] - p.box[1])
            pos_m = p.robot.position_m if (p.robot is not None and p.robot.position_m is not None) else None
            out.distance[key] = math.hypot(*pos_m) if out.ground and pos_m else (math.nan if out.ground else box_h)
        for i, p in enumerate(seen):
            box_h = float(p.box[3] - p.box[1])
            if out.ground:
                if not np.isfinite(ground[i]).all():
                    continue
                point = TrackPoint((float(ground[i, 0]), float(ground[i, 1])), box_h, float(ray_yaw[i]),
                                   frame.odom.yaw if frame.odom is not None else 0.0)
            else:
                point = TrackPoint((0.5 * (p.box[0] + p.box[2]), float(p.box[3])), box_h)
            out.tracks.setdefault(p.id, {})[frame.index] = point
        out.pipeline_s += time.perf_counter() - t0
        out.pipeline_cpu_s += time.process_time() - c0
        if pose is not None:
            t1 = time.perf_counter()
            crops = [pose_crop(frame.image, p.box) for p in seen]
            out.crop_s += time.perf_counter() - t1
            for p, crop in zip(seen, crops):
                pose.add((frame.index, p.id), crop)  # every CHUNK crops, a worker call (timed by pose.wall_s)
        out.frames += 1
