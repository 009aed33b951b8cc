"""Scene set 3 for the tracker evaluation: pedestrian trajectories in metres on the ground, seen through the
project's camera model (``runtime.robot.camera``) at a chosen frame rate, with depth-ordered occlusion and a
stated detector model.

Trajectory sources (``walkers``, each an array of (t seconds, x metres, y metres) rows per person):

- ``load_trajectories(path)``: a file in the ETH/UCY 4-column layout used by the trajectory-prediction
  literature (``frame_id pedestrian_id x y``, whitespace or comma separated, metres, 2.5 annotated rows per
  second with frame ids counting 10 per row at 25 fps). ``--trajectories`` of ``bench.track_real`` takes
  such a file: the real-motion set. No registry package we could find ships such data (bench/README.md,
  tracking section, says what was searched), so the default is the next source;
- ``crowd_walkers(seed)``: a social-force crowd (Helbing & Molnar 1995, with the real-data parameters of
  Moussaid et al. 2009 for the desired speed): 24 people cross an 18 m x 14 m area between random edge
  points; each is pulled to its goal with relaxation time 0.5 s at a desired speed drawn from N(1.34, 0.26)
  m/s (clipped 0.6-2.0), pushed by everyone within 3 m by ``A exp((r - d) / B)`` (A = 2.1 m/s^2, B = 0.3 m,
  r = 0.6 m: two body radii), with speed capped at 1.3x the desired one; 30 % stop once on the way for 1-5 s
  (a phone call, a shop window). So people swerve round each other, slow down in crowds, stop and go, and
  cross paths, which is what the generated ground set does not have (its walkers ignore each other).

Camera (``CAMERA``): a 960 x 540 pinhole with focal length 700 px on a robot, 1.2 m above the ground, pitched 8
degrees down, looking along the area's x axis from 1 m before its near edge. World point p (robot frame:
x forward, y left, z up) -> camera body d = R^T (p - position) -> normalised (-d_y / d_x, -d_z / d_x) -> pixel
(fx xn + cx, fy yn + cy); ``CameraGeometry.rays`` inverts it (checked in tests/bench/test_track_real.py).

Moving camera (``moving_camera_path``, the ``movingF`` sets of ``bench.track_compare``): the same camera on a
robot that turns, drives and bounces, starting from ``CAMERA``'s pose with one step a frame (frame 0's
included). The yaw rate w is an AR(1) process, w_f = a w_{f-1} + sqrt(1 - a^2) e_f (w_{-1} = 0) with e_f ~
N(0, 25 deg/s) and a = exp(-1 / (1.5 s fps)) (correlation time 1.5 s), the yaw psi_f = clip(psi_{f-1} + w_f /
fps, +-25 degrees); the robot drives along its yaw at 0.4 m/s, (x, y) += 0.4 / fps (cos psi_f, sin psi_f) (into
the area: up to 12 m in 30 s); the pitch bounces as 8 + 1 sin(2 pi 1.8 Hz f / fps + phi) degrees (phi uniform).
The people and the detector are those of the fixed camera's scene with the same seed.

People: 1.55-1.95 m tall, 0.26 of their height wide (shoulders and arms), a 7 x 14 grid of sample points on
the plane facing the camera. A sample is hidden when it is outside the frame or inside the box of a person
nearer the camera; the visible box is the box of the visible samples (half a sample spacing wider); the
visible fraction is their share. Near the camera the feet leave the bottom of the frame: a box entering
cut at the bottom comes from the geometry.

Detector (per frame, independent draws): a person with visible fraction v < 0.25 is never detected, others
with probability min(0.97, 0.35 + v); the box is the visible box with Gaussian edge noise of 0.04 visible
heights (the noise of a CNN detector on a moving person), clipped to the frame; score = clip(0.3 + 0.65 v
+ N(0, 0.08), 0.3, 0.95). False detections (owner None): Poisson(0.3) a frame, 40-200 px tall, lasting 1
frame (70 %) or 2-3 frames, scores U(0.3, 0.8); 2 fixed clutter spots each seen with probability 0.3,
score U(0.3, 0.7). Rates are per frame at any frame rate (a detector runs per frame), so a higher frame
rate has the same per-frame noise and more frames.

Ground truth per frame: every person with visible fraction >= 0.25, with their visible box.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from bench.worlds.blobs import Scene
from bench.worlds.detector_noise import add_false_boxes, close_frame, person_like_box
from runtime.errors import HoeError
from runtime.robot.camera import CameraGeometry, CameraIntrinsics, CameraMount

IMG_W, IMG_H = 960, 540
PITCH_DEG = 8.0
CAMERA = CameraGeometry(CameraIntrinsics(IMG_W, IMG_H, 700.0, 700.0, IMG_W / 2, IMG_H / 2),
                        CameraMount((0.0, 0.0, 1.2), 0.0, math.radians(PITCH_DEG), 0.0))
# the moving camera (module docstring)
YAW_RATE_STD_DEG, TURN_TAU_S, MAX_YAW_DEG = 25.0, 1.5, 25.0  # turning: AR(1) yaw rate, deg/s and s; yaw limit
DRIVE_SPEED = 0.4  # m/s forward along the yaw
BOUNCE_DEG, BOUNCE_HZ = 1.0, 1.8  # pitch bounce amplitude and frequency
AREA_X, AREA_Y = (1.0, 19.0), (-7.0, 7.0)  # metres ahead of and left of the camera
GRID_X, GRID_Y = 7, 14
MIN_VISIBLE = 0.25
ETH_ROW_S = 0.4  # ETH/UCY: one annotated row per 10 video frames at 25 fps


def moving_camera_path(frames: int, fps: float, seed: int) -> list[CameraGeometry]:
    """Per frame, the pose of the moving camera of the module docstring (``CAMERA``'s intrinsics)."""
    rng = np.random.default_rng((7, seed))
    a = math.exp(-1.0 / (TURN_TAU_S * fps))
    limit = math.radians(MAX_YAW_DEG)
    phase = rng.uniform(0.0, 2.0 * math.pi)
    rate_std = math.radians(YAW_RATE_STD_DEG)
    x, y, yaw, rate = 0.0, 0.0, 0.0, 0.0
    out = []
    for f in range(frames):
        rate = a * rate + math.sqrt(1.0 - a * a) * rng.normal(0.0, rate_std)
        yaw = min(limit, max(-limit, yaw + rate / fps))
        x, y = x + DRIVE_SPEED / fps * math.cos(yaw), y + DRIVE_SPEED / fps * math.sin(yaw)
        pitch = math.radians(PITCH_DEG + BOUNCE_DEG * math.sin(2.0 * math.pi * BOUNCE_HZ * f / fps + phase))
        out.append(CameraGeometry(CAMERA.intrinsics, CameraMount((x, y, CAMERA.mount.height), 0.0, pitch, yaw)))
    return out


def world_to_pixel(points, geometry: CameraGeometry = CAMERA) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) robot-frame points -> ((N, 2) pixels, (N,) depth along the optical axis); pinhole, no distortion."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d = (p - np.asarray(geometry.mount.position)) @ geometry.mount.rotation  # = R^T (p - position)
    depth = d[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        xn, yn = -d[:, 1] / depth, -d[:, 2] / depth
    k = geometry.intrinsics
    return np.stack([k.fx * xn + k.cx, k.fy * yn + k.cy], axis=1), depth


def load_trajectories(path: str | Path) -> list[np.ndarray]:
    """An ETH/UCY-layout file (see the module docstring) -> one (T, 3) array of (t s, x m, y m) per person,
    shifted so that the mean position of all rows is the centre of ``AREA_X``, ``AREA_Y``."""
    path = Path(path)
    if not path.is_file():
        raise HoeError(f"trajectory file not found: {path}")
    try:
        raw = np.loadtxt(path, delimiter="," if "," in path.read_text(encoding="utf-8")[:200] else None)
    except ValueError as e:
        raise HoeError(f"{path}: expected rows 'frame_id pedestrian_id x y' ({e})") from None
    raw = raw.reshape(-1, raw.shape[-1]) if raw.size else np.zeros((0, 4))
    if raw.shape[1] < 4 or len(raw) == 0:
        raise HoeError(f"{path}: expected rows 'frame_id pedestrian_id x y', got {raw.shape[1]} columns")
    frames = np.unique(raw[:, 0])
    step = float(np.median(np.diff(frames))) if len(frames) > 1 else 10.0
    t = (raw[:, 0] - frames[0]) / step * ETH_ROW_S
    xy = raw[:, 2:4] - raw[:, 2:4].mean(axis=0) + [np.mean(AREA_X), np.mean(AREA_Y)]
    out = []
    for pid in np.unique(raw[:, 1]):
        m = raw[:, 1] == pid
        order = np.argsort(t[m])
        if m.sum() >= 2:
            out.append(np.column_stack([t[m][order], xy[m][order]]))
    return out


def crowd_walkers(seed: int, n: int = 24, duration_s: float = 30.0, dt: float = 0.04) -> list[np.ndarray]:
    """The social-force crowd of the module docstring: one (T, 3) array of (t, x, y) per person."""
    rng = np.random.default_rng(30_000 + seed)

    def edge_point():
        side, u = int(rng.integers(4)), rng.random()
        if side < 2:
            return np.array([AREA_X[0] + u * (AREA_X[1] - AREA_X[0]), AREA_Y[side]])
        return np.array([AREA_X[side - 2], AREA_Y[0] + u * (AREA_Y[1] - AREA_Y[0])])

    start = rng.uniform(-0.3 * duration_s, 0.7 * duration_s, n)
    pos = np.array([edge_point() for _ in range(n)])
    goal = np.array([edge_point() for _ in range(n)])
    for i in range(n):  # a goal on another side, at least 8 m away
        while np.linalg.norm(goal[i] - pos[i]) < 8.0:
            goal[i] = edge_point()
    v0 = np.clip(rng.normal(1.34, 0.26, n), 0.6, 2.0)
    vel = np.zeros((n, 2))
    stop_at = np.where(rng.random(n) < 0.3, rng.uniform(0.2, 0.7, n), np.inf)  # share of the way
    stop_len = rng.uniform(1.0, 5.0, n)
    stopped_until = np.full(n, -np.inf)
    total = np.linalg.norm(goal - pos, axis=1)
    paths: list[list] = [[] for _ in range(n)]
    done = np.zeros(n, bool)
    t0 = min(start.min(), 0.0)
    for k in range(int((duration_s - t0) / dt)):
        t = t0 + k * dt
        active = (t >= start) & ~done
        if not active.any():
            continue
        to_goal = goal - pos
        dist = np.linalg.norm(to_goal, axis=1)
        desired = v0[:, None] * to_goal / np.maximum(dist, 1e-6)[:, None]
        for i in np.flatnonzero(active & np.isfinite(stop_at)):
            if 1.0 - dist[i] / total[i] >= stop_at[i]:
                stopped_until[i], stop_at[i] = t + stop_len[i], np.inf
        halted = t < stopped_until
        desired[halted] = 0.0
        force = (desired - vel) / 0.5
        idx = np.flatnonzero(active)
        diff = pos[idx, None, :] - pos[None, idx, :]
        d = np.linalg.norm(diff, axis=2)
        np.fill_diagonal(d, np.inf)
        push = 2.1 * np.exp((0.6 - d) / 0.3) * (d < 3.0)
        force[idx] += np.sum(push[..., None] * diff / np.maximum(d, 1e-6)[..., None], axis=1)
        vel[idx] += dt * force[idx]
        speed = np.linalg.norm(vel[idx], axis=1)
        cap = 1.3 * v0[idx]
        vel[idx] *= np.minimum(1.0, cap / np.maximum(speed, 1e-9))[:, None]
        vel[halted & active] *= 0.5
        pos[idx] += dt * vel[idx]
        for i in idx:
            paths[i].append((t, pos[i, 0], pos[i, 1]))
        done |= active & (dist < 0.5)
    return [np.array(p) for p in paths if len(p) >= 2]


def _resample(walkers: list[np.ndarray], fps: float, duration_s: float) -> tuple[int, list]:
    """Per frame f (time f / fps), the (person, x, y) of everyone on their path then (linear in time)."""
    frames = int(round(duration_s * fps))
    per_frame: list[list] = [[] for _ in range(frames)]
    for k, w in enumerate(walkers):
        f0, f1 = int(math.ceil(w[0, 0] * fps)), int(math.floor(w[-1, 0] * fps))
        for f in range(max(f0, 0), min(f1, frames - 1) + 1):
            t = f / fps
            per_frame[f].append((k, float(np.interp(t, w[:, 0], w[:, 1])), float(np.interp(t, w[:, 0], w[:, 2]))))
    return frames, per_frame


def _visible(now, heights, geometry: CameraGeometry):
    """For each (person, x, y): (visible fraction, visible box or None)."""
    samples, full = [], []
    for k, x, y in now:
        h = heights[k]
        cam = np.asarray(geometry.mount.position[:2])
        side = np.array([-(y - cam[1]), x - cam[0]])  # perpendicular to the line of sight, on the ground
        side /= max(np.linalg.norm(side), 1e-9)
        s = np.linspace(-0.13 * h, 0.13 * h, GRID_X)
        z = np.linspace(0.02 * h, h, GRID_Y)
        ss, zz = np.meshgrid(s, z)
        pts = np.stack([x + ss * side[0], y + ss * side[1], zz], axis=-1).reshape(-1, 3)
        uv, depth = world_to_pixel(pts, geometry)
        samples.append(uv)
        full.append((float(depth.mean()), uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max(),
                     bool((depth > 0.3).all())))
    out = []
    for i, uv in enumerate(samples):
        d_i, *box, ahead = full[i]
        if not ahead:
            out.append((0.0, None))
            continue
        u, v = uv[:, 0], uv[:, 1]
        ok = (u >= 0) & (u < IMG_W) & (v >= 0) & (v < IMG_H)
        for j, (d_j, x1, y1, x2, y2, ahead_j) in enumerate(full):
            if j != i and ahead_j and d_j < d_i:
                ok &= ~((u >= x1) & (u <= x2) & (v >= y1) & (v <= y2))
        frac = float(ok.mean())
        if not ok.any():
            out.append((frac, None))
            continue
        hu = 0.5 * (box[2] - box[0]) / (GRID_X - 1)
        hv = 0.5 * (box[3] - box[1]) / (GRID_Y - 1)
        vis = [u[ok].min() - hu, v[ok].min() - hv, u[ok].max() + hu, v[ok].max() + hv]
        # a body running out of the frame is cut by the frame's edge, not at the last sample inside it
        vis[0] = 0.0 if (u < 0).any() and vis[0] < 2 * hu else vis[0]
        vis[1] = 0.0 if (v < 0).any() and vis[1] < 2 * hv else vis[1]
        vis[2] = IMG_W - 1.0 if (u >= IMG_W).any() and vis[2] > IMG_W - 1 - 2 * hu else vis[2]
        vis[3] = IMG_H - 1.0 if (v >= IMG_H).any() and vis[3] > IMG_H - 1 - 2 * hv else vis[3]
        out.append((frac, [max(0.0, vis[0]), max(0.0, vis[1]), min(IMG_W - 1.0, vis[2]), min(IMG_H - 1.0, vis[3])]))
    return out


def crowd_scene(seed: int, fps: float = 10.0, walkers: list[np.ndarray] | None = None,
                duration_s: float | None = None, geometry: CameraGeometry = CAMERA,
                camera_path: Callable[[int, float, int], Sequence[CameraGeometry]] | None = None) -> Scene:
    """The seeded scene of the module docstring at ``fps`` (``walkers``: another trajectory source; the
    detector draws depend on ``seed`` and ``fps`` only), seen from ``geometry`` in every frame, or from
    ``camera_path(frames, fps, seed)[f]`` in frame f (e.g. ``moving_camera_path``)."""
    if walkers is None:
        walkers = crowd_walkers(seed)
        duration_s = duration_s or 30.0
    duration_s = duration_s or max(float(w[-1, 0]) for w in walkers)
    rng = np.random.default_rng((40_000 + seed, int(fps * 1000)))
    heights = rng.uniform(1.55, 1.95, len(walkers))
    clutter = [person_like_box(rng, rng.uniform(60, IMG_W - 60), rng.uniform(250, IMG_H - 10), rng.uniform(50, 160))
               for _ in range(2)]
    frames, per_frame = _resample(walkers, fps, duration_s)
    cameras = [geometry] * frames if camera_path is None else camera_path(frames, fps, seed)
    if len(cameras) < frames:
        raise HoeError(f"camera_path gave {len(cameras)} camera poses for {frames} frames")
    transients: list[list] = []
    scene = Scene([], [], [], [])
    for f in range(frames):
        vis = _visible(per_frame[f], heights, cameras[f])
        boxes, scores, owners, gt_ids, gt_boxes = [], [], [], [], []
        for (k, _, _), (frac, vbox) in zip(per_frame[f], vis):
            if frac < MIN_VISIBLE or vbox is None:
                continue
            gt_ids.append(k)
            gt_boxes.append(vbox)
            if rng.random() >= min(0.97, 0.35 + frac):
                continue
            h = vbox[3] - vbox[1]
            boxes.append(np.array(vbox) + rng.normal(0.0, 0.04 * h, 4))
            scores.append(float(np.clip(0.3 + 0.65 * frac + rng.normal(0.0, 0.08), 0.3, 0.95)))
            owners.append(k)
        transients = add_false_boxes(rng, clutter, transients, boxes, scores, owners, clutter_p=0.3,
                                     transient_rate=0.3, transient_score_max=0.8, img_w=IMG_W, img_h=IMG_H)
        close_frame(scene, boxes, scores, owners, gt_ids, gt_boxes, IMG_W, IMG_H)
    return scene
