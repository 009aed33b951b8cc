"""A grid (histogram) filter for the heading on the model's own bins: it keeps a front/back flip as a second
mode instead of averaging it into one Gaussian, and it tracks turns through a grid of turn rates.

State: a probability table g[k, j] >= 0 (sum 1) over turn rates omega_k = (k - K) * rate_step (deg/s,
k = 0 .. 2K) and headings theta_j = j * w + offset (w = 360 / N degrees, the model's bins and its bin
offset, so the model's distribution is a likelihood on the same grid). Angles in degrees, MEBOW convention.

Predict over dt (one frame):
1. heading motion, each rate row separately: g[k] <- g[k] (*) N_wrapped(omega_k dt, v_k), a circular
   convolution with a wrapped normal of mean omega_k dt and variance v_k = angle_var * dt + (rate_step dt)^2
   / 12 (diffusion, plus the rate cell's own width). Done exactly in the Fourier domain: the wrapped normal's
   Fourier coefficients are exp(-i f mu) exp(-f^2 sigma^2 / 2) (mu, sigma in radians, f = 0 .. N/2), so
   g_hat[k, f] <- g_hat[k, f] exp(-i f mu_k) exp(-f^2 sigma_k^2 / 2). That product is applied as its
   circulant matrix (kernel c_k = inverse FFT of the coefficients, C_k[i, j] = c_k[(i - j) mod N]),
   precomputed: the same numbers, without two FFTs a frame. Tiny negative values left by the truncated
   spectrum are clipped to 0.
2. turn-rate change: g <- M g with M[k', k] = (1 - rho) G(omega_k' - omega_k; rate_var dt) + rho prior(k'),
   G a Gaussian normalised over the rate grid, prior(k) a Gaussian of std rate_prior_std around 0, and
   rho = 1 - exp(-dt / switch_s) the chance per frame that a turn starts or stops (a jump to the prior).

Update with the model's distribution p (N bins) and confidence c:
  L_j = floor + (1 - floor) (p_j / max p)^beta,  beta = temper * max(c, min_conf),
  g[k, j] <- g[k, j] L_j, then normalise. The exponent tempers the model's distribution by its confidence
  (c -> 0 gives a flat likelihood: no information); the floor is the chance that the model is simply wrong
  (a flip), so one flipped frame scales the current mode by ``floor`` at worst instead of removing it. When
  the distribution is not given, p_j = exp(-wrap(theta_j - z)^2 / (2 fallback_std^2)) around the angle z.

Guard (it cannot run away from the evidence; on by default, h = 4, k = 0.5, clip = 3; ``guard_h`` 0 turns it
off): before each update, the evidence the frame gives for the filter's belief against "the heading could be
anywhere" is the log predictive ratio of the model's own distribution (p normalised to sum 1; the fallback's
Gaussian when p is not given)
  l_t = log( N sum_j m_j p_j )   (m the predicted heading marginal; a uniform belief gives l = 0),
> 0 when the model puts its mass where the belief is, very negative when its mass is near another mode (a
flip, or a lasting error the belief does not share). A one-sided CUSUM adds the shortfall, time-normalised to
0.1 s frames so that the rule is the same at every frame rate from 10 FPS up (w = min(dt / 0.1 s, 1); below
10 FPS, per frame):
  S_t = max(0, S_{t-1} + w (min(-l_t, guard_clip) - guard_k)),
and when S_t > guard_h the belief is dropped: the table is re-seeded from this frame's likelihood alone,
g[k, j] <- prior(k) L_j (normalised), and S <- 0. A lasting disagreement of d = -l per 0.1 s is followed after
about guard_h / (d - guard_k) tenths of a second; one frame adds at most guard_clip - guard_k, which stays under
guard_h, so a one-frame flip is never followed by the guard (the floor keeps it from being followed by the
update). A flat distribution (an unsure model) gives l = 0: S falls by guard_k each 0.1 s.

Walking cue (``update(..., walk=(heading, speed))`` / ``predict(walk)``; runtime/robot/walking.py measures
it; off unless the pipeline's ``walk_cue`` is on): a person walking at ground speed s is taken to face the
walk's heading psi, up to a von Mises spread and a floor for the ones who do not (a side step, walking
backwards):
  W_j = walk_floor + (1 - walk_floor) exp(kappa (cos(theta_j - psi) - 1)),
  kappa = walk_kappa min(1, s / walk_ref_speed),
  g[k, j] <- g[k, j] W_j, then normalise (with this frame's likelihood, or after a prediction).
A flip then has the model alone against the walk: at kappa 4, W is 0.59 at 30 deg from the walk, 0.04 at
90 deg and the floor (0.02) at 180 deg.

Read-out: the heading marginal m_j = sum_k g[k, j]; its peak j*; the estimate is the circular mean of m
over j* +- half_window. The 1-sigma (``spread``): ``circle`` (the default) takes the whole circle,
s^2 = sum_j m_j d_j^2 + w^2 / 12 (d_j the wrapped distance to the estimate, plus the bin's own width), so a
second mode (a possible flip) widens it as it should; ``window`` takes only j* +- half_window,
s^2 = sum_win m_j d_j^2 / sum_win m_j + w^2 / 12, the spread of the chosen mode alone. The reported 1-sigma
is std_scale * s (1 by default; its calibration per model: docs/heading_filter.md). The
rate is sum_k omega_k sum_j g[k, j].
"""
from __future__ import annotations

