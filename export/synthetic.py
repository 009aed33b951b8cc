"""Synthetic Part-HOE data: an articulated 3D figure with a clear front and back, rendered at a known yaw.

Why: the recipe (losses, confidence learning, crops, augmentation) must be provable without the MEBOW
images. A small model trained on these images must learn orientation from the same cues a person gives
(face, chest, feet pointing forward) and must learn low confidence when the cues are hidden.

The figure (body frame: a = forward, b = left, h = up, metres) is a walking stick-and-box person: capsule
limbs, a box torso with a chest mark on the front only, a hair-coloured head sphere with a skin face decal,
eyes and mouth on the front, shoes pointing forward, and usually (p 0.75 each) a cap whose brim points
forward and a backpack: parts that stick out of the silhouette toward the front or the back, so a figure
facing image-left (90) and one facing image-right (270) differ in their outline, not only in small face
details. Without them a small ViT trained for minutes tells 0 from 180 but not 90 from 270. The figure is
bilaterally symmetric (cap and backpack included), so a horizontal flip with
theta -> 360 - theta is an exact augmentation. Rendering is OpenCV's 2D primitives on perspective-projected
3D parts, far to near (painter's algorithm), with per-part Lambert shading from a random light.

Angles are the MEBOW convention (runtime/types.py, spec §4.2): 0 = back to the camera, 90 = facing
image-left, 180 = facing the camera; in camera coordinates (x right, y down, z forward) the facing vector is
(-sin t, 0, cos t). The label is the yaw relative to the line of sight to the person, which is what the
image shows (the same person turned the same way looks different on the left and right of a wide camera).

Each sample is framed one of several ways ("view"): full, legs (cut above the hips by the top edge: the
low robot camera), upper (cut at the waist by the bottom edge), edge (cut by a side of the frame) and
occluder (rectangles in front). Joints inside the frame are labeled (v = 2, or v = 1 when behind an
occluder); face joints on the far side of the head and joints outside the frame get v = 0 (as COCO
annotators do). The box is the tight box of the visible figure pixels (as COCO). ``occlusion`` is the
fraction of the figure's silhouette that is hidden (outside the frame or behind an occluder).

Styles: ``varied`` (the default) draws random outfits on cluttered backgrounds (walls with furniture, shapes,
coloured noise); ``plain`` keeps one outfit (jittered colours) on smooth gradients. ``plain`` is the set on
which a small ViT from random init learns orientation in CPU-minutes (the training proof, export/demo.py);
``varied`` is the harder set for longer runs.

Output: the formats export/annotations.py reads (COCO-WholeBody 23 joints, orientation JSON whose values
are {"orientation", "occlusion", "view"}). ``render_video`` makes the README demo clip: one figure walking,
turning, spinning in place and passing behind a pillar, with per-frame GT yaw and boxes.

    python -m export.synthetic --out DIR --count N [--seed S] [--style varied|plain]
    python -m export.synthetic --out DIR --video [--seed S]
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from export.annotations import to_wholebody_annotation
from runtime.errors import HoeError

IMAGE_HW = (240, 320)
MARK_COLORS = ((255, 255, 255), (0, 230, 255), (255, 255, 0), (60, 60, 255), (20, 20, 20))  # BGR
VIEWS = ("full", "legs", "upper", "edge", "occluder")
# "varied": random outfits on cluttered backgrounds (the hard set); "plain": one outfit on smooth
# backgrounds, the set a small ViT from random init learns in CPU-minutes (the training proof)
STYLES = ("varied", "plain")
VIEW_PROBS = (0.40, 0.15, 0.10, 0.15, 0.20)
CAP_PROB = 0.75
BACKPACK_PROB = 0.75
MASK_SCALE = 0.25  # resolution of the silhouette used to measure occlusion
SHIFT = 2  # OpenCV sub-pixel bits for drawing
ONE = 1 << SHIFT


# --- geometry -----------------------------------------------------------------------------------------

def facing_vector(deg: float) -> np.ndarray:
    """MEBOW yaw relative to the camera's optical axis -> unit facing vector in camera coordinates."""
    t = math.radians(deg)
    return np.array([-math.sin(t), 0.0, math.cos(t)])


def apparent_yaw(facing_cam: np.ndarray, position_cam: np.ndarray) -> float:
    """MEBOW label of a person at ``position_cam`` facing ``facing_cam``: the yaw relative to the line of sight.

    The line of sight r (ground-plane part of the ray to the person) plays the optical axis' role: the label
    is atan2(-f . x', f . z') with z' = r and x' = r rotated to the right, so a person straight ahead gets
    the plain facing angle.
    """
    r = np.array([position_cam[0], 0.0, position_cam[2]], dtype=np.float64)
    r /= np.linalg.norm(r)
    x_axis = np.array([r[2], 0.0, -r[0]])  # r rotated 90 degrees to the image right about the vertical
    f = facing_cam
    return math.degrees(math.atan2(-float(f @ x_axis), float(f @ r))) % 360.0


@dataclass
class Camera:
    """Pinhole camera, camera coordinates x right, y down, z forward."""

    focal: float
    cx: float
    cy: float

    def project(self, p: np.ndarray) -> np.ndarray:
        """(..., 3) -> (..., 2) pixels."""
        p = np.asarray(p, dtype=np.float64)
        z = np.maximum(p[..., 2:3], 1e-3)
        return np.concatenate([self.focal * p[..., 0:1] / z + self.cx, self.focal * p[..., 1:2] / z + self.cy],
                              axis=-1)


# --- the figure ---------------------------------------------------------------------------------------

@dataclass
class Appearance:
    """Colours (BGR 0..255) and a few shape choices of one figure."""

    skin: tuple
    hair: tuple
    shirt: tuple
    pants: tuple
    shoes: tuple
    mark: tuple
    long_sleeves: bool
    mark_square: bool
    cap: tuple | None = None  # colour of a cap brim pointing forward (None: no cap)
    backpack: tuple | None = None  # colour of a backpack on the back (None: no backpack)


@dataclass
class Pose:
    """Walking pose parameters: phase (rad), stride and arm swing amplitudes (rad), knee and elbow bend."""

    phase: float = 0.0
    stride: float = 0.4
    knee: float = 0.6
    elbow: float = 0.3
    height: float = 1.0  # body size factor (1 = 1.75 m)


