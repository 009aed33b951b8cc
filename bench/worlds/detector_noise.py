"""What the generated tracking worlds share of their detector model (bench/worlds/ground.py, crowd.py): the false
boxes (static clutter that fires now and then, short-lived person-like transients) and the frame's closing step
(clip to the image, drop slivers, highest score first)."""
from __future__ import annotations

import numpy as np

from bench.worlds.blobs import Scene
from runtime.types import Detections


def person_like_box(rng, cx: float, bottom: float, h: float) -> list[float]:
    """A person-shaped box (width 0.3-0.5 heights) standing at (cx, bottom)."""
    w = h * rng.uniform(0.3, 0.5)
    return [cx - w / 2, bottom - h, cx + w / 2, bottom]


def add_false_boxes(rng, clutter, transients: list, boxes: list, scores: list, owners: list, clutter_p: float,
                    transient_rate: float, transient_score_max: float, img_w: float, img_h: float) -> list:
    """One frame's false detections, appended to ``boxes``, ``scores``, ``owners`` (owner None): each clutter
    box fires with probability ``clutter_p`` (edge noise 0.03 heights, score 0.3-0.7); Poisson(``transient_rate``)
    new transients (70 % live one frame, else 2-3; score 0.3-``transient_score_max``) join the living ones (edge
    noise 2 px). Returns the transients still alive for the next frame."""
    for cb in clutter:
        if rng.random() < clutter_p:
            boxes.append(np.array(cb) + rng.normal(0.0, 0.03 * (cb[3] - cb[1]), 4))
            scores.append(float(rng.uniform(0.3, 0.7)))
            owners.append(None)
    for _ in range(rng.poisson(transient_rate)):
        life = 1 if rng.random() < 0.7 else int(rng.integers(2, 4))
        transients.append([person_like_box(rng, rng.uniform(0, img_w), rng.uniform(150, img_h),
                                           rng.uniform(40, 200)), float(rng.uniform(0.3, transient_score_max)), life])
    for t in transients:
        boxes.append(np.array(t[0]) + rng.normal(0.0, 2.0, 4))
        scores.append(t[1])
        owners.append(None)
        t[2] -= 1
    return [t for t in transients if t[2] > 0]


def close_frame(scene: Scene, boxes: list, scores: list, owners: list, gt_ids: list, gt_boxes: list,
                img_w: float, img_h: float) -> None:
    """Append one frame to ``scene``: boxes clipped to the image, slivers (2 px or less) dropped, highest score
    first (a detector's order), with their owners and the frame's ground truth."""
    arr = np.clip(np.asarray(boxes, np.float64).reshape(-1, 4), 0, [img_w - 1, img_h - 1] * 2)
    ok = (arr[:, 2] - arr[:, 0] > 2) & (arr[:, 3] - arr[:, 1] > 2)
    order = np.argsort(-np.asarray(scores, np.float64)[ok], kind="stable")
    keep = np.flatnonzero(ok)[order]
    scene.detections.append(Detections(arr[keep], np.asarray(scores, np.float32)[keep]))
    scene.owners.append([owners[i] for i in keep])
    scene.gt_ids.append(gt_ids)
    scene.gt_boxes.append(np.array(gt_boxes, np.float64).reshape(-1, 4))
