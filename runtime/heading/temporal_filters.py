"""The per-track heading smoothers the pipeline can run (``PipelineConfig.temporal``, ``hoe-infer --temporal``).

Every smoother has the same small protocol (``HeadingSmoother``): ``update(deg, conf, probs, walk)`` once per
frame with an estimate, ``coast(walk)`` once per frame without one, both returning the smoothed heading (None before
the first usable estimate); ``update`` returns ``(gated_deg, smoothed_deg)``. ``walk`` is the person's walking
direction on this frame (runtime/robot/walking.py ``WalkCue``, None without one): only the grid filter uses
it (``GridHeadingFilter``'s walking cue); the Kalman ones ignore it. ``std_deg`` is the smoothed
heading's 1-sigma, ``gate`` the paper's ConfidenceGate (every smoother runs it, so ``gated_deg`` and the
gate's pick age and confidence are reported whichever filter smooths). Estimates under ``min_confidence``
are never used by the gate nor by the filter (they coast). Angles: degrees [0, 360), MEBOW convention.

- ``paper``: the paper's rule as first built (temporal.py ``TrackSmoother``): the gate's pick, fed to the
  Kalman filter once when it is new, as if it were this frame's measurement. A pick up to window - 1 frames
  old is then taken for the present: it lags in turns (the reason for the others).
- ``delayed`` (``DelayedSmoother``): the same picks, fused as delayed measurements with their true age
  (H = [1, -age dt], temporal.py ``AngleKalman``).
- ``kalman`` (``KalmanSmoother``): every frame's own estimate into the Kalman filter, R = meas_std^2 / conf,
  a chi-square gate that inflates R for an outlier (default 6.63 = df 1, 99 %); the gate's pick is reported,
  not used.
- ``grid`` (``GridSmoother``): every frame's 72-bin distribution into the heading x turn-rate histogram
  filter of grid_filter.py, which keeps a front/back flip as a second mode rather than following it. For a
  model whose metadata says it is weak (``heading_filter = raw``, export/filter_calibration.py: one frame
  gives it less than 1 nat), ``grid`` is ``raw``: no filter served such models in every phase kind.
- ``raw`` (``RawSmoother``): this frame's estimate as it is (never worse than raw), held while the track has
  none; its 1-sigma is the spread of the tempered distribution q ~ p^(temper c), s^2 = sum_j q_j
  wrap(theta_j - z)^2 + w^2 / 12 (temper: the model's ``heading_temper``, else 2.5).

Which is the default and why, per model: docs/heading_filter.md (``python -m bench.temporal``, the motion
clips of bench/worlds/motion_clips.py).
"""
from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np

from runtime.heading.grid_filter import GridHeadingFilter
from runtime.heading.temporal import AngleKalman, ConfidenceGate, GatedSmoother, TrackSmoother

TEMPORAL_FILTERS = ("paper", "delayed", "kalman", "grid", "raw")
DEFAULT_TEMPORAL = "grid"  # chosen on the motion tuning clips: docs/heading_filter.md
KALMAN_GATE_CHI2 = 6.63  # the every-frame filter's outlier gate when none is set (chi-square, df 1, 99 %)
HEADING_TEMPER_KEY = "heading_temper"  # ONNX metadata: the grid filter's tempering for this model
# (export/filter_calibration.py measures it); a file without it gets GridHeadingFilter's default (2.5, the
# shipped demo model's setting, which has no such entry)


HEADING_FILTER_KEY = "heading_filter"  # ONNX metadata: "raw" for a model too weak for any filter


def grid_settings(props: dict[str, str]) -> dict:
    """The settings a model's metadata asks for (``make_smoother`` keywords): its ``heading_temper`` when it is
    a positive number, ``model_filter="raw"`` when ``heading_filter`` says so; nothing else (the defaults)."""
    out: dict = {"model_filter": "raw"} if props.get(HEADING_FILTER_KEY) == "raw" else {}
    try:
        temper = float(props.get(HEADING_TEMPER_KEY, "nan"))
    except (TypeError, ValueError):
        return out
    return {**out, "temper": temper} if 0 < temper < 1e3 else out


@runtime_checkable
class HeadingSmoother(Protocol):
    gate: ConfidenceGate

    @property
    def std_deg(self) -> float | None: ...

    def update(self, deg: float, conf: float, probs=None, walk=None) -> tuple[float | None, float | None]: ...

    def coast(self, walk=None) -> float | None: ...

    def reset(self) -> None: ...


class DelayedSmoother(TrackSmoother):
    """The gate's pick fused with its age (see the module docstring): the paper's smoother with ``fuse_age``."""

    fuse_age = True


