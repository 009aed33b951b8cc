"""Tracker: IDs on synthetic crossing / occluded box tracks, ID lifetime, low-score pass, propagate, the
recovery stage (narrow boxes, width jumps, merged blobs, splices) and the bounded coast of lost tracks."""
from __future__ import annotations

import numpy as np
import pytest

from runtime.track.cost import assign, gated_cost, part_similarity
from runtime.track.tracker import Tracker
from runtime.types import Detections

W, H = 40.0, 100.0


def T(**kw) -> Tracker:
    """The tracker with an id at the first match: these tests are about matching, not confirmation
    (tests/track/test_track_states.py covers the life cycle with the default min_hits)."""
    return Tracker(**{"min_hits": 1, **kw})


def box(x1, y1, w=W, h=H):
    return [x1, y1, x1 + w, y1 + h]


def dets(boxes, scores=None, rng=None):
    boxes = np.array(boxes, np.float32).reshape(-1, 4)
    scores = np.full(len(boxes), 0.9, np.float32) if scores is None else np.asarray(scores, np.float32)
    if rng is not None:  # detector order must not matter
        p = rng.permutation(len(boxes))
        boxes, scores = boxes[p], scores[p]
    return Detections(boxes, scores)


def ids_by_truth(tracks, truth: dict[str, list[float]]) -> dict[str, int]:
    """Map each ground-truth box name to the id of the track reporting exactly that box."""
    out = {}
    for name, b in truth.items():
        hit = [t.id for t in tracks if np.allclose(t.box, b)]
        assert len(hit) <= 1
        if hit:
            out[name] = hit[0]
    return out


# ---------------------------------------------------------------- building blocks

def test_associate_maximises_acceptable_pairs():
    # IoU: T1-D1 0.667, T1-D2 0.538, T2-D1 0.667, T2-D2 0.176 (< 0.3).
    # Greedy best-first would take T1-D1 and then reject T2-D2: one match. Two are possible.
    tracks = np.array([[0, 0, 10, 10], [4, 0, 14, 10]], float)
    dts = np.array([[2, 0, 12, 10], [-3, 0, 7, 10]], float)
    def associate(t, d, gate):
        return assign(gated_cost(part_similarity(t, d, parts=False)[0], gate))
    pairs, ut, ud = associate(tracks, dts, 0.3)
    assert sorted(pairs) == [(0, 1), (1, 0)] and ut == [] and ud == []
    pairs, ut, ud = associate(tracks, dts, 0.6)  # only the 0.667 pairs are acceptable; one of them wins
    assert len(pairs) == 1 and len(ut) == 1 and len(ud) == 1
    assert associate(np.zeros((0, 4)), dts, 0.3) == ([], [], [0, 1])


# ---------------------------------------------------------------- life cycle

def test_newborn_track_and_counters():
    tr = T()
    out = tr.update(dets([box(10, 20)], [0.8]))
    assert len(out) == 1
    t = out[0]
    assert (t.id, t.age, t.hits, t.misses) == (1, 1, 1, 0)
    np.testing.assert_array_equal(t.box, box(10, 20))
    assert t.score == pytest.approx(0.8)
    t = tr.update(dets([box(13, 20)], [0.7]))[0]
    assert (t.id, t.age, t.hits, t.misses) == (1, 2, 2, 0)
    np.testing.assert_array_equal(t.box, box(13, 20))  # the detection, not the Kalman estimate
    assert tr.update(Detections.empty()) == []  # missed: not reported ...
    assert tr.active_ids == [1]  # ... but kept
    t = tr.update(dets([box(19, 20)]))[0]
    assert (t.id, t.age, t.hits, t.misses) == (1, 4, 3, 0)


