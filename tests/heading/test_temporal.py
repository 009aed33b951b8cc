"""Confidence gate and circular Kalman filter (runtime/heading/temporal.py), including the 359/0 wrap.

References: a hand-written (deg, conf) sequence for the gate; the Kalman equations worked by hand for one
step, and a plain-NumPy 2-state Kalman filter with wrapped innovation written out below (not filterpy).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from runtime.heading.temporal import AngleKalman, ConfidenceGate, TrackSmoother, wrap180, wrap360


def circ(a, b):
    """Absolute circular difference in degrees."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


# ---------------------------------------------------------------- helpers

def test_wrap_helpers():
    assert wrap180(190) == -170 and wrap180(-190) == 170 and wrap180(180) == -180 and wrap180(0) == 0
    assert wrap360(-10) == 350 and wrap360(720) == 0 and wrap360(-1e-17) == 0.0 and wrap360(359.5) == 359.5


# ---------------------------------------------------------------- gate

SEQ = [(10, 0.5), (20, 0.9), (30, 0.4), (40, 0.3), (50, 0.2), (60, 0.1), (70, 0.35), (80, 0.35)]


def test_gate_picks_most_confident_of_last_five():
    g = ConfidenceGate(window=5)
    expected = [(10, 0.5), (20, 0.9), (20, 0.9), (20, 0.9), (20, 0.9),
                (20, 0.9),  # window frames 1..5 still holds 20/0.9
                (30, 0.4),  # 20/0.9 left the window; best of 30/.4 40/.3 50/.2 60/.1 70/.35
                (80, 0.35)]  # 40/.3 50/.2 60/.1 70/.35 80/.35: a tie goes to the newer estimate
    got = [g.update(d, c) for d, c in SEQ]
    assert got == [(float(d), pytest.approx(c)) for d, c in expected]
    assert g.pick_age == 0


def test_gate_min_confidence_never_uses_weak_estimates():
    g = ConfidenceGate(window=5, min_confidence=0.5)
    got = [g.update(d, c) for d, c in SEQ]
    assert got[:6] == [(10.0, 0.5), (20.0, 0.9), (20.0, 0.9), (20.0, 0.9), (20.0, 0.9), (20.0, 0.9)]
    assert got[6:] == [None, None]
    assert g.pick_seq is None


def test_gate_skip_ages_the_window_and_nan_is_ignored():
    g = ConfidenceGate(window=3)
    assert g.update(100, 0.9) == (100.0, 0.9)
    assert g.skip() == (100.0, 0.9) and g.pick_age == 1
    assert g.update(float("nan"), 0.99) == (100.0, 0.9) and g.pick_age == 2
    assert g.skip() is None  # 100 has left the 3-frame window
    g.reset()
    assert g.update(5, 0.1) == (5.0, 0.1)


def test_gate_across_the_wrap_returns_the_sample_itself():
    g = ConfidenceGate(window=5)
    for d, c in [(358, 0.6), (2, 0.7), (359, 0.5)]:
        out = g.update(d, c)
    assert out == (2.0, 0.7)  # no averaging: never 180


# ---------------------------------------------------------------- Kalman

def reference_kf(meas, dt=0.1, meas_std=10.0, accel_std=200.0, rate_std0=90.0, min_conf=0.05):
    """Independent 2-state filter: x = (angle, rate), innovation wrapped, angle wrapped after update."""
    F = np.array([[1.0, dt], [0.0, 1.0]])
    q = accel_std ** 2
    Q = q * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
    out, x, P = [], None, None
    for z, conf in meas:
        R = meas_std ** 2 / max(conf, min_conf)
        if x is None:
            x = np.array([z % 360.0, 0.0])
            P = np.diag([R, rate_std0 ** 2])
        else:
            x = F @ x
            P = F @ P @ F.T + Q
            y = (z - x[0] + 180.0) % 360.0 - 180.0
            S = P[0, 0] + R
            K = P[:, 0] / S
            x = x + K * y
            P = P - np.outer(K, P[0, :])
            x[0] %= 360.0
        out.append(x[0])
    return np.array(out)


def test_kalman_first_step_across_the_wrap_by_hand():
    kf = AngleKalman(dt=0.1, meas_std_deg=10.0, accel_std_deg=200.0, rate_std0_deg=90.0)
    assert kf.predict() is None
    assert kf.update(350.0, 1.0) == pytest.approx(350.0)
    # P0 = diag(100, 8100); predicted P00 = 100 + 0.1^2 * 8100 + 0.1^4/4 * 200^2 = 100 + 81 + 1 = 182
    # innovation wrap(10 - 350) = +20; K = 182 / (182 + 100); estimate 350 + 20 K = 362.908 -> 2.908
    expected = (350.0 + 20.0 * 182.0 / 282.0) % 360.0
    assert kf.update(10.0, 1.0) == pytest.approx(expected, abs=1e-9)


