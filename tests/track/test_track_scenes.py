"""The two generated scene sets of the tracker evaluation: the ground-plane camera on hand-computed
points, seeding, and that each set holds the cases it is built for."""
from __future__ import annotations

import math

import numpy as np
import pytest

from bench.worlds.blobs import blob_scene
from bench.worlds.ground import IMG_H, IMG_W, ground_scene, project


def test_projection_hand_values():
    # the optical axis (pitched 10 deg down from 3 m) meets the ground 3 / tan(10 deg) = 17.01 m ahead:
    # the image centre; a point at camera height straight ahead is 700 tan(10 deg) = 123.4 px above it
    u, v, _ = project(0.0, 0.0, 3.0 / math.tan(math.radians(10)))
    assert (float(u), float(v)) == pytest.approx((480.0, 270.0))
    u, v, depth = project(0.0, 3.0, 10.0)
    assert float(v) == pytest.approx(270 - 700 * math.tan(math.radians(10)))
    assert float(depth) == pytest.approx(10 * math.cos(math.radians(10)))
    # 1 m to the right at depth d along the axis: 700 / d px right of the centre
    u, _, depth = project(1.0, 0.0, 3.0 / math.tan(math.radians(10)))
    assert float(u) - 480 == pytest.approx(700 / float(depth))


def test_ground_scenes_are_seeded_and_hold_partial_and_false_boxes():
    a, b = ground_scene(2), ground_scene(2)
    assert a.owners == b.owners and all(np.array_equal(x.boxes, y.boxes) for x, y in zip(a.detections, b.detections))
    scores = np.concatenate([d.scores for d in a.detections])
    assert scores.min() >= 0.3 - 1e-6 and scores.max() <= 0.95 + 1e-6
    assert all(np.all(np.diff(d.scores) <= 0) for d in a.detections)  # highest score first
    false = sum(o is None for own in a.owners for o in own)
    real = sum(o is not None for own in a.owners for o in own)
    assert false > 100 and real > 1000
    boxes = np.concatenate([d.boxes for d in a.detections])
    assert boxes[:, 0].min() == 0.0 and boxes[:, 2].max() == pytest.approx(IMG_W - 1)  # cut by the edges
    assert boxes[:, 3].max() == pytest.approx(IMG_H - 1)
    # partial views: ground-truth boxes much wider for their height than a whole person (0.26)
    gt = np.concatenate([g for g in a.gt_boxes if len(g)])
    aspect = (gt[:, 2] - gt[:, 0]) / (gt[:, 3] - gt[:, 1])
    assert (aspect > 0.45).sum() > 20 and np.median(aspect) == pytest.approx(0.28, abs=0.05)


def test_blob_scene_ground_truth_is_the_unhidden_persons():
    s = blob_scene(1)
    assert len(s.gt_ids) == len(s.detections) == 150
    for ids, gt, own in zip(s.gt_ids, s.gt_boxes, s.owners):
        assert len(ids) == len(gt) and set(o for o in own if o is not None) <= set(ids)