def kit_appearance(rng: np.random.Generator) -> Appearance:
    """The "plain" style's figure: one outfit (blue shirt with a white chest mark, dark trousers, orange
    shoes, red cap, yellow backpack), each colour jittered by up to +-20 per channel."""
    def jit(c):
        return tuple(int(np.clip(v + rng.integers(-20, 21), 0, 255)) for v in c)

    app = random_appearance(rng)
    app.shirt, app.pants, app.shoes, app.mark = jit((150, 90, 40)), jit((60, 50, 40)), jit((0, 140, 255)), \
        (255, 255, 255)
    app.cap = jit((40, 40, 220)) if app.cap is not None else None
    app.backpack = jit((40, 210, 230)) if app.backpack is not None else None
    return app


def random_appearance(rng: np.random.Generator) -> Appearance:
    def color(lo=20, hi=235):
        return tuple(int(v) for v in rng.integers(lo, hi, 3))

    skin_tones = [(170, 200, 235), (120, 160, 210), (80, 120, 170), (60, 85, 120), (150, 185, 225)]
    skin = tuple(int(np.clip(c + rng.integers(-15, 16), 0, 255)) for c in skin_tones[rng.integers(len(skin_tones))])
    hair = tuple(int(v) for v in rng.integers(10, 90, 3))
    shirt = color()
    # a bright chest mark, the palette colour furthest from the shirt: the front must be easy to see
    mark = max(MARK_COLORS, key=lambda m: sum(abs(a - b) for a, b in zip(m, shirt)))
    app = Appearance(skin=skin, hair=hair, shirt=shirt, pants=color(15, 200), shoes=color(10, 110),
                     mark=mark, long_sleeves=bool(rng.random() < 0.5), mark_square=bool(rng.random() < 0.5))
    # the two parts that stick out forward / backward make left- and right-facing views easy to tell apart
    # (the chest mark and the face only show from the front)
    if rng.random() < CAP_PROB:
        app.cap = color()
    if rng.random() < BACKPACK_PROB:
        app.backpack = color()
    return app


def random_pose(rng: np.random.Generator) -> Pose:
    walking = rng.random() < 0.75
    return Pose(phase=float(rng.uniform(0, 2 * math.pi)),
                stride=float(rng.uniform(0.15, 0.5)) if walking else float(rng.uniform(0.0, 0.08)),
                knee=float(rng.uniform(0.3, 0.9)) if walking else float(rng.uniform(0.0, 0.15)),
                elbow=float(rng.uniform(0.1, 0.8)), height=float(rng.uniform(0.88, 1.1)))


@dataclass
class Skeleton:
    """Named 3D points of one posed figure in the body frame (a forward, b left, h up), metres."""

    joints: np.ndarray  # (23, 3) COCO-WholeBody order
    head_center: np.ndarray
    head_radius: float
    neck_base: np.ndarray
    hands: np.ndarray  # (2, 3) left, right
    torso: np.ndarray  # (8, 3) box corners: front/back x shoulder/hip x left/right
    pelvis: np.ndarray  # (8, 3)
    mark_center: np.ndarray
    mark_radius: float
    brim: np.ndarray  # (8, 3) box corners of a cap brim in front of the forehead
    backpack: np.ndarray  # (8, 3) box corners of a backpack behind the torso


def _sphere_dir(az: float, el: float) -> np.ndarray:
    """Unit vector in the body frame: azimuth from forward toward left, elevation up."""
    return np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


def _box(front: float, back: float, w_top: float, h_top: float, w_bot: float, h_bot: float) -> np.ndarray:
    """Corners (a, b, h) in the order [f/b][top/bottom][left/right]."""
    pts = []
    for a in (front, back):
        for w, h in ((w_top, h_top), (w_bot, h_bot)):
            for side in (1.0, -1.0):
                pts.append((a, side * w, h))
    return np.array(pts, dtype=np.float64)


