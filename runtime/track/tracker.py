"""Stable person IDs across frames: ByteTrack-style association with a Kalman box filter, made for partly
seen people, plus a recovery stage for persons the motion model lost. The why and the measurements of
every choice: docs/tracking.md.

Track states (``TrackState``; the structure of ByteTrack's ``byte_tracker.py``: a state enum and a
step-marked ``update``):

- TENTATIVE: started from an unmatched detection scoring at least ``high_thr + birth_margin``; no id
  yet, not reported. Confirmed at its ``min_hits``-th match in a row, dropped at its first unmatched
  detector frame (its one-frame false positive never uses an id).
- CONFIRMED: has an id (the next one, given at confirmation, unique per tracker, never reused) and was
  matched at the last detector frame: reported. Unmatched at a detector frame -> LOST.
- LOST: has an id, coasts on its constant-velocity prediction (for ``coast_misses`` frames, then it stands
  where it got to), not reported; any matching stage may find it again (-> CONFIRMED, same id). More
  than ``max_misses`` frames without a match -> REMOVED.
- REMOVED: ended; its id is listed once in ``removed_ids`` (the caller drops per-track state).

Each ``update(dets)`` (a detector frame), with ``runtime.track.cost`` supplying the costs:
1. predict every filter one frame (``runtime.track.box_filter``: one vectorised filter for all tracks; a
   lost track's height velocity is zeroed first, as ByteTrack does, its centre velocity too once it has
   coasted ``coast_misses`` frames, and its centre is kept within ``max_coast`` heights of its last matched
   box); split the valid detections into high (score >=
   ``high_thr``) and low (``low_thr`` <= score < ``high_thr``); with ``camera_motion``, the shift the camera made
   since the frame before, as the tracks matched then agree on it against the high detections
   (``runtime.track.camera_motion``), is added to every track's state, prediction and last matched box;
2. high detections against the confirmed and lost tracks: Hungarian on 1 - score * sim (ByteTrack's
   score fusion) with ``sim`` the part-aware similarity of the predicted full-body box and the detection
   (an upper-body, legs or edge-cut box matches the matching part of the prediction), gated at
   ``match_iou``, each track or detection left unmatched costing ``unmatched_cost`` (a pair is not forced
   to match one more); a lost track's cost (not its gate) is raised by ``lost_cost``, so in a contest of more
   tracks than detections a track matched on the frame before keeps its person unless the lost one overlaps
   clearly better (a lost track left where its person was last seen no longer takes a passer-by's box);
3. low detections against the tracks still unmatched (lost ones too, with ``low_lost``: this re-finds
   people coming out of an occlusion at a low score), part-aware similarity without fusion, gated at
   ``low_match_iou``;
4. recovery (off by default, ``recover_max_misses`` 0: among real walkers it handed ids to neighbours;
   ``RECOVERY_ON`` for background-subtraction boxes): tracks with an id, still unmatched and unmatched for
   fewer than ``recover_max_misses`` frames, against the high detections left, by motion consistency: the
   detection must lie near the path from the track's last matched box to its coasted prediction (a narrow
   distant person whose prediction drifted off, a blob that changed width, a person who stopped behind an
   occluder); a detection mostly inside another confirmed track's prediction is tried as a full box only, as
   in stage 2;
5. tentative tracks against the high detections left (fused IoU >= ``tentative_iou``, as ByteTrack's
   unconfirmed stage): they never take a detection a track with an id could have;
6. matched tracks are corrected with the detection completed to a full body (a part keeps the track's
   size), so a partial box does not shrink the prediction; a box that matched as a full one may bring the
   height down by at most the factor 1 + ``max_shrink`` (a shorter one is a part whose part test failed).
   The reported box is the detection itself (the crop follows what the detector saw). Tentative tracks with
   ``min_hits`` hits are confirmed in detection order;
7. unmatched: tentative -> removed, confirmed -> lost, lost beyond its budget -> removed (``max_misses``
   frames at 10 fps, scaled to the stream's ``frame_rate``);
8. high detections still left, scoring at least ``high_thr + birth_margin``, start tentative tracks
   (confirmed at once when ``min_hits`` is 1).

``propagate()`` is for frames where the detector is skipped: every track is predicted, the confirmed
ones are reported with their predicted box; such frames count as misses (``Track.misses``), so a track's
lifetime is in frames whatever the detection interval. Every setting is a field of ``TrackerConfig``;
``Tracker(config, **overrides)`` takes a config, keyword overrides of its fields, or both.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from enum import Enum

import numpy as np

from runtime.errors import HoeError
from runtime.geometry import box_area, box_intersection_batch, box_iou_batch
from runtime.track.box_filter import BoxKalmanBank
from runtime.track.camera_motion import CameraShift, estimate_shift
from runtime.track.cost import (
    FULL,
    INFEASIBLE,
    assign,
    bound_shrink,
    complete,
    gated_cost,
    part_similarity,
    recovery_cost,
)
from runtime.types import Detections, Track

# the recovery stage as hoe-infer --track-recovery and hoe-ros2's track_recovery turn it on: 1 s, a 0.4-height gate
# (background-subtraction boxes need the wider gate: docs/tracking.md, recover_dist)
RECOVERY_ON = {"recover_max_misses": 10, "recover_dist": 0.4}
STAGES = ("high", "low", "recovery", "tentative")  # stages 2-5 of update, as Tracker.last_matches names them


class TrackState(Enum):
    """Life cycle of a track (see the module docstring)."""

    TENTATIVE = "tentative"  # no id yet; dropped at its first unmatched detector frame
    CONFIRMED = "confirmed"  # has an id, matched at the last detector frame: reported
    LOST = "lost"  # has an id, unmatched at the last detector frame or more: coasts, not reported
    REMOVED = "removed"  # ended; the id is never reused


@dataclass(frozen=True)
class TrackerConfig:
    """Settings of one Tracker; the reasons for each default: docs/tracking.md."""

    high_thr: float = 0.5  # detections at or above this go to the first stage (ByteTrack track_thresh)
    low_thr: float = 0.1  # detections in [low_thr, high_thr) only keep tracks alive (second stage)
    birth_margin: float = 0.2  # a track starts only from a score >= high_thr + this (ByteTrack: + 0.1)
    min_hits: int = 2  # matches in a row before a tentative track is confirmed and takes an id
    match_iou: float = 0.2  # first stage gate on score * sim (ByteTrack: 1 - match_thresh 0.8)
    fuse_score: bool = True  # multiply the similarity by the detection score in the first stage
    low_match_iou: float = 0.5  # second stage gate on sim (low-score detections; ByteTrack 0.5)
    low_lost: bool = True  # the second stage also tries lost tracks (ByteTrack: only the tracked ones)
    tentative_iou: float = 0.2  # tentative tracks: gate on score * IoU (ByteTrack unconfirmed: 1 - 0.7)
    part_aware: bool = True  # try a detection as the top / bottom / left / right part of a prediction
    part_max: float = 0.8  # a detection is a candidate part when at most this fraction of the height / width
    part_iou: float = 0.7  # a part hypothesis needs this IoU with its part of the prediction
    part_weight: float = 0.9  # a part's similarity is discounted by this against a full-box match
    part_crowd_ioa: float = 0.5  # no part hypothesis for a detection lying more than this share inside another
    #   confirmed track's prediction (a person half hidden by another is ambiguous between the two); 1 = off
    lost_cost: float = 0.2  # first stage: added to a lost track's cost (not its gate), so it takes a detection
    #   from a track matched on the frame before only with clearly more overlap (a ghost left behind does not);
    #   the same at every frame rate (scaled by frame_rate / 30 below 30 fps before issue 26's fourth round)
    unmatched_cost: float = 0.6  # stage 2 counts each track and each detection it leaves unmatched as this cost
    #   (ByteTrack's lapjv: half its gate, 0.4), so a forced poor pair is not taken to match one more (issue 35,
    #   MOT17); 0 = off: as many pairs as the gate allows
    max_misses: int = 25  # a track with more consecutive frames than this without a match is removed (2.5 s;
    #   13 before issue 35's second round, when a lost track coasted on its velocity to the end: docs/tracking.md)
    coast_misses: int = 13  # a lost track moves on its velocity until it has missed more frames than this (1.3 s),
    #   then stands where it got to: past a second the constant-velocity guess drifts onto others; >= max_misses: off
    recover_max_misses: int = 0  # recovery stage: tracks unmatched for fewer frames than this (10 before issue 26
    #   round 4; off: wrong on a third to a half of its matches among real walkers, docs/tracking.md); 0 = off
    recover_motion: bool = True  # recovery near the path last box -> prediction (False: near the last box)
    recover_dist: float = 0.2  # recovery gate: centre distance over the mean box height
    recover_height_ratio: float = 2.0  # recovery: the two heights may differ by at most this factor
    recover_contain: float = 0.7  # recovery: intersection / smaller area that passes the height check
    max_coast: float = 2.0  # a lost track's centre stays within this many heights of its last match
    max_shrink: float = 0.2  # a full-box match may bring the track's height down to h_pred / (1 + max_shrink) a
    #   frame, no lower: a shorter box is a part (head and shoulders, legs) whose part test failed on width
    #   (issue 26, fifth round; docs/tracking.md, stage 6); 0 = off
    camera_motion: bool = True  # step 1: read the camera's shift from the boxes and move every track by it (issue 35,
    #   third round; docs/tracking.md, camera motion); a fixed camera gives no shift; False = off
    camera_tol: float = 0.07  # camera motion: a track agrees with a shift when a detection lies within this many of
    #   its heights of its shifted prediction
    camera_share: float = 0.5  # camera motion: the share of reference tracks that must agree while the camera moves
    camera_start_share: float = 0.75  # ... and to start a motion (a chance agreement in a crowd comes alone)
    frame_rate: float = 10.0  # frames per second of the stream: max_misses, coast_misses, recover_max_misses are
    #   counted at 10 fps (the rate they were measured at) and scaled by frame_rate / 10, so they mean the same time

    def __post_init__(self) -> None:
        if not 0.0 <= self.low_thr <= self.high_thr:
            raise HoeError(f"need 0 <= low_thr <= high_thr, got {self.low_thr}, {self.high_thr}")
        for name in ("match_iou", "low_match_iou", "tentative_iou", "part_iou", "part_weight",
                     "recover_contain", "birth_margin", "part_crowd_ioa",
                     "lost_cost", "unmatched_cost", "camera_tol", "camera_share", "camera_start_share"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise HoeError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 < self.part_max < 1.0:
            raise HoeError(f"part_max must be in (0, 1), got {self.part_max}")
        if self.min_hits < 1:
            raise HoeError(f"min_hits must be >= 1 (1 = an id at the first match), got {self.min_hits}")
        if not (math.isfinite(self.max_shrink) and self.max_shrink >= 0):
            raise HoeError(f"max_shrink must be a number >= 0 (0 = off), got {self.max_shrink}")
        if self.max_misses < 0 or self.recover_max_misses < 0:
            raise HoeError(f"max_misses and recover_max_misses must be >= 0, got {self.max_misses}, "
                           f"{self.recover_max_misses}")
        if self.coast_misses < 0:
            raise HoeError(f"coast_misses must be >= 0 (frames at 10 fps), got {self.coast_misses}")
        if not (math.isfinite(self.frame_rate) and self.frame_rate > 0):
            raise HoeError(f"frame_rate must be a positive number of frames per second, got {self.frame_rate}")
        if not (self.max_coast >= 0 and self.recover_dist >= 0 and self.recover_height_ratio >= 1):
            raise HoeError(f"need max_coast >= 0, recover_dist >= 0, recover_height_ratio >= 1, got "
                           f"{self.max_coast}, {self.recover_dist}, {self.recover_height_ratio}")

    @property
    def rate_scale(self) -> float:
        """Frames at this frame rate per frame at the 10 fps the frame counts are given for."""
        return self.frame_rate / 10.0

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]


@dataclass
class _Record:
    """One track's bookkeeping; its filter is row ``i`` of the tracker's BoxKalmanBank for the record at
    position ``i`` of the tracker's list. The caller sees copies as runtime.types.Track."""

    box: np.ndarray  # last reported box: the matched detection, or the prediction when coasting
    score: float
    full_box: np.ndarray  # the last matched detection completed to a full body (recovery, coast bound)
    state: TrackState = TrackState.TENTATIVE
    id: int | None = None
    age: int = 1
    hits: int = 1
    misses: int = 0  # consecutive frames (update or propagate) without a match
    det_index: int = field(default=0, repr=False)  # detection matched this frame (confirmation order)

    @property
    def has_id(self) -> bool:
        return self.state in (TrackState.CONFIRMED, TrackState.LOST)

    def as_track(self) -> Track:
        return Track(id=int(self.id), box=self.box.copy(), score=self.score, age=self.age, hits=self.hits,
                     misses=self.misses)


