"""Orientation metrics and confidence quality: the one home of each, for training, evaluation and the demo.

numpy only (no OpenCV, no torch), so ``export.train``, ``bench.accuracy`` and ``demo`` share one
definition and ``runtime/`` may use it too. Angles are degrees in the MEBOW convention
(docs/preprocessing_and_angles.md).

- Angular error of a prediction p against a ground truth g: d = |p - g| mod 360, error = min(d, 360 - d),
  so errors lie in [0, 180].
- ``orientation_metrics``: MAE = mean error; Acc-t = fraction of errors <= t for t in 5, 15, 22.5, 30, 45
  (inclusive, as the reference's evaluation counts them; the paper's Table I reports 5/15/30 and the MAE).
- Confidence quality (the paper's Fig. 4 analysis, which the released code lacks): a prediction is
  *reliable* when its error <= ``tol_deg`` (20 degrees, the paper's threshold). A score s (the model's
  confidence, or the max of the 72 probabilities) is judged by how well "s >= threshold" picks reliable
  predictions: precision = reliable kept / kept, recall = reliable kept / all reliable.
  ``max_recall_at_full_precision`` is the largest recall any threshold reaches with precision 1.
  ``confidence_auroc`` is the area under the ROC curve of the same detector: the probability that a random
  reliable sample scores above a random unreliable one, ties counting one half (Mann-Whitney U / (P * N)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from runtime.contract import BIN_WIDTH_DEG

ACC_THRESHOLDS_DEG = (5.0, 15.0, 22.5, 30.0, 45.0)
RELIABLE_TOL_DEG = 20.0  # the paper: "samples with an orientation error bigger than 20 deg are unreliable"
# Errors from float arithmetic (e.g. 10.1 - 5.1) may land a hair above an exact threshold; the reference's
# errors are integers, so this tolerance only keeps inclusive thresholds inclusive for continuous angles.
_EPS_DEG = 1e-9
_CURVE_POINTS_IN_REPORT = 200


def acc_key(threshold_deg: float) -> str:
    """5 -> 'acc_5', 22.5 -> 'acc_22_5' (the names of the metrics dict)."""
    text = f"{threshold_deg:g}".replace(".", "_")
    return f"acc_{text}"


def angular_error_deg(pred_deg, gt_deg) -> np.ndarray:
    """|pred - gt| in degrees, wrapped to [0, 180]: d = |pred - gt| mod 360, then min(d, 360 - d)."""
    pred, gt = _finite_pairs(pred_deg, gt_deg, "predictions", "ground-truth angles")
    d = np.abs(pred - gt) % 360.0
    return np.minimum(d, 360.0 - d)


def orientation_metrics(pred_deg, gt_deg) -> dict:
    """MAE and Acc-t for paired predicted and ground-truth angles in degrees (see the module docstring).

    Returns ``{"n", "mae", "acc_5", "acc_15", "acc_22_5", "acc_30", "acc_45"}``: MAE in degrees and the
    accuracies as fractions of n, each counting errors <= the threshold (inclusive). With n == 0 every
    value except n is None (there is nothing to average).
    """
    err = angular_error_deg(pred_deg, gt_deg)
    n = int(err.size)
    out: dict = {"n": n, "mae": float(err.mean()) if n else None}
    for t in ACC_THRESHOLDS_DEG:
        out[acc_key(t)] = float(np.mean(err <= t + _EPS_DEG)) if n else None
    return out


def official_gt_deg(gt_deg) -> np.ndarray:
    """The reference's ground truth as an angle: its label bin int(deg) // 5, times 5 (the bin's lower edge;
    docs/preprocessing_and_angles.md, section Labels)."""
    gt = np.asarray(gt_deg, dtype=np.float64) % 360.0
    return np.floor(gt / BIN_WIDTH_DEG) * BIN_WIDTH_DEG


def _finite_pairs(a, b, a_name: str, b_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two equally long flat float64 arrays of finite values, or a ValueError naming what is wrong."""
    a = np.asarray(a, dtype=np.float64).reshape(-1)
    b = np.asarray(b, dtype=np.float64).reshape(-1)
    if a.shape != b.shape:
        raise ValueError(f"{a.size} {a_name} but {b.size} {b_name}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ValueError(f"{a_name} and {b_name} must be finite")
    return a, b


def _check_scores(scores, errors_deg) -> tuple[np.ndarray, np.ndarray]:
    return _finite_pairs(scores, errors_deg, "scores", "errors")


def max_recall_at_full_precision(scores, errors_deg, tol_deg: float = RELIABLE_TOL_DEG) -> float:
    """Largest recall a score threshold reaches while every retained sample is reliable (precision 1).

    A sample is reliable when its error <= ``tol_deg``. Samples are taken in order of decreasing score,
    a whole group of equal scores at a time (a threshold cannot split a tie), and the walk stops before
    the first group holding an unreliable sample: with b = the highest score of any unreliable sample, the
    result is #{reliable with s > b} / #{reliable}. Edge cases: no reliable sample (or no sample) -> 0.0;
    all reliable -> 1.0.
    """
    s, e = _check_scores(scores, errors_deg)
    reliable = e <= tol_deg + _EPS_DEG
    n_reliable = int(reliable.sum())
    if n_reliable == 0:
        return 0.0
    if reliable.all():
        return 1.0
    worst_bad = s[~reliable].max()
    kept = int((reliable & (s > worst_bad)).sum())
    return kept / n_reliable


def confidence_auroc(scores, errors_deg, tol_deg: float = RELIABLE_TOL_DEG) -> float | None:
    """AUROC of ``scores`` for "error <= tol_deg" (see the module docstring); None when every sample is
    reliable or none is (the area is undefined). Computed from ranks: with midranks r over all samples,
    U = sum of r over the P reliable samples - P (P + 1) / 2, and AUROC = U / (P * N)."""
    s, e = _check_scores(scores, errors_deg)
    reliable = e <= tol_deg + _EPS_DEG
    n_pos = int(reliable.sum())
    n_neg = int(s.size - n_pos)
    if n_pos == 0 or n_neg == 0:
        return None
    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    ranks = np.empty(s.size, np.float64)
    start = np.flatnonzero(np.r_[True, s_sorted[1:] != s_sorted[:-1]])  # first index of each tie group
    end = np.r_[start[1:], s.size]
    for a, b in zip(start, end):
        ranks[order[a:b]] = (a + 1 + b) / 2.0  # the midrank of 1-based ranks a+1 .. b
    u = ranks[reliable].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


@dataclass
class PRCurve:
    """Precision / recall of "score >= threshold" for every distinct score, thresholds descending.

    precision[i] = reliable kept / kept, recall[i] = reliable kept / all reliable (0 when there is no
    reliable sample), where kept = samples with score >= thresholds[i].
    """

    thresholds: np.ndarray  # (K,) float64, distinct scores, descending
    precision: np.ndarray  # (K,)
    recall: np.ndarray  # (K,)
    n_reliable: int
    n: int

    def to_json(self, max_points: int = _CURVE_POINTS_IN_REPORT) -> dict:
        """The curve with at most ``max_points`` points (evenly spaced indices, ends kept) for a report."""
        k = len(self.thresholds)
        idx = np.arange(k) if k <= max_points else np.unique(np.linspace(0, k - 1, max_points).round().astype(int))
        return {
            "n": self.n,
            "n_reliable": self.n_reliable,
            "thresholds": [round(float(v), 6) for v in self.thresholds[idx]],
            "precision": [round(float(v), 6) for v in self.precision[idx]],
            "recall": [round(float(v), 6) for v in self.recall[idx]],
        }


def precision_recall_curve(scores, errors_deg, tol_deg: float = RELIABLE_TOL_DEG) -> PRCurve:
    """Precision-recall points of a score as a detector of reliable predictions (error <= tol_deg)."""
    s, e = _check_scores(scores, errors_deg)
    reliable = e <= tol_deg + _EPS_DEG
    n_reliable = int(reliable.sum())
    if s.size == 0:
        empty = np.zeros((0,), np.float64)
        return PRCurve(empty, empty.copy(), empty.copy(), 0, 0)
    order = np.argsort(-s, kind="stable")
    s_sorted = s[order]
    good_cum = np.cumsum(reliable[order])
    # the last index of each group of equal scores is where a threshold at that score ends
    group_end = np.flatnonzero(np.r_[s_sorted[1:] != s_sorted[:-1], True])
    kept = group_end + 1
    good = good_cum[group_end]
    precision = good / kept
    recall = good / n_reliable if n_reliable else np.zeros_like(precision, dtype=np.float64)
    return PRCurve(s_sorted[group_end], precision.astype(np.float64), recall.astype(np.float64), n_reliable,
                   int(s.size))


def phase_mae_table(phases, gt_deg, preds: dict) -> dict[str, dict]:
    """Per-phase MAE of several predictions of the same frames: ``phases`` (n,) names, ``gt_deg`` (n,) and
    ``preds`` {field: (n,) angles, None or NaN where that field has no value}. Returns {phase: {field: MAE or
    None, "n": frames}} in first-seen phase order, then ``"all"`` over every frame. Each field is averaged over
    the frames where it has a value (its own count is ``n_<field>`` when it differs from ``n``)."""
    phases = [str(p) for p in phases]
    gt = np.asarray(gt_deg, dtype=np.float64).reshape(-1)
    cols = {f: np.array([np.nan if v is None else float(v) for v in vals], np.float64) for f, vals in preds.items()}
    if any(len(c) != len(gt) for c in cols.values()) or len(phases) != len(gt):
        raise ValueError("phases, gt_deg and every prediction need one value per frame")
    table: dict[str, dict] = {}
    for name in list(dict.fromkeys(phases)) + ["all"]:
        sel = np.ones(len(gt), bool) if name == "all" else np.array([p == name for p in phases])
        row: dict = {"n": int(sel.sum())}
        for f, c in cols.items():
            ok = sel & np.isfinite(c)
            row[f] = float(angular_error_deg(c[ok], gt[ok]).mean()) if ok.any() else None
            if int(ok.sum()) != row["n"]:
                row[f"n_{f}"] = int(ok.sum())
        table[name] = row
    return table


def format_phase_table(table: dict[str, dict], fields=None, first: str = "phase") -> str:
    """A markdown table of ``phase_mae_table``'s result: one row per phase (the ``all`` row in bold), one
    column per field (MAE in degrees, one decimal), then the frame count."""
    fields = list(fields or [k for k in next(iter(table.values())) if k != "n" and not k.startswith("n_")])
    lines = [f"| {first} | " + " | ".join(fields) + " | frames |", "|---|" + "---:|" * (len(fields) + 1)]
    for name, row in table.items():
        cells = ["-" if row.get(f) is None else f"{row[f]:.1f}" for f in fields]
        if name == "all":
            cells = [f"**{c}**" for c in cells]
            name = "**all**"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {row['n']} |")
    return "\n".join(lines)
