"""Tracker fixes of issue 26's second round (crowds at 30 fps), each on a hand-made case that fails on the
tracker before it (main at c8f8b49).

- A lost track left where its person stood (the person walked off unseen: a "ghost") must not take the
  detection of somebody walking through that spot from that walker's own track, which matched on the frame
  before. The per-switch diagnosis of the crowd scenes at 30 fps (``python -m bench.track_diagnose``) found
  this as the largest group of our extra switches: two ids taking turns on one person, frame after frame.

Fourth round (real pedestrian trajectories, ETH/UCY): the recovery stage is off by default; the last test
is the group case it got wrong.
"""
from __future__ import annotations

import numpy as np

from runtime.track.tracker import Tracker
from runtime.types import Detections


def box(x, y=100.0, w=40.0, h=100.0):
    return [x, y, x + w, y + h]


def step(trk, boxes):
    b = np.array(boxes, np.float32).reshape(-1, 4)
    return trk.update(Detections(b, np.full(len(b), 0.9, np.float32)))


def test_a_ghost_does_not_take_a_walker_passing_through_it():
    """B stands at x = 300 for 20 frames, then is no longer seen (lost: a ghost at 300). A walks right at
    2 px a frame and passes through B's spot; at the frame it is there its box jitters 4 px back, onto the
    ghost (B stood 3 px lower: IoU 3880 / 4120 = 0.942 with the ghost, 3600 / 4400 = 0.818 with A's own
    prediction). Costs 1 - 0.9 IoU: ghost 0.152, A 0.264. On main the Hungarian gave the box to the ghost (A
    went unmatched), and A's id was gone from A. With ``lost_cost`` 0.2 the ghost's cost is 0.352: A keeps it
    (any lost_cost over 0.112 does)."""
    trk = Tracker(frame_rate=30)
    a_ids, b_id = [], None
    for f in range(80):
        xa = 200.0 + 2.0 * f
        boxes = [box(xa)]
        if f == 52:  # A at 304 in truth; the detector's box at 300
            boxes = [box(300.0)]
        if f < 20:
            boxes.append(box(300.0, y=103.0))
        out = step(trk, boxes)
        if f == 19:
            b_id = next(t.id for t in out if t.box[1] == 103.0)
        a = [t.id for t in out if t.box[1] == 100.0]
        if f >= 2:
            assert len(a) <= 1
            a_ids += a
    assert b_id is not None and b_id not in a_ids
    assert set(a_ids) == {a_ids[0]}


def test_a_ghost_does_not_take_a_walker_at_10_fps_either():
    """The case above at 10 fps (A at 3 px a frame, at B's spot on frame 36; B seen up to frame 25, so lost
    10 frames: within the 2.5 s budget). The same costs: ghost 0.152 + lost cost, A 0.264. Until issue 26's
    fourth round the lost cost fell with the frame rate, 0.2 * 10 / 30 = 0.067 at 10 fps, and the ghost won
    (0.219 < 0.264): on real pedestrian trajectories at 10 fps that scaling cost a fifth of our ID switches
    (docs/tracking.md). Now it is 0.2 at every rate: 0.352, A keeps its id."""
    def a_ids(**kw):
        trk = Tracker(frame_rate=10, **kw)
        out_ids = []
        for f in range(50):
            boxes = [box(300.0)] if f == 36 else [box(196.0 + 3.0 * f)]  # A at 304 in truth on frame 36
            if f < 26:
                boxes.append(box(300.0, y=103.0))
            out = step(trk, boxes)
            out_ids += [t.id for t in out if t.box[1] == 100.0] if f >= 2 else []
        return out_ids
    assert set(a_ids()) == {1}
    assert set(a_ids(lost_cost=0.2 / 3)) == {1, 2}  # the old penalty at 10 fps: the ghost (B's id 2) took
    #   A's box


