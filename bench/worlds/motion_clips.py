"""Motion clips for the heading filters: random scripts of what people do, rendered like the held-out clips.

A clip is a seeded random script of 7-10 segments, each one phase kind, integrated frame by frame at the clip's
frame rate (10, 15 or 30 FPS) from a walking direction psi, a speed v and a body yaw (world yaw,
``facing_vector``'s convention: a body at yaw a faces (-sin a, cos a); walking along psi moves the person by
v dt (-sin psi, cos psi)). The rendering is heading_clips.render_rows (the demo's figure, scene, camera and
pillar). Phase kinds (``KINDS``; the per-frame label in gt.json):

- ``walk``: straight, 0.8-1.5 m/s, facing the way it goes; ``curve``: walking on an arc, 20-90 deg/s;
  ``s_curve``: walking with the direction swinging +-25-60 deg with a period of 2-4 s (body follows);
- ``redirect``: walking, then a change of direction by 60-150 deg at 150-400 deg/s while walking, then on;
- ``side_step``: 0.4-0.8 m/s with the body 90 deg off the path; ``backwards``: 0.4-0.7 m/s facing away from it;
- ``turn``: in place at 20-150 deg/s; ``turn_fast``: in place at 150-400 deg/s; ``spin``: one or two full turns
  at 200-400 deg/s; ``torso``: standing, the body swinging +-20-60 deg with a period of 1.5-3 s;
- ``stop``: standing still 0.8-2.5 s (stop-and-go: walks stop and start without slowing);
- ``far_behind``: walking away to 6-8 m, seen from behind; ``far_front``: from there, walking back to 2-3.5 m
  facing the camera;
- ``partial``: walking to a side until the image edge cuts the figure, and turning there; ``occluded``: walking
  behind the pillar;
- ``drift`` (**the held-out family**, ``HELD_OUT``: never in a tuning clip (``make_rows(seed, fps, tuning=True)``),
  drawn once in every report clip, where it fits the stage):
  walking while the body turns slowly away from the path, 20-60 deg/s, up to 60-150 deg off it (the motion of
  issue 33's failing clip: walking away while turning slowly).

Every segment that would leave the stage (2-8 m from the camera, within 0.55 z of its axis) is drawn again
(up to 30 tries, each after turning in place toward a random point of the stage's middle; else the person turns
and walks back toward the middle, labelled ``walk``).
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from bench.worlds.heading_clips import PILLAR, render_rows

KINDS = ("walk", "curve", "s_curve", "redirect", "side_step", "backwards", "turn", "turn_fast", "spin", "torso",
         "stop", "far_behind", "far_front", "partial", "occluded", "drift")
HELD_OUT = ("drift",)
FPS_CYCLE = (10.0, 15.0, 30.0)
Z_RANGE, X_SLOPE = (2.0, 8.2), 0.55


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def _toward(x: float, z: float, tx: float, tz: float) -> float:
    """World yaw of walking from (x, z) to (tx, tz)."""
    return math.degrees(math.atan2(-(tx - x), tz - z)) % 360.0


class _Script:
    """Frame-by-frame integration of one clip's motion (see the module docstring)."""

    def __init__(self, rng: np.random.Generator, fps: float):
        self.rng, self.dt = rng, 1.0 / fps
        self.x, self.z = float(rng.uniform(-0.8, 0.8)), float(rng.uniform(3.0, 5.0))
        self.yaw = float(rng.uniform(0, 360))
        self.gait = 0.0
        self.rows: list[tuple] = []

    def inside(self, x: float, z: float) -> bool:
        return Z_RANGE[0] <= z <= Z_RANGE[1] and abs(x) <= X_SLOPE * z

    def run(self, frames: list[tuple[float, float, float]], phase: str, edge_ok: bool = False) -> bool:
        """Append frames of (speed m/s, walking direction deg, body yaw deg); False (nothing appended) when the
        path leaves the stage (``edge_ok``: the image edge may cut the figure)."""
        x, z, out = self.x, self.z, []
        gait = self.gait
        for v, psi, yaw in frames:
            x += -v * self.dt * math.sin(math.radians(psi))
            z += v * self.dt * math.cos(math.radians(psi))
            if not (self.inside(x, z) or (edge_ok and Z_RANGE[0] <= z <= Z_RANGE[1] and abs(x) <= 0.8 * z)):
                return False
            gait += 2 * math.pi * v / 1.4 * self.dt if v > 0 else 0.0
            out.append((x, z, yaw % 360.0, gait, v > 0, phase))
        t0 = len(self.rows) * self.dt
        self.rows += [(t0 + k * self.dt, *r) for k, r in enumerate(out)]
        if out:
            self.x, self.z, self.yaw, self.gait = out[-1][0], out[-1][1], out[-1][2], out[-1][3]
        return True

    def n(self, seconds: float) -> int:
        return max(1, int(round(seconds / self.dt)))

    # ---- the phase kinds (each returns the frames, or None when it cannot be drawn here)
    def turn_to(self, target: float, rate: float, phase: str) -> list:
        d = _wrap(target - self.yaw)
        k = self.n(abs(d) / rate)
        return [(0.0, 0.0, self.yaw + d * (i + 1) / k) for i in range(k)]

    def walk(self, seconds, v, psi0, rate=0.0, swing=None, offset=0.0, drift=None):
        """Walking ``seconds`` at ``v``; direction psi0 + rate t (+ swing A sin(2 pi t / T)); body psi + offset
        (+ a drift of ``drift`` = (rate, limit) deg/s, deg)."""
        out = []
        for i in range(self.n(seconds)):
            t = (i + 1) * self.dt
            psi = psi0 + rate * t + (swing[0] * math.sin(2 * math.pi * t / swing[1]) if swing else 0.0)
            off = offset
            if drift is not None:
                off += math.copysign(min(abs(drift[0]) * t, drift[1]), drift[0])
            out.append((v, psi, psi + off))
        return out

    def kind(self, name: str) -> tuple[list, bool] | None:
        r, u = self.rng, self.rng.uniform
        sign = float(r.choice([-1.0, 1.0]))
        if name == "walk":
            return self.walk(u(1.5, 4.0), u(0.8, 1.5), self.yaw), False
        if name == "curve":
            return self.walk(u(2.0, 4.0), u(0.8, 1.4), self.yaw, rate=sign * u(20, 90)), False
        if name == "s_curve":
            return self.walk(u(3.0, 5.0), u(0.8, 1.4), self.yaw, swing=(sign * u(25, 60), u(2.0, 4.0))), False
        if name == "redirect":
            v, lead = u(0.9, 1.4), u(0.7, 1.5)
            first = self.walk(lead, v, self.yaw)
            delta, rate = sign * u(60, 150), u(150, 400)
            k = self.n(abs(delta) / rate)
            psi = self.yaw
            turn = [(v, psi + delta * (i + 1) / k, psi + delta * (i + 1) / k) for i in range(k)]
            after = [(v, psi + delta, psi + delta)] * self.n(u(0.7, 1.5))
            return first + turn + after, False
        if name == "side_step":
            return self.walk(u(1.0, 2.5), u(0.4, 0.8), self.yaw + sign * 90.0, offset=-sign * 90.0), False
        if name == "backwards":
            return self.walk(u(1.0, 2.0), u(0.4, 0.7), self.yaw + 180.0, offset=180.0), False
        if name == "turn":
            return self.turn_to(self.yaw + sign * u(45, 180), u(20, 150), name), False
        if name == "turn_fast":
            return self.turn_to(self.yaw + sign * u(60, 180), u(150, 400), name), False
        if name == "spin":
            total, rate = sign * float(r.choice([360.0, 720.0])), u(200, 400)
            k = self.n(abs(total) / rate)
            return [(0.0, 0.0, self.yaw + total * (i + 1) / k) for i in range(k)], False
        if name == "torso":
            amp, period, y0 = sign * u(20, 60), u(1.5, 3.0), self.yaw
            return [(0.0, 0.0, y0 + amp * math.sin(2 * math.pi * (i + 1) * self.dt / period))
                    for i in range(self.n(u(2.0, 4.0)))], False
        if name == "stop":
            return [(0.0, 0.0, self.yaw)] * self.n(u(0.8, 2.5)), False
        if name == "drift":
            return self.walk(u(2.5, 4.5), u(0.8, 1.3), self.yaw, drift=(sign * u(20, 60), u(60, 150))), False
        return None

    def go_to(self, tx: float, tz: float, phase: str, v: float, turn_phase: str = "turn", edge_ok=False) -> bool:
        """Turn toward (tx, tz) (phase ``turn_phase`` or turn_fast by rate), then walk there as ``phase``."""
        psi = _toward(self.x, self.z, tx, tz)
        rate = float(self.rng.uniform(45, 360))
        turn = self.turn_to(psi, rate, turn_phase)
        dist = math.hypot(tx - self.x, tz - self.z)
        saved = self.save()
        if not self.run(turn, turn_phase if rate < 150 else "turn_fast"):
            return False
        if self.run([(v, psi, psi)] * self.n(dist / v), phase, edge_ok):
            return True
        self.restore(saved)
        return False

    def save(self) -> tuple:
        return self.x, self.z, self.yaw, self.gait, len(self.rows)

    def restore(self, saved: tuple) -> None:
        self.x, self.z, self.yaw, self.gait = saved[:4]
        del self.rows[saved[4]:]

    def add(self, name: str) -> None:
        r, u = self.rng, self.rng.uniform
        for attempt in range(30):
            if name == "far_behind":
                if self.go_to(float(u(-1.0, 1.0)), float(u(6.0, 8.0)), name, float(u(0.9, 1.4))):
                    return
            elif name == "far_front":
                if self.z < 5.5 and not self.go_to(float(u(-1.0, 1.0)), float(u(6.5, 8.0)), "walk", 1.2):
                    continue
                if self.go_to(float(u(-0.6, 0.6)), float(u(2.0, 3.5)), name, float(u(0.9, 1.4))):
                    return
            elif name == "partial":
                z = float(u(2.5, 4.0))
                if self.go_to(float(r.choice([-1, 1])) * 0.72 * z, z, name, 1.2, edge_ok=True):
                    self.run(self.turn_to(self.yaw + 180.0 * float(r.choice([-1, 1])), 360.0, name), name, True)
                    return
            elif name == "occluded":
                z, side = float(u(4.5, 6.0)), float(r.choice([-1, 1]))
                if self.go_to(PILLAR[0] - side * 1.0, z, "walk", 1.2) and self.go_to(PILLAR[0] + side * 1.0, z,
                                                                                     name, 1.2):
                    return
            else:
                saved = self.save()
                if attempt:  # first face a new direction: toward a random point of the stage's middle
                    psi = _toward(self.x, self.z, float(u(-1.0, 1.0)), float(u(3.0, 6.0))) + float(u(-30, 30))
                    rate = float(u(45, 360))
                    self.run(self.turn_to(psi, rate, "turn"), "turn" if rate < 150 else "turn_fast")
                drawn = self.kind(name)
                if drawn is not None and self.run(drawn[0], name):
                    return
                self.restore(saved)
        self.go_to(float(u(-0.5, 0.5)), float(u(3.5, 5.0)), "walk", 1.2)  # back toward the middle


