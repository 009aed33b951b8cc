"""Per-track temporal filtering of the heading: the paper's confidence gate and a circular Kalman filter.

Angles are degrees in [0, 360), MEBOW convention (runtime/types.py). Both stages behave across the 359/0
wrap: no angle is ever averaged or differenced without wrapping the difference to [-180, 180).

- ``ConfidenceGate`` (the Part-HOE paper's robot-following rule): keep the last ``window`` frames and use
  the most confident estimate among them; an estimate under ``min_confidence`` is never used. Ties go to
  the newer estimate. Angles are kept wrapped to [0, 360). ``skip()`` records a frame without an estimate,
  so the window is in frames.
- ``AngleKalman``: filterpy ``KalmanFilter`` with state (angle, angular rate), F = [[1, dt], [0, 1]],
  H = [1, 0], process noise from a white angular acceleration (``Q_discrete_white_noise``). filterpy's
  linear update has no residual hook, so the measurement is unwrapped relative to the prediction,
  z' = pred + wrap(z - pred) with wrap(a) = (a + 180) mod 360 - 180; after the update the state angle is
  wrapped back to [0, 360). The measurement variance grows as the confidence falls,
  R = meas_std^2 / max(conf, min_conf). Optional chi-square gate (``gate_chi2``, e.g. 3.84 = df 1, 95%):
  when the normalised innovation y^2 / (P + R) exceeds it (typically a front/back flip of the model), R is
  inflated just enough to bring it to the gate, so one wild frame moves the estimate only a little while a
  lasting change is still followed as the prediction's uncertainty grows.
  Delayed measurement (``update(..., age=a)``, a >= 0 frames): z is the heading a frames ago, T = a * dt
  seconds before the state's time. On the constant-rate state, theta(t - T) = theta(t) - T omega(t) plus the
  acceleration's share, so H = [1, -T] and R grows by that share's variance, q T^4 / 4 (the angle entry of
  the white-acceleration Q over T; its correlation with the state's own process noise is ignored). a = 0 is
  the plain update above.
- ``GatedSmoother``: the one place every heading smoother's shared steps live (temporal_filters.py's
  protocol): the gate runs on every frame whatever the filter; ``update`` fuses this frame's estimate when it
  is ``usable`` (finite, confidence >= min_confidence) and only predicts otherwise; ``coast`` ages the gate and
  predicts; ``reset`` clears both. A subclass names its filter's predict (``_predict``) and fuse (``_fuse``).
- ``TrackSmoother``: the gate then the filter, for one track. The filter is fed the gate's pick only when
  that pick is a sample it has not seen (a pick held for several frames is not counted again as new
  evidence); otherwise it coasts. The picks' order is monotonic, so one counter suffices.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from runtime.geometry import wrap180, wrap360


def usable(deg, conf=0.0, min_conf: float = -math.inf) -> bool:
    """An estimate a filter may use: both numbers given and finite, the confidence at least ``min_conf``."""
    return (deg is not None and conf is not None and math.isfinite(deg) and math.isfinite(conf)
            and conf >= min_conf)


class ConfidenceGate:
    """The most confident of the last ``window`` frames (see the module docstring)."""

    def __init__(self, window: int = 5, min_confidence: float = 0.0):
        if window < 1:
            raise ValueError(f"window must be >= 1, got {window}")
        self.window = int(window)
        self.min_confidence = float(min_confidence)
        self._buf: deque = deque(maxlen=self.window)  # (seq, deg, conf) or None for a frame without estimate
        self._seq = 0
        self.pick_seq: int | None = None  # sequence number of the last pick (increases with each frame)
        self.pick_age: int | None = None  # frames since the picked estimate (0 = this frame)
        self.pick_conf: float | None = None  # the picked estimate's confidence
        self.pick_deg: float | None = None  # the picked estimate's angle (on frames without an estimate too)

    def update(self, deg: float, conf: float) -> tuple[float, float] | None:
        """Add this frame's estimate; return (deg, conf) of the most confident usable one in the window."""
        self._buf.append((self._seq, wrap360(deg), float(conf)) if usable(deg, conf) else None)
        self._seq += 1
        return self._pick()

    def skip(self) -> tuple[float, float] | None:
        """A frame without an estimate: ages the window. Returns the pick among the remaining frames."""
        self._buf.append(None)
        self._seq += 1
        return self._pick()

    def reset(self) -> None:
        self._buf.clear()
        self.pick_seq = self.pick_age = self.pick_conf = self.pick_deg = None

    def _pick(self) -> tuple[float, float] | None:
        best = None
        for item in self._buf:  # oldest first; ">=" lets a newer estimate win a tie
            if item is not None and item[2] >= self.min_confidence and (best is None or item[2] >= best[2]):
                best = item
        if best is None:
            self.pick_seq = self.pick_age = self.pick_conf = self.pick_deg = None
            return None
        self.pick_seq = best[0]
        self.pick_conf = best[2]
        self.pick_deg = best[1]
        self.pick_age = self._seq - 1 - best[0]
        return best[1], best[2]


