"""Scene set 2 for the tracker evaluation: people on a ground plane seen by a pitched pinhole camera, with
static occluders and a CNN-like detector that draws what it sees and also sees things that are not there.

Built apart from ``bench.worlds.blobs`` on purpose (another camera, motion, occlusion and false-detection
model), so that a tracker tuned on one set is checked on the other.

Camera: 960 x 540 px, focal length 700 px, principal point at the centre, 3 m above the ground, pitched
10 degrees down. A world point (X right, Y up, Z ahead, metres) projects through the camera frame
``d = (X, Y - 3, Z)``, forward ``f = (0, -sin t, cos t)``, image-down ``u = (0, -cos t, -sin t)``:
``x = 480 + 700 d_x / (d . f)``, ``y = 270 + 700 (d . u) / (d . f)``. A person 1.75 m tall is 245 px tall
5 m away and 49 px at 25 m; near the camera the feet leave the bottom of the frame, and walkers near the
sides leave it sideways, so boxes cut by the frame edge come from the geometry, not from a rule.

People: 14 per scene, 1.55-1.95 m tall, 0.26 of their height wide, walking at 0.8-1.6 m/s (10 fps) from a
point on the edge of the walking area (X in [-9, 9], Z in [4, 28]) through 2-4 random waypoints, pausing
at each with probability 0.3 for 1-4 s, then out through another edge point; they start at random frames.

Occluders: 3 pillars (0.5 m wide, 4 m tall), a low wall (1 m high: people behind it show the upper body
only) and, in half the scenes, a hanging sign from 1.1 to 2.6 m (people behind it show the legs only).
Each person is a 7 x 14 grid of sample points on its plane; a sample is hidden when it falls outside the
frame or behind a nearer person's box or an occluder. The visible box is the bounding box of the
visible samples (widened by half a sample spacing); the visible fraction is the share of visible samples.

Detector: a person with visible fraction v < 0.2 is never detected, others with probability
min(0.97, 0.3 + v). The box is the visible box with Gaussian noise of 0.03 visible heights per edge,
clipped to the frame. Score = clip(0.25 + 0.7 v + N(0, 0.08) - 0.1 [visible height < 40 px], 0.3, 0.95).
False detections (owner None), all person-shaped (width 0.3-0.5 of the height):
- clutter: 3 fixed spots per scene (a bin, a poster), each detected in a frame with probability 0.35,
  score U(0.3, 0.7), jittered by 3 % of its height;
- transients: Poisson(0.4) new boxes per frame anywhere, 40-200 px tall, score U(0.3, 0.85), each lasting
  1 frame (70 %) or 2-3 frames, moving at most a few pixels;
- duplicates: a real detection is doubled with probability 0.03 by a box of its upper half, scored 0.2 less.

Ground truth per frame: every person with visible fraction >= 0.2, with its visible box (what a perfect
detector would draw), since the runtime reports the detector's box and the HOE model is made for partial
views. ``owners`` ties each real detection to its person for the detection-tied scores.
"""
from __future__ import annotations

import math

import numpy as np

from bench.worlds.blobs import Scene
from bench.worlds.detector_noise import add_false_boxes, close_frame, person_like_box

IMG_W, IMG_H, FOCAL = 960.0, 540.0, 700.0
CAM_H, PITCH = 3.0, math.radians(10.0)
AREA_X, AREA_Z = (-9.0, 9.0), (4.0, 28.0)
GRID_X, GRID_Y = 7, 14
MIN_VISIBLE = 0.2


def project(x, y, z):
    """Image (u, v) of world points (arrays broadcast together), and their depth along the optical axis."""
    dx, dy, dz = np.asarray(x, float), np.asarray(y, float) - CAM_H, np.asarray(z, float)
    depth = -dy * math.sin(PITCH) + dz * math.cos(PITCH)
    down = -dy * math.cos(PITCH) - dz * math.sin(PITCH)
    return IMG_W / 2 + FOCAL * dx / depth, IMG_H / 2 + FOCAL * down / depth, depth