def pose_skeleton(pose: Pose) -> Skeleton:
    """Forward kinematics of the walking figure; the lowest foot point is put on the ground (h = 0)."""
    s = 1.75 / 1.75 * pose.height
    thigh, shin, hip_half, sh_half = 0.44 * s, 0.43 * s, 0.09 * s, 0.18 * s
    torso_len, neck, head_r, upper_arm, forearm = 0.52 * s, 0.09 * s, 0.11 * s, 0.29 * s, 0.26 * s
    j = np.zeros((23, 3))
    feet = {}
    for side, (hip_i, knee_i, ankle_i, toe_i, small_i, heel_i) in ((1.0, (11, 13, 15, 17, 18, 19)),
                                                                  (-1.0, (12, 14, 16, 20, 21, 22))):
        alpha = side * pose.stride * math.sin(pose.phase)
        kappa = pose.knee * max(0.0, side * math.cos(pose.phase)) + 0.05
        hip = np.array([0.0, side * hip_half, 0.0])
        knee = hip + thigh * np.array([math.sin(alpha), 0.0, -math.cos(alpha)])
        ankle = knee + shin * np.array([math.sin(alpha - kappa), 0.0, -math.cos(alpha - kappa)])
        j[hip_i], j[knee_i], j[ankle_i] = hip, knee, ankle
        j[toe_i] = ankle + s * np.array([0.19, -side * 0.012, -0.07])
        j[small_i] = ankle + s * np.array([0.16, side * 0.035, -0.07])
        j[heel_i] = ankle + s * np.array([-0.05, 0.0, -0.07])
        feet[side] = (toe_i, small_i, heel_i)
    ground = min(j[i, 2] for trio in feet.values() for i in trio)
    hip_h = -ground + 0.0
    j[11:23, 2] += hip_h
    top = hip_h + torso_len
    for side, (sh_i, el_i, wr_i) in ((1.0, (5, 7, 9)), (-1.0, (6, 8, 10))):
        beta = -side * 0.8 * pose.stride * math.sin(pose.phase)
        shoulder = np.array([0.0, side * sh_half, top])
        d1 = np.array([math.sin(beta), side * 0.06, -math.cos(beta)])
        elbow = shoulder + upper_arm * d1 / np.linalg.norm(d1)
        d2 = np.array([math.sin(beta + pose.elbow), side * 0.04, -math.cos(beta + pose.elbow)])
        wrist = elbow + forearm * d2 / np.linalg.norm(d2)
        j[sh_i], j[el_i], j[wr_i] = shoulder, elbow, wrist
    neck_base = np.array([0.0, 0.0, top])
    head_c = np.array([0.015 * s, 0.0, top + neck + head_r])
    j[0] = head_c + head_r * _sphere_dir(0.0, -0.15)
    j[1] = head_c + head_r * _sphere_dir(math.radians(28), math.radians(12))
    j[2] = head_c + head_r * _sphere_dir(-math.radians(28), math.radians(12))
    j[3] = head_c + head_r * _sphere_dir(math.radians(95), 0.0)
    j[4] = head_c + head_r * _sphere_dir(-math.radians(95), 0.0)
    hands = np.stack([j[9] + 0.05 * s * (j[9] - j[7]) / np.linalg.norm(j[9] - j[7]),
                      j[10] + 0.05 * s * (j[10] - j[8]) / np.linalg.norm(j[10] - j[8])])
    d = 0.1 * s
    torso = _box(d, -d, sh_half + 0.03 * s, top + 0.03 * s, hip_half + 0.06 * s, hip_h + 0.1 * s)
    pelvis = _box(0.9 * d, -0.9 * d, hip_half + 0.065 * s, hip_h + 0.12 * s, hip_half + 0.07 * s, hip_h - 0.08 * s)
    brim_h = head_c[2] + 0.45 * head_r
    brim = _box(head_c[0] + 1.75 * head_r, head_c[0] + 0.2 * head_r, 0.8 * head_r, brim_h + 0.012 * s,
                0.8 * head_r, brim_h - 0.012 * s)
    backpack = _box(-d - 0.004 * s, -d - 0.13 * s, sh_half - 0.02 * s, top - 0.04 * s, hip_half + 0.04 * s,
                    top - 0.4 * s)
    return Skeleton(joints=j, head_center=head_c, head_radius=head_r, neck_base=neck_base, hands=hands,
                    torso=torso, pelvis=pelvis, mark_center=np.array([d + 0.002, 0.0, top - 0.2 * s]),
                    mark_radius=0.14 * s, brim=brim, backpack=backpack)


@dataclass
class Placement:
    """Where the figure stands: ground point in camera coordinates and its facing vector."""

    position: np.ndarray  # (3,) camera coords of the point between the feet on the ground
    facing: np.ndarray  # (3,) unit facing vector in camera coords (horizontal)

    def to_camera(self, pts_body: np.ndarray) -> np.ndarray:
        f = self.facing
        up = np.array([0.0, -1.0, 0.0])
        # left = up x forward (right-handed, as REP-103's x forward, y left, z up); up = (0, -1, 0)
        left = np.array([-f[2], 0.0, f[0]])
        pts = np.asarray(pts_body, dtype=np.float64)
        return self.position + pts[..., 0:1] * f + pts[..., 1:2] * left + pts[..., 2:3] * up


# --- rendering ----------------------------------------------------------------------------------------

@dataclass
class Light:
    direction: np.ndarray  # unit vector toward the light, camera coords
    ambient: float
    diffuse: float

    def shade(self, color, normal: np.ndarray) -> tuple:
        k = self.ambient + self.diffuse * max(0.0, float(normal @ self.direction))
        return tuple(float(min(255.0, c * k)) for c in color)


def random_light(rng: np.random.Generator) -> Light:
    d = np.array([rng.uniform(-1, 1), rng.uniform(-1.0, 0.2), -rng.uniform(0.3, 1.0)])
    return Light(direction=d / np.linalg.norm(d), ambient=float(rng.uniform(0.35, 0.65)),
                 diffuse=float(rng.uniform(0.35, 0.75)))


@dataclass
class Part:
    """One thing to draw, far to near. kind: capsule (p0, p1, radius), sphere (p0, radius), box (corners),
    or poly (3D outline points, drawn only if ``normal`` faces the camera)."""

    kind: str
    depth: float
    color: tuple
    p0: np.ndarray | None = None
    p1: np.ndarray | None = None
    radius: float = 0.0
    corners: np.ndarray | None = None
    decals: list = field(default_factory=list)  # parts drawn right after this one (same depth)


def _facing_camera(point: np.ndarray, normal: np.ndarray) -> bool:
    return float(normal @ (-point)) > 0.0


def _pix(pts2d: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(pts2d) * ONE).astype(np.int32)


BOX_FACES = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))


def _draw_part(img: np.ndarray, mask: np.ndarray | None, part: Part, cam: Camera, light: Light,
               mask_scale: float) -> None:
    targets = [(img, 1.0, None)]
    if mask is not None:
        targets.append((mask, mask_scale, 255))
    if part.kind == "capsule":
        mid = 0.5 * (part.p0 + part.p1)
        axis = part.p1 - part.p0
        axis = axis / max(np.linalg.norm(axis), 1e-9)
        view = -mid / np.linalg.norm(mid)
        n = view - (view @ axis) * axis
        n = n / max(np.linalg.norm(n), 1e-9)
        color = light.shade(part.color, n)
        a, b = cam.project(part.p0), cam.project(part.p1)
        r = cam.focal * part.radius / mid[2]
        for target, k, fixed in targets:
            th = max(1, int(round(2 * r * k)))
            cv2.line(target, tuple(_pix(a * k)), tuple(_pix(b * k)), fixed if fixed is not None else color, th,
                     cv2.LINE_AA if fixed is None else cv2.LINE_8, SHIFT)
    elif part.kind == "sphere":
        view = -part.p0 / np.linalg.norm(part.p0)
        n = 0.6 * view + 0.4 * np.array([0.0, -1.0, 0.0])
        color = light.shade(part.color, n / np.linalg.norm(n))
        c = cam.project(part.p0)
        r = cam.focal * part.radius / part.p0[2]
        for target, k, fixed in targets:
            cv2.circle(target, tuple(_pix(c * k)), max(1, int(round(r * k * ONE))),
                       fixed if fixed is not None else color, -1,
                       cv2.LINE_AA if fixed is None else cv2.LINE_8, SHIFT)
    elif part.kind == "box":
        center = part.corners.mean(axis=0)
        for face in BOX_FACES:
            q = part.corners[list(face)]
            u, v = q[1] - q[0], q[3] - q[0]
            n = np.array([u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]])
            fc = q.mean(axis=0)
            if n @ (fc - center) < 0:
                n = -n
            n = n / np.linalg.norm(n)
            if not _facing_camera(fc, n):
                continue
            color = light.shade(part.color, n)
            poly = cam.project(q)
            for target, k, fixed in targets:
                cv2.fillConvexPoly(target, _pix(poly * k), fixed if fixed is not None else color,
                                   cv2.LINE_AA if fixed is None else cv2.LINE_8, SHIFT)
    elif part.kind == "poly":  # decal: drawn on the image only (it lies on a part already in the mask)
        poly = cam.project(part.corners)
        if len(poly) >= 3:
            hull = cv2.convexHull(_pix(poly))
            cv2.fillConvexPoly(img, hull, part.color, cv2.LINE_AA, SHIFT)
    for decal in part.decals:
        _draw_part(img, None, decal, cam, light, mask_scale)