class AngleKalman:
    """Heading filter on the circle (see the module docstring). All angles in degrees, rates in deg/s."""

    def __init__(self, dt: float = 0.1, meas_std_deg: float = 10.0, accel_std_deg: float = 200.0,
                 rate_std0_deg: float = 90.0, min_conf: float = 0.05, gate_chi2: float | None = None):
        self.dt = float(dt)
        self.meas_var = float(meas_std_deg) ** 2
        self.accel_var = float(accel_std_deg) ** 2
        self.rate_var0 = float(rate_std0_deg) ** 2
        self.min_conf = float(min_conf)
        self.gate_chi2 = gate_chi2
        self.kf: KalmanFilter | None = None
        self.last_outlier = False  # the last update was inflated by the chi-square gate

    def measurement_var(self, conf: float) -> float:
        return self.meas_var / max(float(conf), self.min_conf)

    def update(self, deg: float, conf: float, age: int = 0) -> float:
        """Predict one frame, then fuse one measurement taken ``age`` frames ago (0 = this frame); returns the
        smoothed angle in [0, 360). A non-finite one only coasts."""
        self.last_outlier = False
        if not usable(deg, conf):
            out = self.predict()
            return math.nan if out is None else out
        r = self.measurement_var(conf)
        if self.kf is None:
            self.kf = self._start(wrap360(deg), r)
            return wrap360(self.kf.x[0, 0])
        self.kf.predict()
        lag = max(int(age), 0) * self.dt
        h = np.array([[1.0, -lag]])
        r += self.accel_var * lag ** 4 / 4.0
        pred = float((h @ self.kf.x)[0, 0])
        y = wrap180(float(deg) - pred)
        if self.gate_chi2 is not None:
            p = float((h @ self.kf.P @ h.T)[0, 0])
            if y * y / (p + r) > self.gate_chi2:
                r = max(r, y * y / self.gate_chi2 - p)
                self.last_outlier = True
        self.kf.update(np.array([[pred + y]]), R=np.array([[r]]), H=h)
        self.kf.x[0, 0] = wrap360(self.kf.x[0, 0])
        return float(self.kf.x[0, 0])

    @property
    def std_deg(self) -> float | None:
        """1-sigma of the angle estimate, sqrt(P[0, 0]) in degrees (None before the first update)."""
        return None if self.kf is None else float(np.sqrt(max(float(self.kf.P[0, 0]), 0.0)))

    def predict(self) -> float | None:
        """Coast one step without a measurement (None before the first update)."""
        if self.kf is None:
            return None
        self.kf.predict()
        self.kf.x[0, 0] = wrap360(self.kf.x[0, 0])
        return float(self.kf.x[0, 0])

    def reset(self) -> None:
        self.kf = None
        self.last_outlier = False

    def _start(self, deg: float, r: float) -> KalmanFilter:
        kf = KalmanFilter(dim_x=2, dim_z=1)
        kf.F = np.array([[1.0, self.dt], [0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0]])
        kf.Q = Q_discrete_white_noise(dim=2, dt=self.dt, var=self.accel_var)
        kf.x = np.array([[deg], [0.0]])
        kf.P = np.diag([r, self.rate_var0])
        return kf


class GatedSmoother:
    """The paper's gate plus one heading filter, for one track (see the module docstring): the steps every
    smoother shares. ``filter`` has ``std_deg``, ``reset()``; a subclass gives ``_predict(walk)`` (one frame
    without a measurement) and ``_fuse(deg, conf, probs, walk)`` (one frame with a usable one)."""

    def __init__(self, window: int, min_confidence: float, filt):
        self.gate = ConfidenceGate(window, min_confidence)
        self.filter = filt
        self.min_confidence = float(min_confidence)

    @property
    def std_deg(self) -> float | None:
        return self.filter.std_deg

    def update(self, deg: float, conf: float, probs=None, walk=None) -> tuple[float | None, float | None]:
        """This frame's estimate: (the gate's pick or None, the smoothed heading or None)."""
        pick = self.gate.update(deg, conf)
        gated = None if pick is None else pick[0]
        if not usable(deg, conf, self.min_confidence):
            return gated, self._predict(walk)
        return gated, self._fuse(deg, conf, probs, walk)

    def coast(self, walk=None) -> float | None:
        """A frame without an estimate for this track (coasting box, or skipped by the per-frame budget)."""
        self.gate.skip()
        return self._predict(walk)

    def reset(self) -> None:
        self.gate.reset()
        self.filter.reset()

    def _predict(self, walk) -> float | None:
        raise NotImplementedError

    def _fuse(self, deg: float, conf: float, probs, walk) -> float | None:
        raise NotImplementedError


class TrackSmoother(GatedSmoother):
    """Gate + Kalman for one track: ``update(deg, conf)`` -> (gated_deg | None, smoothed_deg | None).

    Each new pick of the gate is fed to the Kalman filter once: as if it were this frame's measurement (the
    paper's rule, ``fuse_age`` False), or with its true age as a delayed measurement (``fuse_age`` True:
    temporal_filters.DelayedSmoother)."""

    fuse_age = False

    def __init__(self, window: int = 5, min_confidence: float = 0.0, dt: float = 0.1, **kalman_kw):
        super().__init__(window, min_confidence, AngleKalman(dt=dt, **kalman_kw))
        self._fed_seq = -1

    @property
    def kalman(self) -> AngleKalman:
        return self.filter

    def update(self, deg: float, conf: float, probs=None, walk=None) -> tuple[float | None, float | None]:
        """``probs`` (the model's distribution) is not used by the paper's rule; accepted for the protocol."""
        pick = self.gate.update(deg, conf)
        if pick is None:
            return None, self.kalman.predict()
        if self.gate.pick_seq > self._fed_seq:
            self._fed_seq = self.gate.pick_seq
            return pick[0], self.kalman.update(pick[0], pick[1], age=self.gate.pick_age if self.fuse_age else 0)
        return pick[0], self.kalman.predict()

    def reset(self) -> None:
        super().reset()
        self._fed_seq = -1

    def _predict(self, walk) -> float | None:
        return self.kalman.predict()