def test_kalman_matches_reference_on_a_noisy_sweep_through_zero():
    rng = np.random.default_rng(3)
    truth = (350.0 + 1.0 * np.arange(60)) % 360.0  # 350 -> 49 through 0
    meas = [((t + rng.normal(0, 3)) % 360.0, float(rng.uniform(0.2, 1.0))) for t in truth]
    kf = AngleKalman()
    got = np.array([kf.update(z, c) for z, c in meas])
    np.testing.assert_allclose(got, reference_kf(meas), atol=1e-9)


def test_sweep_350_to_10_never_near_180_and_tracks_the_truth():
    rng = np.random.default_rng(4)
    kf = AngleKalman(dt=0.04)
    truth = [(350.0 + k) % 360.0 for k in range(21)]  # 350, 351, ..., 359, 0, ..., 10
    for t in truth:
        out = kf.update((t + rng.normal(0, 2)) % 360.0, 0.8)
        assert 0.0 <= out < 360.0
        assert circ(out, 180.0) > 150.0  # nowhere near the far side
        assert circ(out, t) < 6.0


def test_converges_to_a_constant_measurement():
    kf = AngleKalman()
    for _ in range(100):
        out = kf.update(42.0, 0.7)
    assert out == pytest.approx(42.0, abs=1e-3)
    assert abs(kf.kf.x[1, 0]) < 0.05  # the rate settles to 0
    kf.reset()
    for k in range(100):  # a heading right on the wrap, measured 359 / 1 alternately
        out = kf.update(359.0 if k % 2 else 1.0, 0.7)
    assert circ(out, 0.0) < 1.0


def test_low_confidence_moves_the_estimate_less():
    shifts = {}
    for conf in (1.0, 0.5, 0.1):
        kf = AngleKalman()
        for _ in range(30):
            kf.update(100.0, 1.0)
        shifts[conf] = circ(kf.update(130.0, conf), 100.0)
    assert shifts[1.0] > shifts[0.5] > shifts[0.1] > 0.0
    # R = R0 / conf: the conf-0.1 step equals a full-confidence step with 10x the variance
    kf2 = AngleKalman(meas_std_deg=10.0 * math.sqrt(10.0))
    kf2.update(100.0, 10.0)  # conf 10 with R0*10 gives the same initial R as the default at conf 1
    for _ in range(29):
        kf2.update(100.0, 10.0)
    assert circ(kf2.update(130.0, 1.0), 100.0) == pytest.approx(shifts[0.1], rel=1e-9)


def test_chi_square_gate_resists_a_single_flip_but_follows_a_lasting_turn():
    def run(gate, flips):
        kf = AngleKalman(gate_chi2=gate)
        for _ in range(40):
            kf.update(90.0, 0.9)
        outs = [kf.update(270.0, 0.9) for _ in range(flips)]
        return kf, outs
    kf, outs = run(None, 1)
    assert circ(outs[0], 90.0) > 20.0  # without the gate one flip drags the estimate a long way
    kf, outs = run(3.841, 1)
    assert kf.last_outlier and circ(outs[0], 90.0) < 3.0
    _, outs = run(3.841, 40)  # the person really turned: followed within 4 s
    assert circ(outs[-1], 270.0) < 10.0


def test_predict_coasts_with_the_angular_rate_and_wraps():
    kf = AngleKalman(dt=0.1)
    for k in range(50):
        kf.update((300.0 + 6.0 * k) % 360.0, 1.0)  # 60 deg/s
    last = kf.update((300.0 + 6.0 * 50) % 360.0, 1.0)  # 600 -> 240
    p1 = kf.predict()
    assert circ(p1, last + 6.0) < 0.5
    assert circ(kf.predict(), last + 12.0) < 0.5
    kf.reset()
    assert kf.predict() is None


# ---------------------------------------------------------------- track smoother

def test_smoother_feeds_each_picked_sample_once():
    sm = TrackSmoother(window=5)
    out = [sm.update(d, c) for d, c in [(100, 0.9), (300, 0.1), (300, 0.1), (300, 0.1)]]
    # the gate holds 100/0.9; the filter saw it once and coasts with zero rate: exactly 100
    assert out == [(100.0, 100.0)] * 4
    g, s = sm.update(300, 0.1)
    assert g == 100.0 and s == 100.0
    g, s = sm.update(300, 0.1)  # 100 leaves the window: the newest 300/0.1 is picked and fed
    # 300 is 160 degrees *below* 100 on the circle: the estimate moves down through 0, not up through 200
    assert g == 300.0 and (s > 300.0 or s < 100.0)


def test_smoother_coast_and_min_confidence():
    sm = TrackSmoother(window=2, min_confidence=0.3)
    assert sm.update(10, 0.1) == (None, None)  # nothing usable yet, filter not started
    assert sm.coast() is None
    assert sm.update(350, 0.8) == (350.0, 350.0)
    assert sm.coast() == pytest.approx(350.0)
    assert sm.coast() == pytest.approx(350.0)  # 350 has left the 2-frame window; the filter coasts
    g, s = sm.update(20, 0.9)
    assert g == 20.0 and (s > 350.0 or s < 20.0)  # moved the short way, across 0
    sm.reset()
    assert sm.coast() is None
