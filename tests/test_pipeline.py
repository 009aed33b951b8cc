"""Pipeline composition: one batched HOE call per frame, round-robin budget, per-track smoothers,
skipped detection frames, shared thread pool, wrong model kinds. Uses a random-init tiny model.

In-process Pipelines here use ``shared_pool=False``: onnxruntime's global pool is process-wide and, once
made, breaks every later per-session-threads session of the pytest process (other test files). The
shared pool itself runs end to end in the CLI tests (subprocesses)."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from runtime.detect.boxes import ExternalBoxes
from runtime.engine.session import Session, make_session
from runtime.errors import HoeError
from runtime.hoe.crop import crop_batch, cut_by_edge_mask
from runtime.hoe.estimator import HoeEstimator
from runtime.hoe.schedule import (
    EveryKth,
    FollowFirst,
    FrameBudget,
    MostUncertain,
    ScheduleState,
    choose_round_robin,
    parse_schedule,
)
from runtime.pipeline import Pipeline, PipelineConfig, StageTimer
from runtime.types import Frame, PersonSource

from conftest import REPO, STUB_PERSON_BOX, RecordingSession, small_video_frame

THREE = [[20, 40, 80, 200], [120, 30, 180, 210], [220, 50, 290, 220]]  # static, far apart (IoU 0)


def frames_of(n, hw=(240, 320)):
    """n frames with three differently coloured rectangles at THREE (so their crops differ)."""
    out = []
    for i in range(n):
        img = np.full((*hw, 3), 50, np.uint8)
        for k, (x1, y1, x2, y2) in enumerate(THREE):
            img[y1:y2, x1:x2] = (60 + 70 * k, 200 - 60 * k, 90 + 40 * k)
        out.append(Frame(image=img, index=i, time_s=i / 10))
    return out


def boxes_file(tmp_path, per_frame: dict[int, list]) -> ExternalBoxes:
    path = tmp_path / "boxes.jsonl"
    path.write_text("".join(json.dumps({"frame": i, "boxes": b}) + "\n" for i, b in per_frame.items()))
    return ExternalBoxes(path)


def cfg(**kw) -> PipelineConfig:
    """Tracks confirmed at their first detection and HOE for every person on every frame, so these tests count
    frames simply; the default birth rule (a second detection first) has its own test,
    test_default_birth_rule_reports_from_the_second_detection."""
    return PipelineConfig(shared_pool=False, **{"min_hits": 1, "hoe_schedule": "all", **kw})


class CountingSession:
    """A Session that wraps another and records the batch size of every run() call."""

    def __init__(self, session):
        self.session = session
        self.batches: list[int] = []

    def run(self, outputs, feeds):
        self.batches.append(int(next(iter(feeds.values())).shape[0]))
        return self.session.run(outputs, feeds)

    def __getattr__(self, name):
        return getattr(self.session, name)


def counting_estimator(path) -> tuple[HoeEstimator, CountingSession]:
    counter = CountingSession(make_session(path))
    assert isinstance(counter, Session)
    return HoeEstimator(path, session=counter, warn_untrained=False), counter


class RecordingSource:
    """A PersonSource around ExternalBoxes that records which frames it was asked for."""

    def __init__(self, boxes: ExternalBoxes):
        self.boxes, self.calls = boxes, []

    def __call__(self, frame):
        self.calls.append(frame.index)
        return self.boxes(frame)

    def warmup(self, frame_hw, runs=2):
        pass


# ------------------------------------------------------------------------------------------ pure helpers


def test_stage_timer_means():
    t = StageTimer()
    t.add("hoe", 0.010)
    t.add("hoe", 0.030)
    t.add("detect", 0.005)
    assert t.mean_ms("hoe") == pytest.approx(20.0) and t.count["hoe"] == 2
    assert t.summary() == {"hoe": (pytest.approx(20.0), 2), "detect": (pytest.approx(5.0), 1)}
    assert t.mean_ms("never") == 0.0
    t.reset()
    assert t.summary() == {}


def test_round_robin_choice_by_hand():
    last: dict[int, int] = {}
    picks = []
    for frame in range(6):
        (chosen,) = choose_round_robin([1, 2, 3], last, 1)
        last[chosen] = frame
        picks.append(chosen)
    assert picks == [1, 2, 3, 1, 2, 3]
    # a newborn id goes before every id that already had an estimate
    assert choose_round_robin([1, 2, 3, 9], {1: 4, 2: 3, 3: 5}, 2) == [2, 9]
    assert choose_round_robin([4, 5], {}, None) == [4, 5]
    assert choose_round_robin([4, 5], {}, 3) == [4, 5]


def cut_by_edge(box, hw):
    return bool(cut_by_edge_mask(box, hw)[0])


def test_cut_by_edge_rule():
    hw = (240, 320)  # margin 2 px: x1 <= 2, y1 <= 2, x2 >= 317, y2 >= 237
    assert not cut_by_edge((3, 3, 316, 236), hw)
    assert cut_by_edge((2, 50, 100, 100), hw) and cut_by_edge((50, 50, 317, 100), hw)
    assert cut_by_edge((50, -10, 100, 100), hw) and cut_by_edge((50, 50, 100, 237), hw)


def test_config_validation():
    with pytest.raises(HoeError, match="detect_every"):
        PipelineConfig(detect_every=0)
    with pytest.raises(HoeError, match="max_crops"):
        PipelineConfig(max_crops=0)


# ------------------------------------------------------------------------------------------ with a model


def test_one_batched_hoe_call_per_frame_matching_single_crops(hoe_model_tiny, tmp_path):
    frames = frames_of(3)
    boxes = boxes_file(tmp_path, {0: THREE, 1: THREE, 2: []})
    est, counter = counting_estimator(hoe_model_tiny)
    pipe = Pipeline(est, boxes, config=cfg(fps=10, temporal="paper"))  # a new Kalman starts at the estimate
    results = [pipe.process(f) for f in frames]
    assert counter.batches == [3, 3]  # one call per frame with persons, all persons in it; none when empty
    assert results[2].persons == [] and pipe.hoe_calls == 2 and pipe.crops == 6
    # second formulation: each box cropped and estimated on its own, by a separate estimator
    ref = HoeEstimator(hoe_model_tiny, warn_untrained=False)
    by_id = {p.id: p for p in results[0].persons}
    assert sorted(by_id) == [1, 2, 3]
    confs = []
    for tid, box in zip((1, 2, 3), THREE):  # boxes have equal scores: tracker IDs follow the file order
        single = crop_batch(frames[0].image, np.array([box], np.float32), ref.normalizer)
        (est,) = ref.estimate(single.images)
        p = by_id[tid]
        assert p.box == tuple(float(v) for v in box)
        assert p.confidence == pytest.approx(est.confidence, abs=1e-5)
        assert p.deg == est.deg and p.deg_continuous == pytest.approx(est.deg_continuous, abs=1e-3)
        assert p.gated_deg == pytest.approx(est.deg_continuous, abs=1e-3)  # first estimate: the gate's pick
        assert p.smoothed_deg == pytest.approx(est.deg_continuous, abs=1e-3)  # a new Kalman starts at it
        confs.append(est.confidence)
    assert len({round(c, 6) for c in confs}) == 3  # the crops really differ, so a mix-up would show


def test_round_robin_budget_one_with_three_persons(hoe_model_tiny, tmp_path):
    n = 9
    boxes = boxes_file(tmp_path, {i: THREE for i in range(n)})
    est, counter = counting_estimator(hoe_model_tiny)
    pipe = Pipeline(est, boxes, config=cfg(max_crops=1, fps=10))
    results = [pipe.process(f) for f in frames_of(n)]
    assert counter.batches == [1] * n
    for i, r in enumerate(results):
        assert [p.id for p in r.persons] == [1, 2, 3]
        for p in r.persons:
            estimated = (i - (p.id - 1)) % 3 == 0  # person k is estimated on frames k-1, k+2, k+5, ...
            if estimated:
                assert p.deg is not None and p.confidence is not None and p.gated_deg is not None
                assert "no_estimate_this_frame" not in p.flags
            else:
                assert p.deg is None and p.deg_continuous is None and p.confidence is None
                assert "no_estimate_this_frame" in p.flags and "coasting" in p.flags
                first_estimate_frame = p.id - 1
                assert (p.smoothed_deg is None) == (i < first_estimate_frame)
                # the gate's pick among its 5-frame window (an estimate every 3rd frame: always one there), older
                # than this frame
                assert (p.gated_deg is None) == (i < first_estimate_frame)
                assert p.gated_deg is None or p.gated_age >= 1
            assert p.smoothed_deg is None or 0.0 <= p.smoothed_deg < 360.0


def test_smoother_dropped_with_the_track_and_a_new_id_starts_fresh(hoe_model_tiny, tmp_path):
    box = THREE[1]
    per_frame = {0: [box], 1: [box], 2: [box], 6: [box], 7: [box]}  # gone for frames 3-5
    pipe = Pipeline(hoe_model_tiny, boxes_file(tmp_path, per_frame),
                    config=cfg(max_misses=2, fps=10, temporal="paper"), warn_untrained=False)
    results = [pipe.process(f) for f in frames_of(8)]
    assert [p.id for p in results[2].persons] == [1]
    assert all(r.persons == [] for r in results[3:6])
    assert 1 not in pipe._smoothers  # removed after more than max_misses frames
    (p,) = results[6].persons
    assert p.id == 2  # never reused
    assert p.smoothed_deg == pytest.approx(p.deg_continuous, abs=1e-3)  # no history inherited from id 1
    assert set(pipe._smoothers) == {2} and pipe.seen_ids == {1, 2}


def test_detect_every_k_propagates_in_between(hoe_model_tiny, tmp_path):
    source = RecordingSource(boxes_file(tmp_path, {i: [THREE[0]] for i in range(7)}))
    assert isinstance(source, PersonSource)
    pipe = Pipeline(hoe_model_tiny, source, config=cfg(detect_every=3, fps=10), warn_untrained=False)
    results = [pipe.process(f) for f in frames_of(7)]
    assert source.calls == [0, 3, 6]
    for i, r in enumerate(results):
        (p,) = r.persons
        assert p.id == 1 and p.deg is not None  # the propagated box is still estimated
        assert ("box_predicted" in p.flags) == (i % 3 != 0)
    assert pipe.timer.count["detect"] == 3 and pipe.timer.count["track"] == 7


def test_cut_by_edge_flag(hoe_model_tiny, tmp_path):
    boxes = boxes_file(tmp_path, {0: [[0, 50, 60, 200], [120, 30, 180, 210]]})
    pipe = Pipeline(hoe_model_tiny, boxes, config=cfg(), warn_untrained=False)
    r = pipe.process(frames_of(1)[0])
    flags = {tuple(p.box): (p.cut_by_edge, "cut_by_edge" in p.flags) for p in r.persons}
    assert flags == {(0.0, 50.0, 60.0, 200.0): (True, True), (120.0, 30.0, 180.0, 210.0): (False, False)}


def test_yolox_stub_detector_path(hoe_model_tiny, yolox_stub_model):
    pipe = Pipeline(hoe_model_tiny, yolox_stub_model, config=cfg(), warn_untrained=False)
    r = pipe.process(Frame(image=small_video_frame(0), index=0, time_s=0.0))
    (p,) = r.persons
    assert p.box == pytest.approx(STUB_PERSON_BOX[:4], abs=0.05) and p.score == pytest.approx(0.9, abs=1e-3)
    assert not pipe.trained


def test_default_pipeline_puts_both_sessions_on_the_shared_pool(hoe_model_tiny, yolox_stub_model):
    """In a fresh process (the pool is process-wide): onnxruntime's own session options say whether a session
    runs on per-session threads; both of the default Pipeline's sessions must not."""
    code = textwrap.dedent(f"""
        from runtime.pipeline import Pipeline
        pipe = Pipeline({str(hoe_model_tiny)!r}, {str(yolox_stub_model)!r}, warn_untrained=False)
        for s in (pipe.estimator.session, pipe.source.session):
            print(s.ort.get_session_options().use_per_session_threads)
    """)
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False"]
    code_off = code.replace("warn_untrained=False)", "warn_untrained=False, "
                            "config=__import__('runtime.pipeline').pipeline.PipelineConfig(shared_pool=False))")
    out = subprocess.run([sys.executable, "-c", code_off], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "True"]