def _sphere_patch(center: np.ndarray, radius: float, placement: Placement, az_range, el_range,
                  n: int = 7) -> np.ndarray | None:
    """Camera-space points of the camera-facing part of a patch on a sphere (body-frame angles)."""
    az, el = np.meshgrid(np.linspace(*az_range, n), np.linspace(*el_range, n))
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=-1).reshape(-1, 3)
    pts = placement.to_camera(center + radius * dirs)
    normals = pts - placement.to_camera(center)
    keep = np.einsum("ij,ij->i", normals, -pts) > 0.0
    return pts[keep] if keep.sum() >= 3 else None


def build_parts(sk: Skeleton, placement: Placement, app: Appearance, light: Light) -> list[Part]:
    """All drawable parts of a posed, placed figure, sorted far to near."""
    J = placement.to_camera(sk.joints)
    parts: list[Part] = []

    def capsule(i0, i1, radius, color, p0=None, p1=None):
        a = J[i0] if p0 is None else p0
        b = J[i1] if p1 is None else p1
        parts.append(Part("capsule", float(0.5 * (a[2] + b[2])), color, p0=a, p1=b, radius=radius))

    s = sk.head_radius / 0.11
    for hip, knee, ankle in ((11, 13, 15), (12, 14, 16)):
        capsule(hip, knee, 0.075 * s, app.pants)
        capsule(knee, ankle, 0.055 * s, app.pants)
    for ankle, toe, small, heel in ((15, 17, 18, 19), (16, 20, 21, 22)):
        toe_mid = 0.5 * (J[toe] + J[small])
        capsule(None, None, 0.045 * s, app.shoes, p0=J[heel] + 0.3 * (J[ankle] - J[heel]), p1=toe_mid)
    arm_low = app.shirt if app.long_sleeves else app.skin
    for k, (sh, el, wr) in enumerate(((5, 7, 9), (6, 8, 10))):
        capsule(sh, el, 0.05 * s, app.shirt)
        capsule(el, wr, 0.04 * s, arm_low)
        hand = placement.to_camera(sk.hands[k])
        parts.append(Part("sphere", float(hand[2]), app.skin, p0=hand, radius=0.045 * s))
    torso = placement.to_camera(sk.torso)
    torso_part = Part("box", float(torso.mean(axis=0)[2]), app.shirt, corners=torso)
    front_normal = placement.facing
    mark_c = placement.to_camera(sk.mark_center)
    if _facing_camera(mark_c, front_normal):
        ang = np.linspace(0, 2 * math.pi, 4 if app.mark_square else 14, endpoint=False) + \
            (math.pi / 4 if app.mark_square else 0.0)
        ring = np.stack([np.zeros_like(ang), np.cos(ang), np.sin(ang)], axis=1) * sk.mark_radius
        torso_part.decals.append(Part("poly", 0.0, app.mark, corners=placement.to_camera(sk.mark_center + ring)))
    parts.append(torso_part)
    if app.backpack is not None:
        pack = placement.to_camera(sk.backpack)
        parts.append(Part("box", float(pack.mean(axis=0)[2]), app.backpack, corners=pack))
    pelvis = placement.to_camera(sk.pelvis)
    parts.append(Part("box", float(pelvis.mean(axis=0)[2]) + 0.01, app.pants, corners=pelvis))
    head_c = placement.to_camera(sk.head_center)
    neck_top = head_c
    neck_part = Part("capsule", 0.0, app.skin, p0=placement.to_camera(sk.neck_base), p1=neck_top,
                     radius=0.045 * s)
    neck_part.depth = max(float(neck_part.p0[2]), float(head_c[2])) + 0.005  # always behind the head
    parts.append(neck_part)
    head = Part("sphere", float(head_c[2]), app.hair, p0=head_c, radius=sk.head_radius)
    face = _sphere_patch(sk.head_center, sk.head_radius * 1.002, placement,
                         (-math.radians(70), math.radians(70)), (-math.radians(65), math.radians(25)))
    if face is not None:
        head.decals.append(Part("poly", 0.0, light.shade(app.skin, -head_c / np.linalg.norm(head_c)),
                                corners=face))
        for az, el, rr, col in ((math.radians(28), math.radians(12), 0.018, (30, 25, 25)),
                                (-math.radians(28), math.radians(12), 0.018, (30, 25, 25)),
                                (0.0, -math.radians(35), 0.022, (60, 60, 170))):
            patch = _sphere_patch(sk.head_center + sk.head_radius * 1.004 * _sphere_dir(az, el), rr * s,
                                  placement, (0, 2 * math.pi), (-math.pi / 2, math.pi / 2), n=6)
            direction = placement.to_camera(sk.head_center + _sphere_dir(az, el)) - head_c
            if patch is not None and _facing_camera(placement.to_camera(sk.head_center + sk.head_radius
                                                                        * _sphere_dir(az, el)), direction):
                head.decals.append(Part("poly", 0.0, col, corners=patch))
    parts.append(head)
    if app.cap is not None:
        brim = placement.to_camera(sk.brim)
        parts.append(Part("box", float(brim.mean(axis=0)[2]), app.cap, corners=brim))
    parts.sort(key=lambda p: -p.depth)
    return parts


