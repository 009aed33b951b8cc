"""The heading filters of runtime/heading/temporal_filters.py and grid_filter.py against hand-worked values.

References: for the delayed update, the fact that a noise-free constant-rate turn is a fixed point of it
(worked out below); for the grid filter, its first read-out worked by hand and its motion step against a
direct circular convolution with the sampled wrapped normal (summed over wraps, not via the FFT).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime.heading.grid_filter import GridHeadingFilter
from runtime.heading.temporal_filters import DEFAULT_TEMPORAL, TEMPORAL_FILTERS, make_smoother


def circ(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def one_hot(deg, bins=72):
    p = np.zeros(bins)
    p[int(round(deg / (360.0 / bins))) % bins] = 1.0
    return p


def peaked(deg, std=8.0, bins=72):
    th = np.arange(bins) * 360.0 / bins
    d = (th - deg + 180.0) % 360.0 - 180.0
    p = np.exp(-0.5 * (d / std) ** 2)
    return p / p.sum()


# ------------------------------------------------------------------ delayed measurements

# A 90 deg/s turn at 10 FPS (9 deg a frame) through 0, measured exactly. Confidences repeat with period 6:
# 0.9, 0.8, then four frames of 0.1. The gate (window 5) picks the 0.9 frame at age 0; four frames later that
# frame leaves the window and the 0.8 frame becomes the pick at age 4: every cycle hands the filter one fresh
# and one 4-frame-old (36 deg stale) sample.
CONFS = [0.9, 0.8, 0.1, 0.1, 0.1, 0.1]
RATE, DT = 90.0, 0.1


def turn_errors(kind):
    sm = make_smoother(kind, dt=DT, gate_chi2=None)
    errs, ages = [], []
    for k in range(80):
        truth = (300.0 + RATE * DT * k) % 360.0
        _, out = sm.update(truth, CONFS[k % 6])
        errs.append(circ(out, truth))
        ages.append(sm.gate.pick_age)
    return np.array(errs), ages


def test_stale_picks_really_are_four_frames_old():
    _, ages = turn_errors("paper")
    assert ages[5] == 4 and ages[6] == 0 and ages[11] == 4  # the 0.8 frame picked after the 0.9 frame left


def test_delayed_update_tracks_a_constant_rate_turn_where_the_paper_rule_lags():
    # With the state on the truth (theta(t), omega = 90), a sample of age a predicts h x = theta(t) - a dt omega
    # = theta(t - a dt): the innovation is 0 for fresh and stale picks alike, so the truth is a fixed point and
    # the error decays to 0. Stated bound: under 1 degree after 4 s. The paper's rule takes the stale sample
    # for the present: a 36 degree innovation every cycle, so it must stay far outside the bound.
    delayed, _ = turn_errors("delayed")
    paper, _ = turn_errors("paper")
    assert delayed[40:].max() < 1.0
    assert paper[40:].max() > 10.0 and paper[40:].mean() > 5.0


def test_delayed_age_zero_is_the_plain_kalman_update():
    a, b = make_smoother("delayed", dt=DT), make_smoother("paper", dt=DT)
    for k, conf in enumerate([0.5, 0.6, 0.7, 0.8, 0.9]):  # rising confidence: every pick is this frame's
        out_a, out_b = a.update(10.0 * k, conf)[1], b.update(10.0 * k, conf)[1]
        assert a.gate.pick_age == 0 and out_a == pytest.approx(out_b, abs=1e-12)


# ------------------------------------------------------------------ grid filter by hand

def test_grid_first_readout_by_hand():
    # Uniform prior: the heading marginal is the likelihood, floor 0.05 everywhere and 1 at bin 10 (50 deg).
    # Symmetric around bin 10 within +-45 deg: mean 50. Spread: sum w = 1 + 18 * 0.05 = 1.9,
    # sum w d^2 = 0.05 * 2 * 25 * (1 + 4 + ... + 81 = 285) = 712.5, var = 712.5 / 1.9 + 25 / 12.
    g = GridHeadingFilter(dt=0.1, floor=0.05, temper=1.0, half_window_deg=45.0, spread="window")
    assert g.predict() is None
    assert g.update(50.0, 1.0, one_hot(50.0)) == pytest.approx(50.0, abs=1e-9)
    assert g.std_deg == pytest.approx(math.sqrt(712.5 / 1.9 + 25.0 / 12.0), rel=1e-9)
    # the whole circle (the default): bins at 50 + 5k, k = -36 .. 35 (d = 5k, the far bin at d = -180);
    # sum L = 1 + 71 * 0.05 = 4.55, sum L d^2 = 0.05 * 25 * (2 * (1 + ... + 35^2 = 14910) + 36^2) = 38895
    c = GridHeadingFilter(dt=0.1, floor=0.05, temper=1.0, half_window_deg=45.0)
    assert c.update(50.0, 1.0, one_hot(50.0)) == pytest.approx(50.0, abs=1e-9)
    assert c.std_deg == pytest.approx(math.sqrt(38895.0 / 4.55 + 25.0 / 12.0), rel=1e-9)


def test_grid_bin_offset_moves_the_grid():
    g = GridHeadingFilter(bin_offset_deg=2.5)
    assert g.update(50.0, 1.0, one_hot(50.0)) == pytest.approx(52.5, abs=1e-9)


def test_grid_motion_step_is_the_wrapped_normal_convolution():
    dt, step = 0.1, 100.0  # rates -100, 0, 100 deg/s: shifts of -10, 0, 10 degrees per frame
    g = GridHeadingFilter(dt=dt, rate_cells=1, rate_step_deg=step, angle_std_deg=30.0, switch_s=0.0,
                          rate_std_deg=1e-6)  # no rate change: only the motion step acts
    rng = np.random.default_rng(0)
    g.g = rng.random((3, 72))
    g.g /= g.g.sum()
    before = g.g.copy()
    g._predict()
    th = np.arange(72) * 5.0
    var = 30.0 ** 2 * dt + (step * dt) ** 2 / 12.0
    ref = np.zeros_like(before)
    for k, rate in enumerate((-100.0, 0.0, 100.0)):
        d = th[:, None] - th[None, :] - rate * dt  # target minus source minus the shift
        kern = sum(np.exp(-0.5 * (d + 360.0 * m) ** 2 / var) for m in range(-3, 4))
        kern /= kern.sum(axis=0, keepdims=True)
        ref[k] = kern @ before[k]
    np.testing.assert_allclose(g.g, ref / ref.sum(), atol=1e-6)


# ------------------------------------------------------------------ flips

def test_default_does_not_follow_a_one_frame_front_back_flip():
    # 20 frames at 90 deg, one frame whose distribution says 270 with the same confidence, then 90 again.
    # Each of the 20 frames scales the 270 region by the floor (0.05) against 1 at 90, so before the flip the
    # prior there is < 0.05^2 of the prior at 90; the flip scales 90 by 0.05: the 90 mode keeps the peak.
    sm = make_smoother(DEFAULT_TEMPORAL, dt=0.1)
    for _ in range(20):
        sm.update(90.0, 0.9, peaked(90.0))
    _, flip = sm.update(270.0, 0.9, peaked(270.0))
    assert circ(flip, 90.0) < 5.0
    _, after = sm.update(90.0, 0.9, peaked(90.0))
    assert circ(after, 90.0) < 5.0
    sm2 = make_smoother(DEFAULT_TEMPORAL, dt=0.1)  # but a lasting turn-around is followed within 1.5 s
    for _ in range(20):
        sm2.update(90.0, 0.9, peaked(90.0))
    outs = [sm2.update(270.0, 0.9, peaked(270.0))[1] for _ in range(15)]
    assert circ(outs[-1], 270.0) < 10.0


def test_kalman_chi_square_gate_does_not_follow_a_one_frame_flip():
    sm = make_smoother("kalman", dt=0.1)
    for _ in range(20):
        sm.update(90.0, 0.9)
    assert circ(sm.update(270.0, 0.9)[1], 90.0) < 5.0


# ------------------------------------------------------------------ the 359/0 wrap, every filter

@pytest.mark.parametrize("kind", TEMPORAL_FILTERS)
def test_every_filter_across_the_wrap(kind):
    rng = np.random.default_rng(1)
    sm = make_smoother(kind, dt=0.1)
    for k in range(40):  # 10 deg/s from 340 through 0 to 19 deg
        truth = (340.0 + 1.0 * k) % 360.0
        z = (truth + rng.normal(0, 1.0)) % 360.0
        _, out = sm.update(z, 0.9, peaked(z))
        assert 0.0 <= out < 360.0
        assert circ(out, 180.0) > 150.0  # never pulled to the far side
        if k >= 10:
            assert circ(out, truth) < 8.0
    for _ in range(10):  # standing on the wrap, measured at 359 and 1 alternately
        for z in (359.0, 1.0):
            _, out = sm.update(z, 0.9, peaked(z))
    assert circ(out, 0.0) < 5.0 and sm.std_deg is not None and sm.std_deg > 0


@pytest.mark.parametrize("kind", TEMPORAL_FILTERS)
def test_every_filter_coasts_and_resets(kind):
    sm = make_smoother(kind, dt=0.1)
    assert sm.coast() is None and sm.std_deg is None
    sm.update(359.0, 0.9, peaked(359.0))
    assert circ(sm.coast(), 359.0) < 5.0
    sm.reset()
    assert sm.coast() is None


def test_unknown_filter_is_refused():
    with pytest.raises(ValueError, match="grid"):
        make_smoother("median")


# ------------------------------------------------------------------ the walking cue

class Walk:
    def __init__(self, heading_deg, speed_mps):
        self.heading_deg, self.speed_mps = heading_deg, speed_mps


def test_grid_walking_weight_by_hand():
    # a flat table: the marginal after the cue is W itself, normalised. At 0.5 m/s (half the reference speed)
    # kappa = 4 * 0.5 = 2: W(90) = 1, W(180) = 0.02 + 0.98 e^(2 (cos 90 - 1)) = 0.02 + 0.98 e^-2,
    # W(270) = 0.02 + 0.98 e^-4
    g = GridHeadingFilter(dt=0.1)
    g.g = np.full((len(g.rates), 72), 1.0 / (len(g.rates) * 72))
    g.walking(90.0, 0.5)
    m = g.marginal()
    assert m[18] / m[54] == pytest.approx(1.0 / (0.02 + 0.98 * math.exp(-4.0)), rel=1e-9)
    assert m[36] / m[18] == pytest.approx(0.02 + 0.98 * math.exp(-2.0), rel=1e-9)
    assert g.deg == pytest.approx(90.0, abs=1e-9)  # symmetric around 90
    fast = GridHeadingFilter(dt=0.1)  # 2 m/s: kappa stays at 4
    fast.g = np.full((len(fast.rates), 72), 1.0)
    fast.walking(90.0, 2.0)
    mf = fast.marginal()
    assert mf[18] / mf[54] == pytest.approx(1.0 / (0.02 + 0.98 * math.exp(-8.0)), rel=1e-9)
    assert GridHeadingFilter().walking(90.0, 1.0) is None  # nothing before the first measurement


@pytest.mark.parametrize("walk_deg, model_deg", [(358.0, 2.0), (2.0, 358.0)])
def test_grid_walking_across_the_wrap(walk_deg, model_deg):
    sm = make_smoother("grid", dt=0.1)
    for _ in range(10):
        _, out = sm.update(model_deg, 0.9, peaked(model_deg), Walk(walk_deg, 1.2))
    assert circ(out, 0.0) < 5.0  # between the two, never near 180


def test_grid_walking_cue_also_acts_while_coasting():
    sm = make_smoother("grid", dt=0.1)
    for _ in range(10):
        sm.update(90.0, 0.9, peaked(90.0))
    outs = [sm.coast(Walk(120.0, 1.2)) for _ in range(15)]
    plain = make_smoother("grid", dt=0.1)
    for _ in range(10):
        plain.update(90.0, 0.9, peaked(90.0))
    drift = [plain.coast() for _ in range(15)]
    assert circ(outs[-1], 120.0) < 10.0 and circ(drift[-1], 90.0) < 10.0


@pytest.mark.parametrize("kind", ["paper", "delayed", "kalman"])
def test_kalman_smoothers_ignore_the_walking_cue(kind):
    a, b = make_smoother(kind, dt=0.1), make_smoother(kind, dt=0.1)
    for k in range(12):
        deg = (80.0 + 3 * k) % 360.0
        assert a.update(deg, 0.8) == b.update(deg, 0.8, None, Walk(270.0, 1.5))
    assert a.coast() == b.coast(Walk(270.0, 1.5))