def test_ids_never_reused_and_counted_per_tracker():
    tr = T(max_misses=3)
    for f in range(5):
        assert [t.id for t in tr.update(dets([box(100, 50)]))] == [1]
    for f in range(3):  # misses 1, 2, 3: still alive
        assert tr.update(Detections.empty()) == [] and tr.removed_ids == [] and tr.active_ids == [1]
    tr.update(Detections.empty())  # misses 4 > 3: ended
    assert tr.removed_ids == [1] and tr.active_ids == []
    tr.update(Detections.empty())
    assert tr.removed_ids == []  # only the ids ended during the last call
    # the same person comes back at the same place: a new id, never 1 again
    assert [t.id for t in tr.update(dets([box(100, 50)]))] == [2]
    # a second tracker (another stream) counts from 1 on its own
    assert [t.id for t in T().update(dets([box(0, 0)]))] == [1]
    assert [t.id for t in tr.update(dets([box(100, 50), box(300, 50)]))] == [2, 3]


def test_min_hits_confirms_before_giving_an_id():
    tr = T(min_hits=3)
    assert tr.update(dets([box(400, 10)])) == []  # one-frame false positive: never confirmed
    assert tr.update(dets([box(50, 50)])) == []
    assert tr.update(dets([box(52, 50)])) == []
    out = tr.update(dets([box(54, 50)]))
    assert [(t.id, t.hits, t.age) for t in out] == [(1, 3, 3)]  # the false positive did not use id 1


# ---------------------------------------------------------------- synthetic scenes

def test_two_crossing_people_keep_their_ids():
    rng = np.random.default_rng(0)
    tr = T()
    seen: dict[str, set[int]] = {"A": set(), "B": set()}
    for f in range(40):
        truth = {"A": box(20 + 8 * f, 100), "B": box(340 - 8 * f, 108)}  # same place at f = 20
        out = tr.update(dets(list(truth.values()), rng=rng))
        assert len(out) == 2
        for name, i in ids_by_truth(out, truth).items():
            seen[name].add(i)
    assert len(seen["A"]) == 1 and len(seen["B"]) == 1 and seen["A"] != seen["B"]


def test_crossing_with_the_rear_person_hidden_keeps_ids():
    # A walks behind B and is not detected for 5 frames around the crossing. Matching A's reappearance to
    # its last seen box would take B's box (much closer); the constant-velocity coast finds A.
    rng = np.random.default_rng(1)
    tr = T()
    ids: dict[str, set[int]] = {"A": set(), "B": set()}
    for f in range(40):
        truth = {"A": box(20 + 8 * f, 100), "B": box(340 - 8 * f, 104)}
        if 18 <= f <= 22:
            del truth["A"]
        out = tr.update(dets(list(truth.values()), rng=rng))
        got = ids_by_truth(out, truth)
        assert set(got) == set(truth)
        for name, i in got.items():
            ids[name].add(i)
    assert ids["A"] == {1} and ids["B"] == {2}


def test_occluded_person_gets_the_same_id_back():
    tr = T(max_misses=10)
    for f in range(30):
        b = box(50 + 5 * f, 80 + 1 * f)
        out = tr.update(dets([b]) if not 10 <= f < 16 else Detections.empty())
        if 10 <= f < 16:
            assert out == [] and tr.active_ids == [1]
        else:
            assert [t.id for t in out] == [1]
            np.testing.assert_array_equal(out[0].box, b)


def test_low_score_detections_extend_tracks_but_never_start_them():
    tr = T(high_thr=0.5, low_thr=0.1)
    for f in range(5):
        tr.update(dets([box(100 + 3 * f, 50)], [0.9]))
    for f in range(5, 10):  # the person is partly hidden: score 0.3; a lone 0.3 box far away
        out = tr.update(dets([box(100 + 3 * f, 50), box(500, 50)], [0.3, 0.3]))
        assert [(t.id, round(t.score, 3)) for t in out] == [(1, 0.3)]
    out = tr.update(dets([box(130, 50)], [0.05]))  # below low_thr: ignored
    assert out == [] and tr.active_ids == [1]


def test_detector_boxes_that_are_degenerate_are_ignored():
    tr = T()
    out = tr.update(Detections(np.array([[10, 10, 10, 50], [0, 0, np.nan, 5], [0, 0, 20, 40]], np.float32),
                               np.array([0.9, 0.9, 0.8], np.float32)))
    assert len(out) == 1 and np.allclose(out[0].box, [0, 0, 20, 40])


# ---------------------------------------------------------------- detect every k-th frame

