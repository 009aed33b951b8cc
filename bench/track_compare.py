"""Tracker comparison on the scene sets: same detections, same scorer, same frame rate, every tracker.

    python -m bench.track_compare [N] [--first-seed S] [--sets blobs ground crowd10 ... moving30] [--trackers ...]
    python -m bench.track_compare 5 ablations                  # each change of issue 15 alone, and without
    python -m bench.track_eval --synthetic 20 --compare         # the same table with N = 20

Scene sets: ``blobs`` (bench.worlds.blobs: background-subtraction walkers, 10 fps), ``ground``
(bench.worlds.ground: perspective ground plane, occluders, false detections, 10 fps) and ``crowdF``
(bench.worlds.crowd: a social-force crowd, people swerving, stopping and crossing, through the project's
camera model, at F = 10, 15 or 30 fps; ``bench.track_real`` runs the same on a real trajectory file) and
``movingF`` (the same crowd seen from a camera on a robot that turns, drives forward and bounces in pitch,
``bench.worlds.crowd.moving_camera_path``, at F = 10 or 30 fps). Each
tracker runs fresh on each seeded scene, updated on every frame, and is told the set's frame rate (ours:
``frame_rate``; boxmot's ByteTrack and BoT-SORT: ``frame_rate``). ``bench.tracking.score`` scores the reports:
box-level motmetrics (IDF1, ID switches, false positives, missed, MOTA), HOTA (``bench.tracking.hota``) and
the detection-tied view. Trackers: ``bench.tracking.peers.TRACKERS`` (ours, before, two ByteTrack packages)
and ``bench.tracking.boxmot_peers.PEERS`` (boxmot's ByteTrack, OC-SORT, BoT-SORT, defaults and tuned; they run in
boxmot's own environment and are skipped with a note when it is missing).
"""
from __future__ import annotations

import sys
import time
from functools import partial

import numpy as np

from bench.tracking import boxmot_peers
from bench.tracking.hota import hota, scene_sequences
from bench.tracking.peers import BEFORE, make_tracker
from bench.tracking.score import box_scores, pooled_tied_scores
from bench.worlds.blobs import blob_scene
from bench.worlds.crowd import crowd_scene, moving_camera_path
from bench.worlds.ground import ground_scene
from runtime.errors import CommandParser, UsageError, guarded_main

SCENE_SETS = {"blobs": blob_scene, "ground": ground_scene, "crowd10": partial(crowd_scene, fps=10.0),
              "crowd15": partial(crowd_scene, fps=15.0), "crowd30": partial(crowd_scene, fps=30.0),
              "moving10": partial(crowd_scene, fps=10.0, camera_path=moving_camera_path),
              "moving30": partial(crowd_scene, fps=30.0, camera_path=moving_camera_path)}
SET_FPS = {"blobs": 10.0, "ground": 10.0, "crowd10": 10.0, "crowd15": 15.0, "crowd30": 30.0, "moving10": 10.0,
           "moving30": 30.0}

# each change of issue 15 as a set of settings: (name, settings that turn it on over BEFORE)
CHANGES = (
    ("confirm after 2 hits, birth at high + 0.2", {"min_hits": 2, "birth_margin": 0.2}),
    ("score fusion, gate 0.2", {"fuse_score": True, "match_iou": 0.2}),
    ("part-aware similarity + completion", {"part_aware": True}),
    ("motion-consistent recovery", {"recover_motion": True}),
)


def score(set_name: str, tracker: str, scenes, reports, ms: float) -> dict:
    out = {"scenes": set_name, "tracker": tracker, **box_scores(scenes, reports),
           **hota(scene_sequences(scenes, reports))}
    tied = pooled_tied_scores(scenes, reports)
    out.update({"tied_idf1": tied["idf1"], "tied_switches": tied["id_switches"], "ids": tied["ids"],
                "persons": tied["persons"], "ms_per_frame": round(ms, 3)})
    return out


def run_set(set_name: str, seeds, tracker: str, options: dict | None = None, scenes=None) -> dict:
    """Run ``tracker`` on every scene of a set; pooled scores and the mean ms per frame."""
    scenes = scenes if scenes is not None else [SCENE_SETS[set_name](s) for s in seeds]
    reports, ms = run_reports(tracker, scenes, SET_FPS.get(set_name, 10.0), options)
    return score(set_name, tracker, scenes, reports, ms)


