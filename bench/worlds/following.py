"""The simulated world of bench.rpf_sim: the person's scripted path, the HOE measurement stream, the orientation
sources and the robot's controller (the study that runs them, and why: bench/rpf_sim.py's docstring).

World: metres, radians, x/y on the floor, yaw counter-clockwise.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from runtime.geometry import wrap_pi
from runtime.heading.temporal import ConfidenceGate, TrackSmoother
from runtime.heading.temporal_filters import DEFAULT_TEMPORAL, make_smoother

# --------------------------------------------------------------------------------------------------
# The person
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """A piece of a scripted walk: speed ramps linearly from start to end; turn rate is constant.

    Speed is along the person's heading; negative = walking backward (facing forward)."""

    duration_s: float
    speed_start: float  # m/s
    speed_end: float  # m/s
    turn_dps: float = 0.0  # heading change, degrees per second (counter-clockwise positive)


SCENARIOS: dict[str, tuple[Segment, ...]] = {
    # walk, a 90-degree left turn on an arc, a 90-degree right turn, walk on, stop
    "walk_turn": (Segment(1, 0, 1), Segment(3, 1, 1), Segment(3, 1, 1, 30), Segment(2, 1, 1),
                  Segment(3, 1, 1, -30), Segment(2, 1, 1), Segment(1, 1, 0)),
    # walk, stop, spin a full turn in place at 60 deg/s, walk off
    "stop_spin": (Segment(1, 0, 1), Segment(3, 1, 1), Segment(1, 1, 0), Segment(1, 0, 0),
                  Segment(6, 0, 0, 60), Segment(1, 0, 0), Segment(1, 0, 1), Segment(2, 1, 1)),
    # walk, stop, walk backward (still facing forward), stop, walk forward again
    "walk_backward": (Segment(1, 0, 1), Segment(3, 1, 1), Segment(1, 1, 0), Segment(1, 0, 0),
                      Segment(1, 0, -0.6), Segment(4, -0.6, -0.6), Segment(1, -0.6, 0), Segment(1, 0, 0),
                      Segment(1, 0, 1), Segment(2, 1, 1)),
}


@dataclass
class PersonPath:
    """The person's true state at every frame."""

    t: np.ndarray  # (K,) seconds
    x: np.ndarray  # (K,)
    y: np.ndarray  # (K,)
    heading: np.ndarray  # (K,) radians, the body's facing direction

    def __len__(self) -> int:
        return len(self.t)


def person_path(segments: tuple[Segment, ...], rate_hz: float, max_steps: int | None = None) -> PersonPath:
    """Integrate a scripted walk at ``rate_hz`` (Euler steps of 1/rate), starting at the origin facing +x."""
    dt = 1.0 / rate_hz
    ends = np.cumsum([s.duration_s for s in segments])
    n = int(round(ends[-1] * rate_hz)) + 1
    if max_steps is not None:
        n = min(n, max_steps)
    t = np.arange(n) * dt
    x, y, h = np.zeros(n), np.zeros(n), np.zeros(n)
    for k in range(1, n):
        tm = t[k - 1]
        i = min(int(np.searchsorted(ends, tm, side="right")), len(segments) - 1)
        seg = segments[i]
        start = ends[i] - seg.duration_s
        frac = min(max((tm - start) / seg.duration_s, 0.0), 1.0)
        v = seg.speed_start + frac * (seg.speed_end - seg.speed_start)
        h[k] = h[k - 1] + math.radians(seg.turn_dps) * dt
        x[k] = x[k - 1] + v * math.cos(h[k]) * dt
        y[k] = y[k - 1] + v * math.sin(h[k]) * dt
    return PersonPath(t, x, y, h)


