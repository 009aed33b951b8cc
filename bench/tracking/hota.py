"""HOTA (Luiten et al., "HOTA: A Higher Order Metric for Evaluating Multi-Object Tracking", IJCV 2021), written
from its definition because motmetrics 1.4.0 has no HOTA and trackeval needs opencv-python and files in
dataset layouts (docs/tracking.md, Evaluation).

For each localisation threshold alpha in {0.05, 0.10, ..., 0.95}:

- per frame, ground-truth and reported boxes are paired one-to-one (Hungarian) maximising
  ``IoU * A_global(g, t)``, where ``A_global`` is the soft association of the two ids over the whole
  sequence, ``C / (n_g + n_t - C)`` with ``C`` the sum over frames of ``IoU / (sum_t' IoU(g, t') +
  sum_g' IoU(g', t) - IoU(g, t))`` and ``n_g``, ``n_t`` the frames each id appears in (the paper's
  matching, which prefers pairs that are consistently together, as TrackEval computes it); a pair with IoU
  >= alpha is a true positive (TP); unpaired ground truth is FN, unpaired reports FP;
- ``DetA = TP / (TP + FN + FP)``;
- for each TP pair (g, t): ``A(c) = TPA / (TPA + FNA + FPA)`` with ``TPA`` = TPs of exactly (g, t) over the
  sequence, ``FNA`` = frames of g not matched to t, ``FPA`` = frames of t not matched to g, i.e.
  ``TPA / (n_g + n_t - TPA)``; ``AssA = mean over all TPs of A(c)``;
- ``HOTA_alpha = sqrt(DetA * AssA)``.

HOTA, DetA and AssA are the means over the 19 thresholds. Several sequences pool by summing the counts per
alpha (the TP-weighted AssA and the DetA counts), as TrackEval's combined rows do.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from runtime.geometry import box_iou_batch

ALPHAS = np.arange(0.05, 0.96, 0.05)


def _sequence_counts(gt_ids, gt_boxes, hyp_ids, hyp_boxes):
    """Per alpha: (TP, FN, FP, sum over TPs of A(c)) of one sequence."""
    g_index = {g: i for i, g in enumerate(sorted({g for f in gt_ids for g in f}))}
    t_index = {t: i for i, t in enumerate(sorted({t for f in hyp_ids for t in f}))}
    ng, nt = len(g_index), len(t_index)
    g_count, t_count = np.zeros(ng), np.zeros(nt)
    potential = np.zeros((ng, nt))
    ious = []
    for gi, gb, ti, tb in zip(gt_ids, gt_boxes, hyp_ids, hyp_boxes):
        rows = np.array([g_index[g] for g in gi], dtype=int)
        cols = np.array([t_index[t] for t in ti], dtype=int)
        g_count[rows] += 1
        t_count[cols] += 1
        iou = box_iou_batch(np.asarray(gb, float).reshape(-1, 4), np.asarray(tb, float).reshape(-1, 4))
        ious.append((rows, cols, iou))
        if iou.size:
            denom = iou.sum(axis=1, keepdims=True) + iou.sum(axis=0, keepdims=True) - iou
            potential[np.ix_(rows, cols)] += np.where(denom > 0, iou / np.where(denom > 0, denom, 1), 0.0)
    glob = potential / np.maximum(g_count[:, None] + t_count[None, :] - potential, 1e-12)
    tp = np.zeros(len(ALPHAS))
    fn = np.zeros(len(ALPHAS))
    fp = np.zeros(len(ALPHAS))
    pair = np.zeros((len(ALPHAS), ng, nt))
    for rows, cols, iou in ious:
        if iou.size == 0:
            fn += len(rows)
            fp += len(cols)
            continue
        score = glob[np.ix_(rows, cols)] * iou
        r, c = linear_sum_assignment(-score)
        for a, alpha in enumerate(ALPHAS):
            ok = iou[r, c] >= alpha - 1e-10
            n = int(ok.sum())
            tp[a] += n
            fn[a] += len(rows) - n
            fp[a] += len(cols) - n
            pair[a, rows[r[ok]], cols[c[ok]]] += 1
    ass = np.zeros(len(ALPHAS))
    for a in range(len(ALPHAS)):
        m = pair[a]
        a_c = m / np.maximum(g_count[:, None] + t_count[None, :] - m, 1e-12)
        ass[a] = float((m * a_c).sum())
    return tp, fn, fp, ass


def hota(sequences) -> dict:
    """HOTA, DetA, AssA of ``sequences``: an iterable of (gt_ids, gt_boxes, hyp_ids, hyp_boxes), each a list
    over frames (ids: lists; boxes: (n, 4) xyxy). Pooled over the sequences (module docstring)."""
    tp = fn = fp = ass = 0.0
    for seq in sequences:
        a, b, c, d = _sequence_counts(*seq)
        tp, fn, fp, ass = tp + a, fn + b, fp + c, ass + d
    tp, fn, fp, ass = (np.asarray(x, float) * np.ones(len(ALPHAS)) for x in (tp, fn, fp, ass))
    det = tp / np.maximum(tp + fn + fp, 1e-12)
    assa = ass / np.maximum(tp, 1.0)
    h = np.sqrt(det * assa)
    return {"hota": round(float(h.mean()), 4), "deta": round(float(det.mean()), 4),
            "assa": round(float(assa.mean()), 4)}


def scene_sequences(scenes, reports_per_scene):
    """``hota`` input from generated scenes (bench.scenes_*) and per-frame Track lists."""
    for scene, reports in zip(scenes, reports_per_scene):
        yield (scene.gt_ids, scene.gt_boxes, [[t.id for t in r] for r in reports],
               [np.array([t.box for t in r], np.float64).reshape(-1, 4) for r in reports])