def face_joint_visible(sk: Skeleton, placement: Placement, index: int) -> bool:
    """Face keypoints (0-4) on the far side of the head are not labeled (COCO practice)."""
    p = placement.to_camera(sk.joints[index])
    normal = p - placement.to_camera(sk.head_center)
    return _facing_camera(p, normal)


# --- backgrounds, occluders, image effects ------------------------------------------------------------

def plain_background(rng: np.random.Generator, hw: tuple[int, int]) -> np.ndarray:
    """The "plain" style: a smooth gradient between four mid-range colours, no clutter."""
    h, w = hw
    small = rng.integers(60, 200, (2, 2, 3)).astype(np.uint8)
    return cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)


def random_background(rng: np.random.Generator, hw: tuple[int, int]) -> np.ndarray:
    h, w = hw
    kind = rng.integers(3)
    if kind == 0:  # wall and floor with some furniture
        img = np.empty((h, w, 3), np.uint8)
        horizon = int(rng.uniform(0.35, 0.8) * h)
        img[:horizon] = rng.integers(40, 230, 3)
        img[horizon:] = rng.integers(30, 200, 3)
        for _ in range(rng.integers(0, 5)):
            x0, y0 = int(rng.uniform(0, w)), int(rng.uniform(0, horizon))
            cv2.rectangle(img, (x0, y0), (x0 + int(rng.uniform(10, w / 3)), y0 + int(rng.uniform(10, h / 2))),
                          tuple(int(v) for v in rng.integers(0, 255, 3)), -1)
    elif kind == 1:  # gradient with random shapes
        small = rng.integers(0, 255, (2, 2, 3)).astype(np.uint8)
        img = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
        for _ in range(rng.integers(3, 15)):
            col = tuple(int(v) for v in rng.integers(0, 255, 3))
            x, y = int(rng.uniform(0, w)), int(rng.uniform(0, h))
            if rng.random() < 0.5:
                cv2.circle(img, (x, y), int(rng.uniform(3, h / 4)), col, -1)
            else:
                cv2.line(img, (x, y), (int(rng.uniform(0, w)), int(rng.uniform(0, h))), col,
                         int(rng.integers(1, 8)))
    else:  # coloured blurred noise texture
        small = rng.integers(0, 255, (int(rng.integers(3, 12)), int(rng.integers(3, 12)), 3)).astype(np.uint8)
        img = cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC)
    return img


def _figure_extent(parts: list[Part], cam: Camera) -> tuple[float, float, float, float]:
    """Approximate 2D box (x1, y1, x2, y2) of the figure's silhouette."""
    pts, pads = [], []
    for p in parts:
        if p.kind == "capsule":
            for q in (p.p0, p.p1):
                pts.append(cam.project(q))
                pads.append(cam.focal * p.radius / q[2])
        elif p.kind == "sphere":
            pts.append(cam.project(p.p0))
            pads.append(cam.focal * p.radius / p.p0[2])
        elif p.kind == "box":
            for q in p.corners:
                pts.append(cam.project(q))
                pads.append(0.0)
    pts, pads = np.array(pts), np.array(pads)
    return (float((pts[:, 0] - pads).min()), float((pts[:, 1] - pads).min()),
            float((pts[:, 0] + pads).max()), float((pts[:, 1] + pads).max()))


def _random_occluders(rng: np.random.Generator, ext, hw, count: int) -> list[tuple[int, int, int, int]]:
    """Rectangles (x1, y1, x2, y2) over the figure: a low wall, a side pillar or a box over the middle."""
    x1, y1, x2, y2 = ext
    fw, fh = x2 - x1, y2 - y1
    rects = []
    for _ in range(count):
        kind = rng.integers(3)
        if kind == 0:  # low wall / table hiding the legs (or more)
            top = y1 + fh * rng.uniform(0.3, 0.75)
            r = (x1 - fw * rng.uniform(0.2, 1.5), top, x2 + fw * rng.uniform(0.2, 1.5), y2 + fh)
        elif kind == 1:  # pillar covering one side
            cx = x1 + fw * rng.uniform(-0.1, 1.1)
            half = fw * rng.uniform(0.2, 0.6)
            r = (cx - half, y1 - fh, cx + half, y2 + fh)
        else:  # box in the middle
            cx, cy = x1 + fw * rng.uniform(0.2, 0.8), y1 + fh * rng.uniform(0.2, 0.8)
            r = (cx - fw * rng.uniform(0.3, 0.8), cy - fh * rng.uniform(0.1, 0.35),
                 cx + fw * rng.uniform(0.3, 0.8), cy + fh * rng.uniform(0.1, 0.35))
        rects.append(tuple(int(round(v)) for v in r))
    return rects


def _draw_occluder(img: np.ndarray, rng: np.random.Generator, rect) -> None:
    x1, y1, x2, y2 = rect
    col = tuple(int(v) for v in rng.integers(0, 255, 3))
    cv2.rectangle(img, (x1, y1), (x2, y2), col, -1)
    if rng.random() < 0.5:  # a few stripes so it is not a flat colour
        col2 = tuple(int(v) for v in rng.integers(0, 255, 3))
        for k in range(int(rng.integers(1, 5))):
            yy = int(y1 + (y2 - y1) * rng.random())
            cv2.line(img, (x1, yy), (x2, yy), col2, int(rng.integers(1, 4)))


