"""Association costs of the tracker (runtime/track/tracker.py): part-aware box similarity, the recovery gate, and
the gated Hungarian assignment. Formulas and measured choices: docs/tracking.md.

Part-aware similarity of a track's predicted full-body box ``p`` and a detection ``d`` (the product's
subject is the partly seen person, so a box of the upper body, of the legs, or of the part left inside the
frame or beside a pillar must still match its person):

    sim(p, d) = max( IoU(p, d),  w_part * max_k IoU(q_k(p, d), d) )    over the parts k that apply,

where ``q_k`` is the part of ``p`` that ``d`` would be if it showed only that part: ``top`` = p's upper
h_d pixels, ``bottom`` = its lower h_d pixels (both when h_d <= part_max * h_p), ``left`` / ``right`` =
its left / right w_d pixels (when w_d <= part_max * w_p). A part counts only when its own IoU is at least
``part_iou``: q_k has p's width (or height), so a smaller person standing there, narrower in proportion,
does not pass. The winning hypothesis also says how to complete ``d`` to a full-body measurement for the
Kalman filter (``complete``), so a partial box does not shrink the track's prediction.

Score fusion (ByteTrack ``fuse_score``): the first stage uses ``score * sim`` for both the cost and the
gate, so a weak detection needs more overlap than a confident one.

Recovery gate for a track the motion stages left unmatched (``recovery_cost``): the detection's centre
(that of its completion to the track's size when it is a part) must lie within ``max_dist`` mean box
heights of the segment from the track's last matched centre to its coasted prediction: the person
stopped, walked on, or anything in between, but did not go sideways or back. ``motion=False`` shrinks the
segment to the last matched centre (the rule before issue 15). A track whose coasted path is longer than
the gate was walking: a detection behind its last matched box (projection on the path before its start)
is refused, however near.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from runtime.geometry import box_area, box_intersection_batch, box_iou_batch

INFEASIBLE = 1e6  # assignment cost of a pair outside the gate
FULL, TOP, BOTTOM, LEFT, RIGHT = range(5)  # hypotheses of part_similarity


def _wh(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return b[..., 2] - b[..., 0], b[..., 3] - b[..., 1]


def part_similarity(pred, dets, part_max: float = 0.8, part_iou: float = 0.7, part_weight: float = 0.9,
                    parts: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """(sim (M, K), hypothesis (M, K)) of every predicted box (M, 4) with every detection (K, 4), see the
    module docstring; ``parts=False`` gives plain IoU and FULL everywhere."""
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 4)
    d = np.asarray(dets, dtype=np.float64).reshape(-1, 4)
    sim = box_iou_batch(p, d)
    hyp = np.zeros(sim.shape, dtype=np.int64)
    if not parts or sim.size == 0:
        return sim, hyp
    wp, hp = _wh(p)
    wd, hd = _wh(d)
    vert = hd[None, :] <= part_max * hp[:, None]
    horiz = wd[None, :] <= part_max * wp[:, None]
    ii, jj = np.nonzero((sim > 0) & (vert | horiz))  # a part overlaps its prediction (IoU > 0 iff they do)
    if len(ii) == 0:
        return sim, hyp
    pp = p[ii]
    wp, hp, wd, hd = wp[ii], hp[ii], wd[jj], hd[jj]
    q = np.empty((4, len(ii), 4))
    q[:] = pp  # then each hypothesis moves one edge of p: top, bottom, left, right
    q[0, :, 3] = pp[:, 1] + hd
    q[1, :, 1] = pp[:, 3] - hd
    q[2, :, 2] = pp[:, 0] + wd
    q[3, :, 0] = pp[:, 2] - wd
    n = len(ii)
    iou = box_iou_batch(q.reshape(-1, 4), d).reshape(4, n, -1)[:, np.arange(n), jj]  # (4, n): q_k vs its own d
    v, h = vert[ii, jj], horiz[ii, jj]
    applies = np.stack([v, v, h, h])
    iou = np.where(applies & (iou >= part_iou), iou, 0.0)
    best = np.argmax(iou, axis=0)
    val = part_weight * iou[best, np.arange(n)]
    better = val > sim[ii, jj]
    sim[ii[better], jj[better]] = val[better]
    hyp[ii[better], jj[better]] = 1 + best[better]
    return sim, hyp


def complete(det, hyp: int, full_wh) -> np.ndarray:
    """The full-body box that detection ``det`` implies under hypothesis ``hyp`` for a person of size
    ``full_wh`` = (w, h): the detection itself for FULL; otherwise the seen edges are kept and the box is
    extended to the full size on the unseen side."""
    x1, y1, x2, y2 = (float(v) for v in det)
    w, h = float(full_wh[0]), float(full_wh[1])
    if hyp == TOP:
        return np.array([x1, y1, x2, y1 + h])
    if hyp == BOTTOM:
        return np.array([x1, y2 - h, x2, y2])
    if hyp == LEFT:
        return np.array([x1, y1, x1 + w, y2])
    if hyp == RIGHT:
        return np.array([x2 - w, y1, x2, y2])
    return np.array([x1, y1, x2, y2])


def bound_shrink(full, pred, max_shrink: float) -> np.ndarray:
    """The measurement for the filter from ``full`` (a detection matched as a full body) when it is shorter than
    the prediction ``pred`` allows: a person's box height changes by a few per cent a frame, so a box under
    ``h_p / (1 + max_shrink)`` is taken as the top (or bottom) part of a box of that height, by whichever of its
    top or bottom edge is nearer the prediction's; ``full`` itself otherwise (and with ``max_shrink`` 0)."""
    full = np.asarray(full, dtype=np.float64)
    lo = (pred[3] - pred[1]) / (1.0 + max_shrink) if max_shrink > 0 else 0.0
    if full[3] - full[1] >= lo:
        return full
    part = TOP if abs(full[1] - pred[1]) <= abs(full[3] - pred[3]) else BOTTOM
    return complete(full, part, (full[2] - full[0], lo))  # the seen edge kept, height lo from it