def test_default_birth_rule_reports_from_the_second_detection(hoe_model_tiny, tmp_path):
    """The tracker's defaults (docs/tracking.md): a detection at or above score_thr + 0.2 starts a tentative
    track, confirmed (and given an id) at its second match; a one-frame false detection never gets an id."""
    per_frame = {0: [THREE[0] + [0.9], THREE[2] + [0.9]], 1: [THREE[0] + [0.9]], 2: [THREE[0] + [0.9]],
                 3: [THREE[0] + [0.9], THREE[1] + [0.65]], 4: [THREE[0] + [0.9], THREE[1] + [0.65]]}
    pipe = Pipeline(hoe_model_tiny, boxes_file(tmp_path, per_frame), config=PipelineConfig(shared_pool=False),
                    warn_untrained=False)
    results = [pipe.process(f) for f in frames_of(5)]
    assert [[p.id for p in r.persons] for r in results] == [[], [1], [1], [1], [1]]
    # THREE[2] was seen once: dropped unconfirmed; THREE[1] at 0.65 < 0.5 + 0.2 never starts a track
    assert pipe.seen_ids == {1} and results[1].persons[0].box == tuple(float(v) for v in THREE[0])


def test_every_third_frame_schedule_by_hand(hoe_model_tiny, tmp_path):
    """every:3: a new person at once, then on frames k with (k + id) mod 3 == 0. By hand, ids 1, 2, 3 born on
    frame 0: id 2 on frames 1, 4, 7; id 1 on 2, 5, 8; id 3 on 3, 6; so one crop a frame after the first. Between
    its estimates a person is predicted: smoothed_deg on every frame. (The default is all: every frame.)"""
    boxes = boxes_file(tmp_path, {i: THREE for i in range(9)})
    pipe = Pipeline(hoe_model_tiny, boxes, config=PipelineConfig(shared_pool=False, min_hits=1,
                                                                 hoe_schedule="every:3"), warn_untrained=False)
    assert PipelineConfig().hoe_schedule == "all"
    results = [pipe.process(f) for f in frames_of(9)]
    estimated = {i: [k for k, r in enumerate(results) for p in r.persons if p.id == i and p.deg is not None]
                 for i in (1, 2, 3)}
    assert estimated == {1: [0, 2, 5, 8], 2: [0, 1, 4, 7], 3: [0, 3, 6]}
    assert all(p.smoothed_deg is not None and p.smoothed_std_deg is not None for r in results for p in r.persons)


