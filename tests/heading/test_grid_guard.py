"""The grid filter's guard (runtime/heading/grid_filter.py, "Guard"): its CUSUM worked by hand on an 8-bin table,
and hand-made sequences: a lasting flip it must follow, a one-frame flip it must ignore, a slow turn while
walking.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime.heading.grid_filter import GridHeadingFilter

F = 0.01  # the floor of the hand-worked case


def circ(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def peaked(deg, std=8.0, bins=72):
    th = np.arange(bins) * 360.0 / bins
    d = (th - deg + 180.0) % 360.0 - 180.0
    p = np.exp(-0.5 * (d / std) ** 2)
    return p / p.sum()


def still_grid(**kw):
    """8 bins, one rate cell (0 deg/s) and a negligible diffusion: the motion step is the identity."""
    return GridHeadingFilter(dt=0.1, bins=8, rate_cells=0, rate_step_deg=1e-6, angle_std_deg=1e-6, floor=F,
                             temper=1.0, **kw)


def test_cusum_by_hand_on_eight_bins():
    # frame 1, one-hot at bin 0: L = (1, F, ..., F), the table is L / (1 + 7F) and the guard has not run.
    # frame 2, one-hot at bin 4: l = log(8 m_4) = log(8 F / (1 + 7F)); S = w (min(-l, clip) - k) with w = 1.
    g = still_grid(guard_h=4.0, guard_k=0.5, guard_clip=3.0)
    one_hot = np.eye(8)
    g.update(0.0, 1.0, one_hot[0])
    assert g.guard_s == 0.0
    g.update(180.0, 1.0, one_hot[4])
    minus_l = -math.log(8 * F / (1 + 7 * F))  # 2.593
    assert g.guard_s == pytest.approx(minus_l - 0.5, abs=1e-9)
    # frame 2's table: (1, F, .., F) x (F, .., 1 at bin 4, ..) = F at bins 0 and 4, F^2 elsewhere, over 2F + 6F^2
    # frame 3, one-hot at bin 2 (a third heading): 8 m_2 = 8 F / (2 + 6F), -l = 3.25 is clipped to 3, S = 2.093
    # + 2.5 > h = 4: the belief is dropped and the table is frame 3's likelihood alone.
    assert -math.log(8 * F / (2 + 6 * F)) > 3.0
    g.update(90.0, 1.0, one_hot[2])
    assert g.reseeds == 1 and g.guard_s == 0.0
    assert g.marginal()[2] == pytest.approx(1.0 / (1.0 + 7.0 * F))


def test_the_update_itself_follows_a_repeated_sharp_flip_and_drains_the_cusum():
    # the same two frames, then bin 4 again: the floor already moved the table to bin 4 (m_4 = 1 / (2 + 6F)),
    # so l = log(8 / (2 + 6F)) > 0 and S falls: 2.093 - (log(8 / (2 + 6F)) + 0.5), by hand 0.237
    g = still_grid(guard_h=4.0, guard_k=0.5, guard_clip=3.0)
    one_hot = np.eye(8)
    g.update(0.0, 1.0, one_hot[0])
    g.update(180.0, 1.0, one_hot[4])
    g.update(180.0, 1.0, one_hot[4])
    want = (-math.log(8 * F / (1 + 7 * F)) - 0.5) - (math.log(8 / (2 + 6 * F)) + 0.5)
    assert g.guard_s == pytest.approx(want, abs=1e-9) and 0.2 < want < 0.3 and g.reseeds == 0


def test_flat_distribution_drains_the_cusum():
    g = still_grid(guard_h=4.0, guard_k=0.5, guard_clip=3.0)
    g.update(0.0, 1.0, np.eye(8)[0])
    g.update(180.0, 1.0, np.eye(8)[4])
    s = g.guard_s
    g.update(0.0, 1.0, np.full(8, 1 / 8))  # l = log(8 * 1/8) = 0: S falls by k
    assert g.guard_s == pytest.approx(s - 0.5)


def test_one_frame_alone_can_never_reseed():
    with pytest.raises(ValueError):
        GridHeadingFilter(guard_h=2.0, guard_k=0.5, guard_clip=3.0)  # clip - k = 2.5 > h


@pytest.mark.parametrize("fps", [10.0, 15.0, 30.0])
def test_one_frame_flip_is_ignored_and_a_lasting_one_followed_within_half_a_second(fps):
    # 2 s at 90 deg (sharp, confident), then 270: one frame of it is ignored; a lasting one is followed to
    # within 20 deg in 0.5 s at every frame rate (stated in the module docstring: about h / (d - k) tenths).
    kw = dict(dt=1.0 / fps, guard_h=4.0, guard_k=0.5, guard_clip=3.0)
    g = GridHeadingFilter(**kw)
    for _ in range(int(2 * fps)):
        g.update(90.0, 0.9, peaked(90.0))
    assert circ(g.update(270.0, 0.9, peaked(270.0)), 90.0) < 5.0
    outs = [g.update(90.0, 0.9, peaked(90.0)) for _ in range(int(fps))]
    assert max(circ(o, 90.0) for o in outs) < 5.0 and g.reseeds == 0
    g2 = GridHeadingFilter(**kw)
    for _ in range(int(2 * fps)):
        g2.update(90.0, 0.9, peaked(90.0))
    outs = [g2.update(270.0, 0.9, peaked(270.0)) for _ in range(int(round(0.5 * fps)))]
    assert circ(outs[-1], 270.0) < 20.0


def test_slow_turn_while_walking_is_tracked_without_reseeding():
    # 30 deg/s for 6 s at 15 FPS, the model right to within N(0, 10 deg) and never flipping: the guard never
    # fires, and the filter's error is below the raw estimate's.
    rng = np.random.default_rng(3)
    fps = 15.0
    g = GridHeadingFilter(dt=1 / fps, guard_h=4.0, guard_k=0.5, guard_clip=3.0)
    raw_err, out_err = [], []
    for k in range(int(6 * fps)):
        truth = (10.0 + 30.0 * k / fps) % 360.0
        z = (truth + rng.normal(0, 10.0)) % 360.0
        out = g.update(z, 0.7, peaked(z, std=12.0))
        if k >= fps:
            raw_err.append(circ(z, truth))
            out_err.append(circ(out, truth))
    assert g.reseeds == 0
    assert np.mean(out_err) < np.mean(raw_err)