# --------------------------------------------------------------------------------------------------
# The HOE measurement model
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HoeNoise:
    """How a per-frame HOE errs. Errors of a video come in runs (the same hard view lasts several frames), so
    outliers come in episodes: one starts at ``outlier_rate_hz`` (a Poisson rate, per second), lasts a uniform
    time in ``outlier_s`` and keeps one wrong offset (a front/back flip of 180 degrees, or a random angle)
    plus each frame's noise. Outlier frames carry low confidence; some good frames do too. Occlusions (no
    estimate at all) are episodes as well. Times are in seconds, so a run means the same at any frame rate."""

    sigma_deg: float = 6.0  # Gaussian error of every frame (about Part-HOE's full-observation MAE)
    outlier_rate_hz: float = 0.4  # outlier episodes per second (with outlier_s: about 14 % of the time)
    outlier_s: tuple[float, float] = (0.05, 0.65)  # episode length, uniform
    flip_fraction: float = 0.6  # episodes that are front/back flips; the rest have a uniform random offset
    good_confidence: tuple[float, float] = (0.45, 0.95)  # uniform range of a good frame's confidence
    outlier_confidence: tuple[float, float] = (0.05, 0.5)  # an outlier frame's: below the gate's 0.5
    occlusion_rate_hz: float = 0.3  # occlusion episodes per second
    occlusion_s: tuple[float, float] = (0.25, 0.75)  # occlusion length, uniform


@dataclass
class HoeStream:
    """Per-frame draws of one scenario run, shared by every HOE-based source."""

    error_deg: np.ndarray  # (K,) added to the angle the camera sees
    confidence: np.ndarray  # (K,)
    outlier: np.ndarray  # (K,) bool
    occluded: np.ndarray  # (K,) bool: no estimate this frame
    depth_normal: np.ndarray | None = None  # (K,) standard normal draws of the depth position's error
    # recorded streams only: the model's distribution (K, bins) with its bin layout, and its own angle (K,)
    probs: np.ndarray | None = None
    bin_offset_deg: float = 0.0
    model_deg: np.ndarray | None = None


def _episodes(n: int, rate_hz: float, length_s: tuple[float, float], frame_rate: float,
              rng: np.random.Generator) -> np.ndarray:
    """Per frame, the index of the episode start that covers it, or -1. An episode starts at a frame with
    probability rate / frame_rate and covers ceil(length * frame_rate) frames (at least one); a later start
    inside a running episode takes over from that frame on."""
    starts = rng.random(n) < rate_hz / frame_rate
    frames = np.maximum(1, np.ceil(rng.uniform(*length_s, n) * frame_rate)).astype(int)
    owner = np.full(n, -1)
    for k in np.flatnonzero(starts):
        owner[k:k + frames[k]] = k
    return owner


def hoe_stream(n: int, frame_rate: float, noise: HoeNoise, rng: np.random.Generator) -> HoeStream:
    """Draw the errors, confidences and occlusions of ``n`` frames (fixed draw order: reproducible)."""
    gauss = rng.normal(0.0, noise.sigma_deg, n) if noise.sigma_deg > 0 else np.zeros(n)
    owner = _episodes(n, noise.outlier_rate_hz, noise.outlier_s, frame_rate, rng)
    outlier = owner >= 0
    flip = rng.random(n) < noise.flip_fraction  # read at the episode's start frame
    offset = np.where(flip, 180.0, rng.uniform(-180.0, 180.0, n))
    err = gauss + np.where(outlier, offset[np.maximum(owner, 0)], 0.0)
    conf = np.where(outlier, rng.uniform(*noise.outlier_confidence, n), rng.uniform(*noise.good_confidence, n))
    occluded = _episodes(n, noise.occlusion_rate_hz, noise.occlusion_s, frame_rate, rng) >= 0
    depth_normal = rng.standard_normal(n)  # drawn last: the draws above do not depend on it
    return HoeStream(err, conf, outlier, occluded, depth_normal)


def recorded_stream(n: int, gt_deg, est_deg, confidence, probs, bin_offset_deg: float = 0.0,
                    start: int = 0) -> HoeStream:
    """A stream of a real model's outputs on a rendered clip (bench.temporal's record) instead of the noise
    model: frame k of the simulation gets recorded frame (start + k) mod len: its error against the clip's
    ground truth (wrapped to [-180, 180)), confidence and 72-bin distribution, or an occlusion where the
    model gave nothing (est_deg NaN). The error structure (flips, runs of bad frames, what the confidence says
    about them) is the model's; the distribution is moved with the angle (``shifted_probs``)."""
    gt, est = np.asarray(gt_deg, np.float64), np.asarray(est_deg, np.float64)
    idx = (start + np.arange(n)) % len(gt)
    occluded = ~np.isfinite(est[idx])
    err = np.where(occluded, 0.0, (np.nan_to_num(est[idx]) - gt[idx] + 180.0) % 360.0 - 180.0)
    conf = np.nan_to_num(np.asarray(confidence, np.float64)[idx])
    return HoeStream(err, conf, np.abs(err) > 45.0, occluded, np.zeros(n),
                     probs=np.asarray(probs, np.float64)[idx], bin_offset_deg=bin_offset_deg,
                     model_deg=np.nan_to_num(est[idx]))


