"""The tracker comparison on real pedestrian trajectories: a file in the ETH/UCY layout (``frame_id
pedestrian_id x y`` in metres, 2.5 rows a second) seen through the project's camera model at 10, 15 and 30
fps, with the detector model of ``bench.worlds.crowd``, scored like ``bench.track_compare``.

    python -m bench.track_real --trajectories biwi_hotel.txt [more files] [--fps 10 15 30] [--seeds 3]
                               [--trackers ours ...] [--per-file]

Without ``--trajectories`` it runs the social-force crowd of ``bench.worlds.crowd`` instead (the ``crowdF``
sets of ``bench.track_compare``). Each seed draws the detector's noise, misses and false detections anew on
the same trajectories; people's heights are drawn per seed too. The trajectories are linearly interpolated
between the annotated rows (0.4 s apart), so motion within 0.4 s is straight at constant speed: turns and
stops are as sharp as the annotation. Several files are pooled into one row per tracker and frame rate
(``realF``); ``--per-file`` adds a row per file (``realF:<file stem>``). Where such files come from and
which were used for the project's table: bench/README.md, tracking section.
"""
from __future__ import annotations

import sys
from pathlib import Path

from bench.track_compare import DEFAULT_TRACKERS, markdown, run_reports, score
from bench.tracking.boxmot_peers import available
from bench.worlds.crowd import crowd_scene, load_trajectories
from runtime.errors import CommandParser, guarded_main


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_real", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectories", nargs="+", help="ETH/UCY-layout files: frame_id pedestrian_id x y (metres)")
    ap.add_argument("--fps", nargs="+", type=float, default=[10.0, 15.0, 30.0])
    ap.add_argument("--seeds", type=int, default=3, help="detector draws per frame rate")
    ap.add_argument("--trackers", nargs="+", default=list(DEFAULT_TRACKERS))
    ap.add_argument("--per-file", action="store_true", help="also a row per trajectory file")
    args = ap.parse_args(argv)
    # HoeError (one line, exit 1) for a missing or malformed file, before any work
    files = {Path(p).stem: load_trajectories(p) for p in args.trajectories} if args.trajectories else {"": None}
    rows = []
    for fps in args.fps:
        name = f"{'real' if args.trajectories else 'crowd'}{fps:g}"
        scenes = {stem: [crowd_scene(s, fps, walkers=w) for s in range(args.seeds)] for stem, w in files.items()}
        pooled = [sc for v in scenes.values() for sc in v]
        for t in args.trackers:
            if t.startswith("boxmot-") and not available():
                print(f"note: {t} skipped (no boxmot environment)", file=sys.stderr)
                continue
            start = len(rows)
            reports, ms = run_reports(t, pooled, fps)
            rows.append(score(name, t, pooled, reports, ms))
            if args.per_file and len(files) > 1:
                k = 0
                for stem, v in scenes.items():
                    rows.append(score(f"{name}:{stem}", t, v, reports[k:k + len(v)], ms))
                    k += len(v)
            print(markdown(rows[start:], header=False), file=sys.stderr, flush=True)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(guarded_main(main))