def _segment_distance(px, py, ax, ay, bx, by) -> tuple[np.ndarray, np.ndarray]:
    """(distance of points (px, py) to the segments a-b, whether the point lies behind a: its projection on
    the line a-b falls before a) (all broadcast together)."""
    vx, vy = bx - ax, by - ay
    vv = vx * vx + vy * vy
    t = ((px - ax) * vx + (py - ay) * vy) / np.where(vv > 0, vv, 1.0)
    tc = np.clip(t, 0.0, 1.0)
    return np.hypot(px - (ax + tc * vx), py - (ay + tc * vy)), t < 0


def recovery_cost(last, dets, pred=None, min_iou: float = 0.3, max_dist: float = 0.5,
                  max_height_ratio: float = 2.0, min_contain: float = 0.7,
                  part_max: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(cost (M, K), hypothesis (M, K)) of every track (last matched full box ``last`` (M, 4), coasted prediction
    ``pred`` (M, 4) or None) with every detection (K, 4): the distance of the detection's centre to the
    segment last -> pred, over the mean of the two heights; ``INFEASIBLE`` outside the gate.

    With ``pred=None`` (the rule before issue 15) a pair passes when ((IoU with the last box >= ``min_iou``
    or distance <= ``max_dist``) and heights within a factor ``max_height_ratio``) or intersection /
    smaller area >= ``min_contain``. With ``pred`` it must be within ``max_dist`` of the segment and have
    a compatible height or lie mostly inside the last box; a detection at most ``part_max`` of the track's
    height (when given) is also tried as the track's upper or lower part, centred as its completion."""
    t = np.asarray(last, dtype=np.float64).reshape(-1, 1, 4)
    d = np.asarray(dets, dtype=np.float64).reshape(1, -1, 4)
    ht, hd = t[..., 3] - t[..., 1], d[..., 3] - d[..., 1]
    ax, ay = 0.5 * (t[..., 0] + t[..., 2]), 0.5 * (t[..., 1] + t[..., 3])
    if pred is None:
        bx, by = ax, ay
    else:
        q = np.asarray(pred, dtype=np.float64).reshape(-1, 1, 4)
        bx, by = 0.5 * (q[..., 0] + q[..., 2]), 0.5 * (q[..., 1] + q[..., 3])
    px, py = 0.5 * (d[..., 0] + d[..., 2]), 0.5 * (d[..., 1] + d[..., 3])
    norm = np.maximum(0.5 * (ht + hd), 1e-6)
    raw, behind = _segment_distance(px, py, ax, ay, bx, by)
    dist = raw / norm
    ratio = np.maximum(ht, hd) / np.maximum(np.minimum(ht, hd), 1e-6)
    small = np.minimum(box_area(last)[:, None], box_area(dets)[None, :])
    contain = box_intersection_batch(last, dets) / np.maximum(small, 1e-6)
    if pred is None:
        iou = box_iou_batch(last, dets)
        ok = (((iou >= min_iou) | (dist <= max_dist)) & (ratio <= max_height_ratio)) | (contain >= min_contain)
        return np.where(ok, dist, INFEASIBLE), np.zeros(dist.shape, dtype=np.int64)
    shape_ok = (ratio <= max_height_ratio) | (contain >= min_contain)
    hyp = np.zeros(dist.shape, dtype=np.int64)
    if part_max is not None:  # the detection as the upper or the lower part of the track's body
        is_part = np.broadcast_to(hd <= part_max * ht, dist.shape)
        for k, cy in ((TOP, d[..., 1] + 0.5 * ht), (BOTTOM, d[..., 3] - 0.5 * ht)):
            part_raw, part_behind = _segment_distance(px, cy, ax, ay, bx, by)
            part_dist = part_raw / np.maximum(ht, 1e-6)
            better = is_part & (part_dist < dist)
            dist, hyp = np.where(better, part_dist, dist), np.where(better, k, hyp)
            behind = np.where(better, part_behind, behind)
        shape_ok = shape_ok | is_part
    # a track whose path is longer than the gate was walking: a detection behind its last box is not it
    walking = np.hypot(bx - ax, by - ay) / np.maximum(ht, 1e-6) > max_dist
    ok = (dist <= max_dist) & shape_ok & ~(walking & behind)
    return np.where(ok, dist, INFEASIBLE), hyp


def assign(cost: np.ndarray, unmatched: float | None = None):
    """Hungarian matching on a cost matrix whose infeasible pairs cost ``INFEASIBLE``.

    Without ``unmatched``: first as many acceptable pairs as possible, then the least total cost. With it, every
    row and every column left unmatched costs ``unmatched`` (ByteTrack's ``lapjv(..., cost_limit)`` prices them
    at half its gate): the matching minimises ``sum of the pairs' costs + unmatched * (rows + cols left)``, so a
    pair costing more than ``2 * unmatched`` over the alternative is left out rather than forced. Solved exactly
    as one square assignment: each row may take its own dummy column, each column its own dummy row, at that
    price (dummy-dummy pairs free).
    Returns (pairs [(row, col)], unmatched rows, unmatched cols)."""
    n_t, n_d = cost.shape
    if n_t == 0 or n_d == 0:
        return [], list(range(n_t)), list(range(n_d))
    if unmatched is None:
        rows, cols = linear_sum_assignment(cost)
    else:
        big = np.full((n_t + n_d, n_d + n_t), INFEASIBLE)
        big[:n_t, :n_d] = cost
        big[np.arange(n_t), n_d + np.arange(n_t)] = unmatched
        big[n_t + np.arange(n_d), np.arange(n_d)] = unmatched
        big[n_t:, n_d:] = 0.0
        r, c = linear_sum_assignment(big)
        keep = (r < n_t) & (c < n_d)
        rows, cols = r[keep], c[keep]
    pairs = [(int(i), int(j)) for i, j in zip(rows, cols) if cost[i, j] < INFEASIBLE]
    mt = {i for i, _ in pairs}
    md = {j for _, j in pairs}
    return pairs, [i for i in range(n_t) if i not in mt], [j for j in range(n_d) if j not in md]


def gated_cost(sim: np.ndarray, gate: float) -> np.ndarray:
    """1 - sim where sim >= gate, INFEASIBLE elsewhere."""
    return np.where(sim >= gate, 1.0 - sim, INFEASIBLE)