def test_tracker_settings_reach_the_tracker_and_recovery_is_off_by_default(hoe_model_tiny, tmp_path):
    boxes = boxes_file(tmp_path, {})
    pipe = Pipeline(hoe_model_tiny, boxes, config=cfg(fps=15), warn_untrained=False)
    assert pipe.tracker.config.recover_max_misses == 0 and pipe.tracker.config.frame_rate == 15
    pipe = Pipeline(hoe_model_tiny, boxes, config=cfg(recover_max_misses=10, recover_dist=0.4, max_misses=7),
                    warn_untrained=False)
    t = pipe.tracker.config
    assert (t.recover_max_misses, t.recover_dist, t.max_misses) == (10, 0.4, 7)
    with pytest.raises(HoeError, match="recover_max_misses must be >= 0"):
        Pipeline(hoe_model_tiny, boxes, config=cfg(recover_max_misses=-1), warn_untrained=False)


def test_a_person_source_must_offer_the_protocol(hoe_model_tiny):
    with pytest.raises(HoeError, match="PersonSource"):
        Pipeline(hoe_model_tiny, lambda frame: None, config=cfg(), warn_untrained=False)


def test_wrong_model_kinds_are_hoe_errors(hoe_model_tiny, yolox_stub_model, tmp_path):
    boxes = boxes_file(tmp_path, {})
    with pytest.raises(HoeError, match="not a Part-HOE orientation model"):
        Pipeline(yolox_stub_model, boxes, config=cfg())
    with pytest.raises(HoeError, match="is a Part-HOE orientation model"):
        Pipeline(hoe_model_tiny, hoe_model_tiny, config=cfg())


