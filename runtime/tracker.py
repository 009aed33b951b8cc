"""Stable person IDs across frames: ByteTrack-style two-stage IoU association with a Kalman box filter.

Per tracked person, a constant-velocity Kalman filter (filterpy) on the box, as ByteTrack/DeepSORT:
state (cx, cy, a, h, vcx, vcy, va, vh) with a = w/h, one step per frame, measurement (cx, cy, a, h). Noise
standard deviations scale with the box height h, so one setting works for near and far people:
process pos h/20 (a: 1e-2), vel h/160 (a: 1e-5); measurement h/20 (a: 0.1); at birth pos 2h/20, vel 10h/160.

Each ``update(dets)`` (a frame where the detector ran):
1. every track is predicted one frame (a lost track's height velocity is zeroed first, as ByteTrack does,
   so a coasting box does not keep growing or shrinking);
2. high-score detections (score >= high_thr) are matched to all tracks, Hungarian on 1 - IoU between the
   predicted box and the detection (scipy ``linear_sum_assignment``), pairs with IoU < match_iou rejected;
3. low-score detections (low_thr <= score < high_thr) are matched to the tracks still unmatched, with the
   stricter IoU >= low_match_iou: they keep an occluded or blurred person's track alive but never start one;
4. an unmatched high-score detection starts a new track; a track gets its ID once it has ``min_hits``
   matches in a row (an unconfirmed track that misses a detector frame is dropped silently, so one-frame
   false positives do not use up IDs);
5. a track without a match for more than ``max_misses`` consecutive frames ends; its ID is listed in
   ``removed_ids`` (so the caller can drop per-track state such as orientation filters).

``propagate()`` is for frames where the detector is skipped (detect every k-th frame): every track is
predicted one frame and the tracks that were matched at the last detector frame are reported with the
Kalman-predicted box. Frames handled by ``propagate()`` count as misses (``Track.misses``), so a
track's lifetime is in frames whatever k is.

Reported boxes are the matched detector boxes (the crop should follow what the detector saw); the
Kalman estimate is only used to coast. IDs start at 1 for each Tracker and are never reused; there is no
class-level state, so two trackers (two streams) never share IDs. Not done (by choice): ByteTrack's
score fusion in the cost, duplicate-track removal, aspect-ratio filtering of detections.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.optimize import linear_sum_assignment

from runtime.types import Detections, Track

STD_POS = 1.0 / 20.0  # ByteTrack _std_weight_position
STD_VEL = 1.0 / 160.0  # ByteTrack _std_weight_velocity
_INFEASIBLE = 1e6  # assignment cost of a pair under the IoU threshold


def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of every xyxy box in ``a`` (M, 4) with every box in ``b`` (K, 4) -> (M, K)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(1, -1, 4)
    iw = np.clip(np.minimum(a[..., 2], b[..., 2]) - np.maximum(a[..., 0], b[..., 0]), 0, None)
    ih = np.clip(np.minimum(a[..., 3], b[..., 3]) - np.maximum(a[..., 1], b[..., 1]), 0, None)
    inter = iw * ih
    area_a = np.clip(a[..., 2] - a[..., 0], 0, None) * np.clip(a[..., 3] - a[..., 1], 0, None)
    area_b = np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None)
    union = area_a + area_b - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def associate(track_boxes: np.ndarray, det_boxes: np.ndarray, min_iou: float):
    """Hungarian matching on 1 - IoU. Returns (pairs [(track i, det j)], unmatched tracks, unmatched dets).

    Pairs under ``min_iou`` get a prohibitive cost, so the assignment first maximises the number of
    acceptable pairs and never trades a good pair for a forced bad one; they are then rejected.
    """
    n_t, n_d = len(track_boxes), len(det_boxes)
    if n_t == 0 or n_d == 0:
        return [], list(range(n_t)), list(range(n_d))
    iou = iou_matrix(track_boxes, det_boxes)
    cost = np.where(iou >= min_iou, 1.0 - iou, _INFEASIBLE)
    rows, cols = linear_sum_assignment(cost)
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if iou[i, j] >= min_iou]
    mt = {i for i, _ in pairs}
    md = {j for _, j in pairs}
    return pairs, [i for i in range(n_t) if i not in mt], [j for j in range(n_d) if j not in md]


def box_to_xyah(box) -> np.ndarray:
    x1, y1, x2, y2 = (float(v) for v in box)
    h = y2 - y1
    return np.array([0.5 * (x1 + x2), 0.5 * (y1 + y2), (x2 - x1) / h, h])


def xyah_to_box(xyah) -> np.ndarray:
    cx, cy, a, h = (float(v) for v in xyah[:4])
    h = max(h, 1.0)  # a long coast must not produce an empty or inverted box
    w = max(a, 1e-3) * h
    return np.array([cx - 0.5 * w, cy - 0.5 * h, cx + 0.5 * w, cy + 0.5 * h], dtype=np.float32)


def make_box_filter(box) -> KalmanFilter:
    """The ByteTrack constant-velocity filter, started at a detection with zero velocity."""
    kf = KalmanFilter(dim_x=8, dim_z=4)
    kf.F = np.eye(8)
    kf.F[:4, 4:] = np.eye(4)
    kf.H = np.eye(4, 8)
    z = box_to_xyah(box)
    kf.x = np.concatenate([z, np.zeros(4)]).reshape(8, 1)
    h = z[3]
    std = [2 * STD_POS * h, 2 * STD_POS * h, 1e-2, 2 * STD_POS * h,
           10 * STD_VEL * h, 10 * STD_VEL * h, 1e-5, 10 * STD_VEL * h]
    kf.P = np.diag(np.square(std))
    return kf


def _process_noise(h: float) -> np.ndarray:
    std = [STD_POS * h, STD_POS * h, 1e-2, STD_POS * h, STD_VEL * h, STD_VEL * h, 1e-5, STD_VEL * h]
    return np.diag(np.square(std))


def _measurement_noise(h: float) -> np.ndarray:
    return np.diag(np.square([STD_POS * h, STD_POS * h, 1e-1, STD_POS * h]))


@dataclass
class _TrackState:
    """Internal state of one track (the caller sees copies as runtime.types.Track)."""

    kf: KalmanFilter
    box: np.ndarray  # last reported box: the matched detection, or the KF prediction when coasting
    score: float
    id: int | None = None  # given on confirmation (min_hits matches in a row)
    age: int = 1
    hits: int = 1
    misses: int = 0  # consecutive frames (update or propagate) without a match
    det_misses: int = 0  # consecutive detector frames (update) without a match

    def predict(self) -> None:
        if self.det_misses > 0:
            self.kf.x[7, 0] = 0.0  # lost: freeze the height velocity (ByteTrack)
        h = max(float(self.kf.x[3, 0]), 1.0)
        self.kf.predict(Q=_process_noise(h))
        self.age += 1

    def predicted_box(self) -> np.ndarray:
        return xyah_to_box(self.kf.x[:, 0])

    def correct(self, box: np.ndarray, score: float) -> None:
        h = max(float(self.kf.x[3, 0]), 1.0)
        self.kf.update(box_to_xyah(box), R=_measurement_noise(h))
        self.box = np.asarray(box, dtype=np.float32).copy()
        self.score = float(score)
        self.hits += 1
        self.misses = 0
        self.det_misses = 0

    def as_track(self) -> Track:
        return Track(id=int(self.id), box=self.box.copy(), score=self.score, age=self.age, hits=self.hits,
                     misses=self.misses)


class Tracker:
    """Per-stream person tracker (see the module docstring). One instance per video / camera."""

    def __init__(self, high_thr: float = 0.5, low_thr: float = 0.1, match_iou: float = 0.3,
                 max_misses: int = 30, min_hits: int = 1, low_match_iou: float = 0.5):
        if not 0.0 <= low_thr <= high_thr:
            raise ValueError(f"need 0 <= low_thr <= high_thr, got {low_thr}, {high_thr}")
        self.high_thr = float(high_thr)
        self.low_thr = float(low_thr)
        self.match_iou = float(match_iou)
        self.low_match_iou = float(low_match_iou)
        self.max_misses = int(max_misses)
        self.min_hits = max(1, int(min_hits))
        self._tracks: list[_TrackState] = []
        self._next_id = 1
        self.removed_ids: list[int] = []

    def update(self, dets: Detections) -> list[Track]:
        """One detector frame. Returns the confirmed tracks matched this frame (misses == 0), by ID."""
        self.removed_ids = []
        for t in self._tracks:
            t.predict()
        boxes = np.asarray(dets.boxes, dtype=np.float64).reshape(-1, 4)
        scores = np.asarray(dets.scores, dtype=np.float64).reshape(-1)
        with np.errstate(invalid="ignore"):  # degenerate or non-finite boxes are ignored
            valid = np.isfinite(boxes).all(axis=1) & (boxes[:, 2] > boxes[:, 0]) & (boxes[:, 3] > boxes[:, 1])
        high = np.flatnonzero(valid & (scores >= self.high_thr))
        low = np.flatnonzero(valid & (scores >= self.low_thr) & (scores < self.high_thr))
        pred = np.array([t.predicted_box() for t in self._tracks]).reshape(-1, 4)

        pairs, rest_t, rest_high = associate(pred, boxes[high], self.match_iou)
        matched = [(ti, high[dj]) for ti, dj in pairs]
        pairs2, rest_t2, _ = associate(pred[rest_t], boxes[low], self.low_match_iou)
        matched += [(rest_t[ti], low[dj]) for ti, dj in pairs2]
        unmatched = [rest_t[i] for i in rest_t2]

        for ti, dj in matched:
            t = self._tracks[ti]
            t.correct(boxes[dj], scores[dj])
            if t.id is None and t.hits >= self.min_hits:
                t.id = self._take_id()
        dead = set()
        for ti in unmatched:
            t = self._tracks[ti]
            t.misses += 1
            t.det_misses += 1
            t.box = t.predicted_box()
            if t.id is None or t.misses > self.max_misses:
                dead.add(ti)
        self._drop(dead)
        for dj in rest_high:
            self._birth(boxes[high[dj]], scores[high[dj]])
        return self._report()

    def propagate(self) -> list[Track]:
        """A frame without detection: coast every track one frame; report those matched at the last
        detector frame, with the Kalman-predicted box (``misses`` = frames since that match)."""
        self.removed_ids = []
        dead = set()
        for i, t in enumerate(self._tracks):
            t.predict()
            t.misses += 1
            t.box = t.predicted_box()
            if t.id is not None and t.misses > self.max_misses:
                dead.add(i)
        self._drop(dead)
        return self._report()

    @property
    def active_ids(self) -> list[int]:
        """IDs of every confirmed track still alive (reported or lost)."""
        return sorted(t.id for t in self._tracks if t.id is not None)

    def _report(self) -> list[Track]:
        out = [t.as_track() for t in self._tracks if t.id is not None and t.det_misses == 0]
        return sorted(out, key=lambda tr: tr.id)

    def _drop(self, dead: set[int]) -> None:
        self.removed_ids += sorted(self._tracks[i].id for i in dead if self._tracks[i].id is not None)
        self._tracks = [t for i, t in enumerate(self._tracks) if i not in dead]

    def _birth(self, box: np.ndarray, score: float) -> None:
        t = _TrackState(kf=make_box_filter(box), box=np.asarray(box, np.float32).copy(), score=float(score))
        if self.min_hits <= 1:
            t.id = self._take_id()
        self._tracks.append(t)

    def _take_id(self) -> int:
        i = self._next_id
        self._next_id += 1
        return i