def shifted_probs(probs: np.ndarray, shift_deg: float) -> np.ndarray:
    """p(theta - shift) on the same bins: the distribution turned by ``shift_deg`` (linear interpolation
    between bins, circular)."""
    n = len(probs)
    pos = (np.arange(n) - shift_deg * n / 360.0) % n
    lo = np.floor(pos).astype(int)
    frac = pos - lo
    return (1.0 - frac) * probs[lo % n] + frac * probs[(lo + 1) % n]


# --------------------------------------------------------------------------------------------------
# The person's position
# --------------------------------------------------------------------------------------------------

POSITIONS = ("exact", "depth")


@dataclass(frozen=True)
class DepthPosition:
    """The person's position as an RGB-D camera on the robot measures it (docs/depth.md's noise model): the
    true position moved along the viewing ray by a Gaussian error of 1-sigma ``noise_k * rho^2`` (rho: the
    distance from the camera), independent from frame to frame. The error across the ray (the box's
    bearing) is left out: it is the same for every position source."""

    noise_k: float = 0.01  # 1/m, runtime.robot.depth.DepthConfig's default

    def measure(self, person_xy: tuple[float, float], camera_xy: tuple[float, float],
                normal: float) -> tuple[float, float]:
        dx, dy = person_xy[0] - camera_xy[0], person_xy[1] - camera_xy[1]
        rho = math.hypot(dx, dy)
        if rho == 0.0:
            return person_xy
        err = self.noise_k * rho * rho * float(normal)
        return person_xy[0] + err * dx / rho, person_xy[1] + err * dy / rho


def camera_angle_deg(yaw_robot: float, bearing: float) -> float:
    """The MEBOW angle the robot's camera sees for a person at ``bearing`` whose heading in the robot frame is
    ``yaw_robot`` (radians): the MEBOW convention measures it counter-clockwise from the viewing ray
    (docs/preprocessing_and_angles.md, section The angle convention), so it is yaw - bearing.
    ``runtime.robot.follow.hoe_to_robot_yaw`` maps it back (a test checks the round trip)."""
    return math.degrees(wrap_pi(yaw_robot - bearing)) % 360.0


# --------------------------------------------------------------------------------------------------
# Orientation sources: each gives the person's world heading for a frame, or None (hold the last one)
# --------------------------------------------------------------------------------------------------


@dataclass
class Frame:
    """What a source may use at frame k."""

    k: int
    person_xy: tuple[float, float]  # exact (leg tracker)
    true_heading: float  # only the ``perfect`` source reads this
    hoe_heading: float | None  # world heading from the per-frame HOE; None when occluded
    hoe_confidence: float
    hoe_probs: np.ndarray | None = None  # the distribution over world headings (recorded streams), or None


class PerfectSource:
    def update(self, f: Frame) -> float | None:
        return f.true_heading


class VelocitySource:
    """The traditional RPF heading: direction of the displacement over the last ``window_s`` seconds."""

    def __init__(self, rate_hz: float, window_s: float = 0.3, min_speed: float = 0.25):
        self.lag = max(1, int(round(window_s * rate_hz)))
        self.dt = 1.0 / rate_hz
        self.min_speed = min_speed
        self.history: list[tuple[float, float]] = []

    def update(self, f: Frame) -> float | None:
        self.history.append(f.person_xy)
        if len(self.history) <= self.lag:
            return None
        (x0, y0), (x1, y1) = self.history[-1 - self.lag], self.history[-1]
        if math.hypot(x1 - x0, y1 - y0) < self.min_speed * self.lag * self.dt:
            return None  # standing: no direction, keep the last one
        return math.atan2(y1 - y0, x1 - x0)


class RawHoeSource:
    def update(self, f: Frame) -> float | None:
        return f.hoe_heading