def test_recovery_takes_no_part_hypothesis_inside_another_persons_box():
    """Issue 26, third round. A (40 x 120) walks right at 6 px a frame up to x = 100, then goes unseen for 5
    frames (lost; its prediction coasts on towards x = 130); B (x 112-162, y 90-230) stands beside it and is
    seen on every frame. Then a 40 x 60 box appears at A's last place (x 100-140, y 100-160): A's upper half,
    or a part of B (30 x 60 of its 40 x 60 lie in B's box: 0.75 > part_crowd_ioa 0.5). Stage 2 does not take
    it (the prediction moved on). Stage 4 on main took it for A as A's upper part (completed centre on A's
    last centre: distance 0), the part hypothesis stage 2 already refuses in a crowd. Now stage 4 applies the
    same crowd rule: as a full box its centre (120, 130) lies 30 px off A's path (last centre (120, 160) ->
    prediction, about (150, 160)), 30 / 90 mean heights = 0.33 > recover_dist 0.2, so A stays lost. (The recovery
    stage is an option since round 4: on here.)"""
    trk = Tracker(frame_rate=10, recover_max_misses=10)
    b = [112.0, 90.0, 162.0, 230.0]
    for f in range(8):
        x = 100.0 - 6.0 * (7 - f)
        out = step(trk, [[x, 100.0, x + 40.0, 220.0], b])
    assert [t.id for t in out] == [1, 2]
    for _ in range(5):
        step(trk, [b])
    out = step(trk, [b, [100.0, 100.0, 140.0, 160.0]])
    assert [t.id for t in out] == [2]
    assert all(stage != "recovery" for _, _, stage, _ in trk.last_matches)
    # the same box with B gone is no longer ambiguous: A is found again as its upper part, in stage 4
    trk = Tracker(frame_rate=10, recover_max_misses=10)
    for f in range(8):
        x = 100.0 - 6.0 * (7 - f)
        step(trk, [[x, 100.0, x + 40.0, 220.0]])
    for _ in range(5):
        step(trk, [])
    out = step(trk, [[100.0, 100.0, 140.0, 160.0]])
    assert [t.id for t in out] == [1]
    assert trk.last_matches == [(1, 0, "recovery", 1)]


def test_a_neighbour_seen_while_the_person_is_hidden_does_not_take_the_id():
    """Issue 26, fourth round (real trajectories: people walk in groups). A (40 x 100) walks right at 4 px a
    frame, seen alone for 10 frames (B, beside it, hidden behind it). For frames 10-12 A is hidden and B is
    seen instead, 18 px ahead of A: B's box against A's prediction has IoU (40 - 18) / (40 + 18) = 0.379,
    fused with B's partial-view score 0.5: 0.19 < the 0.2 gate, so stage 2 rightly refuses it; but its centre
    lies 18 px = 0.18 heights off A's path, inside the recovery gate of 0.2, and the recovery stage (on by
    default before this round) gave A's id to B; when A came back at frame 13 it started a new id: a swap.
    Now recovery is off by default (on real walkers a third to a half of its matches were someone else, in
    docs/tracking.md): A stays lost for three frames and is found again in stage 2 at frame 13; B gets its
    own id once it is seen at a birth score (0.8)."""
    def run(**kw):
        trk = Tracker(frame_rate=10, **kw)
        seen = []
        for f in range(20):
            a = box(100.0 + 4 * f)
            b = box(a[0] + 18.0)
            frame = [(a, 0.9)] if f < 10 else ([(b, 0.5)] if f < 13 else [(a, 0.9), (b, 0.8)])
            out = trk.update(Detections(np.array([x for x, _ in frame], np.float32),
                                        np.array([s for _, s in frame], np.float32)))
            seen += [(f, t.id, "A" if abs(t.box[0] - a[0]) < 1 else "B") for t in out]
        return seen
    new = run()
    assert {(i, who) for _, i, who in new} == {(1, "A"), (2, "B")}
    assert [f for f, i, _ in new if i == 1] == list(range(1, 10)) + list(range(13, 20))
    old = run(recover_max_misses=10)
    assert (10, 1, "B") in old and (14, 2, "A") in old  # the swap the old default made