def _photometric(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    gain = rng.uniform(0.6, 1.3, 3) * rng.uniform(0.8, 1.1)
    out = img.astype(np.float32) * gain.astype(np.float32) + np.float32(rng.uniform(-25, 25))
    if rng.random() < 0.7:
        noise = rng.standard_normal(out.shape[:2] + (1,), dtype=np.float32)
        out += noise * np.float32(rng.uniform(1, 8))
    out = np.clip(out, 0, 255).astype(np.uint8)
    if rng.random() < 0.3:
        out = cv2.GaussianBlur(out, (3, 3) if rng.random() < 0.7 else (5, 5), 0)
    return out


# --- one still sample ---------------------------------------------------------------------------------

@dataclass
class Rendered:
    """One rendered image and its annotation."""

    image: np.ndarray  # (H, W, 3) BGR
    joints: np.ndarray  # (23, 3) x, y, v (v in {0, 1, 2})
    bbox_xywh: np.ndarray  # (4,)
    deg: float
    occlusion: float
    view: str


def _annotate(sk: Skeleton, placement: Placement, cam: Camera, hw, occluders) -> np.ndarray:
    h, w = hw
    pts = cam.project(placement.to_camera(sk.joints))
    joints = np.zeros((23, 3))
    for i, (x, y) in enumerate(pts):
        if not (0.0 <= x < w and 0.0 <= y < h):
            continue
        if i <= 4 and not face_joint_visible(sk, placement, i):
            continue
        hidden = any(r[0] <= x <= r[2] and r[1] <= y <= r[3] for r in occluders)
        joints[i] = (x, y, 1 if hidden else 2)
    return joints


def _silhouette(parts: list[Part], cam: Camera, ext, hw, occluders) -> tuple[float, np.ndarray | None]:
    """(hidden fraction of the silhouette, tight box of the visible pixels in image coords or None)."""
    h, w = hw
    x1, y1, x2, y2 = ext
    ox, oy = min(0.0, x1) - 4, min(0.0, y1) - 4  # canvas covering the frame and the whole figure
    cw = int(math.ceil((max(w, x2) + 4 - ox) * MASK_SCALE)) + 1
    ch = int(math.ceil((max(h, y2) + 4 - oy) * MASK_SCALE)) + 1
    mask = np.zeros((ch, cw), np.uint8)
    shifted = Camera(cam.focal, cam.cx - ox, cam.cy - oy)
    dummy = np.zeros((1, 1, 3), np.uint8)
    light = Light(np.array([0.0, 0.0, -1.0]), 1.0, 0.0)
    for p in parts:
        if p.kind != "poly":
            _draw_part(dummy, mask, Part(p.kind, p.depth, p.color, p.p0, p.p1, p.radius, p.corners), shifted,
                       light, MASK_SCALE)
    total = int(np.count_nonzero(mask))
    if total == 0:
        return 1.0, None
    visible = np.zeros_like(mask)
    fx0, fy0 = int(round(-ox * MASK_SCALE)), int(round(-oy * MASK_SCALE))
    fx1, fy1 = int(round((w - ox) * MASK_SCALE)), int(round((h - oy) * MASK_SCALE))
    visible[fy0:fy1, fx0:fx1] = mask[fy0:fy1, fx0:fx1]
    for r in occluders:
        rx0, ry0 = int(round((r[0] - ox) * MASK_SCALE)), int(round((r[1] - oy) * MASK_SCALE))
        rx1, ry1 = int(round((r[2] - ox) * MASK_SCALE)) + 1, int(round((r[3] - oy) * MASK_SCALE)) + 1
        visible[max(ry0, 0):max(ry1, 0), max(rx0, 0):max(rx1, 0)] = 0
    n_vis = int(np.count_nonzero(visible))
    if n_vis == 0:
        return 1.0, None
    ys, xs = np.nonzero(visible)
    bx0 = max(0.0, xs.min() / MASK_SCALE + ox)
    by0 = max(0.0, ys.min() / MASK_SCALE + oy)
    bx1 = min(float(w), (xs.max() + 1) / MASK_SCALE + ox)
    by1 = min(float(h), (ys.max() + 1) / MASK_SCALE + oy)
    return 1.0 - n_vis / total, np.array([bx0, by0, bx1 - bx0, by1 - by0])


def _refine_box(image_mask: np.ndarray, occ_free: np.ndarray) -> np.ndarray | None:
    ys, xs = np.nonzero(image_mask & occ_free)
    if len(xs) == 0:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()], dtype=np.float64)


def _place(view: str, rng: np.random.Generator, ext, hw, cut: float) -> tuple[float, float]:
    """Image translation (dx, dy) that frames the figure (extent at principal point 0) for a view.
    ``cut``: for legs / upper, the fraction of the figure's height kept in view."""
    h, w = hw
    x1, y1, x2, y2 = ext
    fw, fh = x2 - x1, y2 - y1

    def free_x():
        lo, hi = 2 - x1, w - 2 - x2
        return rng.uniform(lo, hi) if hi > lo else 0.5 * (lo + hi)

    if view in ("full", "occluder"):
        lo, hi = 2 - y1, h - 2 - y2
        return free_x(), (rng.uniform(lo, hi) if hi > lo else 0.5 * (lo + hi))
    if view == "legs":  # the top edge cuts at fraction ``cut`` of the height above the feet
        return free_x(), -(y2 - cut * fh)
    if view == "upper":  # the bottom edge cuts at fraction ``cut`` of the height below the head top
        return free_x(), h - (y1 + cut * fh)
    if view == "edge":
        side = rng.integers(4)
        lo, hi = 2 - y1, h - 2 - y2
        dy = rng.uniform(lo, hi) if hi > lo else 0.5 * (lo + hi)
        if side == 0:  # left edge cuts a fraction f of the width
            return -(x1 + rng.uniform(0.25, 0.65) * fw), dy
        if side == 1:
            return w - (x2 - rng.uniform(0.25, 0.65) * fw), dy
        if side == 2:  # top edge cuts the head and more
            return free_x(), -(y1 + rng.uniform(0.15, 0.4) * fh)
        return free_x(), h - (y2 - rng.uniform(0.15, 0.4) * fh)
    raise ValueError(view)