class GatedHoeSource:
    """``runtime.heading.temporal.ConfidenceGate``: the most confident of the last frames, above a minimum."""

    def __init__(self, window: int, min_confidence: float):
        self.gate = ConfidenceGate(window=window, min_confidence=min_confidence)

    def update(self, f: Frame) -> float | None:
        if f.hoe_heading is None:
            out = self.gate.skip()  # a frame without an estimate still ages the window
        else:
            out = self.gate.update(math.degrees(f.hoe_heading) % 360.0, f.hoe_confidence)
        return None if out is None else math.radians(out[0])


class SmoothedHoeSource:
    """``runtime.heading.temporal.TrackSmoother``: the gate followed by the circular Kalman filter."""

    def __init__(self, window: int, min_confidence: float, dt: float):
        self.smoother = TrackSmoother(window=window, min_confidence=min_confidence, dt=dt)

    def update(self, f: Frame) -> float | None:
        if f.hoe_heading is None:
            out = self.smoother.coast()
        else:
            _, out = self.smoother.update(math.degrees(f.hoe_heading) % 360.0, f.hoe_confidence)
        return None if out is None else math.radians(out)


class FilterHoeSource:
    """``runtime.heading.temporal_filters.make_smoother(kind)``: the runtime's heading filters (default: the
    pipeline's), fed every frame's angle, confidence and (recorded streams) distribution."""

    def __init__(self, kind: str, window: int, min_confidence: float, dt: float, bin_offset_deg: float = 0.0):
        self.smoother = make_smoother(kind, window=window, min_confidence=min_confidence, dt=dt,
                                      bin_offset_deg=bin_offset_deg)

    def update(self, f: Frame) -> float | None:
        if f.hoe_heading is None:
            out = self.smoother.coast()
        else:
            _, out = self.smoother.update(math.degrees(f.hoe_heading) % 360.0, f.hoe_confidence, f.hoe_probs)
        return None if out is None else math.radians(out)


@dataclass(frozen=True)
class GateConfig:
    """The paper keeps the most confident of the last 5 frames at about 25 FPS: 0.2 s, kept in seconds so a
    lower frame rate does not lengthen how stale a pick may be."""

    window_s: float = 0.2
    min_confidence: float = 0.5

    def window(self, rate_hz: float) -> int:
        return max(1, int(round(self.window_s * rate_hz)))


def make_source(name: str, rate_hz: float, gate: GateConfig, bin_offset_deg: float = 0.0):
    if name == "perfect":
        return PerfectSource()
    if name == "velocity":
        return VelocitySource(rate_hz)
    if name == "hoe_raw":
        return RawHoeSource()
    if name == "hoe_gate":
        return GatedHoeSource(gate.window(rate_hz), gate.min_confidence)
    if name == "hoe_gate_kalman":
        return SmoothedHoeSource(gate.window(rate_hz), gate.min_confidence, 1.0 / rate_hz)
    if name == "hoe_filter":  # the runtime's default filter; every frame is used (no minimum confidence)
        return FilterHoeSource(DEFAULT_TEMPORAL, gate.window(rate_hz), 0.0, 1.0 / rate_hz, bin_offset_deg)
    raise ValueError(f"unknown source {name!r}")


# --------------------------------------------------------------------------------------------------
# The robot
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Controller:
    """A holonomic base: the person's measured velocity as feedforward plus a proportional pull toward the
    target, the sum clipped to the speed limits. Heading: proportional, clipped."""

    gain: float = 3.0  # 1/s, position
    max_speed: float = 1.5  # m/s
    yaw_gain: float = 3.0  # 1/s
    max_yaw_rate: float = 2.0  # rad/s
    feedforward: bool = True  # add the person's velocity (from the leg tracker) to the command

    def step(self, pose: tuple[float, float, float], target: tuple[float, float, float], dt: float,
             person_velocity: tuple[float, float] = (0.0, 0.0)):
        x, y, yaw = pose
        ff = person_velocity if self.feedforward else (0.0, 0.0)
        vx = ff[0] + self.gain * (target[0] - x)
        vy = ff[1] + self.gain * (target[1] - y)
        speed = math.hypot(vx, vy)
        if speed > self.max_speed:
            vx, vy = vx * self.max_speed / speed, vy * self.max_speed / speed
        w = self.yaw_gain * wrap_pi(target[2] - yaw)
        w = min(max(w, -self.max_yaw_rate), self.max_yaw_rate)
        return x + vx * dt, y + vy * dt, wrap_pi(yaw + w * dt)
