"""Camera motion read from the boxes (runtime/track/camera_motion.py) and its use in the tracker: hand-computed
shifts, each rule of the module docstring on a case that only it decides, and a camera jolt that breaks every id
without the compensation and none with it."""
from __future__ import annotations

import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.track.camera_motion import estimate_shift
from runtime.track.tracker import Tracker
from runtime.types import Detections

H, W = 100.0, 40.0


def boxes_at(xs, ys=None, h=H, w=W) -> np.ndarray:
    ys = [200.0] * len(xs) if ys is None else ys
    return np.array([[x, y, x + w, y + h] for x, y in zip(xs, ys)], float)


XS = [0.0, 150.0, 300.0, 450.0, 600.0, 750.0]  # six people, far apart (no pair closer than 1.5 heights)


def test_fixed_camera_gives_no_shift():
    pred = boxes_at(XS)
    dets = pred + np.array([2.0, -1.0, 2.0, -1.0]) * np.array([[1], [-1], [1], [-1], [1], [-1]])  # noise 2 px
    est = estimate_shift(pred, dets)
    assert not est.taken and est.support == 6  # the zero shift explains all six (residuals 0.022 h <= 0.07)


def test_a_shared_pan_is_found_exactly():
    pred = boxes_at(XS)
    est = estimate_shift(pred, pred + [24.0, -6.0, 24.0, -6.0])
    assert est.taken and est.support == 6 and est.reference == 6
    np.testing.assert_allclose(est.shift, [24.0, -6.0])


def test_shift_is_the_mean_of_the_inliers():
    # displacements 20, 22, 24 px (tol 7 px at h 100): each candidate is within 7 px of the others, so all three
    # have support 3; the tie goes to the smallest |t| = 20, whose inliers are all three: mean (20+22+24)/3 = 22
    pred = boxes_at(XS[:3])
    dets = pred + np.array([[20.0, 0, 20.0, 0], [22.0, 0, 22.0, 0], [24.0, 0, 24.0, 0]])
    np.testing.assert_allclose(estimate_shift(pred, dets).shift, [22.0, 0.0])


def test_starting_a_motion_needs_the_larger_share():
    # 6 reference tracks, 4 of them seen shifted by 30 px, 2 not detected: share 4/6 = 0.67 < 0.75 to start, >= 0.5
    # to keep a motion going; the zero shift explains none (support(0) = 0 < 3)
    pred = boxes_at(XS)
    dets = pred[:4] + [30.0, 0.0, 30.0, 0.0]
    assert not estimate_shift(pred, dets, moving=False).taken
    np.testing.assert_allclose(estimate_shift(pred, dets, moving=True).shift, [30.0, 0.0])


def test_no_shift_when_half_the_tracks_stay_put():
    # 3 of 6 at their predictions, 3 shifted by 30 px: support(0) = 3 >= 0.5 * 6, so the frame needs no shift
    pred = boxes_at(XS)
    dets = np.concatenate([pred[:3], pred[3:] + [30.0, 0.0, 30.0, 0.0]])
    assert not estimate_shift(pred, dets, moving=True).taken


def test_two_people_turning_together_are_not_a_camera():
    pred = boxes_at(XS[:2])  # fewer than MIN_SUPPORT = 3 reference tracks
    assert not estimate_shift(pred, pred + [30.0, 0.0, 30.0, 0.0], moving=True).taken
    pred = boxes_at(XS[:4])  # 4 tracks, only 2 agree: support 2 < 3, although the zero shift explains none
    dets = np.concatenate([pred[:2] + [30.0, 0.0, 30.0, 0.0], pred[2:] + [0.0, 45.0, 0.0, 45.0]])
    dets[3] += [90.0, 0.0, 90.0, 0.0]
    assert not estimate_shift(pred, dets, moving=True).taken


def test_a_box_of_another_size_is_not_the_same_person():
    # each detection is the prediction shifted by 30 px but 1.5x as tall (outside the 1.3 height ratio)
    pred = boxes_at(XS)
    dets = pred + [30.0, 0.0, 30.0, 0.0]
    dets[:, 3] = dets[:, 1] + 1.5 * H
    assert not estimate_shift(pred, dets, moving=True).taken


