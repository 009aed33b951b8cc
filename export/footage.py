"""Person crops from a user's own footage (a video, an image folder or a ROS bag) for the label-free fidelity
check and the static int8 calibration: the people are the robot's, the camera and light are the robot's.

    crops = footage_crops(Footage(video="my.mp4", boxes="boxes.jsonl"), count=300, part=1)

Dataflow: frames (``runtime.io.sources.open_source`` or ``runtime.ros.bag_source.open_bag``, the readers
``hoe-infer`` uses) -> person boxes (a ``--boxes`` JSON-lines file, or a person detector run on the frames
``runtime.detect.load.load_detector`` opens) -> crops at the model's input size [N, 3, 256, 192] float32,
normalised as the fp32 file says (``runtime.hoe.crop.crop_batch``).

``part``: the footage is cut into blocks of ``BLOCK_FRAMES`` frames; part 0 takes the even blocks, part 1 the
odd ones, None all. The export calibrates on part 0 and checks on part 1 of the same footage, so a variant is
never judged on the very crops it was calibrated on. Frames are taken evenly over the part (every k-th frame
with a person) until ``count`` crops, so the crops see the whole clip, not its first seconds.

Bad footage is refused with one ``HoeError`` line, before any model file is written: a source that cannot be
read, boxes for frames the footage does not have or lying outside its frames (boxes made for another video),
and footage in which no person was found.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.errors import HoeError

BLOCK_FRAMES = 25  # about a second of video: calibration and check frames alternate in blocks this long
DETECTOR_SCORE = 0.5  # a detector's box counts as a person from this score (the tracker's high threshold)
MIN_BOX_PX = 24  # boxes shorter than this are too small to crop a person from


@dataclass(frozen=True)
class Footage:
    """One source (exactly one of video, images, bag) and one person source (boxes or detector)."""

    video: Path | None = None
    images: Path | None = None
    bag: Path | None = None
    topic: str | None = None  # the bag's image topic (None: its only one)
    boxes: Path | None = None  # a hoe-infer --boxes JSON-lines file for these frames
    detector: Path | None = None  # or a person detector file (YOLOX, ultralytics, RTMDet)

    def __post_init__(self):
        given = [p for p in (self.video, self.images, self.bag) if p is not None]
        if len(given) != 1:
            raise HoeError("give one footage source: a video, an image folder or a bag")
        if (self.boxes is None) == (self.detector is None):
            raise HoeError("give the people in the footage as boxes (a --boxes JSON-lines file) or a person detector")

    @property
    def name(self) -> str:
        return str(self.video or self.images or self.bag)


def _open(footage: Footage):
    if footage.bag is not None:
        from runtime.ros.bag_source import open_bag
        return open_bag(footage.bag, footage.topic)
    from runtime.io.sources import open_source
    return open_source(video=footage.video, images=footage.images)


def _in_part(index: int, part: int | None) -> bool:
    return part is None or (index // BLOCK_FRAMES) % 2 == part


def check_boxes_match(boxes, frame_count: int, hw: tuple[int, int], footage: Footage) -> None:
    """Boxes made for other footage: frames beyond the last one read, or boxes wholly outside the frame."""
    frames = boxes.frames
    if frames and frames[-1] >= frame_count:
        raise HoeError(f"{footage.boxes} gives boxes up to frame {frames[-1]}, but {footage.name} has {frame_count} "
                       "frames: the boxes were made for other footage; make them for this one (python -m "
                       "bench.bg_boxes, or your detector)")
    h, w = hw
    for i in frames:
        b = boxes.for_frame(i).boxes
        outside = (b[:, 0] >= w) | (b[:, 1] >= h) | (b[:, 2] <= 0) | (b[:, 3] <= 0)
        if outside.any():
            x1, y1, x2, y2 = (round(float(v), 1) for v in b[np.flatnonzero(outside)[0]])
            raise HoeError(f"{footage.boxes}: frame {i} has box [{x1}, {y1}, {x2}, {y2}] outside the {w}x{h} frames "
                           f"of {footage.name}: the boxes were made for other footage")


def footage_crops(footage: Footage, count: int, part: int | None = None, normalizer=None,
                  device: str = "cpu") -> tuple[np.ndarray, str]:
    """(up to ``count`` crops [N, 3, 256, 192] float32, a few words on where they came from); see the module
    docstring. ``device``: the engine of the detector, when one finds the people."""
    from runtime.detect.boxes import ExternalBoxes
    from runtime.hoe.crop import crop_batch

    if count <= 0:
        raise HoeError(f"the crop count must be positive, got {count}")
    boxes = ExternalBoxes(footage.boxes) if footage.boxes is not None else None
    detector = None
    if footage.detector is not None:
        from runtime.detect.load import load_detector
        detector = load_detector(footage.detector, score_thr=DETECTOR_SCORE, device=device)
    with _open(footage) as src:
        declared = src.info.frame_count or 0
        if boxes is not None:  # frames with a person, evenly over the part: about 1.2 count / (boxes a frame)
            cand = [i for i in boxes.frames if _in_part(i, part) and _tall(boxes.for_frame(i).boxes).any()]
            per = sum(int(_tall(boxes.for_frame(i).boxes).sum()) for i in cand) / max(len(cand), 1)
            k = min(len(cand), int(np.ceil(1.2 * count / max(per, 1e-9))) + 1) if cand else 0
            chosen = {cand[j] for j in np.unique(np.linspace(0, len(cand) - 1, k).round().astype(int))} if k else set()
            stride = 1
        else:  # a detector: every stride-th frame of the part (two persons a frame assumed), until count crops
            chosen = None
            stride = max(1, int(declared / 2 / max(count / 2, 1))) if declared else 1
        out, read, hw = [], 0, None
        for frame in src:
            read, hw = frame.index + 1, frame.image.shape[:2]
            if len(out) >= count and boxes is None:
                break
            if not _in_part(frame.index, part) or len(out) >= count:
                continue
            if chosen is not None:
                if frame.index not in chosen:
                    continue
                dets = boxes.for_frame(frame.index).boxes
            else:
                if frame.index % stride:
                    continue
                dets = detector(frame).boxes
            dets = dets[_tall(dets)]
            if len(dets):
                out.extend(crop_batch(frame.image, dets, normalizer).images)
    if read == 0:
        raise HoeError(f"{footage.name} has no frames")
    if boxes is not None:
        check_boxes_match(boxes, read, hw, footage)
    if not out:
        who = (f"{footage.boxes} has no box of at least {MIN_BOX_PX} px" if boxes is not None
               else f"the detector {Path(footage.detector).name} found none at score >= {DETECTOR_SCORE}")
        where = "" if part is None else f" in the frames kept for this step (blocks of {BLOCK_FRAMES})"
        raise HoeError(f"no person in {footage.name}{where}: {who}; give footage in which people are seen")
    crops = np.stack(out[:count]).astype(np.float32)
    half = "" if part is None else f", {'even' if part == 0 else 'odd'} {BLOCK_FRAMES}-frame blocks"
    return crops, f"{len(crops)} person crops of {Path(footage.name).name}{half}"


def _tall(boxes: np.ndarray) -> np.ndarray:
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    return (boxes[:, 3] - boxes[:, 1]) >= MIN_BOX_PX
