"""Trackers on a MOTChallenge-layout folder (real detections), scored by MOTChallenge's rules.

    python -m bench.track_mot DIR [--seqs NAME ...] [--trackers ours bytetrack boxmot-ocsort ...]
                                  [--set KEY=VALUE ...] [--camera-motion SEED ...] [--json OUT]

DIR is one sequence folder or a folder of them; each sequence folder holds ``seqinfo.ini`` (``frameRate``,
``seqLength``, ``imWidth``, ``imHeight``), ``det/det.txt`` (frame, -1, left, top, width, height, score: the
boxes every tracker is fed) and ``gt/gt.txt`` (frame, id, left, top, width, height, flag, class, visibility).
Each tracker runs fresh on each sequence, updated on every frame, told the sequence's frame rate (ours:
``TrackerConfig.frame_rate``; sv.ByteTrack and boxmot's ByteTrack and BoT-SORT: their ``frame_rate``) and
its image size (boxmot's worker). ``--set`` overrides ours' settings (``--set max_misses=20``).
``--camera-motion SEED ...`` runs each selected sequence once per seed, seen from a synthetic moving camera
(``bench.tracking.camera_warp``: detections and ground truth moved by the same per-frame pan and zoom; rows
named ``<sequence>-w<seed>``), instead of as filmed; a sequence's motion depends on the seed and its name only.

Scoring (``mot_preprocess``, the rules of TrackEval's ``mot_challenge_2d_box`` preprocessing, docs/tracking.md,
Evaluation): per frame the reported boxes are paired one-to-one with every ground-truth box, of any class and
flag (Hungarian on IoU, pairs under IoU 0.5 not allowed); a report paired with a distractor (person on a vehicle,
static person, distractor, reflection: classes 2, 7, 8, 12) is dropped, neither true nor false; then only
ground truth of class 1 (pedestrian) with a non-zero flag is kept. The kept boxes are scored by
``bench.tracking.score.box_scores`` (motmetrics at IoU >= 0.5: IDF1, MOTA, ID switches, FP, FN) and
``bench.tracking.hota`` (HOTA, DetA, AssA), per sequence and pooled over the sequences (``combined``).
"""
from __future__ import annotations

import configparser
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from bench.track_compare import run_reports
from bench.tracking import boxmot_peers
from bench.tracking.camera_warp import warp_sequences
from bench.tracking.hota import hota
from bench.tracking.score import box_scores
from runtime.errors import CommandParser, HoeError, UsageError, guarded_main
from runtime.geometry import box_iou_batch
from runtime.track.tracker import TrackerConfig
from runtime.types import Detections, Track

DISTRACTORS = (2, 7, 8, 12)  # person_on_vehicle, static_person, distractor, reflection (MOT16/17 class ids)
PEDESTRIAN = 1
TRACKERS = ("ours", "bytetrack", *(f"boxmot-{n}" for n in ("bytetrack", "ocsort", "botsort")))


@dataclass
class MotSequence:
    """One MOTChallenge sequence: the detections per frame (index 0 = frame 1) and the ground truth."""

    name: str
    fps: float
    width: int
    height: int
    detections: list[Detections]  # per frame, highest score first
    gt_ids: list[np.ndarray]  # per frame: ids of every ground-truth row (any class, any flag)
    gt_boxes: list[np.ndarray]  # per frame: (n, 4) xyxy
    gt_flags: list[np.ndarray]  # per frame: the flag column (0 = ignore)
    gt_classes: list[np.ndarray]  # per frame: the class column


def _rows(path: Path, min_cols: int) -> np.ndarray:
    if not path.is_file():
        raise HoeError(f"{path} is missing; a MOTChallenge sequence folder needs seqinfo.ini, det/det.txt, gt/gt.txt")
    try:
        with open(path) as f:
            lines = [ln.replace(" ", "").split(",") for ln in f if ln.strip()]
        data = np.array([[float(v) for v in ln[:min_cols]] for ln in lines], dtype=np.float64).reshape(-1, min_cols)
    except ValueError:
        raise HoeError(f"{path}: every line must hold at least {min_cols} comma-separated numbers") from None
    return data


def _per_frame(rows: np.ndarray, length: int) -> list[np.ndarray]:
    frame = rows[:, 0].astype(int)
    order = np.argsort(frame, kind="stable")
    rows, frame = rows[order], frame[order]
    cuts = np.searchsorted(frame, np.arange(1, length + 2))
    return [rows[cuts[f]:cuts[f + 1]] for f in range(length)]