def _walk(rng, frames: int) -> tuple[int, np.ndarray]:
    """(first frame, (T, 2) ground positions X, Z per frame) of one walker."""
    def edge_point():
        side = rng.integers(4)
        t = rng.random()
        if side == 0:
            return np.array([AREA_X[0], AREA_Z[0] + t * (AREA_Z[1] - AREA_Z[0])])
        if side == 1:
            return np.array([AREA_X[1], AREA_Z[0] + t * (AREA_Z[1] - AREA_Z[0])])
        return np.array([AREA_X[0] + t * (AREA_X[1] - AREA_X[0]), AREA_Z[1] if side == 2 else AREA_Z[0]])

    def inner_point():
        return np.array([rng.uniform(*AREA_X) * 0.8, rng.uniform(AREA_Z[0] + 1, AREA_Z[1] - 2)])

    start = int(rng.integers(-frames // 3, frames * 2 // 3))
    speed = rng.uniform(0.8, 1.6) / 10.0  # metres per frame
    route = [edge_point()] + [inner_point() for _ in range(int(rng.integers(2, 5)))] + [edge_point()]
    pos, path = route[0].copy(), [route[0].copy()]
    for target in route[1:]:
        while np.linalg.norm(target - pos) > speed:
            pos = pos + speed * (target - pos) / np.linalg.norm(target - pos)
            path.append(pos.copy())
        pos = target.copy()
        path.append(pos.copy())
        if target is not route[-1] and rng.random() < 0.3:
            path += [pos.copy()] * int(rng.integers(10, 41))
    return start, np.array(path)


def _occluders(rng):
    """Image-space occluders as (depth, u1, u2, v1, v2) rectangles (depth of their front)."""
    occ = []
    for _ in range(3):  # pillars
        x, z = rng.uniform(-5, 5), rng.uniform(6, 18)
        u1, v_top, d = project(x - 0.25, 4.0, z)
        u2, v_bot, _ = project(x + 0.25, 0.0, z)
        occ.append((float(d), float(u1), float(u2), float(v_top), float(v_bot)))
    x, z = rng.uniform(-4, 2), rng.uniform(7, 12)  # a low wall, 3-6 m long
    u1, v_top, d = project(x, 1.0, z)
    u2, v_bot, _ = project(x + rng.uniform(3, 6), 0.0, z)
    occ.append((float(d), float(u1), float(u2), float(v_top), float(v_bot)))
    if rng.random() < 0.5:  # a hanging sign, 2-3 m wide
        x, z = rng.uniform(-4, 3), rng.uniform(8, 14)
        u1, v_top, d = project(x, 2.6, z)
        u2, v_bot, _ = project(x + rng.uniform(2, 3), 1.1, z)
        occ.append((float(d), float(u1), float(u2), float(v_top), float(v_bot)))
    return occ


def _visible_boxes(people_now, occ):
    """For each (person, X, Z, height): (visible fraction, visible box or None, full box)."""
    full, samples = [], []
    for _, x, z, hp in people_now:
        r = 0.13 * hp
        gx, gy = np.meshgrid(np.linspace(x - r, x + r, GRID_X), np.linspace(0.02 * hp, hp, GRID_Y))
        u, v, d = project(gx, gy, np.full_like(gx, z))
        full.append((float(d.mean()), [float(u.min()), float(v.min()), float(u.max()), float(v.max())]))
        samples.append((u, v))
    out = []
    for i, (u, v) in enumerate(samples):
        d_i, box = full[i]
        ok = (u >= 0) & (u < IMG_W) & (v >= 0) & (v < IMG_H)
        for j, (d_j, b) in enumerate(full):
            if j != i and d_j < d_i:
                ok &= ~((u >= b[0]) & (u <= b[2]) & (v >= b[1]) & (v <= b[3]))
        for d_o, u1, u2, v1, v2 in occ:
            if d_o < d_i:
                ok &= ~((u >= u1) & (u <= u2) & (v >= v1) & (v <= v2))
        frac = float(ok.mean())
        if not ok.any():
            out.append((frac, None, box))
            continue
        hu = 0.5 * (box[2] - box[0]) / (GRID_X - 1)
        hv = 0.5 * (box[3] - box[1]) / (GRID_Y - 1)
        vis = [max(0.0, u[ok].min() - hu), max(0.0, v[ok].min() - hv),
               min(IMG_W - 1, u[ok].max() + hu), min(IMG_H - 1, v[ok].max() + hv)]
        out.append((frac, vis, box))
    return out


def ground_scene(seed: int, n: int = 14, frames: int = 200) -> Scene:
    """The seeded scene described in the module docstring."""
    rng = np.random.default_rng(10_000 + seed)  # apart from blobs.py's seeds
    walkers = [(*_walk(rng, frames), rng.uniform(1.55, 1.95)) for _ in range(n)]
    occ = _occluders(rng)
    clutter = [person_like_box(rng, rng.uniform(60, IMG_W - 60), rng.uniform(200, IMG_H - 10),
                                rng.uniform(50, 160)) for _ in range(3)]
    transients: list[list] = []  # [box, score, frames left]
    scene = Scene([], [], [], [])
    for f in range(frames):
        now = [(k, *path[f - start], hp) for k, (start, path, hp) in enumerate(walkers)
               if 0 <= f - start < len(path)]
        now = [(k, x, z, hp) for k, x, z, hp in now if project(x, 0.0, z)[2] > 0.5]
        vis = _visible_boxes(now, occ)
        boxes, scores, owners, gt_ids, gt_boxes = [], [], [], [], []
        for (k, *_), (frac, vbox, _) in zip(now, vis):
            if frac < MIN_VISIBLE or vbox is None:
                continue
            gt_ids.append(k)
            gt_boxes.append(vbox)
            if rng.random() >= min(0.97, 0.3 + frac):
                continue
            h = vbox[3] - vbox[1]
            b = np.array(vbox) + rng.normal(0.0, 0.03 * h, 4)
            s = 0.25 + 0.7 * frac + rng.normal(0.0, 0.08) - (0.1 if h < 40 else 0.0)
            boxes.append(b)
            scores.append(float(np.clip(s, 0.3, 0.95)))
            owners.append(k)
            if rng.random() < 0.03:  # a duplicate box of the upper half
                boxes.append(np.array([b[0], b[1], b[2], b[1] + 0.5 * (b[3] - b[1])]))
                scores.append(float(np.clip(scores[-1] - 0.2, 0.3, 0.95)))
                owners.append(None)
        transients = add_false_boxes(rng, clutter, transients, boxes, scores, owners, clutter_p=0.35,
                                     transient_rate=0.4, transient_score_max=0.85, img_w=IMG_W, img_h=IMG_H)
        close_frame(scene, boxes, scores, owners, gt_ids, gt_boxes, IMG_W, IMG_H)
    return scene