def test_propagate_coasts_between_detections():
    tr = T()
    vx, vy = 6.0, 2.0
    k = 3
    for f in range(31):
        b = box(20 + vx * f, 40 + vy * f)
        out = tr.update(dets([b])) if f % k == 0 else tr.propagate()
        assert [t.id for t in out] == [1]
        if f % k == 0:
            np.testing.assert_array_equal(out[0].box, b)
            assert out[0].misses == 0
    # frames 31, 32 (last detection at 30): constant-velocity prediction, within a pixel of the truth
    for j, f in enumerate((31, 32), start=1):
        t = tr.propagate()[0]
        assert t.misses == j
        np.testing.assert_allclose(t.box, box(20 + vx * f, 40 + vy * f), atol=1.0)
    t = tr.update(dets([box(20 + vx * 33, 40 + vy * 33)]))[0]
    assert t.misses == 0 and t.id == 1


def test_propagate_counts_misses_and_ends_tracks():
    tr = T(max_misses=4)
    tr.update(dets([box(10, 10)]))
    tr.update(Detections.empty())  # lost at a detector frame: not reported while coasting
    assert tr.propagate() == []
    for _ in range(2):
        tr.propagate()
        assert tr.removed_ids == []
    tr.propagate()  # 5 frames without a match > 4
    assert tr.removed_ids == [1] and tr.active_ids == []


# ---------------------------------------------------------------- recovery stage and coasting bound

# the tracker before issue 15 (bench.tracking.peers.BEFORE), and that without its recovery stage and coast bound;
# RECOVERY: the recovery stage on (an option, off by default since issue 26's fourth round)
BEFORE = dict(min_hits=1, birth_margin=0.0, match_iou=0.3, fuse_score=False, part_aware=False,
              recover_motion=False, max_misses=30, recover_dist=0.5, recover_max_misses=10)
PLAIN = dict(BEFORE, recover_max_misses=0, max_coast=float("inf"))
RECOVERY = dict(recover_max_misses=10)


def test_recovery_cost_hand_values():
    from runtime.track.tracker import recovery_cost

    last = [[0, 0, 10, 40]]  # centre (5, 20), height 40
    dets = [[12, 0, 22, 40],  # centre 12 px right, no overlap: 12 / 40 = 0.3 heights -> by distance
            [20, 0, 30, 40],  # 20 px: 20 / 40 = 0.5 heights, exactly at the gate
            [21, 0, 31, 40],  # 21 px: 0.525 > 0.5, no overlap -> infeasible
            [0, 10, 10, 30],  # height ratio 2 > 1.5, but wholly inside the last box -> cost 0
            [2, 20, 8, 40],  # legs only, inside: centre (5, 30), 10 px / mean height 30
            [0, 30, 10, 50],  # ratio 2, IoU 100/500, half inside (0.5 < 0.7), 20/30 heights -> infeasible
            [40, 0, 50, 120]]  # height 120, far away -> infeasible
    cost = recovery_cost(np.array(last, float), np.array(dets, float), min_iou=0.3, max_dist=0.5,
                         max_height_ratio=1.5, min_contain=0.7)[0][0]
    np.testing.assert_allclose(cost[[0, 1, 3, 4]], [12 / 40, 20 / 40, 0.0, 10 / 30])
    assert (cost[[2, 5, 6]] >= 1e6).all()
    # the same pairs with a looser height gate: the 20 px-tall boxes now pass on distance alone
    cost = recovery_cost(np.array(last, float), np.array(dets, float), min_iou=0.3, max_dist=0.7,
                         max_height_ratio=2.0, min_contain=0.7)[0][0]
    assert cost[5] == pytest.approx(20 / 30) and cost[6] >= 1e6


def narrow_walker_ids(**kw) -> list[int]:
    """A distant person, 14 x 45 px, walks right at 3 px/frame for 10 frames, stops where the detector
    loses them for 3 frames, and is detected again standing on the same spot (frames 13-19)."""
    tr = T(**kw)
    ids = []
    for f in range(20):
        x = 300 + 3 * min(f, 9)
        if 10 <= f <= 12:
            assert tr.update(Detections.empty()) == []
            continue
        out = tr.update(dets([box(x, 80, w=14, h=45)]))
        assert len(out) == 1
        ids.append(out[0].id)
    return ids