def render_sample(rng: np.random.Generator, hw: tuple[int, int] = IMAGE_HW, view: str | None = None,
                  deg: float | None = None, style: str = "varied") -> Rendered:
    """One random image of one figure at a random (or given) yaw and view, in a STYLES style."""
    if style not in STYLES:
        raise HoeError(f"unknown synthetic style {style!r}; use one of {', '.join(STYLES)}")
    appearance = kit_appearance if style == "plain" else random_appearance
    background = plain_background if style == "plain" else random_background
    h, w = hw
    for _ in range(20):
        v = view or VIEWS[int(rng.choice(len(VIEWS), p=VIEW_PROBS))]
        d = float(rng.uniform(0.0, 360.0)) if deg is None else float(deg) % 360.0
        pose, app, light = random_pose(rng), appearance(rng), random_light(rng)
        sk = pose_skeleton(pose)
        body_h = float(sk.head_center[2] + sk.head_radius)
        distance = float(rng.uniform(2.5, 7.0))
        cam_height = float(rng.uniform(0.3, 1.9))
        cut = 1.0
        if v == "legs":  # from the feet up to 30-60 % of the height (hips and below, or a bit more)
            cut = float(rng.uniform(0.3, 0.6))
            px_h = h * rng.uniform(0.75, 0.97) / cut
        elif v == "upper":  # from the head down to 40-65 % of the height
            cut = float(rng.uniform(0.4, 0.65))
            px_h = h * rng.uniform(0.7, 0.97) / cut
        else:
            px_h = h * rng.uniform(0.4, 0.92)
        placement = Placement(position=np.array([0.0, cam_height, distance]), facing=facing_vector(d))
        cam0 = Camera(focal=px_h * distance / body_h, cx=0.0, cy=0.0)
        parts = build_parts(sk, placement, app, light)
        ext = _figure_extent(parts, cam0)
        dx, dy = _place(v, rng, ext, hw, cut)
        cam = Camera(cam0.focal, dx, dy)
        ext = (ext[0] + dx, ext[1] + dy, ext[2] + dx, ext[3] + dy)
        occluders = []
        if v == "occluder":
            occluders = _random_occluders(rng, ext, hw, 1 if rng.random() < 0.7 else 2)
        occlusion, box = _silhouette(parts, cam, ext, hw, occluders)
        if box is None or occlusion > 0.9 or box[3] < 16 or box[2] < 6:
            continue
        img = background(rng, hw)
        fig_mask = np.zeros((h, w), np.uint8)
        for p in parts:
            _draw_part(img, fig_mask, p, cam, light, 1.0)
        occ_free = np.ones((h, w), bool)
        for r in occluders:
            _draw_occluder(img, rng, r)
            occ_free[max(r[1], 0):max(r[3] + 1, 0), max(r[0], 0):max(r[2] + 1, 0)] = False
        box = _refine_box(fig_mask > 0, occ_free)
        if box is None or box[3] < 16 or box[2] < 6:
            continue
        joints = _annotate(sk, placement, cam, hw, occluders)
        return Rendered(image=_photometric(img, rng), joints=joints, bbox_xywh=box, deg=d,
                        occlusion=float(round(occlusion, 4)), view=v)
    raise RuntimeError("could not place a visible figure in 20 tries")  # a bug, not a user error


