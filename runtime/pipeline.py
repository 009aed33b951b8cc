"""One object composing the runtime's stages, for ``hoe-infer`` and for a robot's own Python code.

    pipe = Pipeline("parthoe_s.onnx", detector="yolox_nano.onnx", config=PipelineConfig(fps=30))
    for frame in frames:
        result = pipe.process(frame)      # FrameResult: one PersonResult per reported track

Each stage comes in through a small interface, never by its type: the person source is any
``runtime.types.PersonSource`` (a detector from ``runtime.detect.load.load_detector``, ``ExternalBoxes``, a
robot's own perception) or the path of a detector file; the HOE model is a ``HoeEstimator`` (on any
``runtime.engine.session.Session``) or the path of a Part-HOE file.

Per frame:
1. detect: the person source on every ``detect_every``-th frame; on the frames in between the tracker
   propagates its tracks (constant-velocity prediction);
2. track: ``Tracker.update`` / ``propagate``; the smoothers of ``removed_ids`` are dropped;
3. crop: the reported tracks the HOE schedule picks for this frame (``hoe_schedule``, a ``HoeSchedule``:
   every track by default; every k-th frame, round-robin, largest filter uncertainty first, or the followed
   person every frame and the others round-robin), at most ``max_crops`` of them by round-robin (the tracks
   whose last estimate is oldest go first, newborn tracks before all), are cut into ONE batch by the
   estimator, at its own input size and normalisation;
4. hoe: ONE model call for the whole batch;
5. smooth: per track, the heading smoother ``temporal`` names (runtime/heading/temporal_filters.py: the paper's
   confidence gate over the last ``gate_window`` estimates always runs, for ``gated_deg``; the filter behind it
   gives ``smoothed_deg`` and its 1-sigma ``smoothed_std_deg``); it is created when the track is first
   reported and dropped when the tracker removes the track, so an ID never inherits another person's history.
   A track without an estimate this frame (round-robin skip, invalid box, or lost by the tracker for a
   while) coasts its filter, which keeps every filter stepping once per frame (dt = 1 / fps).
   With ``walk_cue`` (and the robot stage's geometry), the positions of the boxes seen this frame (depth or
   feet) also give each track's walking direction (runtime/robot/walking.py), which the grid filter multiplies in.

6. robot (optional, ``robot=RobotFrame(CameraGeometry(...), FollowConfig(...))``): each person's position,
   bearing, heading and follow pose in the robot's frame, and the followed person (runtime/robot/frame.py).

Per person flags: ``cut_by_edge`` (the box touches the frame border: partial observation),
``box_predicted`` (no detection this frame: the box is the tracker's prediction), ``no_estimate_this_frame``
(no HOE run for this person: ``deg``, ``deg_continuous``, ``confidence`` and ``gated_deg`` are null),
``coasting`` (``smoothed_deg`` is a prediction with no new measurement), ``below_min_confidence`` (an
estimate was made but its confidence is under ``min_confidence``), ``invalid_estimate`` (the model ran on the
crop but its output was NaN or infinite: treated as no estimate, the track and its filter go on).

The detector and HOE sessions share one onnxruntime thread pool when the Pipeline builds them
(``shared_pool``; why and its caveat: runtime/engine/session.py). ``timer`` holds the mean time per stage. Apart
from that pool there is no global state: two Pipelines are two independent streams.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from runtime.detect.load import check_detector_file, load_detector
from runtime.engine import AutoRun
from runtime.errors import HoeError
from runtime.heading.temporal_filters import (
    DEFAULT_TEMPORAL,
    TEMPORAL_FILTERS,
    HeadingSmoother,
    grid_settings,
    make_smoother,
)
from runtime.hoe.crop import cut_by_edge_mask
from runtime.hoe.estimator import HoeEstimator
from runtime.hoe.schedule import (
    DEFAULT_HOE_SCHEDULE,
    FrameBudget,
    HoeSchedule,
    ScheduleState,
    choose_round_robin,
    parse_schedule,
)
from runtime.robot.frame import RobotFrame
from runtime.robot.walking import WalkingDirections
from runtime.timing import StageTimer
from runtime.track.tracker import Tracker, TrackerConfig
from runtime.types import Detections, Estimate, Frame, FrameResult, PersonResult, PersonSource, Track

STAGES = ("detect", "track", "crop", "hoe", "smooth")


@dataclass
class PipelineConfig:
    """Settings of one Pipeline. Defaults follow the specs (YOLOX NMS 0.45, ByteTrack thresholds,
    the paper's gate window of 5)."""

    detect_every: int = 1  # run the detector on every k-th frame; track-propagate in between
    score_thr: float = 0.5  # a detection at or above this starts or continues a track (ByteTrack high)
    low_score_thr: float = 0.1  # detections in [low, high) only keep existing tracks alive; detector floor
    nms_thr: float = 0.45  # detector NMS IoU
    max_crops: int | None = None  # HOE budget: crops per frame (round-robin across tracks); None = all
    # which persons get HOE on a frame (parse_schedule: all, every:K, rr:N, uncertain:N, follow:N); the others
    # are predicted by their filter. Default all (every frame): a fixed every:3 lags fast turns (bench/README.md,
    # section HOE rate)
    hoe_schedule: str = DEFAULT_HOE_SCHEDULE
    # frame budget (runtime/hoe/schedule.py): detector rate and crops a frame chosen from measured stage times,
    # follow target first; replaces detect_every and hoe_schedule; None = off
    target_fps: float | None = None
    # the heading filter (runtime/heading/temporal_filters.py): "grid" (the model's 72 bins, every frame), "kalman"
    # (every frame's angle), "delayed" (the gate's pick with its age), "paper" (the pick as if current)
    temporal: str = DEFAULT_TEMPORAL
    # the walking direction as a heading cue in the grid filter (runtime/robot/walking.py): needs the robot stage
    # (camera geometry) and a camera that does not move or frames that carry the robot's odometry (Frame.odom);
    # off by default (docs/robot_frame.md, section "The walking cue")
    walk_cue: bool = False
    gate_window: int = 5  # the confidence gate keeps the best of the last N estimates
    min_confidence: float = 0.0  # estimates below this are never used by the gate
    fps: float = 10.0  # the source frame rate: the Kalman filters' dt = 1 / fps
    match_iou: float | None = None  # tracker gate override; None: the tracker's default (docs/tracking.md)
    max_misses: int | None = None  # frames a lost track survives without a detection; None: tracker default
    min_hits: int | None = None  # matches before a new track is confirmed and gets its ID; None: default (2)
    recover_max_misses: int | None = None  # the tracker's recovery stage for tracks lost fewer frames than this
    #   (background-subtraction boxes, sparse scenes with pillars: 10); None: the default, off (docs/tracking.md)
    recover_dist: float | None = None  # its gate in box heights; None: the tracker's 0.2 (background-subtraction
    #   boxes: 0.4, docs/tracking.md)
    kalman_meas_std_deg: float = 10.0  # heading measurement noise at confidence 1 (grows as 1/conf)
    kalman_accel_std_deg: float = 200.0  # white angular acceleration (deg/s^2): how fast a person may turn
    kalman_gate_chi2: float | None = None  # e.g. 3.84: damp single-frame flips; None: off ("kalman": 6.63)
    shared_pool: bool = True  # detector + HOE on onnxruntime's process-wide thread pool (runtime/engine/session.py)
    threads: int | None = None  # threads per engine (None: one per core); fewer helps on a CPU shared with others
    max_batch: int = 8  # most crops per HOE model call: memory stays bounded in a crowd; warm-up runs sizes 1..this
    detect_ahead: bool = False  # run_stream reads and detects frame t+1 in a worker thread during frame t's HOE

    def __post_init__(self) -> None:
        if self.detect_every < 1:
            raise HoeError(f"detect_every must be >= 1, got {self.detect_every}")
        if self.max_crops is not None and self.max_crops < 1:
            raise HoeError(f"max_crops must be >= 1 (or None for all persons), got {self.max_crops}")
        if not self.fps > 0:
            raise HoeError(f"fps must be > 0, got {self.fps}")
        if not 0.0 <= self.low_score_thr <= self.score_thr <= 1.0:
            raise HoeError(f"need 0 <= low_score_thr <= score_thr <= 1, got {self.low_score_thr}, "
                           f"{self.score_thr}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise HoeError(f"min_confidence must be in [0, 1], got {self.min_confidence}")
        parse_schedule(self.hoe_schedule)
        if self.target_fps is not None and not (self.target_fps > 0 and math.isfinite(self.target_fps)):
            raise HoeError(f"target_fps must be a positive number of frames per second, got {self.target_fps}")
        if self.target_fps is not None and self.detect_ahead:
            raise HoeError("target_fps decides the detector's frames while running: use it without detect_ahead")
        if self.temporal not in TEMPORAL_FILTERS:
            raise HoeError(f"temporal must be one of {', '.join(TEMPORAL_FILTERS)}, got {self.temporal!r}")
        if self.walk_cue and self.temporal != "grid":
            raise HoeError(f"the walking cue is used by the grid filter only: use temporal='grid' with it, not "
                           f"{self.temporal!r}")
        if self.max_batch < 1:
            raise HoeError(f"max_batch must be >= 1, got {self.max_batch}")
        if self.threads is not None and self.threads < 1:
            raise HoeError(f"threads must be >= 1 (or None for one per core), got {self.threads}")


class Pipeline:
    """Person source -> tracker -> batched crops -> HOE -> per-track smoothing (see the module docstring)."""

    def __init__(self, hoe_model: str | Path | HoeEstimator, detector: str | Path | PersonSource,
                 device: str = "cpu", config: PipelineConfig | None = None, warn_untrained: bool = True,
                 robot: RobotFrame | None = None, robot_later: bool = False):
        """``robot_later``: the robot stage is set afterwards (``pipe.robot = ...``: the ROS node, once camera_info
        arrives); until then ``walk_cue`` gives no cue."""
        self.config = config or PipelineConfig()
        c = self.config
        self.device = device
        if isinstance(detector, (str, Path)):
            check_detector_file(detector)  # both files' kinds before either engine opens (or probes) one
        # --device auto: the HOE file's choice first, the detector's on the engines it leaves, one line for both
        auto_run = AutoRun() if device == "auto" else None
        if isinstance(hoe_model, (str, Path)):
            hoe_model = HoeEstimator(hoe_model, device=device, shared_pool=c.shared_pool,
                                     warn_untrained=warn_untrained, threads=c.threads, max_batch=c.max_batch,
                                     auto_run=auto_run)
        self.estimator: HoeEstimator = hoe_model
        # the heading filter's settings the model's metadata asks for (export/filter_calibration.py; none: defaults)
        session = getattr(hoe_model, "session", None)
        self._filter_kw = grid_settings(session.metadata()) if hasattr(session, "metadata") else {}
        if detector is None:
            raise HoeError("a person source is needed: a person detector model (--detector) or a boxes file "
                           "(--boxes)")
        if isinstance(detector, (str, Path)):
            detector = load_detector(detector, score_thr=c.low_score_thr, nms_thr=c.nms_thr, device=device,
                                     shared_pool=c.shared_pool, threads=c.threads, auto_run=auto_run)
        if auto_run is not None and auto_run.line():
            print(auto_run.line(), file=sys.stderr, flush=True)
        if not isinstance(detector, PersonSource):
            raise HoeError(f"the person source must be a detector file or a PersonSource (called with a Frame, "
                           f"returning Detections; with a warmup method), got {type(detector).__name__}")
        self.source: PersonSource = detector
        self.robot = robot  # the robot-frame stage (camera geometry, follow target), when given
        if c.walk_cue and robot is None and not robot_later:
            raise HoeError("the walking cue needs the camera's geometry: give the robot frame (--camera-info FILE and "
                           "--camera-height M, docs/robot_frame.md)")
        # per-track walking directions for the grid filter's cue (None: off)
        self.walking = WalkingDirections(dt=1.0 / c.fps) if c.walk_cue else None
        self._odom_seen = False  # a frame has carried the robot's odometry pose (Frame.odom)
        overrides = {k: v for k, v in (("match_iou", c.match_iou), ("max_misses", c.max_misses),
                                       ("min_hits", c.min_hits), ("recover_max_misses", c.recover_max_misses),
                                       ("recover_dist", c.recover_dist))
                     if v is not None}
        self.tracker = Tracker(TrackerConfig(high_thr=c.score_thr, low_thr=c.low_score_thr, frame_rate=c.fps),
                               **overrides)
        self._smoothers: dict[int, HeadingSmoother] = {}
        self._last_estimated: dict[int, int] = {}
        self.schedule: HoeSchedule = parse_schedule(c.hoe_schedule)  # replaceable by any HoeSchedule
        self._target_id: int | None = None  # the robot stage's followed person, last frame
        self.budget = FrameBudget(c.target_fps) if c.target_fps else None
        self._process_end: float | None = None  # when the last process() returned (the budget's between-frames time)
        self.timer = StageTimer()
        self.frames = 0  # frames processed
        self.hoe_calls = 0  # model calls made (at most one per frame)
        self.crops = 0  # crops estimated
        self.seen_ids: set[int] = set()  # every track id reported so far
        self.last_estimates: dict[int, Estimate | None] = {}  # the last frame's estimates by track id (benchmarks)

    @property
    def trained(self) -> bool:
        """False for a random-init model: its orientations are meaningless."""
        return self.estimator.trained

    def state_sizes(self) -> dict[str, int]:
        """Sizes of the per-track state, for monitoring a long run: every ``per_track_*`` table must stay within
        ``tracks_alive`` (the tracker's confirmed tracks, reported or lost), or state is leaking."""
        return {"tracks_alive": len(self.tracker.active_ids), "per_track_smoothers": len(self._smoothers),
                "per_track_last_estimated": len(self._last_estimated),
                "per_track_walks": len(self.walking) if self.walking is not None else 0}

    def warmup(self, frame_hw: tuple[int, int] = (480, 640), runs: int = 2) -> None:
        """Warm both models up (the first runs of an engine are slow; OpenVINO compiles the likely person
        counts now, not mid-stream), then clear the timers. Touches no tracking state."""
        self.source.warmup(frame_hw, runs)
        largest = self.estimator.max_batch or self.config.max_batch
        if self.config.max_crops:
            largest = min(largest, self.config.max_crops)
        self.estimator.warmup(range(1, largest + 1), runs)
        self.timer.reset()

    def detects_on(self, ordinal: int) -> bool:
        """Whether the ``ordinal``-th frame this Pipeline processes (0-based) gets the person source."""
        return ordinal % self.config.detect_every == 0

    def process(self, frame: Frame, detections: Detections | None = None) -> FrameResult:
        """Run every stage on one frame and return its result (an empty person list is valid).

        ``detections``: the person source's answer for this frame when the caller already ran it (run_stream's
        detect-ahead worker); only used on a frame ``detects_on``, where the source is then not called again."""
        c, timer = self.config, self.timer
        t_frame = time.perf_counter()
        spent0 = (timer.total_s.get("detect", 0.0), timer.total_s.get("hoe", 0.0))
        plan = self.budget.plan(len(self.tracker.active_ids)) if self.budget else None
        run_detector = self.budget.detect_now(plan) if plan else self.detects_on(self.frames)
        if run_detector and detections is not None:
            dets = detections
        elif run_detector:
            with timer.measure("detect"):
                dets = self.source(frame)
        with timer.measure("track"):
            tracks: list[Track] = self.tracker.update(dets) if run_detector else self.tracker.propagate()
            for tid in self.tracker.removed_ids:
                self._smoothers.pop(tid, None)
                self._last_estimated.pop(tid, None)
            if self.walking is not None:
                self.walking.drop(self.tracker.removed_ids)

        with timer.measure("crop"):
            ids = [t.id for t in tracks]
            state = ScheduleState(self.frames, self._last_estimated, {
                i: (self._smoothers[i].std_deg if i in self._smoothers else None) for i in ids}, self._target_id)
            run_hoe = plan is None or self.budget.hoe_now(plan)
            schedule = self.schedule if plan is None or plan.crops is None or not run_hoe else \
                self.budget.schedule_for(plan)
            chosen = set(choose_round_robin(sorted(schedule.choose(ids, state)), self._last_estimated,
                                            c.max_crops)) if run_hoe else set()
            to_crop = [t for t in tracks if t.id in chosen]
            batch = self.estimator.crop(frame.image, np.array([t.box for t in to_crop], np.float32).reshape(-1, 4))
        estimates: dict[int, Estimate | None] = {}  # None: the model's output for this crop was not usable
        if len(batch.kept):
            with timer.measure("hoe"):
                ests = self.estimator.estimate(batch.images)
            self.hoe_calls += 1
            self.crops += len(ests)
            for k, est in zip(batch.kept, ests):
                estimates[to_crop[int(k)].id] = est

        self.last_estimates = estimates
        with timer.measure("smooth"):
            cut = cut_by_edge_mask(np.array([t.box for t in tracks], np.float64).reshape(-1, 4),
                                   frame.image.shape[:2])
            walks = (self._walks(tracks, frame.image.shape[:2], frame.odom, frame.depth)
                     if self.walking is not None and self.robot is not None else {})
            persons = [self._person(t, estimates.get(t.id), bool(k), t.id in estimates, walks.get(t.id))
                       for t, k in zip(tracks, cut)]
            reported = {t.id for t in tracks}
            for tid, smoother in self._smoothers.items():  # lost (unreported) tracks: keep time moving
                if tid not in reported:
                    smoother.coast()
        self.frames += 1
        self.seen_ids.update(reported)
        result = FrameResult(frame=frame.index, time_s=frame.time_s, persons=persons, stamp_ns=frame.stamp_ns,
                             frame_id=frame.frame_id)
        if self.robot is not None:
            with timer.measure("robot"):
                self.robot.apply(result, frame.image.shape[:2], self.tracker.active_ids, depth=frame.depth)
            self._target_id = result.target_id
        if self.budget is not None:
            d_ms = 1e3 * (timer.total_s.get("detect", 0.0) - spent0[0])
            h_ms = 1e3 * (timer.total_s.get("hoe", 0.0) - spent0[1])
            total_ms = 1e3 * (time.perf_counter() - t_frame)
            between = 0.0 if self._process_end is None else 1e3 * (t_frame - self._process_end)
            if between > 0.5 * self.budget.budget_ms:  # the source was waiting for its next frame: not work
                between = 0.0
            self.budget.observe(d_ms if run_detector else None, h_ms, len(estimates),
                                total_ms - d_ms - h_ms + between)
            result.ran = {"detect": bool(run_detector), "crops": len(estimates), "detect_every": plan.detect_every,
                          "crop_budget": plan.crops, "hoe_every": round(plan.hoe_every, 2)}
            self._process_end = time.perf_counter()
        return result

    def _walks(self, tracks: list[Track], frame_hw: tuple[int, int], odom, depth) -> dict:
        """This frame's walking cues (runtime/robot/walking.py) from the positions of the boxes the detector saw
        (from depth where the robot stage reads it, else the feet; a predicted box gives none: its motion is the
        tracker's own), in the odometry frame when the frame has the robot's pose (once a frame has had one, a
        frame without gives no positions)."""
        ground, ray_yaw = self.robot.walk_positions([t.box for t in tracks], frame_hw, depth)
        ground[[t.misses > 0 for t in tracks]] = np.nan
        frame_yaw = 0.0
        if odom is not None:  # into the odometry frame, which does not move with the robot (walking.py docstring)
            if not self._odom_seen:  # the histories so far are in the robot frame: not comparable
                self.walking.clear()
            self._odom_seen = True
            c, s = math.cos(odom.yaw), math.sin(odom.yaw)
            ground = ground @ np.array([[c, s], [-s, c]]) + np.array([odom.x, odom.y])
            frame_yaw = odom.yaw
        elif self._odom_seen:  # odometry missing on this frame: its positions are in another frame
            ground[:] = np.nan
        return self.walking.observe(self.frames, [t.id for t in tracks], ground, ray_yaw, frame_yaw)

    def _person(self, track: Track, est: Estimate | None, cut: bool, ran: bool, walk=None) -> PersonResult:
        c = self.config
        smoother = self._smoothers.get(track.id)
        if smoother is None:
            smoother = make_smoother(c.temporal, window=c.gate_window, min_confidence=c.min_confidence,
                                     dt=1.0 / c.fps, meas_std_deg=c.kalman_meas_std_deg,
                                     accel_std_deg=c.kalman_accel_std_deg, gate_chi2=c.kalman_gate_chi2,
                                     bins=self.estimator.meta.bins, bin_offset_deg=self.estimator.meta.bin_offset_deg,
                                     **self._filter_kw)
            self._smoothers[track.id] = smoother
        flags = ["cut_by_edge"] if cut else []
        if track.misses > 0:
            flags.append("box_predicted")
        p = PersonResult(id=track.id, box=tuple(float(v) for v in track.box), score=float(track.score),
                         cut_by_edge=cut, flags=flags)
        if est is None:
            p.smoothed_deg = smoother.coast(walk)
            # the gate's pick among its window (older than this frame; gated_age says how old): on the frames a
            # schedule gives no HOE the robot stage still has a gated heading, "heading_stale" only when the
            # window holds none
            p.gated_deg = smoother.gate.pick_deg
            if ran:  # the model ran on this crop but gave no usable output (NaN, inf)
                flags.append("invalid_estimate")
            flags += ["no_estimate_this_frame", "coasting"]
            self._filter_state(p, smoother)
            return p
        self._last_estimated[track.id] = self.frames
        p.deg, p.deg_continuous, p.confidence = est.deg, est.deg_continuous, est.confidence
        if est.confidence < c.min_confidence:
            flags.append("below_min_confidence")
        # the gate sees the continuous angle: it is stable between bins and across 355/0 (estimator doc)
        p.gated_deg, p.smoothed_deg = smoother.update(est.deg_continuous, est.confidence, est.probs, walk)
        if p.gated_deg is None:
            flags.append("coasting")
        self._filter_state(p, smoother)
        return p

    @staticmethod
    def _filter_state(p: PersonResult, smoother: HeadingSmoother) -> None:
        """What the robot-frame stage needs besides the angles: the filter's spread and the gate's pick."""
        p.smoothed_std_deg = smoother.std_deg if p.smoothed_deg is not None else None
        p.gated_confidence = smoother.gate.pick_conf
        p.gated_age = smoother.gate.pick_age
