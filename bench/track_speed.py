"""Tracker time per frame with N persons in view: ``python -m bench.track_speed [--frames 600] [--persons 5 20]``.

N (default 10) 40-120 px tall walkers cross a 960 px wide view and wrap around at its edges, so all N are in
view on every frame; each box gets 3 % edge noise, 5 % of the boxes are missed and one false detection in
three frames is added, scores 0.3-0.95 (both score stages and the recovery stage run). The tracker is
updated on every frame; the wall time of ``update`` alone is measured (mean, median, p95 over the frames
after a 50-frame warm-up) and the thread's CPU time (what the tracker costs when other processes share the
cores), with the same detections for ours, the tracker before issue 15, sv.ByteTrack and, when their
environment is there, boxmot's peers (``bench.tracking.boxmot_peers``: their mean wall time per ``update``, timed
inside their own process, all frames).
"""
from __future__ import annotations

import time

import numpy as np

from bench.tracking.boxmot_peers import LAST_CPU_MS, PEERS, available, run_peer
from bench.tracking.peers import make_tracker
from bench.worlds.blobs import Scene
from runtime.errors import CommandParser, guarded_main
from runtime.types import Detections


def ten_walkers(frames: int, seed: int = 0, n: int = 10) -> list[Detections]:
    rng = np.random.default_rng(seed)
    h = rng.uniform(40, 120, n)
    w = 0.38 * h
    x0 = rng.uniform(0, 960, n)
    y0 = rng.uniform(60, 400, n)
    v = rng.choice([-1, 1], n) * rng.uniform(0.04, 0.1, n) * h
    out = []
    for f in range(frames):
        x = (x0 + v * f) % 960.0
        boxes = np.stack([x, y0, x + w, y0 + h], axis=1) + rng.normal(0, 0.03, (n, 4)) * h[:, None]
        scores = rng.uniform(0.3, 0.95, n)
        keep = rng.random(n) > 0.05
        boxes, scores = boxes[keep], scores[keep]
        if rng.random() < 1 / 3:
            fh = rng.uniform(40, 120)
            fx, fy = rng.uniform(0, 900), rng.uniform(60, 400)
            boxes = np.vstack([boxes, [fx, fy, fx + 0.4 * fh, fy + fh]])
            scores = np.append(scores, rng.uniform(0.3, 0.8))
        order = np.argsort(-scores)
        out.append(Detections(boxes[order], scores[order]))
    return out


def time_tracker(name: str, per_frame: list[Detections], warmup: int = 50) -> dict:
    trk = make_tracker(name)
    ms, cpu = [], []
    for f, dets in enumerate(per_frame):
        t0, c0 = time.perf_counter(), time.thread_time()
        trk.update(dets)
        if f >= warmup:
            ms.append(1000.0 * (time.perf_counter() - t0))
            cpu.append(1000.0 * (time.thread_time() - c0))
    ms, cpu = np.asarray(ms), np.asarray(cpu)
    return {"tracker": name, "mean": round(float(ms.mean()), 3), "median": round(float(np.median(ms)), 3),
            "p95": round(float(np.percentile(ms, 95)), 3), "cpu_mean": round(float(cpu.mean()), 3)}


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_speed", description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--persons", type=int, nargs="+", default=[10])
    ap.add_argument("--peers", nargs="*", default=list(PEERS), help="boxmot peers to time as well")
    args = ap.parse_args(argv)
    for n in args.persons:
        per_frame = ten_walkers(args.frames, n=n)
        print(f"{n} persons:")
        for name in ("ours", "before", "bytetrack"):
            try:
                r = time_tracker(name, per_frame)
            except Exception as e:  # a peer that is not installed
                print(f"  {name}: skipped ({e})")
                continue
            print(f"  {r['tracker']:22s} ms/frame wall mean {r['mean']:.3f}  median {r['median']:.3f}  p95 "
                  f"{r['p95']:.3f}  | CPU (this thread) mean {r['cpu_mean']:.3f}")
        for name in args.peers if available() else []:
            scene = Scene(per_frame, [[]] * len(per_frame), [[]] * len(per_frame), [np.zeros((0, 4))] * len(per_frame))
            _, ms = run_peer(name, [scene], 10.0)
            print(f"  {name:22s} ms/frame wall mean {ms:.3f}  | CPU (its thread) mean {LAST_CPU_MS[name]:.3f} "
                  "(timed in its own process)")
    return 0


if __name__ == "__main__":
    raise SystemExit(guarded_main(main))