def run_reports(tracker: str, scenes, fps: float, options: dict | None = None) -> tuple[list, float]:
    """(per scene, the tracker's reports of every frame; mean ms per frame) of a fresh tracker per scene."""
    if tracker.startswith("boxmot-"):
        return boxmot_peers.run_peer(tracker, scenes, fps)
    reports, seconds, frames = [], 0.0, 0
    for scene in scenes:
        opts = dict(options or {})
        if tracker in ("ours", "before"):
            opts.setdefault("frame_rate", fps)
        trk = make_tracker(tracker, opts, fps=fps)
        rep = []
        t0 = time.perf_counter()
        for dets in scene.detections:
            rep.append(trk.update(dets))
        seconds += time.perf_counter() - t0
        frames += len(scene.detections)
        reports.append(rep)
    return reports, 1000.0 * seconds / max(frames, 1)


DEFAULT_TRACKERS = ("ours", "bytetrack", *boxmot_peers.PEERS)


def compare(seeds, sets=tuple(SCENE_SETS), trackers=DEFAULT_TRACKERS, log=None):
    rows = []
    for s in sets:
        scenes = [SCENE_SETS[s](seed) for seed in seeds]
        for t in trackers:
            if t.startswith("boxmot-") and not boxmot_peers.available():
                if log:
                    print(f"note: {t} skipped (no boxmot environment at {boxmot_peers.PYTHON})", file=log)
                continue
            rows.append(run_set(s, seeds, t, scenes=scenes))
            if log:
                print(markdown(rows[-1:], header=False), file=log, flush=True)
    return rows


def ablations(seeds, sets=("blobs", "ground")):
    """Rows: before; before + each change alone; all (ours); all minus each change."""
    rows = []
    for s in sets:
        scenes = [SCENE_SETS[s](seed) for seed in seeds]
        rows.append({**run_set(s, seeds, "before", scenes=scenes), "variant": "before"})
        for name, on in CHANGES:
            rows.append({**run_set(s, seeds, "before", on, scenes=scenes), "variant": f"before + {name}"})
        rows.append({**run_set(s, seeds, "ours", scenes=scenes), "variant": "ours (all)"})
        for name, on in CHANGES:
            off = {k: BEFORE.get(k) for k in on}
            rows.append({**run_set(s, seeds, "ours", off, scenes=scenes), "variant": f"ours - {name}"})
    return rows


COLUMNS = ("hota", "idf1", "mota", "id_switches", "false_positives", "missed", "assa", "deta", "tied_idf1",
           "tied_switches", "ids", "ms_per_frame")


def markdown(rows, first: str = "tracker", header: bool = True) -> str:
    head = ["scenes", first, *COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] if header else []
    for r in rows:
        vals = [r["scenes"], r.get(first, r["tracker"])]
        vals += [f"{r[c]:.3f}" if isinstance(r[c], float) and c != "ms_per_frame" else str(r[c]) for c in COLUMNS]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("n", nargs="?", type=int, default=5, help="seeded scenes per set")
    ap.add_argument("--first-seed", type=int, default=0, help="seeds first .. first + n - 1 (default 0)")
    ap.add_argument("mode", nargs="?", choices=["compare", "ablations"], default="compare")
    ap.add_argument("--sets", nargs="+", default=list(SCENE_SETS), choices=list(SCENE_SETS))
    ap.add_argument("--trackers", nargs="+", default=list(DEFAULT_TRACKERS))
    args = ap.parse_args(argv)
    if args.n < 1 or args.first_seed < 0:
        raise UsageError(f"n must be >= 1 and --first-seed >= 0, got {args.n}, {args.first_seed}")
    seeds = np.arange(args.first_seed, args.first_seed + args.n)
    if args.mode == "ablations":
        print(markdown(ablations(seeds, sets=args.sets), first="variant"))
    else:
        print(markdown(compare(seeds, args.sets, args.trackers, log=sys.stderr)))
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