def xywh_to_xyxy(r: np.ndarray) -> np.ndarray:
    """(n, 4) left, top, width, height -> x1, y1, x2, y2 (x2 = left + width, as TrackEval's IoU)."""
    r = np.asarray(r, dtype=np.float64).reshape(-1, 4)
    return np.concatenate([r[:, :2], r[:, :2] + r[:, 2:4]], axis=1)


def load_sequence(folder) -> MotSequence:
    """Read one MOTChallenge sequence folder (module docstring); HoeError names a missing or malformed file."""
    folder = Path(folder)
    ini = configparser.ConfigParser()
    if not ini.read(folder / "seqinfo.ini"):
        raise HoeError(f"{folder / 'seqinfo.ini'} is missing; a MOTChallenge sequence folder needs seqinfo.ini, "
                       "det/det.txt, gt/gt.txt")
    try:
        s = ini["Sequence"]
        fps, length = float(s["frameRate"]), int(s["seqLength"])
        width, height = int(s.get("imWidth", 1920)), int(s.get("imHeight", 1080))
    except (KeyError, ValueError):
        raise HoeError(f"{folder / 'seqinfo.ini'} needs a [Sequence] section with numeric frameRate and "
                       "seqLength") from None
    if fps <= 0 or length < 1:
        raise HoeError(f"{folder / 'seqinfo.ini'}: frameRate must be > 0 and seqLength >= 1")
    det = _rows(folder / "det" / "det.txt", 7)
    gt = _rows(folder / "gt" / "gt.txt", 8)
    for name, r in (("det/det.txt", det), ("gt/gt.txt", gt)):
        if len(r) and (r[:, 0].min() < 1 or r[:, 0].max() > length):
            raise HoeError(f"{folder / name}: frame numbers must lie in 1..seqLength ({length})")
    dets = []
    for r in _per_frame(det, length):
        r = r[np.argsort(-r[:, 6], kind="stable")]
        dets.append(Detections(xywh_to_xyxy(r[:, 2:6]), r[:, 6]))
    per = _per_frame(gt, length)
    return MotSequence(name=folder.name, fps=fps, width=width, height=height, detections=dets,
                       gt_ids=[r[:, 1].astype(int) for r in per], gt_boxes=[xywh_to_xyxy(r[:, 2:6]) for r in per],
                       gt_flags=[r[:, 6].astype(int) for r in per], gt_classes=[r[:, 7].astype(int) for r in per])


def find_sequences(root, names=None) -> list[Path]:
    """``root`` itself when it is a sequence folder, else its sub-folders holding a seqinfo.ini (sorted), or
    only those in ``names``."""
    root = Path(root)
    if not root.is_dir():
        raise HoeError(f"{root} is not a folder")
    found = [root] if (root / "seqinfo.ini").is_file() else sorted(p.parent for p in root.glob("*/seqinfo.ini"))
    if names:
        by_name = {p.name: p for p in found}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise UsageError(f"no sequence {', '.join(missing)} in {root}; there are {', '.join(by_name) or 'none'}")
        found = [by_name[n] for n in names]
    if not found:
        raise HoeError(f"no MOTChallenge sequence (a folder with seqinfo.ini) in {root}")
    return found


@dataclass
class _Scored:
    """What ``box_scores`` reads of a scene: the ground truth left after preprocessing."""

    gt_ids: list
    gt_boxes: list


def mot_preprocess(seq: MotSequence, reports: list[list[Track]]) -> tuple[_Scored, list[list[Track]]]:
    """(ground truth to score, reports to score) after MOTChallenge's preprocessing (module docstring)."""
    gt_ids, gt_boxes, kept = [], [], []
    for ids, boxes, flags, classes, tracks in zip(seq.gt_ids, seq.gt_boxes, seq.gt_flags, seq.gt_classes,
                                                   reports):
        drop = set()
        if len(ids) and tracks:
            hyp = np.array([t.box for t in tracks], np.float64).reshape(-1, 4)
            iou = box_iou_batch(boxes, hyp)
            iou[iou < 0.5 - np.finfo(float).eps] = 0.0
            r, c = linear_sum_assignment(-iou)
            ok = iou[r, c] > np.finfo(float).eps
            drop = {int(j) for i, j in zip(r[ok], c[ok]) if classes[i] in DISTRACTORS}
        kept.append([t for k, t in enumerate(tracks) if k not in drop])
        keep = (flags != 0) & (classes == PEDESTRIAN)
        gt_ids.append(list(ids[keep]))
        gt_boxes.append(boxes[keep])
    return _Scored(gt_ids, gt_boxes), kept


