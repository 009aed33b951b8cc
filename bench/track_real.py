"""The tracker comparison on real pedestrian trajectories: a file in the ETH/UCY layout (``frame_id
pedestrian_id x y`` in metres, 2.5 rows a second) seen through the project's camera model at 10, 15 and 30
fps, with the detector model of ``bench.worlds.crowd``, scored like ``bench.track_compare``.

    python -m bench.track_real --trajectories biwi_hotel.txt [--fps 10 15 30] [--seeds 3] [--trackers ours ...]

Without ``--trajectories`` it runs the social-force crowd of ``bench.worlds.crowd`` instead (the ``crowdF``
sets of ``bench.track_compare``). Each seed draws the detector's noise, misses and false detections anew on
the same trajectories; people's heights are drawn per seed too. The trajectories are linearly interpolated
between the annotated rows (0.4 s apart), so motion within 0.4 s is straight at constant speed: turns and
stops are as sharp as the annotation.
"""
from __future__ import annotations

import sys

from bench.track_compare import DEFAULT_TRACKERS, SET_FPS, markdown, run_set
from bench.tracking.boxmot_peers import available
from bench.worlds.crowd import crowd_scene, load_trajectories
from runtime.errors import CommandParser, guarded_main


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_real", description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectories", help="ETH/UCY-layout file: frame_id pedestrian_id x y (metres)")
    ap.add_argument("--fps", nargs="+", type=float, default=[10.0, 15.0, 30.0])
    ap.add_argument("--seeds", type=int, default=3, help="detector draws per frame rate")
    ap.add_argument("--trackers", nargs="+", default=list(DEFAULT_TRACKERS))
    args = ap.parse_args(argv)
    walkers = load_trajectories(args.trajectories) if args.trajectories else None  # HoeError: one line, exit 1
    rows = []
    for fps in args.fps:
        name = f"{'real' if walkers else 'crowd'}{fps:g}"
        SET_FPS[name] = fps
        scenes = [crowd_scene(s, fps, walkers=walkers) for s in range(args.seeds)]
        for t in args.trackers:
            if t.startswith("boxmot-") and not available():
                print(f"note: {t} skipped (no boxmot environment)", file=sys.stderr)
                continue
            rows.append(run_set(name, range(args.seeds), t, scenes=scenes))
            print(markdown(rows[-1:], header=False), file=sys.stderr, flush=True)
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(guarded_main(main))