@pytest.mark.parametrize("max_crops,max_batch,runs_after", [(None, 8, [8, 7, 6, 5, 4, 3, 2]), (3, 8, [3, 2]),
                                                          (None, 1, [])])
def test_warmup_runs_every_batch_size_once_largest_first(hoe_model_tiny, tmp_path, max_crops, max_batch, runs_after):
    """Warm-up runs batch 1 ``runs`` times, then each size up to max_batch (capped by max_crops) once, largest
    first, so the engine's memory and per-shape kernels are ready before the first frame."""
    session = RecordingSession(make_session(hoe_model_tiny))
    est = HoeEstimator(hoe_model_tiny, session=session, warn_untrained=False, max_batch=max_batch)
    config = PipelineConfig(shared_pool=False, max_crops=max_crops, max_batch=max_batch)
    pipe = Pipeline(est, boxes_file(tmp_path, {0: []}), config=config)
    pipe.warmup((48, 64), runs=2)
    assert session.batches == [1, 1] + runs_after
    with pytest.raises(HoeError, match="max_batch must be >= 1"):
        PipelineConfig(max_batch=0)


def test_a_crowd_runs_in_calls_of_at_most_max_batch_with_the_same_results(hoe_model_tiny):
    """11 crops with max_batch 4: calls of 4, 4 and 3, whose outputs equal one call of 11 (a second
    formulation: the unsplit batch)."""
    rng = np.random.default_rng(0)
    x = rng.standard_normal((11, 3, 256, 192)).astype(np.float32)
    session = RecordingSession(make_session(hoe_model_tiny))
    split = HoeEstimator(hoe_model_tiny, session=session, warn_untrained=False, max_batch=4).infer(x)
    whole = HoeEstimator(hoe_model_tiny, warn_untrained=False).infer(x)
    assert session.batches == [4, 4, 3]
    np.testing.assert_allclose(split.orientation, whole.orientation, rtol=0, atol=1e-6)
    np.testing.assert_allclose(split.confidence, whole.confidence, rtol=0, atol=1e-6)
    with pytest.raises(HoeError, match="max_batch must be >= 1"):
        HoeEstimator(hoe_model_tiny, warn_untrained=False, max_batch=0)