def make_rows(seed: int, fps: float, tuning: bool = False, segments: int | None = None) -> list[tuple]:
    """Per-frame rows (time, x, z, world yaw, gait phase, walking, phase kind) of clip ``seed`` at ``fps``;
    ``tuning`` leaves the held-out family out (see the module docstring)."""
    rng = np.random.default_rng(50_000 + seed)
    kinds = [k for k in KINDS if not (tuning and k in HELD_OUT)]
    script = _Script(rng, fps)
    count = segments or int(rng.integers(7, 11))
    names = [str(k) for k in rng.choice(kinds, size=count, replace=True)]
    if not tuning:  # every report clip has the held-out family once
        names.insert(int(rng.integers(0, count + 1)), str(rng.choice(HELD_OUT)))
    # every clip starts with a walk so that a filter has seen the person before the first hard phase
    for name in ["walk", *names]:
        script.add(str(name))
    return script.rows


def clip_name(seed: int, tuning: bool) -> str:
    fps = FPS_CYCLE[seed % len(FPS_CYCLE)]
    return f"{'t' if tuning else 'r'}{seed}_{int(fps)}fps"


def render_motion_clip(root, seed: int, tuning: bool) -> tuple[str, Path]:
    """(name, folder) of motion clip ``seed`` (of the tuning or the report set), rendered into ``root`` unless
    it is there; its frame rate is FPS_CYCLE[seed mod 3]."""
    name = clip_name(seed, tuning)
    fps = FPS_CYCLE[seed % len(FPS_CYCLE)]
    out = render_rows(Path(root) / name, make_rows(seed, fps, tuning), 60_000 + seed, fps)
    return name, out
