"""Synthetic camera motion on a MOTChallenge sequence: every frame's boxes moved as a moving camera would move them.

A sequence filmed from a still camera (or one that moves little) becomes one filmed from a panning, zooming
camera: frame f's detection boxes and ground-truth boxes (every row, any class or flag) are all mapped by the
same similarity of the image plane, a scale s_f about the image centre c = (W / 2, H / 2) then a shift
(dx_f, dy_f):

    x' = s_f (x - c_x) + c_x + dx_f,    y' = s_f (y - c_y) + c_y + dy_f     (both corners of every box)

so the scene's own motion is untouched and the camera's is added on top, the same for the tracker's input and
for the scorer's truth. Boxes are not clipped to the image: what the warp pushes out of the frame keeps its
coordinates (the trackers and the scorer read numbers, not pixels).

The camera motion (``camera_motion``), per frame f = 0 .. n-1 of a sequence at ``fps`` frames a second and W
pixels wide: velocities are AR(1) processes with correlation time tau = 1 s, a = exp(-1 / (tau fps)),

    v_0 = 0,   v_f = a v_{f-1} + sqrt(1 - a^2) e_f,   e_f ~ N(0, sigma)   (f >= 1; stationary std sigma)

one for the horizontal pan (sigma_x = 4 px a frame for W = 1920 at 30 fps, scaled by k = W / 1920 * 30 /
fps, so the pan is the same share of the image a second at every size and rate), one for the vertical pan
(sigma_y = 0.3 sigma_x) and one for the log zoom (sigma_z = 0.1 / fps a frame, i.e. 0.1 a second); the pose is
their running sum, dx_f = sum_{j<=f} v^x_j, dy_f likewise, s_f = exp(sum_{j<=f} v^z_j), so frame 0 is unwarped.

Seeds: ``sequence_rng(seed, name)`` draws from NumPy's generator seeded with (seed, crc32(name)), so a
sequence's motion depends on the seed and its own name only, not on which other sequences are run with it.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import replace

import numpy as np
from scipy.signal import lfilter

PAN_STD_PX = 4.0  # horizontal pan velocity std, px a frame, for a 1920 px wide image at 30 fps
VERTICAL_SHARE = 0.3  # vertical pan std / horizontal
ZOOM_STD = 0.1  # log-zoom velocity std, per second
TAU_S = 1.0  # correlation time of the three velocities, seconds


def sequence_rng(seed: int, name: str) -> np.random.Generator:
    """The generator of sequence ``name``'s motion for ``seed`` (module docstring: stable across runs)."""
    return np.random.default_rng([int(seed), zlib.crc32(name.encode("utf-8"))])


def ar1(e: np.ndarray, a: float) -> np.ndarray:
    """v_0 = 0, v_f = a v_{f-1} + sqrt(1 - a^2) e_f along axis 0 (module docstring)."""
    e = np.asarray(e, dtype=np.float64).copy()
    e[:1] = 0.0
    return lfilter([math.sqrt(1.0 - a * a)], [1.0, -a], e, axis=0)


def camera_motion(frames: int, fps: float, width: int, rng: np.random.Generator,
                  pan_std: float = PAN_STD_PX, zoom_std: float = ZOOM_STD, tau_s: float = TAU_S) -> np.ndarray:
    """(frames, 3) rows (s_f, dx_f, dy_f) of the module docstring's camera motion."""
    a = math.exp(-1.0 / (tau_s * fps))
    k = width / 1920.0 * 30.0 / fps
    sigma = np.array([pan_std * k, VERTICAL_SHARE * pan_std * k, zoom_std / fps])
    v = ar1(rng.normal(size=(frames, 3)) * sigma, a)
    pose = np.cumsum(v, axis=0)
    return np.column_stack([np.exp(pose[:, 2]), pose[:, 0], pose[:, 1]])


def warp_boxes(boxes, s: float, dx: float, dy: float, cx: float, cy: float) -> np.ndarray:
    """(n, 4) x1, y1, x2, y2 -> the same boxes under the similarity of the module docstring."""
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 4).copy()
    b[:, 0::2] = s * (b[:, 0::2] - cx) + cx + dx
    b[:, 1::2] = s * (b[:, 1::2] - cy) + cy + dy
    return b


def warp_sequence(seq, seed: int, motion: np.ndarray | None = None):
    """A copy of ``seq`` (a ``bench.track_mot.MotSequence``) named ``<name>-w<seed>`` whose detection and
    ground-truth boxes are moved by ``motion`` (rows (s, dx, dy) per frame; default: ``camera_motion`` drawn
    from ``sequence_rng(seed, seq.name)``); scores, ids, flags and classes unchanged."""
    n = len(seq.detections)
    if motion is None:
        motion = camera_motion(n, seq.fps, seq.width, sequence_rng(seed, seq.name))
    motion = np.asarray(motion, dtype=np.float64).reshape(n, 3)
    cx, cy = seq.width / 2.0, seq.height / 2.0
    dets = [replace(d, boxes=warp_boxes(d.boxes, *m, cx, cy)) for d, m in zip(seq.detections, motion)]
    gt = [warp_boxes(b, *m, cx, cy) for b, m in zip(seq.gt_boxes, motion)]
    return replace(seq, name=f"{seq.name}-w{seed}", detections=dets, gt_boxes=gt)


def warp_sequences(sequences, seeds) -> list:
    """Every sequence warped once per seed, in the order sequence by sequence, seed by seed."""
    return [warp_sequence(s, int(seed)) for s in sequences for seed in seeds]
