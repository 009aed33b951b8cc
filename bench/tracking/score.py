"""Scores of a tracker's reports against a generated scene's ground truth.

- ``box_scores``: the MOT measures computed by ``motmetrics`` (py-motmetrics, whose CLEAR-MOT and
  identity measures are checked against the MOTChallenge devkit): per frame, every ground-truth box is
  paired with the reported boxes at IoU >= 0.5 (distance 1 - IoU from ``runtime.geometry``), and the
  library does the rest: IDF1 (Ristani et al. 2016), ID switches, false positives, missed, MOTA. Scenes
  are pooled (``generate_overall``: sums of the counts, IDF1 from the summed IDTP).
- ``tied_scores``: the detection-tied view (each reported box is the detector box it was matched to, so
  it has the owner of that detection): IDF1 on single-owner detections, ID switches (a person's id differs
  from the one at its previous report), glued ids (one id on more than one person). It sees what the box
  view cannot: the id on an upper-body box whose IoU with the full person is under 0.5.

motmetrics is a bench-only dependency (``pip install -e .[bench]``, see bench/README.md).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from runtime.errors import HoeError
from runtime.geometry import box_iou_batch

MOT_METRICS = ("idf1", "idtp", "num_switches", "num_false_positives", "num_misses", "mota", "num_objects")


def box_scores(scenes, reports_per_scene, iou: float = 0.5) -> dict:
    """Pooled motmetrics scores of ``reports_per_scene[s][f]`` (Track lists) against ``scenes[s]``."""
    try:
        import motmetrics as mm
    except ImportError:
        raise HoeError("box-level scores need motmetrics: pip install -e '.[bench]' (bench/README.md, "
                       "tracking section)") from None

    accs = []
    for scene, reports in zip(scenes, reports_per_scene):
        acc = mm.MOTAccumulator(auto_id=True)
        for ids, gt, tracks in zip(scene.gt_ids, scene.gt_boxes, reports):
            hyp = np.array([t.box for t in tracks], np.float64).reshape(-1, 4)
            dist = 1.0 - box_iou_batch(gt, hyp)
            dist[dist > 1.0 - iou] = np.nan
            acc.update(list(ids), [t.id for t in tracks], dist)
        accs.append(acc)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pandas FutureWarnings from inside motmetrics
        summary = mm.metrics.create().compute_many(accs, metrics=list(MOT_METRICS),
                                                   names=[str(i) for i in range(len(accs))],
                                                   generate_overall=True)
    row = summary.loc["OVERALL"]
    return {"idf1": round(float(row["idf1"]), 4), "id_switches": int(row["num_switches"]),
            "false_positives": int(row["num_false_positives"]), "missed": int(row["num_misses"]),
            "mota": round(float(row["mota"]), 4), "gt_boxes": int(row["num_objects"])}


@dataclass
class TiedScores:
    """Detection-tied identity scores (see the module docstring)."""

    idf1: float
    idtp: float  # true-positive id matches of the best one-to-one assignment
    boxes: int  # ground-truth boxes + reported boxes on them (the IDF1 denominator, halved: 2 IDTP / boxes)
    id_switches: int
    glued_ids: int
    persons: int
    ids: int


def tied_scores(per_frame, owners, reports) -> TiedScores:
    """Score ``reports`` (per-frame Track lists) against ``owners`` (per-frame person of each detection,
    None for boxes without a single owner). A reported track is tied to the detection with its exact box
    (the tracker reports the matched detector box)."""
    gt_count: dict = {}
    id_count: dict = {}
    pair_count: dict = {}
    last_id: dict = {}
    switches = 0
    for dets, own, tracks in zip(per_frame, owners, reports):
        for k in own:
            if k is not None:
                gt_count[k] = gt_count.get(k, 0) + 1
        for t in tracks:
            hit = np.flatnonzero(np.all(dets.boxes == np.asarray(t.box, np.float32), axis=1))
            k = own[int(hit[0])] if len(hit) else None
            if k is None:
                continue
            id_count[t.id] = id_count.get(t.id, 0) + 1
            pair_count[(k, t.id)] = pair_count.get((k, t.id), 0) + 1
            if k in last_id and last_id[k] != t.id:
                switches += 1
            last_id[k] = t.id
    persons, ids = sorted(gt_count), sorted(id_count)
    m = np.zeros((len(persons), len(ids)))
    for (k, i), c in pair_count.items():
        m[persons.index(k), ids.index(i)] = c
    idtp = float(m[linear_sum_assignment(-m)].sum()) if m.size else 0.0
    total = sum(gt_count.values()) + sum(id_count.values())
    owners_of = {i: {k for (k, j) in pair_count if j == i} for i in ids}
    return TiedScores(idf1=round(2.0 * idtp / total, 4) if total else 1.0, idtp=idtp, boxes=total,
                      id_switches=switches, glued_ids=sum(len(v) > 1 for v in owners_of.values()),
                      persons=len(persons), ids=len(ids))


def pooled_tied_scores(scenes, reports_per_scene) -> dict:
    """``tied_scores`` of every scene; counts summed, IDF1 pooled (2 * total IDTP / total boxes)."""
    idtp = boxes = 0.0
    out = {"persons": 0, "ids": 0, "id_switches": 0, "glued_ids": 0}
    for scene, reports in zip(scenes, reports_per_scene):
        sc = tied_scores(scene.detections, scene.owners, reports)
        idtp += sc.idtp
        boxes += sc.boxes
        for key in out:
            out[key] += getattr(sc, key)
    out["idf1"] = round(2.0 * idtp / boxes, 4) if boxes else 1.0
    return out
