"""Where a tracker's identity switches come from: every switch of the detection-tied view, with the stage that
made it and what happened to the ids involved.

    python -m bench.track_diagnose [--sets crowd30 ...] [--seeds 100 101 102] [--trackers ours boxmot-botsort]
                                   [--set-option key=value ...] [--list]

A switch (as in ``bench.tracking.score.tied_scores``): person k is reported under id B on a frame after
being reported under id A != B. Each is put in one kind by what B was before:

- ``new``: B was never on anybody before (a new track took k over: the old one was lost or removed);
- ``swap``: B was last on another person m (B jumped from m to k);
- ``back``: B was k's own earlier id (an id given back after a detour).

For ours, each switch also names the matching stage of ``Tracker.update`` that gave k's detection to B
(``runtime.track.tracker.STAGES``; ``birth`` for a new id confirmed from a tentative track) and whether the
match used a part hypothesis (``part``) or the full box. ``gap`` counts the frames k went unreported before
the switch (1: reported on the frame before). The summary counts switches per set, kind, stage, part and gap
(1, 2-5, 6+ frames); ``--list`` prints every switch. Scenes are those of ``bench.track_compare``; tune on
seeds other than the reported ones (0-4), e.g. the default 100-104.
"""
from __future__ import annotations

import sys
from collections import Counter

import numpy as np

from bench.track_compare import SCENE_SETS, SET_FPS
from bench.tracking import boxmot_peers
from bench.tracking.peers import make_tracker
from runtime.errors import CommandParser, UsageError, guarded_main
from runtime.track.cost import FULL


def tied_owner(dets, owners, box) -> object:
    """The owner of the detection whose box is ``box`` (None for clutter or no such detection)."""
    hit = np.flatnonzero(np.all(dets.boxes == np.asarray(box, np.float32), axis=1))
    return owners[int(hit[0])] if len(hit) else None


def switch_events(scene, reports, stages=None) -> list[dict]:
    """Every switch of the tied view (module docstring). ``stages[f]``: {id: (stage, hypothesis)} of frame f
    (ours), or None."""
    last_id: dict = {}  # person -> (id, frame)
    last_on: dict = {}  # id -> person it was last on
    born: dict = {}  # id -> first frame reported
    out = []
    for f, (dets, own, tracks) in enumerate(zip(scene.detections, scene.owners, reports)):
        for t in tracks:
            born.setdefault(t.id, f)
            k = tied_owner(dets, own, t.box)
            if k is None:
                continue
            if k in last_id and last_id[k][0] != t.id:
                a, fa = last_id[k]
                prev = last_on.get(t.id)
                kind = "new" if prev is None else ("back" if prev == k else "swap")
                stage, hyp = (stages[f].get(t.id, ("?", FULL)) if stages else ("-", FULL))
                if stage == "tentative":
                    stage = "birth"
                out.append({"frame": f, "person": k, "old": a, "new": t.id, "kind": kind, "stage": stage,
                            "part": hyp != FULL, "gap": f - fa, "from": prev, "age_new": f - born[t.id]})
            last_id[k] = (t.id, f)
            last_on[t.id] = k
    return out


def run_ours(scene, fps: float, options: dict):
    trk = make_tracker("ours", {"frame_rate": fps, **options}, fps=fps)
    reports, stages = [], []
    for dets in scene.detections:
        reports.append(trk.update(dets))
        stages.append({i: (st, h) for i, _, st, h in trk.last_matches if i is not None})
    return reports, stages


def gap_bin(g: int) -> str:
    return "1" if g <= 1 else ("2-5" if g <= 5 else "6+")


def summarise(events: list[dict]) -> dict:
    return {"switches": len(events),
            "kind": dict(Counter(e["kind"] for e in events)),
            "stage": dict(Counter(e["stage"] for e in events)),
            "part": sum(e["part"] for e in events),
            "gap": dict(Counter(gap_bin(e["gap"]) for e in events)),
            "kind x gap": dict(Counter(f"{e['kind']}/{gap_bin(e['gap'])}" for e in events)),
            "stage x kind": dict(Counter(f"{e['stage']}/{e['kind']}" for e in events))}


def diagnose(set_name: str, seeds, tracker: str, options: dict | None = None) -> list[dict]:
    scenes = [SCENE_SETS[set_name](int(s)) for s in seeds]
    fps = SET_FPS[set_name]
    events = []
    if tracker.startswith("boxmot-"):
        reports, _ = boxmot_peers.run_peer(tracker, scenes, fps)
        for s, (scene, rep) in zip(seeds, zip(scenes, reports)):
            events += [{**e, "seed": int(s)} for e in switch_events(scene, rep)]
        return events
    for s, scene in zip(seeds, scenes):
        rep, stages = run_ours(scene, fps, options or {})
        events += [{**e, "seed": int(s)} for e in switch_events(scene, rep, stages)]
    return events


def parse_options(items) -> dict:
    out = {}
    for item in items or []:
        key, sep, val = item.partition("=")
        if not sep:
            raise UsageError(f"--set-option takes key=value, got {item!r}")
        out[key] = {"true": True, "false": False}.get(val.lower(), None)
        if out[key] is None:
            out[key] = float(val) if any(ch in val for ch in ".e") else int(val)
    return out


def main(argv=None) -> int:
    ap = CommandParser(prog="python -m bench.track_diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", nargs="+", default=["crowd30"], choices=list(SCENE_SETS))
    ap.add_argument("--seeds", nargs="+", type=int, default=list(range(100, 105)))
    ap.add_argument("--trackers", nargs="+", default=["ours"])
    ap.add_argument("--set-option", nargs="*", default=[], help="ours' settings, key=value")
    ap.add_argument("--list", action="store_true", help="print every switch")
    args = ap.parse_args(argv)
    options = parse_options(args.set_option)
    for s in args.sets:
        for t in args.trackers:
            events = diagnose(s, args.seeds, t, options if t == "ours" else None)
            print(f"{s} {t}: {summarise(events)}")
            if args.list:
                for e in events:
                    print("   ", e)
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
