"""The trackers ``bench.track_eval`` compares, behind one small interface: ``update(Detections) ->
list[Track]`` (detector box, id) for every frame. Only the wrappers live here; the peers are the packages'
own code, run unchanged.

- ``ours``: ``runtime.track.tracker.Tracker`` with its defaults (or given overrides);
- ``before``: ours with every change of issue 15 switched off (``BEFORE``): the tracker as it was, id on
  the first hit, plain IoU gate 0.3, no score fusion, no part hypotheses, recovery near the last box;
- ``bytetrack``: ``supervision.ByteTrack`` (supervision 0.30.9, the last release that ships it; a line-by-
  line port of the official ByteTrack) with the official ByteTrack defaults: track_thresh 0.5
  (``track_activation_threshold``), track_buffer 30, match_thresh 0.8, at the scene's frame rate; it
  reports a track from its second match, as the official code does;
- ``bytetrack-rf``: ``trackers.ByteTrackTracker`` (Roboflow's maintained successor of the above, a clean-
  room re-implementation) with its own defaults at the scene's frame rate.

Both peers return the detector boxes of the tracked detections, as ours does, so one scorer serves all.
The peers are bench-only dependencies (bench/README.md, tracking section, says how to install them
without pulling ``opencv-python`` over ``opencv-python-headless``).
"""
from __future__ import annotations

import warnings

import numpy as np

from runtime.errors import HoeError
from runtime.track.tracker import Tracker
from runtime.types import Detections, Track

BEFORE = {"min_hits": 1, "birth_margin": 0.0, "match_iou": 0.3, "fuse_score": False, "part_aware": False,
          "recover_motion": False, "max_misses": 30, "recover_dist": 0.5,
          "recover_max_misses": 10, "max_shrink": 0.0}
FPS = 10.0


def _sv_detections(dets: Detections):
    import supervision as sv

    return sv.Detections(xyxy=np.asarray(dets.boxes, np.float32).reshape(-1, 4),
                         confidence=np.asarray(dets.scores, np.float32),
                         class_id=np.zeros(len(dets), dtype=int))


def _tracks(out) -> list[Track]:
    keep = [i for i in range(len(out)) if out.tracker_id[i] >= 0]
    res = [Track(id=int(out.tracker_id[i]), box=np.asarray(out.xyxy[i], np.float32),
                 score=float(out.confidence[i])) for i in keep]
    return sorted(res, key=lambda t: t.id)


class SupervisionByteTrack:
    """``supervision.ByteTrack`` with the official ByteTrack defaults (see the module docstring)."""

    def __init__(self, fps: float = FPS) -> None:
        try:
            import supervision as sv
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # its deprecation notice
                self._t = sv.ByteTrack(track_activation_threshold=0.5, lost_track_buffer=30,
                                       minimum_matching_threshold=0.8, frame_rate=fps)
        except (ImportError, AttributeError):
            raise HoeError("the bytetrack comparison needs supervision 0.30.9 (the last release with "
                           "sv.ByteTrack); see bench/README.md, tracking section") from None

    def update(self, dets: Detections) -> list[Track]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return _tracks(self._t.update_with_detections(_sv_detections(dets)))


class RoboflowByteTrack:
    """``trackers.ByteTrackTracker`` with its defaults at the stream's frame rate (see the module docstring)."""

    def __init__(self, fps: float = FPS) -> None:
        try:
            from trackers import ByteTrackTracker
        except ImportError:
            raise HoeError("the bytetrack-rf comparison needs the trackers package; see bench/README.md, "
                           "tracking section") from None
        self._t = ByteTrackTracker(frame_rate=fps)

    def update(self, dets: Detections) -> list[Track]:
        return _tracks(self._t.update(_sv_detections(dets)))


TRACKERS = ("ours", "before", "bytetrack", "bytetrack-rf")


def make_tracker(name: str, options: dict | None = None, fps: float = FPS):
    """A fresh tracker by name (``TRACKERS``) for a stream at ``fps``; ``options`` override ours' settings."""
    if name == "ours":
        return Tracker(**(options or {}))
    if name == "before":
        return Tracker(**{**BEFORE, **(options or {})})
    if name == "bytetrack":
        return SupervisionByteTrack(fps)
    if name == "bytetrack-rf":
        return RoboflowByteTrack(fps)
    raise HoeError(f"unknown tracker {name!r}; choose from {', '.join(TRACKERS)}")