# ------------------------------------------------------------------------------------------ HOE schedules

def test_schedules_by_hand():
    ids = [1, 2, 3, 4]
    last = {1: 10, 2: 11, 3: 9}  # 4 never estimated
    st = ScheduleState(frame=12, last_estimated=last, std_deg={1: 3.0, 2: 20.0, 3: 5.0, 4: None}, target_id=2)
    # every 3rd frame, staggered: (12 + id) % 3 == 0 -> id 3; id 4 was never estimated; id 3 is also overdue
    assert EveryKth(3).choose(ids, st) == [3, 4]
    assert EveryKth(3).choose(ids, ScheduleState(13, {1: 12, 2: 12, 3: 12, 4: 12}, {})) == [2]
    # two most uncertain: the never-estimated 4 first, then the largest sigma, 2 (20 deg)
    assert MostUncertain(2).choose(ids, st) == [2, 4]
    # the target (2) every frame, plus one other round-robin: 4 (never estimated) before 3 (frame 9)
    assert FollowFirst(1).choose(ids, st) == [2, 4]
    # no target known: n + 1 round-robin
    assert FollowFirst(1).choose(ids, ScheduleState(12, last, {}, None)) == [3, 4]
    assert parse_schedule("all").choose(ids, st) == ids
    assert parse_schedule("rr:2").choose(ids, st) == [3, 4]


@pytest.mark.parametrize("bad", ["every:0", "rr:x", "uncertain", "sometimes", "follow:-1"])
def test_bad_schedule_and_temporal_are_refused(bad):
    with pytest.raises(HoeError, match="schedule"):
        PipelineConfig(hoe_schedule=bad)
    with pytest.raises(HoeError, match="temporal"):
        PipelineConfig(temporal="median")