def test_narrow_distant_box_lost_three_frames_keeps_its_id():
    # while lost, the coast carries the predicted box 4 x 3 = 12 px right of the spot: IoU of two 14 px
    # wide boxes 12 px apart is 2/26 < 0.3, so the IoU stages cannot match it; the last matched box can
    assert set(narrow_walker_ids(**RECOVERY)) == {1}
    assert set(narrow_walker_ids()) == set(narrow_walker_ids(**PLAIN)) == {1, 2}  # a new id


def test_box_that_changes_width_abruptly_keeps_its_id():
    # background-subtraction boxes (vtest frames 110-114): the blob grows to the right for two frames (an
    # arm, a shadow), the filter's centre, aspect and velocity follow it, and when the blob shrinks back
    # the prediction overlaps the new box too little. The last matched box [433, 208, 476, 286] and the
    # new [457, 208, 478, 284] have IoU 19*76 / (43*78 + 21*76 - 19*76) = 0.41 >= 0.3.
    seq = [[425 + f, 206, 443 + f, 279] for f in range(8)]
    seq += [[433, 206, 451, 279], [433, 206, 463, 284], [433, 208, 476, 286], [457, 208, 478, 284],
            [462, 208, 487, 287]]
    tr = T()
    assert [tr.update(dets([b]))[0].id for b in seq] == [1] * 13
    tr = T(**PLAIN)
    assert [tr.update(dets([b]))[0].id for b in seq] == [1] * 11 + [2, 2]


def test_recovery_does_not_take_a_far_new_person():
    # A is lost for 3 frames; a different person appears 60 px (0.6 heights) beside A's last box, not
    # overlapping it: a new id (the old rule and the motion rule agree: A stood still)
    for kw in (RECOVERY, BEFORE):
        tr = T(**kw)
        for f in range(5):
            tr.update(dets([box(100, 100)]))
        for f in range(3):
            tr.update(Detections.empty())
        assert [t.id for t in tr.update(dets([box(160, 100)]))] == [2]


def test_recovery_never_steals_a_neighbours_detection():
    # A and B walk side by side 45 px apart (0.45 heights, inside the recovery gate). A is hidden for
    # 4 frames; B's detection stays B's (it matches B's prediction first) and A gets its id back.
    rng = np.random.default_rng(2)
    tr = T(**RECOVERY)
    for f in range(20):
        truth = {"A": box(100 + 4 * f, 100), "B": box(145 + 4 * f, 100)}
        if 8 <= f <= 11:
            del truth["A"]
        got = ids_by_truth(tr.update(dets(list(truth.values()), rng=rng)), truth)
        assert set(got) == set(truth)
        assert got["B"] == (2 if f else got["B"])
        if "A" in got:
            assert got["A"] == 1
    assert tr.active_ids == [1, 2]


def test_merged_blob_that_splits_keeps_both_ids():
    # two walkers 30 px apart; for 4 frames the detector sees one blob (their union), then two again.
    # One track follows the blob; the other is lost, and its last box lies inside the blob's area, so
    # at the split the leftover detection returns to it instead of starting a new id. The split lands 0.25
    # heights from the lost track's path: background-subtraction input needs recover_dist 0.4 (docs/tracking.md).
    def run(**kw):
        tr = T(**{"recover_dist": 0.4, **RECOVERY, **kw})
        seen = {"A": set(), "B": set()}
        for f in range(16):
            a, b = box(100 + 3 * f, 100), box(150 + 3 * f, 104)
            if 6 <= f <= 9:
                out = tr.update(dets([[a[0], a[1], b[2], b[3]]]))
                assert len(out) == 1
                continue
            got = ids_by_truth(tr.update(dets([a, b])), {"A": a, "B": b})
            for k, v in got.items():
                seen[k].add(v)
        return seen
    seen = run()
    assert seen == {"A": {1}, "B": {2}}
    seen = run(**PLAIN)
    assert len(seen["A"] | seen["B"]) == 3  # without recovery the split creates a new id


