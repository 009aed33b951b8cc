"""Partial observation: the part-aware similarity and completion on hand-computed boxes, and hand-built
sequences where the detector sees only the upper body, only the legs, or the part of a person left inside
the frame; the motion check of the recovery stage (a walking track is not given a box behind it)."""
from __future__ import annotations

import numpy as np
import pytest

from runtime.track.cost import (
    BOTTOM,
    FULL,
    LEFT,
    RIGHT,
    TOP,
    bound_shrink,
    complete,
    part_similarity,
    recovery_cost,
)
from runtime.track.tracker import Tracker
from runtime.types import Detections

P = [[0.0, 0.0, 40.0, 100.0]]  # a predicted full body, 40 x 100
RECOVERY = {"recover_max_misses": 10}  # the recovery stage on (off by default since issue 26, round 4)


def dets(boxes, scores=None):
    boxes = np.array(boxes, np.float32).reshape(-1, 4)
    scores = np.full(len(boxes), 0.9, np.float32) if scores is None else np.asarray(scores, np.float32)
    return Detections(boxes, scores)


def test_part_similarity_hand_values():
    d = [[0, 0, 40, 35],  # upper 35 %: IoU 1400 / 4000 = 0.35; as the top part: IoU 1 -> 0.9 * 1
         [2, 60, 38, 100],  # legs, 36 wide: IoU 1440 / 4000 = 0.36; bottom part [0, 60, 40, 100]: 1440 / 1600
         [0, 0, 12, 100],  # left 12 px (cut by the frame's right edge or a pillar): left part, IoU 1
         [30, 0, 40, 100],  # right 10 px: right part, IoU 1
         [10, 0, 30, 50],  # a smaller person, half size: top part [0, 0, 40, 50] IoU 1000 / 2000 = 0.5 < gate
         [0, 0, 40, 90]]  # 90 % of the height (> part_max 0.8): not a part, plain IoU 0.9
    sim, hyp = part_similarity(np.array(P), np.array(d, float), part_max=0.8, part_iou=0.6, part_weight=0.9)
    np.testing.assert_allclose(sim[0], [0.9, 0.9 * 0.9, 0.9, 0.9, 0.25, 0.9])
    assert list(hyp[0]) == [TOP, BOTTOM, LEFT, RIGHT, FULL, FULL]
    plain, hyp = part_similarity(np.array(P), np.array(d, float), parts=False)
    np.testing.assert_allclose(plain[0], [0.35, 0.36, 0.3, 0.25, 0.25, 0.9])
    assert not hyp.any()


@pytest.mark.parametrize("hyp, expected", [
    (FULL, [5, 10, 25, 30]),
    (TOP, [5, 10, 25, 110]),  # the seen top edge kept, the full height 100 below it
    (BOTTOM, [5, -70, 25, 30]),
    (LEFT, [5, 10, 45, 30]),  # the seen left edge kept, the full width 40 to its right
    (RIGHT, [-15, 10, 25, 30]),
])
def test_completion_keeps_the_seen_edges(hyp, expected):
    np.testing.assert_allclose(complete([5, 10, 25, 30], hyp, (40, 100)), expected)


def test_bound_shrink_hand_cases():
    pred = [0, 0, 40, 120]  # P: 120 tall; max_shrink 0.2 -> a full-box match keeps at least 120 / 1.2 = 100
    np.testing.assert_allclose(bound_shrink([5, 2, 30, 50], pred, 0.2), [5, 2, 30, 102])  # top edge nearer: top part
    np.testing.assert_allclose(bound_shrink([5, 60, 30, 118], pred, 0.2), [5, 18, 30, 118])  # bottom edge nearer
    np.testing.assert_allclose(bound_shrink([5, 10, 30, 110], pred, 0.2), [5, 10, 30, 110])  # 100 tall: kept as is
    np.testing.assert_allclose(bound_shrink([5, 2, 30, 50], pred, 0.0), [5, 2, 30, 50])  # 0: off


def walk(tr, frames, view=lambda f, b: (b, 0.9)):
    """A 40 x 100 person walking right 4 px a frame from x = 100; ``view`` turns the true box into what the
    detector gives. Returns the ids reported per frame."""
    ids = []
    for f in range(frames):
        b = [100 + 4 * f, 50, 140 + 4 * f, 150]
        seen, score = view(f, b)
        out = tr.update(dets([seen], [score]))
        ids.append([t.id for t in out])
    return ids


def test_upper_body_behind_a_wall_keeps_the_id_and_the_prediction_keeps_its_height():
    # frames 6-9: only the upper 35 % is seen, at a partial view's low score 0.5: fused plain IoU
    # 0.35 * 0.5 = 0.175 is under the 0.2 gate, the top-part hypothesis gives 0.9 * 1 * 0.5 = 0.45
    def upper(f, b):
        return ([b[0], b[1], b[2], b[1] + 35], 0.5) if 6 <= f <= 9 else (b, 0.9)
    tr = Tracker()
    ids = walk(tr, 10, upper)
    assert ids == [[]] + [[1]] * 9
    # the filter was fed completed boxes (the seen top edge + the full height 100): no shrinking
    assert tr.propagate()[0].box[3] - tr.propagate()[0].box[1] == pytest.approx(100.0, abs=0.5)
    # without the part hypothesis the first partial frame is unmatched: the recovery stage's distance from
    # the box centre (120 + 4f, 67.5) to the track's path is 32.5 px over the mean height 67.5 = 0.48 > 0.4.
    # With a looser recovery gate (0.5) the id survives, but the filter learns the 35 px box and shrinks
    for kw in ({}, RECOVERY):
        assert walk(Tracker(part_aware=False, **kw), 10, upper)[6] == []
    tr = Tracker(part_aware=False, recover_dist=0.5, **RECOVERY)
    assert walk(tr, 10, upper)[6:] == [[1]] * 4
    box = tr.propagate()[0].box
    assert box[3] - box[1] < 60.0