def test_every_second_frame_schedule_in_the_pipeline(hoe_model_tiny, tmp_path):
    n = 6
    boxes = boxes_file(tmp_path, {i: THREE for i in range(n)})
    est, counter = counting_estimator(hoe_model_tiny)
    pipe = Pipeline(est, boxes, config=cfg(hoe_schedule="every:2", fps=10))
    results = [pipe.process(f) for f in frames_of(n)]
    # frame 0: all three new; then (frame + id) % 2 == 0: ids 1, 3 on odd frames, id 2 on even ones
    assert counter.batches == [3, 2, 1, 2, 1, 2]
    for i, r in enumerate(results[1:], start=1):
        for p in r.persons:
            assert (p.deg is not None) == ((i + p.id) % 2 == 0)
            assert p.smoothed_deg is not None and p.smoothed_std_deg is not None  # predicted when skipped


# ------------------------------------------------------------------------------------------ frame budget

def test_budget_plan_by_hand():
    b = FrameBudget(25.0, headroom=1.0)  # 40 ms a frame
    assert (b.plan(5).detect_every, b.plan(5).crops) == (1, None)  # nothing measured yet: everything
    b.observe(30.0, 20.0, 1, 5.0)  # detector 30 ms, one crop 20 ms, the rest 5 ms
    # K = 1: 40 - 30 - 5 = 5 ms, no crop fits; K = 2: 40 - 15 - 5 = 20 ms: one crop
    p = b.plan(5)
    assert (p.detect_every, p.crops) == (2, 1)
    b2 = FrameBudget(25.0, headroom=1.0, smoothing=1.0)
    b2.observe(30.0, 20.0, 2, 5.0)  # 10 ms a crop: K = 2 leaves 20 ms, two crops
    assert (b2.plan(5).detect_every, b2.plan(5).crops) == (2, 2)
    assert b2.plan(1).crops == 1  # never more crops than persons
    b2.observe(None, 400.0, 1, 5.0)  # a crop now costs 400 ms: nothing fits, keep the target at K = 4
    p = b2.plan(5)  # room at K = 4: 40 - 7.5 - 5 = 27.5 ms; E = ceil(400 / 27.5) = 15, capped at 3
    assert (p.detect_every, p.crops, p.hoe_every) == (4, 1, 3)


def test_budget_hoe_cadence_by_hand():
    """AVX2-like stage times: detector 16 ms, 57 ms a crop, 4 ms the rest; 25 FPS (40 ms). By hand: K = 1 leaves
    40 - 16 - 4 = 20 ms, K = 4 leaves 40 - 4 - 4 = 32 ms: no crop fits on every frame, so K = 4, N = 1 and
    E = 57 / 32 = 1.78125 (a frame 4 + 4 + 57 / E = 40 ms on average). The credit (1 / E = 0.5614 a frame,
    first frame runs) by hand: 1 -> run, 0.561, 1.123 -> run, 0.684, 1.246 -> run, 0.807, 1.368 -> run, 0.930,
    1.491 -> run, 1.053 -> run: 6 HOE frames in 10 = 0.6, near 1 / E = 0.56. At 10 FPS (100 ms) one crop fits
    at K = 1: 100 - 16 - 4 = 80 ms, N = 1, E = 1; with 30 ms crops, N = floor(80 / 30) = 2."""
    b = FrameBudget(25.0, headroom=1.0, smoothing=1.0)
    b.observe(16.0, 57.0, 1, 4.0)
    p = b.plan(5)
    assert (p.detect_every, p.crops) == (4, 1) and p.hoe_every == pytest.approx(57.0 / 32.0)
    ran = [b.hoe_now(p) for _ in range(10)]
    assert ran == [True, False, True, False, True, False, True, False, True, True]
    assert [b.detect_now(p) for _ in range(8)] == [True, False, False, False, True, False, False, False]
    b10 = FrameBudget(10.0, headroom=1.0, smoothing=1.0)
    b10.observe(16.0, 57.0, 1, 4.0)
    assert (b10.plan(5).detect_every, b10.plan(5).crops, b10.plan(5).hoe_every) == (1, 1, 1)
    b10.observe(16.0, 60.0, 2, 4.0)
    assert (b10.plan(5).detect_every, b10.plan(5).crops, b10.plan(5).hoe_every) == (1, 2, 1)
    with pytest.raises(ValueError, match="max_hoe_every"):
        FrameBudget(25.0, headroom=1.0, max_hoe_every=0)
    # the default plans to 97 % of the frame: 38.8 ms at 25 FPS; K = 4 leaves 38.8 - 4 - 4 = 30.8 ms, E = 57 / 30.8
    d = FrameBudget(25.0, smoothing=1.0)
    d.observe(16.0, 57.0, 1, 4.0)
    assert d.budget_ms == pytest.approx(38.8) and d.plan(5).hoe_every == pytest.approx(57.0 / 30.8)