class Tracker:
    """Per-stream person tracker (see the module docstring). One instance per video / camera."""

    def __init__(self, config: TrackerConfig | None = None, **overrides):
        unknown = sorted(set(overrides) - set(TrackerConfig.field_names()))
        if unknown:
            raise HoeError(f"unknown tracker setting(s) {', '.join(unknown)}; the settings are "
                           f"{', '.join(TrackerConfig.field_names())}")
        self.config = replace(config or TrackerConfig(), **overrides)
        self._tracks: list[_Record] = []
        self._kf = BoxKalmanBank()
        self._next_id = 1
        self.removed_ids: list[int] = []
        self.last_matches: list[tuple[int | None, int, str, int]] = []  # diagnostics: (id, detection, stage,
        #   hypothesis) of every match of the last update; stage one of STAGES, id None for a tentative track
        self.last_camera_shift = CameraShift(np.zeros(2), 0, 0)  # diagnostics: the last update's camera shift
        self._camera_moving = False  # a camera shift was taken at the last detector frame

    # ------------------------------------------------------------------------------------------ frames

    def update(self, dets: Detections) -> list[Track]:
        """One detector frame. Returns the confirmed tracks matched this frame (misses == 0), by id."""
        c = self.config
        self.removed_ids = []
        # step 1: predict; split the valid detections by score
        pred = self._predict()
        boxes = np.asarray(dets.boxes, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(dets.scores, dtype=np.float64).reshape(-1)
        with np.errstate(invalid="ignore"):  # degenerate or non-finite boxes are ignored
            valid = np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        high = list(np.flatnonzero(valid & (scores >= c.high_thr)))
        if c.camera_motion:
            pred = self._compensate(pred, boxes[high])
        low = list(np.flatnonzero(valid & (scores >= c.low_thr) & (scores < c.high_thr)))
        pool = [i for i, t in enumerate(self._tracks) if t.has_id]
        matches: list[tuple[int, int, int]] = []  # (track, detection, hypothesis)

        # step 2: high detections against the tracks with an id, part-aware, score-fused
        pool, high = self._match(pool, high, pred, boxes, scores if c.fuse_score else None, c.match_iou,
                                 matches, lost_cost=c.lost_cost, unmatched=c.unmatched_cost or None)
        stage_ends = [len(matches)]
        # step 3: low detections against the tracks still unmatched
        second = [i for i in pool if self._tracks[i].state is TrackState.CONFIRMED
                  or c.low_lost]
        rest, _ = self._match(second, low, pred, boxes, None, c.low_match_iou, matches)
        pool = [i for i in pool if i not in second or i in rest]
        stage_ends.append(len(matches))
        # step 4: recovery by motion consistency, against the high detections left
        cand = [i for i in pool if self._tracks[i].misses < c.recover_max_misses * c.rate_scale]
        if cand and high:
            last = np.array([self._tracks[i].full_box for i in cand])
            args = (last, boxes[high], pred[cand] if c.recover_motion else None, c.match_iou, c.recover_dist,
                    c.recover_height_ratio, c.recover_contain)
            cost, hyp = recovery_cost(*args, c.part_max if c.part_aware else None)
            if c.part_crowd_ioa < 1.0 and (hyp != FULL).any():  # stage 2's crowd rule: no part in a crowd
                ambiguous = (hyp != FULL) & (self._crowding(cand, pred, boxes[high]) > c.part_crowd_ioa)
                if ambiguous.any():
                    full_cost, _ = recovery_cost(*args, None)
                    cost, hyp = np.where(ambiguous, full_cost, cost), np.where(ambiguous, FULL, hyp)
            pairs, _, rest = assign(cost)
            matches += [(cand[i], high[j], int(hyp[i, j])) for i, j in pairs]
            done = {cand[i] for i, _ in pairs}
            pool = [i for i in pool if i not in done]
            high = [high[j] for j in rest]
        stage_ends.append(len(matches))
        # step 5: tentative tracks against the high detections left
        tentative = [i for i, t in enumerate(self._tracks) if t.state is TrackState.TENTATIVE]
        tentative, high = self._match(tentative, high, pred, boxes, scores if c.fuse_score else None,
                                      c.tentative_iou, matches, parts=False)

        # step 6: correct the matched tracks with the completed detection; confirm in detection order
        self._correct(matches, pred, boxes, scores)
        for t in sorted((self._tracks[i] for i, _, _ in matches), key=lambda t: t.det_index):
            if t.state is TrackState.TENTATIVE and t.hits >= c.min_hits:
                self._confirm(t)
        stage = [STAGES[sum(k >= e for e in stage_ends)] for k in range(len(matches))]
        self.last_matches = [(self._tracks[i].id, int(j), st, int(h)) for (i, j, h), st in zip(matches, stage)]
        # step 7: unmatched: tentative -> removed, confirmed -> lost, lost too long -> removed
        dead = set(tentative)
        for i in pool:
            t = self._tracks[i]
            t.misses += 1
            t.box = pred[i].astype(np.float32)
            t.state = TrackState.LOST
            if t.misses > self._lost_budget():
                dead.add(i)
        self._drop(dead)
        # step 8: births from the high detections left that clear the birth threshold
        born = [j for j in high if scores[j] >= c.high_thr + c.birth_margin - 1e-6]  # float32 scores
        self._birth(boxes[born], scores[born])
        return self._report()

    def propagate(self) -> list[Track]:
        """A frame without detection: coast every track one frame; report the confirmed ones with their
        predicted box (``misses`` = frames since the last match)."""
        self.removed_ids, self.last_matches = [], []
        pred = self._predict()
        dead = set()
        for i, t in enumerate(self._tracks):
            t.misses += 1
            t.box = pred[i].astype(np.float32)
            if t.has_id and t.misses > self._lost_budget():
                dead.add(i)
        self._drop(dead)
        return self._report()

    @property
    def active_ids(self) -> list[int]:
        """Ids of every confirmed or lost track (alive, reported or not)."""
        return sorted(t.id for t in self._tracks if t.has_id)

    @property
    def states(self) -> dict[int, TrackState]:
        """State of every track with an id (tentative tracks have none yet)."""
        return {t.id: t.state for t in self._tracks if t.has_id}

    # ------------------------------------------------------------------------------------------ steps

    def _predict(self) -> np.ndarray:
        """Predict every filter one frame (lost ones: height velocity zeroed, coast bounded); age += 1.
        Returns the (N, 4) predicted boxes."""
        x = self._kf.x
        coast = self.config.coast_misses * self.config.rate_scale
        for i, t in enumerate(self._tracks):
            if t.state is TrackState.LOST:
                x[i, 7] = 0.0  # freeze the height velocity (ByteTrack)
                if t.misses > coast:  # missed more than coast_misses frames: it waits where it got to
                    x[i, 4:6] = 0.0
                self._bound_coast(i, t)
            t.age += 1
        self._kf.predict()
        return self._kf.boxes().astype(np.float64).reshape(-1, 4)

    def _compensate(self, pred: np.ndarray, high_boxes: np.ndarray) -> np.ndarray:
        """Step 1, camera motion: the shift the reference tracks (confirmed, matched on the frame before) share
        onto this frame's high detections (``runtime.track.camera_motion``), added to every track's state,
        last matched box and prediction. Returns the predictions."""
        c = self.config
        ref = [i for i, t in enumerate(self._tracks)
               if t.state is TrackState.CONFIRMED and t.misses == 0 and t.hits >= 2]
        est = estimate_shift(pred[ref], high_boxes, self._camera_moving, c.camera_tol, c.camera_share,
                             c.camera_start_share)
        self.last_camera_shift, self._camera_moving = est, est.taken
        if not est.taken:
            return pred
        dx, dy = est.shift
        self._kf.x[:, 0] += dx
        self._kf.x[:, 1] += dy
        step = np.array([dx, dy, dx, dy])
        for t in self._tracks:
            t.full_box = t.full_box + step
        return pred + step

    def _bound_coast(self, i: int, t: _Record) -> None:
        """Keep the centre after the coming step within ``max_coast`` heights of the last matched full box:
        a step that would leave that disc stops the track on its rim (velocity zeroed). A wrong velocity
        (edge noise on a standing person) cannot carry a lost track across the frame onto somebody else."""
        x, m = self._kf.x[i], t.full_box
        centre = np.array([0.5 * (m[0] + m[2]), 0.5 * (m[1] + m[3])])
        limit = self.config.max_coast * float(m[3] - m[1])
        off = x[0:2] + x[4:6] - centre
        dist = float(np.hypot(off[0], off[1]))
        if dist > limit:
            x[4:6] = 0.0
            x[0:2] = centre + off * (limit / dist)

    def _match(self, rows: list[int], cols: list[int], pred, boxes, scores, gate: float, matches: list,
               parts: bool | None = None, lost_cost: float = 0.0,
               unmatched: float | None = None) -> tuple[list[int], list[int]]:
        """Hungarian between tracks ``rows`` and detections ``cols`` on 1 - sim (times the scores when
        given), gated; ``lost_cost`` is added to the cost (not the gate) of lost tracks; ``unmatched``: the
        price of a track or detection left unmatched (``cost.assign``);
        appends to ``matches`` and returns the unmatched (rows, cols)."""
        if not rows or not cols:
            return rows, cols
        c = self.config
        sim, hyp = part_similarity(pred[rows], boxes[cols], c.part_max, c.part_iou, c.part_weight,
                                   c.part_aware if parts is None else parts)
        if c.part_crowd_ioa < 1.0 and (hyp != FULL).any():
            crowd = self._crowding(rows, pred, boxes[cols])
            ambiguous = (hyp != FULL) & (crowd > c.part_crowd_ioa)
            if ambiguous.any():
                sim = np.where(ambiguous, box_iou_batch(pred[rows], boxes[cols]), sim)
                hyp = np.where(ambiguous, FULL, hyp)
        if scores is not None:
            sim = sim * scores[cols][None, :]
        cost = gated_cost(sim, gate)
        if lost_cost > 0:  # a lost track pays to take a detection from a track seen on the last frame
            lost = np.array([self._tracks[i].state is TrackState.LOST for i in rows])[:, None]
            cost = np.where(lost & (cost < INFEASIBLE), cost + lost_cost, cost)
        pairs, rest_r, rest_c = assign(cost, unmatched)
        matches += [(rows[i], cols[j], int(hyp[i, j])) for i, j in pairs]
        return [rows[i] for i in rest_r], [cols[j] for j in rest_c]

    def _crowding(self, rows: list[int], pred, dets) -> np.ndarray:
        """(M, K): for track ``rows[m]`` and detection k, the largest share of k's area inside the prediction of
        another confirmed track (a part seen beside or behind somebody else)."""
        others = [i for i, t in enumerate(self._tracks) if t.state is TrackState.CONFIRMED]
        out = np.zeros((len(rows), len(dets)))
        if not others:
            return out
        ioa = box_intersection_batch(pred[others], dets) / np.maximum(box_area(dets), 1e-9)[None, :]
        order = np.argsort(-ioa, axis=0)
        first, second = ioa[order[0], np.arange(len(dets))], np.zeros(len(dets))
        if len(others) > 1:
            second = ioa[order[1], np.arange(len(dets))]
        owner = np.asarray(others)[order[0]]
        for m, i in enumerate(rows):
            out[m] = np.where(owner == i, second, first)
        return out

    def _correct(self, matches, pred, boxes, scores) -> None:
        if not matches:
            return
        c = self.config
        rows, full = [], []
        for i, j, hyp in matches:
            t = self._tracks[i]
            p = pred[i]
            t.full_box = complete(boxes[j], hyp, (p[2] - p[0], p[3] - p[1]))
            if hyp == FULL:  # a box much shorter than the prediction is a part that failed its part test
                t.full_box = bound_shrink(t.full_box, p, c.max_shrink)
            t.box = boxes[j].astype(np.float32)
            t.score = float(scores[j])
            t.hits += 1
            t.misses = 0
            t.det_index = int(j)
            if t.state is TrackState.LOST:
                t.state = TrackState.CONFIRMED
            rows.append(i)
            full.append(t.full_box)
        self._kf.update(rows, np.array(full))

    def _lost_budget(self) -> float:
        """Frames a lost track may go unmatched: ``max_misses`` (at 10 fps) at the stream's frame rate."""
        return self.config.max_misses * self.config.rate_scale

    def _report(self) -> list[Track]:
        out = [t.as_track() for t in self._tracks if t.state is TrackState.CONFIRMED]
        return sorted(out, key=lambda tr: tr.id)

    def _drop(self, dead: set[int]) -> None:
        if not dead:
            return
        for i in sorted(dead):
            t = self._tracks[i]
            if t.has_id:
                self.removed_ids.append(t.id)
            t.state = TrackState.REMOVED
        self.removed_ids.sort()
        keep = np.array([i not in dead for i in range(len(self._tracks))], dtype=bool)
        self._tracks = [t for t, k in zip(self._tracks, keep) if k]
        self._kf.keep(keep)

    def _birth(self, boxes: np.ndarray, scores: np.ndarray) -> None:
        self._kf.add(boxes)
        for b, s in zip(boxes, scores):
            t = _Record(box=b.astype(np.float32), score=float(s), full_box=b.copy())
            if self.config.min_hits <= 1:
                self._confirm(t)
            self._tracks.append(t)

    def _confirm(self, t: _Record) -> None:
        t.id = self._next_id
        self._next_id += 1
        t.state = TrackState.CONFIRMED