import math

import numpy as np

from runtime.heading.temporal import usable


class GridHeadingFilter:
    """Heading x turn-rate histogram filter (see the module docstring). ``update`` / ``predict`` return the
    heading in [0, 360) (None before the first measurement); ``std_deg`` its 1-sigma."""

    # Defaults: chosen by a random search on the earlier heading clips' tuning seeds, then checked on the motion
    # tuning clips (bench/worlds/motion_clips.py, seeds 0-49) for the shipped model: within 1 deg of raw in every
    # phase kind, 68 % within 1 sigma; ``temper`` comes from the model's metadata when it has one
    # (docs/heading_filter.md).
    def __init__(self, dt: float = 0.1, bins: int = 72, bin_offset_deg: float = 0.0, rate_step_deg: float = 45.0,
                 rate_cells: int = 9, angle_std_deg: float = 30.0, rate_std_deg: float = 150.0,
                 rate_prior_std_deg: float = 200.0, switch_s: float = 0.7, temper: float = 2.5,
                 floor: float = 0.01, min_conf: float = 0.05, half_window_deg: float = 60.0,
                 fallback_std_deg: float = 15.0, std_scale: float = 1.0, spread: str = "circle",
                 walk_kappa: float = 4.0, walk_floor: float = 0.02, walk_ref_speed_mps: float = 1.0,
                 guard_h: float = 4.0, guard_k: float = 0.5, guard_clip: float = 3.0):
        if bins < 8 or rate_cells < 0 or not dt > 0:
            raise ValueError(f"need bins >= 8, rate_cells >= 0, dt > 0; got {bins}, {rate_cells}, {dt}")
        self.dt, self.n, self.offset = float(dt), int(bins), float(bin_offset_deg)
        self.width = 360.0 / self.n
        self.temper, self.floor, self.min_conf = float(temper), float(floor), float(min_conf)
        self.fallback_std = float(fallback_std_deg)
        self.std_scale = float(std_scale)
        if spread not in ("window", "circle"):
            raise ValueError(f"spread must be 'window' or 'circle', got {spread!r}")
        self.spread = spread
        if not (walk_kappa >= 0 and 0 < walk_floor <= 1 and walk_ref_speed_mps > 0):
            raise ValueError(f"need walk_kappa >= 0, 0 < walk_floor <= 1, walk_ref_speed_mps > 0; got {walk_kappa}, "
                             f"{walk_floor}, {walk_ref_speed_mps}")
        self.walk_kappa, self.walk_floor = float(walk_kappa), float(walk_floor)
        self.walk_ref = float(walk_ref_speed_mps)
        if not (guard_h >= 0 and guard_k >= 0 and guard_clip > 0 and (guard_h == 0 or guard_clip - guard_k < guard_h)):
            raise ValueError(f"need guard_h >= 0, guard_k >= 0, 0 < guard_clip - guard_k < guard_h (one frame "
                             f"alone never re-seeds); got {guard_h}, {guard_k}, {guard_clip}")
        self.guard_h, self.guard_k, self.guard_clip = float(guard_h), float(guard_k), float(guard_clip)
        self.guard_s = 0.0  # the CUSUM S_t of the module docstring
        self.reseeds = 0  # how often the guard dropped the belief (since the last reset)
        self.half = max(1, int(round(half_window_deg / self.width)))
        self.theta = np.arange(self.n) * self.width + self.offset  # bin centres, degrees
        self.rates = (np.arange(2 * rate_cells + 1) - rate_cells) * float(rate_step_deg)  # deg/s
        # 1. heading motion: per-rate Fourier multipliers of the wrapped normal (f = 0 .. N/2)
        f = np.arange(self.n // 2 + 1)
        mu = np.deg2rad(self.rates * self.dt)  # [K]
        var = np.deg2rad(1.0) ** 2 * (angle_std_deg ** 2 * self.dt + (rate_step_deg * self.dt) ** 2 / 12.0)
        motion = np.exp(-1j * np.outer(mu, f)) * np.exp(-0.5 * var * f[None, :] ** 2)  # [K, F]
        kernel = np.fft.irfft(motion, n=self.n, axis=1)  # [K, N]: c_k
        diff_idx = (np.arange(self.n)[:, None] - np.arange(self.n)[None, :]) % self.n
        self._motion = np.ascontiguousarray(kernel[:, diff_idx])  # [K, N, N]: C_k
        # 2. rate change: M[k', k] = (1 - rho) G(k' - k) + rho prior(k')
        prior = np.exp(-0.5 * (self.rates / rate_prior_std_deg) ** 2)
        self._prior = prior / prior.sum()
        diff = self.rates[:, None] - self.rates[None, :]
        g = np.exp(-0.5 * diff ** 2 / max(rate_std_deg ** 2 * self.dt, 1e-12))
        g /= g.sum(axis=0, keepdims=True)
        rho = 1.0 - math.exp(-self.dt / switch_s) if switch_s > 0 else 0.0
        self._rate_move = (1.0 - rho) * g + rho * self._prior[:, None]  # columns sum to 1
        self.g: np.ndarray | None = None
        self.deg: float | None = None
        self.std_deg: float | None = None
        self.rate_deg: float | None = None

    def model_distribution(self, deg: float, probs=None) -> np.ndarray:
        """p of the module docstring, normalised to sum 1: the model's distribution, or the fallback's Gaussian
        around ``deg`` when it is not given (or not N finite values >= 0 with a positive one)."""
        p = None if probs is None else np.asarray(probs, dtype=np.float64).reshape(-1)
        if p is None or p.size != self.n or not (np.isfinite(p).all() and (p >= 0).all() and p.max() > 0):
            d = (self.theta - float(deg) + 180.0) % 360.0 - 180.0
            p = np.exp(-0.5 * (d / self.fallback_std) ** 2)
        return p / p.sum()

    def likelihood(self, deg: float, conf: float, probs=None) -> np.ndarray:
        """L_j of the module docstring: (N,) values in [floor, 1]."""
        p = self.model_distribution(deg, probs)
        beta = self.temper * max(float(conf), self.min_conf)
        return self.floor + (1.0 - self.floor) * (p / p.max()) ** beta

    def update(self, deg: float, conf: float, probs=None, walk=None) -> float | None:
        """Predict one frame, then multiply by this frame's likelihood (and the walking cue W when ``walk`` =
        (heading deg, speed m/s) is given); an unusable estimate only predicts."""
        if not usable(deg, conf):
            return self.predict(walk)
        like = self.likelihood(deg, conf, probs)
        dist = self.model_distribution(deg, probs) if self.guard_h > 0 else None
        w = self.walk_weight(*walk) if walk is not None else None
        if w is not None:
            like = like * w  # the same as multiplying after the update: normalising is linear
        if self.g is None:
            self.g = self._prior[:, None] * like[None, :]
        else:
            self._predict()
            if self._guard(dist):
                self.g = self._prior[:, None] * like[None, :]
            else:
                self.g = self.g * like[None, :]
        total = self.g.sum()
        if not total > 0 or not math.isfinite(total):  # cannot happen with floor > 0; restart rather than NaN
            self.g = self._prior[:, None] * like[None, :]
            total = self.g.sum()
        self.g /= total
        return self._read()

    def _guard(self, dist: np.ndarray | None) -> bool:
        """The CUSUM step of the module docstring on this frame's model distribution p; True: re-seed now."""
        if self.guard_h <= 0:
            return False
        ratio = self.n * float(self.g.sum(axis=0) @ dist)
        shortfall = min(-math.log(max(ratio, 1e-300)), self.guard_clip)
        self.guard_s = max(0.0, self.guard_s + min(self.dt / 0.1, 1.0) * (shortfall - self.guard_k))
        if self.guard_s > self.guard_h:
            self.guard_s = 0.0
            self.reseeds += 1
            return True
        return False

    def walk_weight(self, heading_deg: float, speed_mps: float) -> np.ndarray | None:
        """W_j of the module docstring (N,), in [walk_floor, 1]; None for a cue that is not a number."""
        if not (usable(heading_deg, speed_mps) and speed_mps > 0):
            return None
        kappa = self.walk_kappa * min(1.0, float(speed_mps) / self.walk_ref)
        return self.walk_floor + (1.0 - self.walk_floor) * np.exp(
            kappa * (np.cos(np.deg2rad(self.theta - heading_deg)) - 1.0))

    def walking(self, heading_deg: float, speed_mps: float) -> float | None:
        """Multiply the current table by the walking cue W alone (what ``update``/``predict`` do with ``walk``);
        returns the new read-out. No effect before the first measurement or on a bad cue."""
        if self.g is None:
            return self.deg
        self._walk((heading_deg, speed_mps))
        return self._read()

    def predict(self, walk=None) -> float | None:
        """One frame without a measurement (None before the first one); the walking cue multiplied in when
        given."""
        if self.g is None:
            return None
        self._predict()
        self._walk(walk)
        return self._read()

    def _walk(self, walk) -> None:
        """g <- g W, normalised, for a usable cue (heading deg, speed m/s); nothing otherwise."""
        w = None if walk is None else self.walk_weight(*walk)
        if w is not None:
            self.g = self.g * w[None, :]
            self.g /= self.g.sum()  # W >= walk_floor > 0: the sum stays positive

    def reset(self) -> None:
        self.g = None
        self.guard_s, self.reseeds = 0.0, 0
        self.deg = self.std_deg = self.rate_deg = None

    def marginal(self) -> np.ndarray | None:
        """The heading distribution m_j (sums to 1), None before the first measurement."""
        return None if self.g is None else self.g.sum(axis=0)

    def _predict(self) -> None:
        g = np.clip(np.matmul(self._motion, self.g[:, :, None])[:, :, 0], 0.0, None)
        g = self._rate_move @ g
        self.g = g / g.sum()

    def _read(self) -> float:
        m = self.g.sum(axis=0)
        peak = int(m.argmax())
        idx = (peak + np.arange(-self.half, self.half + 1)) % self.n
        w = m[idx]
        ang = np.deg2rad(self.theta[idx])
        mean = math.degrees(math.atan2(float((w * np.sin(ang)).sum()), float((w * np.cos(ang)).sum()))) % 360.0
        if self.spread == "window":
            d = (self.theta[idx] - mean + 180.0) % 360.0 - 180.0
            var = float((w * d * d).sum() / max(w.sum(), 1e-300)) + self.width ** 2 / 12.0
        else:  # the whole circle: a second mode (a possible flip) widens the 1-sigma
            d = (self.theta - mean + 180.0) % 360.0 - 180.0
            var = float((m * d * d).sum() / max(m.sum(), 1e-300)) + self.width ** 2 / 12.0
        self.deg = 0.0 if mean >= 360.0 else mean
        self.std_deg = self.std_scale * math.sqrt(var)
        self.rate_deg = float(self.rates @ self.g.sum(axis=1))
        return self.deg