def test_budget_gives_the_others_every_third_single_crop():
    """One crop a HOE frame (N = 1) at E = 57 / 32 = 1.78: k = max(3, ceil(3 / (3 - 1.78))) = max(3, 3) = 3, so the
    followed person (id 2) gets two HOE frames of three and the others (1, 3) round-robin the third; alone, the
    followed person gets all of them."""
    b = FrameBudget(25.0, headroom=1.0, smoothing=1.0)
    b.observe(16.0, 57.0, 1, 4.0)
    plan = b.plan(3)
    last: dict[int, int] = {}
    picks = []
    for k in range(9):
        chosen = b.schedule_for(plan).choose([1, 2, 3], ScheduleState(k, last, {}, target_id=2))
        picks.append(chosen)
        last.update({i: k for i in chosen})
    assert picks == [[2], [2], [1], [2], [2], [3], [2], [2], [1]]
    alone = [b.schedule_for(plan).choose([2], ScheduleState(9 + j, last, {}, target_id=2)) for j in range(3)]
    assert alone == [[2], [2], [2]]  # the third is the others' turn: there are none


def test_budget_keeps_the_followed_cadence_within_three_frames():
    """By hand: a 70 ms crop, detector 16 ms, the rest 4 ms, 25 FPS: room at K = 4 is 40 - 4 - 4 = 32 ms, E = 70 /
    32 = 2.1875; k = ceil(3 / (3 - 2.1875)) = ceil(3.69) = 4: the others get every 4th HOE frame, the target every
    2.1875 * 4 / 3 = 2.92 frames. With a 100 ms crop E = 3.125 -> capped at 3 = M: no turn for the others."""
    b = FrameBudget(25.0, headroom=1.0, smoothing=1.0)
    b.observe(16.0, 70.0, 1, 4.0)
    plan = b.plan(4)
    assert plan.hoe_every == pytest.approx(70.0 / 32.0)
    kinds = [type(b.schedule_for(plan)).__name__ for _ in range(8)]
    assert kinds == ["FollowFirst"] * 3 + ["OthersFirst"] + ["FollowFirst"] * 3 + ["OthersFirst"]
    b.observe(None, 100.0, 1, 4.0)
    plan = b.plan(4)
    assert plan.hoe_every == 3.0
    assert {type(b.schedule_for(plan)).__name__ for _ in range(12)} == {"FollowFirst"}


def test_budget_in_the_pipeline_says_what_ran(hoe_model_tiny, tmp_path):
    n = 9
    boxes = boxes_file(tmp_path, {i: THREE for i in range(n)})
    pipe = Pipeline(hoe_model_tiny, boxes, config=cfg(target_fps=1e4, fps=10), warn_untrained=False)
    results = [pipe.process(f) for f in frames_of(n)]
    ran = [r.to_json()["ran"] for r in results]
    assert ran[0]["detect"] and ran[0]["crops"] == 3  # first frame: everything, measured
    # 0.1 ms a frame fits nothing: the detector every 4th frame, one crop (the followed, else round-robin) on
    # on one frame in 3 (max_hoe_every; frame 0's plan left a full credit, so frame 1 runs), the others predicted
    assert [r["crops"] for r in ran[1:]] == [1, 0, 0, 1, 0, 0, 1, 0]
    assert [r["detect"] for r in ran[1:]] == [False, False, False, True, False, False, False, True]
    assert all(r["hoe_every"] == 3 for r in ran[1:])
    assert all(p.smoothed_deg is not None for p in results[3].persons)  # no HOE on that frame: predicted
    with pytest.raises(HoeError, match="target_fps"):
        PipelineConfig(target_fps=0)