def test_a_lost_tracks_coast_stays_near_its_last_box():
    # A walks right at 10 px/frame (box height 100) and vanishes for 25 frames: the unbounded constant-
    # velocity coast ends 260 px further, where another person C then appears and would take A's id.
    # Bounded at max_coast = 2 heights (200 px), A's coast stops 60 px short: C gets a new id.
    def run(**kw):
        tr = T(max_misses=30, coast_misses=30, **kw)  # coasting to the end: the bound alone
        for f in range(10):
            tr.update(dets([box(100 + 10 * f, 100)]))
        for f in range(25):
            assert tr.update(Detections.empty()) == []
        out = tr.update(dets([box(190 + 260, 100)]))  # last box x1 190: C is 260 px right of it
        return [t.id for t in out]
    assert run(recover_max_misses=0, max_coast=float("inf")) == [1]  # the fly-away this bound prevents
    assert run() == [2]
    assert run(max_coast=3.0) == [1]  # 300 px: the bound is what made the difference


def test_a_lost_track_stops_after_coast_misses_and_waits_there():
    # A walks right at 10 px/frame (x1 190 at its last match, frame 9) and goes unseen for 20 frames (10 fps).
    # It moves on its velocity while it has missed at most coast_misses = 13 frames: the predictions of frames
    # 10-23, 14 steps, to x1 ~330; then it stands. Coasting to the end it would be at 190 + 21 * 10 = 400.
    # A person at 330 is A (same id); one at 400 is somebody else (new id); with the rule off, the reverse.
    def run(x1, **kw):
        tr = T(max_misses=30, max_coast=float("inf"), **kw)
        for f in range(10):
            tr.update(dets([box(100 + 10 * f, 100)]))
        for f in range(20):
            assert tr.update(Detections.empty()) == []
        return [t.id for t in tr.update(dets([box(x1, 100)]))]
    assert run(330) == [1] and run(400) == [2]  # the default, coast_misses 13
    assert run(330, coast_misses=30) == [2] and run(400, coast_misses=30) == [1]  # off: the constant-velocity guess
    assert run(400, frame_rate=20) == [1]  # at 20 fps 20 frames are 1 s, under 1.3 s: it never stopped


def test_recovery_bridges_a_splice_in_the_video():
    # the footage jumps: every person is 15 px (0.15 heights) from where they were, beyond the IoU gate
    # for these 20 px wide boxes, and keeps walking from there
    tr = T(**RECOVERY)
    for f in range(6):
        tr.update(dets([box(100 + f, 100, w=20), box(300 - f, 140, w=20)]))
    out = tr.update(dets([box(121, 100, w=20), box(280, 140, w=20)]))
    assert sorted(t.id for t in out) == [1, 2]
    assert ids_by_truth(out, {"A": box(121, 100, w=20), "B": box(280, 140, w=20)}) == {"A": 1, "B": 2}


# ---------------------------------------------------------------- settings

@pytest.mark.parametrize("kw, message", [
    ({"low_thr": 0.6}, "need 0 <= low_thr <= high_thr"),
    ({"match_iou": 1.5}, "match_iou must be in [0, 1]"),
    ({"min_hits": 0}, "min_hits must be >= 1"),
    ({"max_misses": -1}, "max_misses and recover_max_misses must be >= 0"),
    ({"recover_height_ratio": 0.5}, "recover_height_ratio >= 1"),
    ({"max_shrink": -0.1}, "max_shrink must be a number >= 0"),
    ({"max_shrink": float("nan")}, "max_shrink must be a number >= 0"),
    ({"match_ious": 0.3}, "unknown tracker setting(s) match_ious"),
])
def test_bad_settings_fail_with_one_line(kw, message):
    from runtime.errors import HoeError

    with pytest.raises(HoeError) as e:
        Tracker(**kw)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_config_and_overrides_combine():
    from runtime.track.tracker import TrackerConfig

    tr = Tracker(TrackerConfig(max_misses=5, min_hits=2), min_hits=3)
    assert (tr.config.max_misses, tr.config.min_hits, tr.config.high_thr) == (5, 3, 0.5)
