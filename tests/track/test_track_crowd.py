"""Tracker fixes of issue 26's second round (crowds at 30 fps), each on a hand-made case that fails on the
tracker before it (main at c8f8b49).

- A lost track left where its person stood (the person walked off unseen: a "ghost") must not take the
  detection of somebody walking through that spot from that walker's own track, which matched on the frame
  before. The per-switch diagnosis of the crowd scenes at 30 fps (``python -m bench.track_diagnose``) found
  this as the largest group of our extra switches: two ids taking turns on one person, frame after frame.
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


def test_the_lost_cost_is_full_from_30_fps_and_in_proportion_below():
    for fps, want in ((30, 0.2), (60, 0.2), (15, 0.1), (10, 0.2 / 3)):
        assert abs(Tracker(frame_rate=fps).config.lost_penalty - want) < 1e-12
    assert Tracker(lost_cost=0, frame_rate=30).config.lost_penalty == 0.0
