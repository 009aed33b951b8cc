"""Held-out clips for the temporal benchmark: seeded scripts other than the demo's, rendered with the project's
synthetic figure and scene (export/synthetic/, the pieces the demo clip is made of) at 10, 15 or 30 FPS.

A script is a list of segments, each one phase: ``walk`` (to a random point, facing the way it goes),
``turn`` (in place, 45-90 deg/s), ``turn_fast`` (in place, 180-360 deg/s), ``spin`` (one or two full turns
in place at 180-360 deg/s), ``stop`` (standing still), ``approach`` (walking up to about 1.5 m, where the low
camera sees only the legs and hips), ``leave`` (walking away to 6-7 m), ``partial`` (walking to a side of the
frame until the figure is cut by the image edge, turning there) and ``occluded`` (walking behind the pillar).
Every walk starts with a turn toward where it goes, at a rate drawn from 45-360 deg/s (phase ``turn`` or
``turn_fast`` by its rate), since people turn before they walk off. Each clip has every phase at least once,
in a seeded order. The camera, pillar and figure are the demo clip's (export/synthetic/video.py), so the
demo's model sees the same kind of images; the paths, turns and rates are not the demo's.

Output per clip (the demo clip's formats): ``clip.mp4``, ``gt.json`` (per frame: box, label deg, occlusion,
phase) and ``boxes.jsonl`` (``hoe-infer --boxes``).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from export.synthetic.draw import build_parts, figure_extent, random_light, silhouette
from export.synthetic.figure import Camera, Placement, Pose, apparent_yaw, facing_vector, kit_figure, pose_skeleton
from export.synthetic.scene import compose, random_background
from export.synthetic.video import PILLAR_COLOR

PHASES = ("walk", "turn", "turn_fast", "spin", "stop", "approach", "leave", "partial", "occluded")
SLOW_RATES, FAST_RATES = (45.0, 60.0, 90.0), (180.0, 270.0, 360.0)
WALK_SPEED = 1.2  # m/s
HW = (360, 480)
FOCAL, CAM_HEIGHT = 380.0, 0.6
PILLAR = (-0.45, 3.6, 0.22)  # x, z, half width (metres): the demo clip's pillar


def walk_yaw(dx: float, dz: float) -> float:
    """World yaw (facing_vector's convention) of a figure walking along (dx, dz): facing = (-sin t, cos t)."""
    return math.degrees(math.atan2(-dx, dz)) % 360.0


def make_script(seed: int) -> list[tuple]:
    """Segments (duration s, (x0, z0), (x1, z1), yaw0, yaw1, walking, phase) of clip ``seed`` (see module doc)."""
    rng = np.random.default_rng(seed)
    pos = (float(rng.uniform(-1.0, 1.0)), float(rng.uniform(3.0, 5.0)))
    yaw = float(rng.uniform(0, 360))
    segs: list[tuple] = []

    def turn(target: float, rate: float | None = None):
        nonlocal yaw
        delta = (target - yaw + 180.0) % 360.0 - 180.0
        if abs(delta) < 10.0:
            return
        rate = rate or float(rng.choice(SLOW_RATES + FAST_RATES))
        segs.append((abs(delta) / rate, pos, pos, yaw, yaw + delta, False, "turn" if rate < 150 else "turn_fast"))
        yaw = (yaw + delta) % 360.0

    def walk(to, phase):
        nonlocal pos, yaw
        dx, dz = to[0] - pos[0], to[1] - pos[1]
        dist = math.hypot(dx, dz)
        if dist < 0.3:
            return
        turn(walk_yaw(dx, dz))
        segs.append((dist / WALK_SPEED, pos, to, yaw, yaw, True, phase))
        pos = to

    order = list(rng.permutation(PHASES))
    for phase in order:
        if phase == "walk":
            walk((float(rng.uniform(-1.5, 1.5)), float(rng.uniform(2.5, 5.5))), "walk")
        elif phase in ("turn", "turn_fast"):
            rate = float(rng.choice(SLOW_RATES if phase == "turn" else FAST_RATES))
            delta = float(rng.uniform(45, 180)) * rng.choice([-1, 1])
            turn(yaw + delta, rate)
        elif phase == "spin":
            rate = float(rng.choice(FAST_RATES))
            delta = float(rng.choice([360.0, 720.0])) * rng.choice([-1, 1])
            segs.append((abs(delta) / rate, pos, pos, yaw, yaw + delta, False, "spin"))
        elif phase == "stop":
            segs.append((float(rng.uniform(1.0, 2.0)), pos, pos, yaw, yaw, False, "stop"))
        elif phase == "approach":
            walk((float(rng.uniform(-0.3, 0.3)), float(rng.uniform(1.4, 1.7))), "approach")
        elif phase == "leave":
            walk((float(rng.uniform(-1.0, 1.0)), float(rng.uniform(6.0, 7.0))), "leave")
        elif phase == "partial":
            z = float(rng.uniform(2.5, 4.0))
            side = float(rng.choice([-1, 1]))
            walk((side * 0.72 * z, z), "partial")  # the image edge is at x = +-0.63 z: about half the figure out
            segs.append((0.5, pos, pos, yaw, yaw + 180.0 * rng.choice([-1, 1]), False, "partial"))
            yaw = segs[-1][4] % 360.0
        elif phase == "occluded":
            z = float(rng.uniform(4.5, 6.0))
            side = float(rng.choice([-1, 1]))
            walk((PILLAR[0] - side * 1.0, z), "walk")
            walk((PILLAR[0] + side * 1.0, z), "occluded")
    return segs


def script_rows(segments, fps: float):
    """(time, x, z, world yaw, gait phase, walking, phase name) per frame."""
    rows, t, gait = [], 0.0, 0.0
    for dur, p0, p1, y0, y1, walking, name in segments:
        n = max(1, int(round(dur * fps)))
        speed = math.hypot(p1[0] - p0[0], p1[1] - p0[1]) / dur if dur > 0 else 0.0
        for k in range(n):
            u = k / n
            gait += (2 * math.pi * speed / 1.4 / fps) if walking else 0.0
            rows.append((t, p0[0] + u * (p1[0] - p0[0]), p0[1] + u * (p1[1] - p0[1]), (y0 + u * (y1 - y0)) % 360.0,
                         gait, walking, name))
            t += 1.0 / fps
    return rows


def render_clip(out_dir, seed: int, fps: float) -> Path:
    """Render clip ``seed`` at ``fps`` into ``out_dir`` (clip.mp4, gt.json, boxes.jsonl); returns out_dir.
    Reuses an existing complete rendering."""
    return render_rows(out_dir, script_rows(make_script(seed), fps), seed, fps)


def render_rows(out_dir, rows, seed: int, fps: float) -> Path:
    """Render per-frame rows (``script_rows``' tuples) with scene ``seed`` into ``out_dir``; returns out_dir.
    Reuses an existing complete rendering."""
    out = Path(out_dir)
    if (out / "gt.json").exists():
        return out
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(10_000 + seed)
    h, w = HW
    light = random_light(rng)
    app = kit_figure()
    bg = random_background(np.random.default_rng(20_000 + seed), HW)
    bg[: int(0.55 * h)] = (200, 205, 210)
    bg[int(0.55 * h):] = (120, 130, 140)
    cam = Camera(focal=FOCAL, cx=w / 2, cy=h * 0.5)
    px, pz, ph = PILLAR
    pp = cam.project(np.array([[px - ph, -5.0, pz], [px + ph, CAM_HEIGHT, pz]]))
    pillar = (int(pp[0, 0]), int(pp[0, 1]), int(pp[1, 0]), int(pp[1, 1]))

    def draw_pillar(img, rect):
        cv2.rectangle(img, rect[:2], rect[2:], PILLAR_COLOR, -1)

    writer = cv2.VideoWriter(str(out / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    frames = []
    with open(out / "boxes.jsonl", "w") as boxes_f:
        for i, (t, x, z, yaw, gait, walking, name) in enumerate(rows):
            pose = Pose(phase=gait, stride=0.4 if walking else 0.0, knee=0.6 if walking else 0.05, elbow=0.3)
            placement = Placement(position=np.array([x, CAM_HEIGHT, z]), facing=facing_vector(yaw))
            parts = build_parts(pose_skeleton(pose), placement, app, light)
            occluders = [pillar] if z > pz else []
            occlusion, _ = silhouette(parts, cam, figure_extent(parts, cam), HW, occluders)
            img = bg.copy()
            if not occluders:
                draw_pillar(img, pillar)
            box = compose(img, parts, cam, light, occluders, draw_pillar)
            xyxy = None if box is None else [float(box[0]), float(box[1]), float(box[0] + box[2]),
                                             float(box[1] + box[3])]
            frames.append({"frame": i, "time_s": round(t, 4), "box": xyxy,
                           "deg": round(apparent_yaw(placement.facing, placement.position), 2),
                           "occlusion": round(float(occlusion), 4), "phase": name})
            boxes_f.write(json.dumps({"frame": i, "boxes": [] if xyxy is None else
                                      [[round(v, 1) for v in xyxy] + [1.0]]}) + "\n")
            writer.write(img)
    writer.release()
    (out / "gt.json").write_text(json.dumps({"video": "clip.mp4", "fps": fps, "seed": seed, "frames": frames}))
    return out
