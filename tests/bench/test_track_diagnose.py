"""bench.track_diagnose: the kinds of id switches on hand-written reports, and the stage names the tracker gives
its matches."""
from __future__ import annotations

import numpy as np

from bench.track_diagnose import parse_options, summarise, switch_events
from bench.worlds.blobs import Scene
from runtime.track.tracker import STAGES, Tracker
from runtime.types import Detections, Track

P = np.array([[0, 0, 10, 20], [50, 0, 60, 20]], np.float32)  # person 0's and person 1's detection, every frame


def scene(frames: int) -> Scene:
    dets = [Detections(P.copy(), np.full(2, 0.9, np.float32)) for _ in range(frames)]
    return Scene(dets, [[0, 1]] * frames, [[0, 1]] * frames, [P.astype(np.float64)] * frames)


def report(*pairs):
    """Tracks (id, person) of one frame: the track reports that person's detection box."""
    return [Track(id=i, box=P[k].copy(), score=0.9) for i, k in pairs]


def test_switch_kinds_by_hand():
    # frame: person 0's id, person 1's id
    # 0: 1, 2   1: 1, 2   2: 2, 1 (two swaps)   3: 2, -   4: 1, 3 (person 0 takes id 1 again, but id 1 was
    # last on person 1: a swap; person 1 gets a never-seen id after 2 unreported frames: new)
    reps = [report((1, 0), (2, 1)), report((1, 0), (2, 1)), report((2, 0), (1, 1)), report((2, 0)),
            report((1, 0), (3, 1))]
    ev = switch_events(scene(5), reps)
    got = [(e["frame"], e["person"], e["old"], e["new"], e["kind"], e["gap"]) for e in ev]
    assert got == [(2, 0, 1, 2, "swap", 1), (2, 1, 2, 1, "swap", 1), (4, 0, 2, 1, "swap", 1),
                   (4, 1, 1, 3, "new", 2)]
    # frame 4 as 1, 2 again: both swaps; a person's own earlier id, not worn by anybody since, is "back"
    reps[4] = report((1, 0), (2, 1))
    ev = switch_events(scene(5), reps)
    assert [(e["person"], e["new"], e["kind"]) for e in ev][2:] == [(0, 1, "swap"), (1, 2, "swap")]
    reps = [report((1, 0)), report((2, 0)), report((1, 0))]
    assert [e["kind"] for e in switch_events(scene(3), reps)] == ["new", "back"]
    s = summarise(switch_events(scene(3), reps))
    assert s["switches"] == 2 and s["kind"] == {"new": 1, "back": 1} and s["gap"] == {"1": 2}


def test_tracker_names_the_stage_of_each_match():
    trk = Tracker(min_hits=2)
    d = Detections(P[:1].copy(), np.array([0.9], np.float32))
    trk.update(d)
    assert trk.last_matches == []  # a birth is no match
    trk.update(d)
    assert trk.last_matches == [(1, 0, "tentative", 0)]  # confirmed by its second match: id 1
    trk.update(Detections(P[:1].copy(), np.array([0.3], np.float32)))
    assert trk.last_matches == [(1, 0, "low", 0)]
    trk.update(d)
    assert trk.last_matches == [(1, 0, "high", 0)] and set(STAGES) == {"high", "low", "recovery", "tentative"}
    assert parse_options(["lost_cost=0.3", "low_lost=false", "max_misses=13"]) == {
        "lost_cost": 0.3, "low_lost": False, "max_misses": 13}