def generate_dataset(out_dir, count: int, seed: int = 0, hw: tuple[int, int] = IMAGE_HW,
                     jpeg_quality: int = 92, progress: bool = False, style: str = "varied") -> Path:
    """Write ``count`` images and their annotations in the layout export.annotations.find_dataset reads:
    out_dir/images/NNNNNN.jpg, out_dir/wholebody.json, out_dir/orientation.json."""
    if count <= 0:
        raise HoeError(f"--count must be positive, got {count}")
    out = Path(out_dir)
    (out / "images").mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    images, anns, orientation = [], [], {}
    t0 = time.time()
    for i in range(count):
        r = render_sample(rng, hw, style=style)
        image_id, ann_id = i + 1, 100000 + i + 1
        name = f"{image_id:06d}.jpg"
        cv2.imwrite(str(out / "images" / name), r.image, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        images.append({"id": image_id, "file_name": name, "height": hw[0], "width": hw[1]})
        anns.append(to_wholebody_annotation(ann_id, image_id, r.bbox_xywh, r.joints))
        orientation[f"{image_id}_{ann_id}"] = {"orientation": round(r.deg, 3), "occlusion": r.occlusion,
                                               "view": r.view}
        if progress and (i + 1) % 200 == 0:
            print(f"\r{i + 1}/{count} images ({time.time() - t0:.1f}s)", end="", file=sys.stderr, flush=True)
    if progress:
        print(file=sys.stderr)
    with open(out / "wholebody.json", "w") as f:
        json.dump({"info": {"description": f"parthoe-edge synthetic set, seed {seed}, style {style}"},
                   "images": images,
                   "annotations": anns, "categories": [{"id": 1, "name": "person"}]}, f)
    with open(out / "orientation.json", "w") as f:
        json.dump(orientation, f)
    return out


# --- the demo video -----------------------------------------------------------------------------------

@dataclass
class VideoFrameGT:
    frame: int
    time_s: float
    box: tuple[float, float, float, float] | None  # x1, y1, x2, y2 of the visible figure, None if hidden
    deg: float  # MEBOW label relative to the line of sight
    occlusion: float
    phase: str  # "walk", "turn", "approach", "spin", "leave"


def _video_script(fps: float):
    """(time, position X, Z, world yaw, walking phase, label) per frame for the demo clip (about 12 s)."""
    segments = [  # (duration s, start (X, Z), end (X, Z), yaw start, yaw end, walking, name)
        (3.0, (-2.2, 5.5), (1.0, 5.5), 270.0, 270.0, True, "walk"),
        (1.0, (1.0, 5.5), (1.0, 5.5), 270.0, 180.0, False, "turn"),
        (2.5, (1.0, 5.5), (0.3, 1.6), 180.0, 180.0, True, "approach"),
        (3.0, (0.3, 1.6), (0.3, 1.6), 180.0, 720.0, False, "spin"),
        (2.5, (0.3, 1.6), (-0.8, 6.0), 0.0, 0.0, True, "leave"),
    ]
    rows = []
    t = 0.0
    phase = 0.0
    for dur, p0, p1, y0, y1, walking, name in segments:
        n = int(round(dur * fps))
        for k in range(n):
            u = k / n
            x = p0[0] + u * (p1[0] - p0[0])
            z = p0[1] + u * (p1[1] - p0[1])
            yaw = y0 + u * (y1 - y0)
            speed = math.hypot(p1[0] - p0[0], p1[1] - p0[1]) / dur
            phase += (2 * math.pi * speed / 1.4 / fps) if walking else 0.0
            rows.append((t, x, z, yaw % 360.0, phase, walking, name))
            t += 1.0 / fps
    return rows


def render_video(out_dir, seed: int = 0, fps: float = 15.0, hw: tuple[int, int] = (360, 480)) -> Path:
    """Write the demo clip: out_dir/synthetic_demo.mp4, gt.json (per-frame GT) and boxes.jsonl
    (runtime/boxes.py ExternalBoxes format, so the demo needs no detector). Returns the video path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    h, w = hw
    light = random_light(rng)
    # the "plain" style's outfit (kit_appearance), which the demo's synthetic model is trained on
    app = Appearance(skin=(150, 180, 225), hair=(30, 35, 45), shirt=(150, 90, 40), pants=(60, 50, 40),
                     shoes=(0, 140, 255), mark=(255, 255, 255), long_sleeves=False, mark_square=False,
                     cap=(40, 40, 220), backpack=(40, 210, 230))
    bg = random_background(np.random.default_rng(seed + 1), hw)
    bg[: int(0.55 * h)] = (200, 205, 210)
    bg[int(0.55 * h):] = (120, 130, 140)
    cam = Camera(focal=380.0, cx=w / 2, cy=h * 0.5)
    cam_height = 0.6  # a low robot camera: close up, only the legs and hips are in view
    pillar_x, pillar_z, pillar_half = -0.45, 3.6, 0.22  # a pillar the figure passes behind
    video_path = out / "synthetic_demo.mp4"
    writer = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise HoeError(f"cannot write {video_path}: OpenCV has no mp4v encoder here")
    gts: list[VideoFrameGT] = []
    with open(out / "boxes.jsonl", "w") as boxes_f:
        for i, (t, x, z, yaw, phase, walking, name) in enumerate(_video_script(fps)):
            pose = Pose(phase=phase, stride=0.4 if walking else 0.0, knee=0.6 if walking else 0.05, elbow=0.3)
            sk = pose_skeleton(pose)
            placement = Placement(position=np.array([x, cam_height, z]), facing=facing_vector(yaw))
            parts = build_parts(sk, placement, app, light)
            ext = _figure_extent(parts, cam)
            pz = pillar_z
            pillar_pts = np.array([[pillar_x - pillar_half, -5.0, pz], [pillar_x + pillar_half, cam_height, pz]])
            pp = cam.project(pillar_pts)
            pillar = (int(pp[0, 0]), int(pp[0, 1]), int(pp[1, 0]), int(pp[1, 1]))
            occluders = [pillar] if z > pz else []
            occlusion, _ = _silhouette(parts, cam, ext, hw, occluders)
            img = bg.copy()
            if not occluders:
                cv2.rectangle(img, pillar[:2], pillar[2:], (90, 110, 150), -1)
            fig_mask = np.zeros((h, w), np.uint8)
            for p in parts:
                _draw_part(img, fig_mask, p, cam, light, 1.0)
            occ_free = np.ones((h, w), bool)
            if occluders:
                cv2.rectangle(img, pillar[:2], pillar[2:], (90, 110, 150), -1)
                occ_free[max(pillar[1], 0):pillar[3] + 1, max(pillar[0], 0):pillar[2] + 1] = False
            box = _refine_box(fig_mask > 0, occ_free)
            xyxy = None if box is None else (float(box[0]), float(box[1]), float(box[0] + box[2]),
                                             float(box[1] + box[3]))
            label = apparent_yaw(placement.facing, placement.position)
            gts.append(VideoFrameGT(frame=i, time_s=round(t, 4), box=xyxy, deg=round(label, 2),
                                    occlusion=round(occlusion, 4), phase=name))
            boxes_f.write(json.dumps({"frame": i, "boxes": [] if xyxy is None else
                                      [[round(v, 1) for v in xyxy] + [1.0]]}) + "\n")
            writer.write(img)
    writer.release()
    with open(out / "gt.json", "w") as f:
        json.dump({"video": video_path.name, "fps": fps, "convention": "MEBOW degrees relative to the line of "
                   "sight: 0 back to camera, 90 facing image-left, 180 facing camera",
                   "frames": [g.__dict__ for g in gts]}, f)
    return video_path


def save_montage(dataset_dir, out_png, count: int = 24, cols: int = 6) -> Path:
    """A PNG grid of the first images with their box, joints and labels drawn, to eyeball the data."""
    from export.annotations import load_dataset

    samples = load_dataset(dataset_dir)[:count]
    tiles = []
    for s in samples:
        img = cv2.imread(str(s.image_path))
        x, y, bw, bh = (int(round(v)) for v in s.bbox_xywh)
        cv2.rectangle(img, (x, y), (x + bw, y + bh), (0, 255, 0), 1)
        for jx, jy, jv in s.joints:
            if jv > 0:
                cv2.circle(img, (int(jx), int(jy)), 2, (0, 0, 255), -1)
        cv2.putText(img, f"{s.deg:.0f} {s.view} {s.occlusion:.2f}", (3, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.42,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(img)
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[r:r + cols]) for r in range(0, len(tiles), cols)]
    cv2.imwrite(str(out_png), np.vstack(rows))
    return Path(out_png)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m export.synthetic", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--count", type=int, default=1000, help="number of images (one figure each)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--style", default="varied", choices=STYLES,
                    help="varied: random outfits, cluttered backgrounds; plain: one outfit, smooth backgrounds")
    ap.add_argument("--video", action="store_true", help="write the demo clip (+ gt.json, boxes.jsonl) instead")
    ap.add_argument("--montage", metavar="PNG", help="also write a PNG grid of the first 24 images")
    args = ap.parse_args(argv)
    try:
        t0 = time.time()
        if args.video:
            path = render_video(args.out, args.seed)
            print(f"wrote {path} with gt.json and boxes.jsonl in {time.time() - t0:.1f}s")
            return 0
        generate_dataset(args.out, args.count, args.seed, progress=True, style=args.style)
        if args.montage:
            save_montage(args.out, args.montage)
        print(f"wrote {args.count} images to {args.out} in {time.time() - t0:.1f}s")
        return 0
    except HoeError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
