"""Scene set 1 for the tracker evaluation: walkers in a band seen by background subtraction.

``blob_scene(seed)`` imitates what ``bench.bg_boxes`` does to a street clip like vtest.avi (a fixed camera,
people walking sideways across it): 10 walkers in a horizontal band, each a box of constant size moving at
constant speed with a sideways sway, entering and leaving the scene at random frames. Per frame:

- a person whose box is covered for more than half by a nearer person (lower feet) is hidden (no box);
- any other person is missed with probability 0.08;
- two overlapping boxes (intersection > 5 % of the first) are merged into one blob with probability 0.7
  (the union box; it has no single owner);
- otherwise the box is cut to the upper 45 % (probability 0.04) or the lower 55 % (0.04), and every edge
  gets Gaussian noise of 0.03 box heights;
- one third of the walkers are distant: 40-55 px tall and 12-16 px wide;
- every score is 0.9 (background subtraction gives no useful confidence) and there are no false
  detections other than merged blobs.

Ground truth per frame: every person on screen that is not hidden, with their true (uncut, noise-free)
box. The scene set of ``bench.worlds.ground`` is built on another camera model on purpose.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.geometry import box_area, box_intersection_batch
from runtime.types import Detections


@dataclass
class Scene:
    """A generated sequence: what the detector gives and what is true, frame by frame."""

    detections: list[Detections]  # per frame
    owners: list[list]  # per frame, the person of each detection (None: a merged box or a false one)
    gt_ids: list[list[int]]  # per frame, the persons that count as present
    gt_boxes: list[np.ndarray]  # per frame, (len(gt_ids), 4) their boxes


def _inter(a, b) -> float:
    return float(box_intersection_batch(a, b)[0, 0])


def _area(b) -> float:
    return float(box_area(b)[0])


def blob_scene(seed: int, n: int = 10, frames: int = 150, width: float = 768.0) -> Scene:
    """The seeded scene described in the module docstring."""
    rng = np.random.default_rng(seed)
    people = []
    for k in range(n):
        far = k % 3 == 0
        h = rng.uniform(40, 55) if far else rng.uniform(60, 140)
        w = rng.uniform(12, 16) if far else h * rng.uniform(0.3, 0.42)
        speed = h * rng.uniform(0.04, 0.1) * rng.choice([-1, 1])  # box heights per frame: walking
        t0 = int(rng.integers(0, frames // 2))
        people.append((rng.uniform(0, width), rng.uniform(150, 260) - h / 2, w, h, speed, t0,
                       int(rng.integers(t0 + 40, frames + 40))))
    scene = Scene([], [], [], [])
    for f in range(frames):
        vis = []
        for k, (x0, y, w, h, speed, t0, t1) in enumerate(people):
            x = x0 + speed * (f - t0) + 2.0 * np.sin(f / 3.0 + k)  # walking sway
            if t0 <= f < t1 and -w < x < width:
                vis.append((k, np.array([x, y, x + w, y + h])))
        seen, present = [], []
        for k, b in vis:  # hidden behind a person nearer the camera (lower feet) covering half of it
            hidden = any(b2[3] > b[3] and _inter(b, b2) > 0.5 * _area(b) for k2, b2 in vis if k2 != k)
            if not hidden:
                present.append((k, b))
            if not hidden and rng.random() > 0.08:
                seen.append((k, b))
        boxes, own, used = [], [], set()
        for i, (k, b) in enumerate(seen):
            if i in used:
                continue
            used.add(i)
            partner = next((j for j in range(i + 1, len(seen)) if j not in used
                            and _inter(b, seen[j][1]) > 0.05 * _area(b)), None)
            if partner is not None and rng.random() < 0.7:  # one blob for both
                used.add(partner)
                b2 = seen[partner][1]
                boxes.append([min(b[0], b2[0]), min(b[1], b2[1]), max(b[2], b2[2]), max(b[3], b2[3])])
                own.append(None)
                continue
            h, bb, r = b[3] - b[1], b.copy(), rng.random()
            if r < 0.04:
                bb[3] = bb[1] + 0.45 * h  # upper body only
            elif r < 0.08:
                bb[1] = bb[1] + 0.45 * h  # legs only
            boxes.append(list(bb + rng.normal(0.0, 0.03 * h, 4)))
            own.append(k)
        arr = np.asarray(boxes, np.float32).reshape(-1, 4)
        ok = (arr[:, 2] - arr[:, 0] > 2) & (arr[:, 3] - arr[:, 1] > 2)
        scene.detections.append(Detections(arr[ok], np.full(int(ok.sum()), 0.9, np.float32)))
        scene.owners.append([o for o, keep in zip(own, ok) if keep])
        scene.gt_ids.append([k for k, _ in present])
        scene.gt_boxes.append(np.array([b for _, b in present], np.float64).reshape(-1, 4))
    return scene
