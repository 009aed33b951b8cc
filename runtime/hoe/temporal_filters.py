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
  filter of grid_filter.py, which keeps a front/back flip as a second mode rather than following it.

Which is the default and why: bench/README.md, section Temporal (``python -m bench.temporal``).
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

from runtime.hoe.grid_filter import GridHeadingFilter
from runtime.hoe.temporal import AngleKalman, ConfidenceGate, GatedSmoother, TrackSmoother

TEMPORAL_FILTERS = ("paper", "delayed", "kalman", "grid")
DEFAULT_TEMPORAL = "grid"  # chosen on bench.temporal's clips: bench/README.md, section Temporal
# the default HOE cadence (runtime.hoe.schedule.parse_schedule): every person on every frame. "every:3" is the
# fastest fixed cadence within 1 deg of it overall, but it lags fast turns by 5.5 deg more than the raw estimate
# on bench.temporal's clips (bench/README.md, section HOE rate): a choice for a slow CPU (--target-fps uses it
# as its bound), not the default.
DEFAULT_HOE_SCHEDULE = "all"
KALMAN_GATE_CHI2 = 6.63  # the every-frame filter's outlier gate when none is set (chi-square, df 1, 99 %)
HEADING_TEMPER_KEY = "heading_temper"  # ONNX metadata: the grid filter's tempering for this model
# (export/filter_calibration.py measures it); a file without it gets GridHeadingFilter's default (2.5, the
# shipped demo model's setting, which has no such entry)


def grid_settings(props: dict[str, str]) -> dict[str, float]:
    """The grid filter settings a model's metadata asks for (``make_smoother``'s grid keywords): its
    ``heading_temper`` when it is a positive number, else nothing (the defaults)."""
    try:
        temper = float(props.get(HEADING_TEMPER_KEY, "nan"))
    except (TypeError, ValueError):
        return {}
    return {"temper": temper} if temper > 0 and temper < 1e3 else {}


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


def _cue(walk):
    """The grid filter's (heading deg, speed m/s) of a ``WalkCue`` (None without one)."""
    return None if walk is None else (walk.heading_deg, walk.speed_mps)


def make_smoother(kind: str, window: int = 5, min_confidence: float = 0.0, dt: float = 0.1,
                  meas_std_deg: float = 10.0, accel_std_deg: float = 200.0, gate_chi2: float | None = None,
                  bins: int = 72, bin_offset_deg: float = 0.0, **grid_kw) -> HeadingSmoother:
    """One track's smoother of ``kind`` (one of TEMPORAL_FILTERS). The Kalman settings go to the Kalman
    filters, ``bins`` / ``bin_offset_deg`` (the model's bin layout) and ``grid_kw`` to the grid filter."""
    kalman_kw = dict(meas_std_deg=meas_std_deg, accel_std_deg=accel_std_deg)
    if kind == "paper":
        return TrackSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "delayed":
        return DelayedSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "kalman":
        return KalmanSmoother(window, min_confidence, dt, gate_chi2=gate_chi2, **kalman_kw)
    if kind == "grid":
        return GridSmoother(window, min_confidence, dt, bins=bins, bin_offset_deg=bin_offset_deg, **grid_kw)
    raise ValueError(f"unknown temporal filter {kind!r}; choose one of {', '.join(TEMPORAL_FILTERS)}")