def test_legs_only_keep_the_id():
    def legs(f, b):  # frames 5-8: the legs, lower 40 %, 36 px wide
        return ([b[0] + 2, b[3] - 40, b[2] - 2, b[3]], 0.6) if 5 <= f <= 8 else (b, 0.9)
    assert walk(Tracker(), 12, legs) == [[]] + [[1]] * 11


def test_a_box_cut_by_the_frame_edge_keeps_the_id_to_the_last_pixels():
    # walking left out of a frame starting at x = 0: the detector clips the box, visible width
    # 40, 40, 40, 32, 24, 16 at a score falling with it (0.9 ... 0.54); the person's right part is seen
    tr = Tracker()
    ids = []
    for f in range(6):
        x1 = 16 - 8 * f
        seen = [max(0.0, x1), 50, x1 + 40, 150]
        w = seen[2] - seen[0]
        out = tr.update(dets([seen], [0.3 + 0.6 * w / 40]))
        ids.append([t.id for t in out])
    assert ids == [[]] + [[1]] * 5
    box = tr.propagate()[0].box  # the filter kept the full 40 px width beyond the edge
    assert box[2] - box[0] > 35.0 and box[0] < -10


def test_recovery_does_not_hand_a_walking_track_to_someone_behind_it():
    # A walks right 12 px a frame (100 px tall), is lost for 4 frames (its coast runs 5 x 12 = 60 px
    # ahead, longer than the 0.5-height gate: it was walking); a newcomer N appears 30 px BEHIND A's last box.
    # The old rule (near the last box: 30 / 100 = 0.3 <= 0.5) handed A's id to N.
    last = [[208, 50, 248, 150]]
    pred = [[268, 50, 308, 150]]
    newcomer = [[178, 50, 218, 150]]
    ahead = [[280, 50, 320, 150]]  # 12 px beyond the prediction: on the path
    cost, _ = recovery_cost(np.array(last, float), np.array(newcomer + ahead, float), np.array(pred, float))
    assert cost[0, 0] >= 1e6 and cost[0, 1] == pytest.approx(12 / 100)
    old, _ = recovery_cost(np.array(last, float), np.array(newcomer, float))
    assert old[0, 0] == pytest.approx(30 / 100)

    def run(**kw):
        tr = Tracker(**RECOVERY, **kw)
        for f in range(10):
            tr.update(dets([[100 + 12 * f, 50, 140 + 12 * f, 150]]))
        for f in range(4):
            tr.update(Detections.empty())
        return [t.id for t in tr.update(dets(newcomer))]
    assert run() == []  # N starts a tentative track of its own; A stays lost
    assert run(recover_motion=False, recover_dist=0.4) == [1]  # the takeover the motion check prevents


def test_a_standing_track_is_recovered_all_around_its_last_box():
    # a person who stood still (no path) and reappears 15 px to the left: within the 0.2-height gate, same
    # id; 30 px away passes the 0.4 gate that background-subtraction boxes need (issue 15), not the default
    def run(x, **kw):
        tr = Tracker(**RECOVERY, **kw)
        for f in range(6):
            tr.update(dets([[200, 50, 240, 150]]))
        for f in range(3):
            tr.update(Detections.empty())
        return [t.id for t in tr.update(dets([[x, 50, x + 40, 150]]))]
    assert run(185) == [1]
    assert run(170) == []
    assert run(170, recover_dist=0.4) == [1]


def test_a_short_box_matched_as_a_full_one_does_not_halve_the_track():
    # issue 26, fifth round (the blob scenes: a walker's blob shows only head and shoulders for a frame).
    # A 14 x 48 person standing at x = 620; at frame `half_at` the detector sees the upper half, and narrower
    # (9 x 24, [620, 225, 629, 249]): the top-part hypothesis [620, 226, 634, 250] fails (IoU 207 / 345 = 0.6 <
    # part_iou 0.7), plain IoU 207 / 681 = 0.30 (fused 0.27) passes the 0.2 gate: a full-box match. A filter set
    # by two boxes (the birth's wide covariance) took most of that height; the full box of the next frame then
    # missed the halved prediction and was born anew. Now the measurement keeps 48 / 1.2 = 40 px of height.
    def run(half_at, **kw):
        tr = Tracker(**kw)
        ids = []
        for f in range(half_at + 4):
            box = [620, 225, 629, 249] if f == half_at else [620, 226, 634, 274]
            ids.append([t.id for t in tr.update(dets([box]))])
        return ids
    assert run(2) == [[], [1], [1], [1], [1], [1]]
    assert run(2, max_shrink=0) == [[], [1], [1], [], [2], [2]]  # the rule off: the old behaviour
    # a track matched 4 times already has a settled height: the same box does not cost its id, rule or no rule
    assert run(5, max_shrink=0)[5:] == [[1], [1], [1], [1]]
    assert run(5)[5:] == [[1], [1], [1], [1]]