def score(sequences: list[MotSequence], reports: list[list[list[Track]]]) -> dict:
    """HOTA, DetA, AssA, IDF1, MOTA, ID switches, FP, FN of ``reports[s][f]`` on ``sequences``, pooled."""
    pre = [mot_preprocess(s, r) for s, r in zip(sequences, reports)]
    scenes, kept = [p[0] for p in pre], [p[1] for p in pre]
    seqs = [(sc.gt_ids, sc.gt_boxes, [[t.id for t in r] for r in rep],
             [np.array([t.box for t in r], np.float64).reshape(-1, 4) for r in rep]) for sc, rep in zip(scenes, kept)]
    return {**hota(seqs), **box_scores(scenes, kept)}


def run_tracker(name: str, sequences: list[MotSequence], options: dict | None = None) -> tuple[list, float]:
    """(per sequence, per frame, the reports of ``name``; ms per frame over all frames)."""
    if name.startswith("boxmot-"):
        return boxmot_peers.run_peer(name, sequences, [s.fps for s in sequences],
                                     sizes=[(s.width, s.height) for s in sequences])
    reports, total, frames = [], 0.0, 0
    for s in sequences:
        rep, ms = run_reports(name, [s], s.fps, options if name == "ours" else None)
        reports += rep
        total += ms * len(s.detections)
        frames += len(s.detections)
    return reports, total / max(frames, 1)


COLUMNS = ("hota", "idf1", "mota", "id_switches", "deta", "assa", "false_positives", "missed")


def markdown(rows) -> str:
    head = ["sequence", "tracker", *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        vals = [r["sequence"], r["tracker"]] + [f"{r[c]:.3f}" if isinstance(r[c], float) else str(r[c])
                                                  for c in COLUMNS]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines)


def evaluate(sequences: list[MotSequence], trackers, options: dict | None = None, log=None) -> list[dict]:
    """Rows (sequence, tracker, scores): every sequence, then ``combined`` (all pooled), per tracker."""
    rows = []
    for t in trackers:
        if t.startswith("boxmot-") and not boxmot_peers.available():
            if log:
                print(f"note: {t} skipped (no boxmot environment at {boxmot_peers.PYTHON})", file=log)
            continue
        reports, ms = run_tracker(t, sequences, options)
        for s, rep in zip(sequences, reports):
            rows.append({"sequence": s.name, "tracker": t, **score([s], [rep])})
        rows.append({"sequence": "combined", "tracker": t, **score(sequences, reports), "ms_per_frame": round(ms, 3)})
        if log:
            print(markdown(rows[-1:]).splitlines()[-1], file=log, flush=True)
    return rows


def _parse_sets(items) -> dict:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--set takes KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            raise UsageError(f"--set {key}: {value!r} is not a number, true/false or a quoted string") from None
    return out


def _parse_seeds(items) -> list[int]:
    if items is None:
        return []
    if not all(v.isascii() and v.isdigit() for v in items):
        raise UsageError(f"--camera-motion takes seeds, integers >= 0, got {' '.join(items)}")
    return [int(v) for v in items]


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_mot", description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", help="a MOTChallenge sequence folder, or a folder of them")
    ap.add_argument("--seqs", nargs="+", help="only these sequence folders (names)")
    ap.add_argument("--trackers", nargs="+", default=list(TRACKERS))
    ap.add_argument("--set", nargs="+", dest="sets", metavar="KEY=VALUE", help="settings of ours (TrackerConfig)")
    ap.add_argument("--camera-motion", nargs="+", metavar="SEED",
                    help="run each sequence seen from a synthetic moving camera, once per seed (integers >= 0)")
    ap.add_argument("--json", help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    options = _parse_sets(args.sets)
    seeds = _parse_seeds(args.camera_motion)
    unknown = sorted(set(options) - set(TrackerConfig.field_names()))
    if unknown:
        raise UsageError(f"unknown tracker setting(s) {', '.join(unknown)}; the settings are "
                         f"{', '.join(TrackerConfig.field_names())}")
    TrackerConfig(**options)  # a bad value: one line (exit 1) before any work
    sequences = [load_sequence(p) for p in find_sequences(args.dir, args.seqs)]
    if seeds:
        sequences = warp_sequences(sequences, seeds)
    rows = evaluate(sequences, args.trackers, options, log=sys.stderr)
    print(markdown(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(guarded_main(main))