class KalmanSmoother(GatedSmoother):
    """Every frame's estimate into the Kalman filter (see the module docstring)."""

    def __init__(self, window: int = 5, min_confidence: float = 0.0, dt: float = 0.1, gate_chi2=None, **kalman_kw):
        super().__init__(window, min_confidence, AngleKalman(
            dt=dt, gate_chi2=KALMAN_GATE_CHI2 if gate_chi2 is None else gate_chi2, **kalman_kw))

    @property
    def kalman(self) -> AngleKalman:
        return self.filter

    def _predict(self, walk) -> float | None:
        return self.kalman.predict()

    def _fuse(self, deg, conf, probs, walk) -> float | None:
        return self.kalman.update(deg, conf)


class GridSmoother(GatedSmoother):
    """Every frame's distribution into the histogram filter (see the module docstring)."""

    def __init__(self, window: int = 5, min_confidence: float = 0.0, dt: float = 0.1, **grid_kw):
        super().__init__(window, min_confidence, GridHeadingFilter(dt=dt, **grid_kw))

    @property
    def grid(self) -> GridHeadingFilter:
        return self.filter

    def _predict(self, walk) -> float | None:
        return self.grid.predict(_cue(walk))

    def _fuse(self, deg, conf, probs, walk) -> float | None:
        return self.grid.update(deg, conf, probs, _cue(walk))


class RawHeading:
    """This frame's estimate as the heading, held over frames without one; 1-sigma from the tempered
    distribution (see the module docstring)."""

    def __init__(self, bins: int = 72, bin_offset_deg: float = 0.0, temper: float = 2.5, min_conf: float = 0.05):
        self.theta = np.arange(int(bins)) * (360.0 / bins) + float(bin_offset_deg)
        self.width = 360.0 / bins
        self.temper, self.min_conf = float(temper), float(min_conf)
        self.deg: float | None = None
        self.std_deg: float | None = None

    def update(self, deg: float, conf: float, probs=None) -> float:
        self.deg = float(deg) % 360.0
        d = (self.theta - self.deg + 180.0) % 360.0 - 180.0
        p = None if probs is None else np.asarray(probs, np.float64).reshape(-1)
        if p is not None and p.size == self.theta.size and np.isfinite(p).all() and (p >= 0).all() and p.max() > 0:
            q = (p / p.max()) ** (self.temper * max(float(conf), self.min_conf))
            self.std_deg = math.sqrt(float((q * d * d).sum() / q.sum()) + self.width ** 2 / 12.0)
        return self.deg

    def predict(self) -> float | None:
        return self.deg

    def reset(self) -> None:
        self.deg = self.std_deg = None


class RawSmoother(GatedSmoother):
    """The raw estimate behind the smoother protocol (see the module docstring)."""

    def __init__(self, window: int = 5, min_confidence: float = 0.0, bins: int = 72, bin_offset_deg: float = 0.0,
                 temper: float = 2.5):
        super().__init__(window, min_confidence, RawHeading(bins, bin_offset_deg, temper))

    def _predict(self, walk) -> float | None:
        return self.filter.predict()

    def _fuse(self, deg, conf, probs, walk) -> float | None:
        return self.filter.update(deg, conf, probs)


def _cue(walk):
    """The grid filter's (heading deg, speed m/s) of a ``WalkCue`` (None without one)."""
    return None if walk is None else (walk.heading_deg, walk.speed_mps)


def make_smoother(kind: str, window: int = 5, min_confidence: float = 0.0, dt: float = 0.1,
                  meas_std_deg: float = 10.0, accel_std_deg: float = 200.0, gate_chi2: float | None = None,
                  bins: int = 72, bin_offset_deg: float = 0.0, model_filter: str | None = None,
                  **grid_kw) -> HeadingSmoother:
    """One track's smoother of ``kind`` (one of TEMPORAL_FILTERS). The Kalman settings go to the Kalman
    filters, ``bins`` / ``bin_offset_deg`` (the model's bin layout) and ``grid_kw`` to the grid filter;
    ``model_filter`` "raw" (``grid_settings`` of a weak model) turns ``grid`` into ``raw``."""
    kalman_kw = dict(meas_std_deg=meas_std_deg, accel_std_deg=accel_std_deg)
    if kind == "raw" or (kind == "grid" and model_filter == "raw"):
        return RawSmoother(window, min_confidence, bins, bin_offset_deg, float(grid_kw.get("temper", 2.5)))
    if kind == "paper":
        return TrackSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "delayed":
        return DelayedSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "kalman":
        return KalmanSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "grid":
        return GridSmoother(window, min_confidence, dt, bins=bins, bin_offset_deg=bin_offset_deg, **grid_kw)
    raise ValueError(f"unknown temporal filter {kind!r}; choose one of {', '.join(TEMPORAL_FILTERS)}")
