"""Camera motion read from the boxes alone: the image shift that every track's prediction missed this frame.

A moving camera (a robot, a car, a hand) moves everybody in the image at once. The tracker's constant-velocity
prediction carries a steady pan; what it misses is a change of the camera's motion (a turn starting, a stop, a
jolt), and it misses it for every track alike, the lost ones too, which no measurement corrects. The tracker
sees no frames, so the shift is read from the boxes: the predictions ``p_i`` of the reference tracks (confirmed,
matched on the frame before) and this frame's high-score detections ``d_j``. With ``c`` a box's centre, ``h``
its height and ``r`` = ``HEIGHT_RATIO``:

    pairs        (i, j) with  h_j / h_i in [1/r, r]                      (the same person could be both)
    candidates   t_ij = c(d_j) - c(p_i)  for the pairs with |t_ij| <= MAX_SHIFT * h_i, and t = 0
    support(t)   = #{ i : some pair (i, j) with |c(d_j) - c(p_i) - t| <= tol * h_i }
    t*           = the candidate with the largest support (ties: the smaller |t|)
    shift        = the mean of t_ij over t*'s inliers (each inlier track with its nearest detection under t*)

The shift is taken only when the frame needs one and the tracks share it:

- support(0) < ``share`` * M (M reference tracks): no shift explains the frame, so people walking at their
  own steady speeds, whose residuals are near 0, never move the others (a fixed camera gives no shift);
- support(t*) > support(0), support(t*) >= ``MIN_SUPPORT`` and support(t*) >= ``share`` * M, where ``share`` is
  ``keep_share`` while the camera moved on the frame before and ``start_share`` (higher) otherwise: a real
  camera motion lasts for frames, while a chance agreement of a few people in a crowd comes alone.

Distances are scaled by each track's height, so near and far people count alike. The tracker adds the shift to
every track's state before it associates (runtime/track/tracker.py, step 1; docs/tracking.md, camera motion).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_SHIFT = 1.0  # candidates: a camera jolt of at most one person height a frame
HEIGHT_RATIO = 1.3  # a pair's heights within this factor (a person's box height changes by a few % a frame)
MIN_SUPPORT = 3  # tracks that must agree on a shift (two people may turn together)
MAX_REFERENCE = 64  # at most this many reference tracks, the tallest (the work grows with M^2 K)


@dataclass(frozen=True)
class CameraShift:
    """One frame's estimate: ``shift`` (dx, dy) in pixels, zeros when none was taken; ``support`` the
    reference tracks that agree with what was taken (the zero shift's support when it explains the frame, 0 when
    a shift was found but refused); ``reference`` the tracks it was read from."""

    shift: np.ndarray
    support: int
    reference: int

    @property
    def taken(self) -> bool:
        return bool(np.any(self.shift != 0.0))


def _centres(b: np.ndarray) -> np.ndarray:
    return np.stack([0.5 * (b[:, 0] + b[:, 2]), 0.5 * (b[:, 1] + b[:, 3])], axis=1)


def estimate_shift(pred, dets, moving: bool = False, tol: float = 0.07, keep_share: float = 0.5,
                   start_share: float = 0.75) -> CameraShift:
    """The shared shift of the reference tracks' predicted boxes ``pred`` (M, 4) onto this frame's detections
    ``dets`` (K, 4); ``moving``: a shift was taken on the frame before (module docstring)."""
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 4)
    d = np.asarray(dets, dtype=np.float64).reshape(-1, 4)
    if len(p) > MAX_REFERENCE:
        p = p[np.argsort(-(p[:, 3] - p[:, 1]), kind="stable")[:MAX_REFERENCE]]
    m = len(p)
    none = CameraShift(np.zeros(2), 0, m)
    if m < MIN_SUPPORT or len(d) == 0:
        return none
    hp = np.maximum(p[:, 3] - p[:, 1], 1e-6)
    ratio = (d[:, 3] - d[:, 1])[None, :] / hp[:, None]
    pair = (ratio <= HEIGHT_RATIO) & (ratio >= 1.0 / HEIGHT_RATIO)  # (M, K)
    t = _centres(d)[None, :, :] - _centres(p)[:, None, :]  # (M, K, 2) every pair's displacement
    length = np.hypot(t[..., 0], t[..., 1]) / hp[:, None]  # (M, K) in track heights
    support0 = int((np.where(pair, length, np.inf).min(axis=1) <= tol).sum())
    if support0 >= keep_share * m:  # no shift explains the frame (a fixed camera: nearly every frame)
        return CameraShift(np.zeros(2), support0, m)
    cand = np.concatenate([np.zeros((1, 2)), t[pair & (length <= MAX_SHIFT)]])  # candidate 0 = no shift
    # (C, M, K): residual of every pair under every candidate, in track heights; inf off the pairs
    res = np.hypot(t[None, ..., 0] - cand[:, 0, None, None], t[None, ..., 1] - cand[:, 1, None, None])
    res = np.where(pair[None], res / hp[None, :, None], np.inf)
    nearest = res.min(axis=2)  # (C, M) each track's nearest detection under each candidate
    support = (nearest <= tol).sum(axis=1)
    share = keep_share if moving else start_share
    k = int(np.lexsort((np.hypot(cand[:, 0], cand[:, 1]), -support))[0])
    if k == 0 or support[k] <= support[0] or support[k] < MIN_SUPPORT or support[k] < share * m:
        return CameraShift(np.zeros(2), 0, m)
    inliers = np.flatnonzero(nearest[k] <= tol)
    j = np.argmin(res[k, inliers], axis=1)
    return CameraShift(t[inliers, j].mean(axis=0), int(support[k]), m)
