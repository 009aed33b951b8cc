"""Tracker fixes of issue 26 (real pedestrian motion at the camera's frame rate), each on a hand-made case.

The first two fail on the tracker before issue 26 (main at 316af75), which counted its lost budget
(``max_misses`` 20) and its recovery window (``recover_max_misses`` 10) in frames whatever the frame rate:
run against it (``Tracker()``, it has no ``frame_rate``) they give ids {1, 2} instead of {1}:

- a long occlusion at 30 fps: 36 frames (1.2 s) hidden is past 20 frames (0.67 s at 30 fps): removed;
- a stop-and-go at 30 fps: a walker stops behind a pillar for 15 frames (0.5 s) and shows up where it
  stopped; its prediction walked on 37 px (no overlap with a 40 px wide box) and the 10-frame recovery window
  (0.33 s at 30 fps) had closed: a new id.

(Fourth round: the recovery stage is off by default, so the stop-and-go case needs ``recover_max_misses=10``;
the lost budget, 1.3 s then, 2.5 s since issue 35's second round, holds the 1.2 s occlusion.)

(Issue 35 removed the two OC-SORT ideas borrowed in issue 26, the re-update after a gap and the direction
term: off by default, they did not pay on MOT17 with real detections either.)
"""
from __future__ import annotations

import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.track.tracker import Tracker
from runtime.types import Detections


def box(x, y=100.0, w=40.0, h=100.0):
    return [x, y, x + w, y + h]


def run(frames, **kw):
    trk = Tracker(**kw)
    out = []
    for b in frames:
        b = np.array(b, np.float32).reshape(-1, 4)
        out.append(trk.update(Detections(b, np.full(len(b), 0.9, np.float32))))
    return out


def ids(reports) -> set[int]:
    return {t.id for r in reports for t in r}


def test_long_occlusion_at_30_fps_keeps_the_id():
    frames = [[box(100 + 1.0 * f)] if not 30 <= f < 66 else [] for f in range(100)]
    assert ids(run(frames, frame_rate=30)) == {1}
    # the same occlusion at 10 fps is 3.6 s, past the 2.5 s budget: a new id is right there
    assert ids(run(frames, frame_rate=10)) == {1, 2}


def test_stop_and_go_behind_an_occluder_at_30_fps_keeps_the_id():
    xs, x = [], 100.0
    for f in range(120):
        if not 40 <= f < 75:  # walks 2.5 px a frame (0.76 heights a second), stands still 35 frames
            x += 2.5
        xs.append(x)
    frames = [[box(xs[f])] if not 40 <= f < 55 else [] for f in range(120)]  # hidden the first 15 of them
    # the recovery stage (an option since issue 26's fourth round) finds the person standing on the coasted
    # path; without it the prediction has walked on 15 x 2.5 = 37.5 px (IoU 0.03): a new id
    reports = run(frames, frame_rate=30, recover_max_misses=10)
    assert ids(reports) == {1}
    assert ids(run(frames, frame_rate=30)) == {1, 2}
    assert all(len(r) == 1 for f, r in enumerate(reports) if f >= 56)  # found again and followed on


def test_frame_rate_scales_the_budgets_and_is_validated():
    c = Tracker(frame_rate=25).config
    assert c.rate_scale == 2.5 and c.max_misses * c.rate_scale == 62.5  # 2.5 s at 25 fps
    assert c.coast_misses * c.rate_scale == 32.5  # 1.3 s
    for bad in (0, -5, float("nan"), float("inf")):
        with pytest.raises(HoeError, match="frame_rate"):
            Tracker(frame_rate=bad)


def test_no_part_hypothesis_for_a_strip_inside_another_persons_box():
    """Two confirmed people side by side; a 12 px strip at the left of A's predicted box, wholly inside B's
    (B stands in front, 5 px to the left). As A's left part it is a 0.9 match; since it lies inside B's
    box it could as well be a part of B, so it keeps its plain IoU with A's prediction (12 / 40 = 0.3)."""
    trk = Tracker(min_hits=1)
    a, b = box(100.0), box(95.0)
    for _ in range(3):
        trk.update(Detections(np.array([a, b], np.float32), np.full(2, 0.9, np.float32)))
    pred = np.array([a, b], float)  # both stand still: the predictions are their boxes
    strip = np.array([[100.0, 100.0, 112.0, 200.0]])
    crowd = trk._crowding([0, 1], pred, strip)
    np.testing.assert_allclose(crowd[:, 0], [1.0, 1.0])  # inside B's box (for A), inside A's (for B)
    got = {}
    for ioa in (1.0, 0.5):
        trk.config = Tracker(min_hits=1, part_crowd_ioa=ioa).config
        matches: list = []
        rest, _ = trk._match([0], [0], pred, strip, np.array([0.6]), 0.2, matches)
        got[ioa] = (matches, rest)
    assert got[1.0][0] == [(0, 0, 3)]  # LEFT part of A: 0.9 * 0.6 = 0.54 >= 0.2
    assert got[0.5] == ([], [0])  # plain IoU 0.3 * 0.6 = 0.18 < 0.2: not A's
