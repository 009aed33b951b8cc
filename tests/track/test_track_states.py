"""Tracker life cycle with the default settings, on hand-built box sequences: every TrackState transition
(tentative -> confirmed, tentative -> removed, confirmed -> lost -> confirmed, lost -> removed), the birth
rule stricter than the match rule, ids given only on confirmation, in detection order, never reused."""
from __future__ import annotations

import numpy as np

from runtime.track.tracker import Tracker, TrackState
from runtime.types import Detections


def box(x1, y1, w=40.0, h=100.0):
    return [x1, y1, x1 + w, y1 + h]


def dets(boxes, scores=None):
    boxes = np.array(boxes, np.float32).reshape(-1, 4)
    scores = np.full(len(boxes), 0.9, np.float32) if scores is None else np.asarray(scores, np.float32)
    return Detections(boxes, scores)


def test_tentative_is_confirmed_at_the_second_hit_and_takes_id_1():
    tr = Tracker()
    assert tr.update(dets([box(100, 50)])) == []  # tentative: not reported, no id
    assert tr.active_ids == [] and tr.states == {}
    out = tr.update(dets([box(103, 50)]))
    assert [(t.id, t.hits, t.age) for t in out] == [(1, 2, 2)]
    assert tr.states == {1: TrackState.CONFIRMED}


def test_tentative_is_dropped_after_one_miss_without_using_an_id():
    tr = Tracker()
    tr.update(dets([box(100, 50)]))  # tentative
    assert tr.update(Detections.empty()) == [] and tr.removed_ids == []  # dropped silently: it had no id
    tr.update(dets([box(100, 50)]))  # a new tentative track at the same place (hits 1 again) ...
    assert tr.update(Detections.empty()) == []
    tr.update(dets([box(100, 50)]))
    out = tr.update(dets([box(100, 50)]))  # ... confirmed at its second hit in a row: id 1, not 3
    assert [t.id for t in out] == [1]


def test_birth_needs_high_thr_plus_margin_but_matching_needs_only_high_thr():
    tr = Tracker()  # high_thr 0.5, birth_margin 0.2: births from 0.7, first-stage matches from 0.5
    for f in range(3):
        assert tr.update(dets([box(100, 50)], [0.65])) == []  # 0.65 never starts a track
    assert tr.states == {}
    tr.update(dets([box(100, 50)], [0.7]))
    tr.update(dets([box(102, 50)], [0.55]))  # the second hit may be weaker: confirmed
    out = tr.update(dets([box(104, 50)], [0.55]))
    assert [(t.id, round(t.score, 2)) for t in out] == [(1, 0.55)]


def test_confirmed_lost_confirmed_keeps_the_id_then_lost_removed_after_max_misses():
    tr = Tracker(max_misses=3)
    for f in range(5):
        tr.update(dets([box(100 + 4 * f, 50)]))
    assert tr.states == {1: TrackState.CONFIRMED}
    assert tr.update(Detections.empty()) == [] and tr.states == {1: TrackState.LOST}  # lost: not reported
    out = tr.update(dets([box(124, 50)]))  # walked on 2 frames x 4 px: the coast finds it
    assert [t.id for t in out] == [1] and tr.states == {1: TrackState.CONFIRMED}
    for f in range(3):  # misses 1, 2, 3 <= max_misses: still lost
        tr.update(Detections.empty())
        assert tr.states == {1: TrackState.LOST} and tr.removed_ids == []
    tr.update(Detections.empty())  # misses 4 > 3: removed, reported once in removed_ids
    assert tr.removed_ids == [1] and tr.states == {} and tr.active_ids == []
    tr.update(Detections.empty())
    assert tr.removed_ids == []
    tr.update(dets([box(100, 50)]))
    assert [t.id for t in tr.update(dets([box(100, 50)]))] == [2]  # never 1 again


def test_ids_follow_detection_order_when_confirmed_together():
    tr = Tracker()
    far = [box(600, 50), box(100, 50), box(350, 50)]  # detector order, not position order
    tr.update(dets(far))
    out = tr.update(dets(far))
    got = {t.id: float(t.box[0]) for t in out}
    assert got == {1: 600.0, 2: 100.0, 3: 350.0}


def test_a_tentative_track_never_takes_the_detection_of_a_confirmed_one():
    # A is confirmed; a one-frame false positive F lands right next to A's next box. At the next frame only
    # A's box is there: it overlaps both A's prediction and the tentative F, and goes to A (first stage).
    tr = Tracker()
    tr.update(dets([box(100, 50)]))
    tr.update(dets([box(104, 50)]))
    tr.update(dets([box(108, 50), box(118, 50)], [0.9, 0.8]))  # F: tentative, IoU with A's box 0.6
    out = tr.update(dets([box(112, 50)]))
    assert [t.id for t in out] == [1]
    assert tr.states == {1: TrackState.CONFIRMED}  # F unmatched: dropped, it never had an id
    assert len(tr._tracks) == 1


def test_propagate_reports_confirmed_tracks_only_and_keeps_tentative_ones_waiting():
    tr = Tracker()
    tr.update(dets([box(100, 50)]))
    tr.update(dets([box(104, 50)]))  # A confirmed
    tr.update(dets([box(108, 50), box(400, 50)]))  # B tentative
    out = tr.propagate()
    assert [(t.id, t.misses) for t in out] == [(1, 1)]
    # the predicted box moves on from the last detection (x1 108) but not beyond the walk's 4 px a frame
    assert 108.0 < out[0].box[0] <= 112.0 and out[0].box[1] == 50.0
    out = tr.update(dets([box(116, 50), box(400, 50)]))  # B's second hit confirms it
    assert [t.id for t in out] == [1, 2]


def test_a_flickering_track_lives_as_long_as_a_steady_one():
    # issue 35 removed the shorter life of flickering tracks (reliable_rate): every lost track has max_misses
    def frames_alive_after(pattern, max_misses=8, **kw):
        tr = Tracker(max_misses=max_misses, **kw)
        for hit in pattern:
            tr.update(dets([box(100, 50)]) if hit else Detections.empty())
        n = 0
        while tr.active_ids:
            tr.update(Detections.empty())
            n += 1
        return n
    # removed at misses 9 > 8 (the 9th empty frame), steady or matched in 5 frames of 8
    assert frames_alive_after([1] * 8) == 9
    assert frames_alive_after([1, 1, 0, 1, 0, 1, 0, 1]) == 9
    # at 30 fps the budget is the same time: 8 frames at 10 fps are 24 frames, removed at misses 25
    assert frames_alive_after([1] * 8, frame_rate=30.0) == 25