def test_distances_count_in_each_tracks_height():
    # near people (200 px tall) seen shifted 30 px, far ones (50 px) 35 px. A 5 px disagreement is 0.025 of a near
    # height (within tol 0.07) but 0.1 of a far one (outside): candidate 30 keeps only the 3 near people, candidate
    # 35 all 6 (the near ones accept it). The shift is the mean of the inliers: (3 * 30 + 3 * 35) / 6 = 32.5
    pred = np.concatenate([boxes_at(XS[:3], h=200.0, w=80.0), boxes_at(XS[3:], h=50.0, w=20.0)])
    dets = pred + [30.0, 0.0, 30.0, 0.0]
    dets[3:] += [5.0, 0.0, 5.0, 0.0]
    est = estimate_shift(pred, dets, moving=True, tol=0.07)
    assert est.support == 6
    np.testing.assert_allclose(est.shift, [32.5, 0.0])
    # with the near people 35 and the far ones 30 instead, no candidate suits all: 30 keeps the far 3 and the near
    # (5 / 200 = 0.025), so it still wins with 6; at tol 0.02 the near people refuse it: 3 against 3, the smaller |t|
    dets = pred + [30.0, 0.0, 30.0, 0.0]
    dets[:3] += [5.0, 0.0, 5.0, 0.0]
    np.testing.assert_allclose(estimate_shift(pred, dets, moving=True, tol=0.07).shift, [32.5, 0.0])
    tight = estimate_shift(pred, dets, moving=True, tol=0.02, keep_share=0.5)
    assert tight.support == 3
    np.testing.assert_allclose(tight.shift, [30.0, 0.0])


def test_no_reference_or_no_detection():
    assert not estimate_shift(np.zeros((0, 4)), boxes_at(XS)).taken
    assert not estimate_shift(boxes_at(XS), np.zeros((0, 4))).taken


# ---------------------------------------------------------------- in the tracker

def _walk(tracker: Tracker, frames: int, jolt_at: int, jolt: float, hidden: int | None = None):
    """Five people walking right at 4 px a frame; from frame ``jolt_at`` on the camera has turned: everybody sits
    ``jolt`` px further left (0.6 heights: more than a box width, so no box overlaps its prediction); person
    ``hidden`` is not detected for the 3 frames from the jolt on. Returns the ids of each person per frame."""
    xs = np.array(XS[:5])
    seen = []
    for f in range(frames):
        x = xs + 4.0 * f - (jolt if f >= jolt_at else 0.0)
        keep = [k for k in range(5) if not (hidden == k and jolt_at <= f < jolt_at + 3)]
        b = boxes_at(x[keep])
        out = tracker.update(Detections(b.astype(np.float32), np.full(len(b), 0.9, np.float32)))
        by_box = {round(float(t.box[0]), 1): t.id for t in out}
        seen.append({k: by_box.get(round(float(x[k]), 1)) for k in keep})
    return seen


def test_a_camera_jolt_keeps_every_id_with_compensation_and_none_without():
    on = _walk(Tracker(), 20, jolt_at=10, jolt=60.0, hidden=2)
    off = _walk(Tracker(camera_motion=False), 20, jolt_at=10, jolt=60.0, hidden=2)
    before = on[9]
    assert sorted(before) == [0, 1, 2, 3, 4] and None not in before.values()
    # with compensation the four people seen at the jolt keep their ids, and the one hidden through it comes back
    # with its own id 3 frames later (its lost track moved with the camera)
    for f in range(10, 20):
        assert all(on[f][k] == before[k] for k in on[f]), f
    assert on[13][2] == before[2]
    # without it every box is 60 px from its prediction (IoU 0): all lose their ids, new ones are born
    assert off[9] == before
    assert all(off[19][k] not in before.values() for k in range(5))


def test_fixed_camera_scene_is_the_same_with_and_without_compensation():
    on = _walk(Tracker(), 20, jolt_at=99, jolt=0.0, hidden=None)
    off = _walk(Tracker(camera_motion=False), 20, jolt_at=99, jolt=0.0, hidden=None)
    assert on == off and len(set(on[19].values())) == 5


@pytest.mark.parametrize("name, value", [("camera_tol", -0.1), ("camera_share", 1.5), ("camera_start_share", -1)])
def test_bad_camera_settings_are_refused(name, value):
    with pytest.raises(HoeError, match=name):
        Tracker(**{name: value})
