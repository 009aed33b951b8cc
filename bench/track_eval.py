"""Tracker-only evaluation: unique IDs, track lengths, fragmentations, jumps, ms per frame on a boxes file;
IDF1 and ID switches on seeded synthetic scenes with ground truth.

    python -m bench.track_eval --boxes boxes.jsonl [--video vtest.avi] [--json report.json]
    python -m bench.track_eval --synthetic 20        # seeded scenes with ground truth: IDF1, ID switches
    python -m bench.track_eval --synthetic 20 --compare     # both scene sets, ours vs ByteTrack (motmetrics)
    python -m bench.track_eval --synthetic 20 --ablations   # each change of issue 15 alone, and without

Runs ``runtime.track.tracker.Tracker`` alone (no HOE model, no detector) over a ``hoe-infer --boxes`` JSON-lines
file, frame by frame exactly as the Pipeline drives it (``update`` on detector frames, ``propagate`` on the
frames in between when ``--detect-every`` > 1), and reports what a viewer of the output would see. There is
no ground truth, so ID quality is judged by proxies:

- unique IDs: every id the tracker reported at least once (fewer is better for a fixed scene);
- track lengths: for each id, ``last reported frame - first reported frame + 1``, summarised and binned;
- fragmentations: the heuristic for "one person, two ids". Precisely: a track A *ends* at ``e_A``, its last
  reported frame, when ``e_A`` is before the last frame of the sequence; a track B *starts* at ``s_B``, its
  first reported frame. (A, B) is a candidate when ``0 < s_B - e_A <= max_gap`` and the distance between the
  centre of A's box at ``e_A`` and the centre of B's box at ``s_B`` is ``<= max_dist`` pixels. Candidates are
  paired one-to-one (each ending and each start used at most once), smallest gap first, then smallest
  distance; the number of pairs is the fragmentation count. A pair with a ``--cut`` frame ``c`` (the first
  frame after a splice in the video) in ``e_A < c <= s_B`` is counted apart as ``at_cut``: a jump in the
  footage is not the tracker's fault;
- jumps: the counter-check, since fewer fragmentations can also come from gluing two persons together.
  A jump is a step between two consecutive reports of one id (frames f1 < f2) where the box centre moved
  more than ``jump_ratio`` times the mean box height of the two (default 0.5; a walker moves about 0.1
  heights per frame at 10 fps, so a real person rarely jumps even after a few missed frames, while an id
  taken over by another person often does). Blind spot: the tracker's recovery stage only accepts pairs
  within 0.5 heights (or overlapping), so its own mistakes stay under the default ratio; ``--synthetic``
  measures those;
- tracker time: wall milliseconds per ``update``/``propagate`` call (mean, p95, max).

``--synthetic N`` is the ground-truth counterpart (no fewer-ids-at-any-price): the first N seeded scenes of
``bench.worlds.blobs`` (walkers in a band as background subtraction sees them: hidden people, misses,
merged blobs, upper-body and legs boxes, narrow distant people), scored detection-tied
(``bench.tracking.score.tied_scores``: IDF1 on single-owner boxes, ID switches, glued ids). With
``--compare`` it runs both scene sets (``bench.worlds.ground`` is the second, built on another camera
model) through ours, the tracker before issue 15 and two ByteTrack packages, scored box-level with
motmetrics as well (``bench.track_compare``); ``--ablations`` runs each change of issue 15 alone and the
whole without each. Those two need the ``bench`` extra (bench/README.md, tracking section).

``--video`` only supplies the frame count (frames after the last line of the boxes file are empty frames,
they still age the tracks) and the frame rate; the video is not decoded. The tracker options of the CLI
are passed to ``Tracker`` unchanged, so two settings can be compared on the same boxes.
"""
from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from bench.tracking.score import tied_scores
from bench.worlds.blobs import blob_scene
from runtime.detect.boxes import ExternalBoxes
from runtime.errors import CommandParser, HoeError, guarded_main
from runtime.io.sources import video_frame_count
from runtime.track.tracker import Tracker, TrackerConfig
from runtime.types import Detections

LENGTH_BINS = ((1, 1), (2, 4), (5, 9), (10, 49), (50, 99), (100, None))  # inclusive frame ranges


@dataclass
class TrackSpan:
    """Where one id was reported: first/last reported frame, its box there, frames reported."""

    id: int
    first_frame: int
    last_frame: int
    first_box: list[float]
    last_box: list[float]
    reported: int = 1
    jumps: list[tuple[int, int, float]] = field(default_factory=list)  # (f1, f2, distance / height)

    @property
    def length(self) -> int:
        return self.last_frame - self.first_frame + 1


@dataclass
class Fragmentation:
    """Track ``ended_id`` ended at ``end_frame``; ``new_id`` started ``gap`` frames later, ``distance_px``
    away (box centres); ``at_cut``: a splice of the video lies between the two."""

    ended_id: int
    new_id: int
    end_frame: int
    start_frame: int
    gap: int
    distance_px: float
    at_cut: bool


@dataclass
class EvalReport:
    """Everything ``track_eval`` measures on one boxes file (see the module docstring)."""

    frames: int
    detections: int  # boxes in the file
    reported: int  # (id, frame) reports of the tracker
    unique_ids: int
    length: dict[str, float]  # min, p25, median, mean, p75, max of the track lengths (frames)
    length_bins: dict[str, int]  # "1", "2-4", ..., "100+": tracks per length bin
    fragmentations: int  # all pairs
    fragmentations_at_cut: int  # pairs across a --cut frame
    fragmentations_excl_cut: int
    jumps: int  # steps of one id longer than jump_ratio box heights (see the module docstring)
    ms_per_frame: dict[str, float]  # mean, p95, max tracker wall time per frame
    settings: dict = field(default_factory=dict)  # max_gap, max_dist, detect_every, cuts, tracker options
    pairs: list[Fragmentation] = field(default_factory=list)
    jump_list: list[tuple[int, int, int, float]] = field(default_factory=list)  # (id, f1, f2, step)


def run_tracker(per_frame: list[Detections], tracker: Tracker, detect_every: int = 1):
    """Drive ``tracker`` like the Pipeline does. Returns (reports, seconds): ``reports[f]`` is the list of
    Tracks reported at frame f, ``seconds[f]`` the wall time of that frame's tracker call."""
    reports, seconds = [], []
    for f, dets in enumerate(per_frame):
        t0 = time.perf_counter()
        out = tracker.update(dets) if f % detect_every == 0 else tracker.propagate()
        seconds.append(time.perf_counter() - t0)
        reports.append(out)
    return reports, np.asarray(seconds, dtype=np.float64)


def _centre(box) -> np.ndarray:
    return np.array([0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])], dtype=np.float64)


def spans_from_reports(reports, jump_ratio: float = 0.5) -> dict[int, TrackSpan]:
    """First/last reported frame and box of every id in ``reports`` (a list of per-frame Track lists), and
    its jumps (steps longer than ``jump_ratio`` box heights, see the module docstring)."""
    spans: dict[int, TrackSpan] = {}
    for f, tracks in enumerate(reports):
        for t in tracks:
            box = [float(v) for v in t.box]
            s = spans.get(t.id)
            if s is None:
                spans[t.id] = TrackSpan(t.id, f, f, box, box)
                continue
            h = 0.5 * ((box[3] - box[1]) + (s.last_box[3] - s.last_box[1]))
            step = float(np.linalg.norm(_centre(box) - _centre(s.last_box))) / max(h, 1e-6)
            if step > jump_ratio:
                s.jumps.append((s.last_frame, f, round(step, 2)))
            s.last_frame, s.last_box = f, box
            s.reported += 1
    return spans


def find_fragmentations(spans: dict[int, TrackSpan], n_frames: int, max_gap: int = 10, max_dist: float = 40.0,
                        cuts: tuple[int, ...] = ()) -> list[Fragmentation]:
    """The one-to-one (ended track, new track) pairs of the module docstring's definition, ordered by the
    ending frame."""
    ended = [s for s in spans.values() if s.last_frame < n_frames - 1]
    cands = []
    for a in ended:
        ca = _centre(a.last_box)
        for b in spans.values():
            gap = b.first_frame - a.last_frame
            if b.id == a.id or not 0 < gap <= max_gap:
                continue
            d = float(np.linalg.norm(_centre(b.first_box) - ca))
            if d <= max_dist:
                cands.append((gap, d, a, b))
    cands.sort(key=lambda c: (c[0], c[1], c[2].id, c[3].id))
    used_a, used_b, out = set(), set(), []
    for gap, d, a, b in cands:
        if a.id in used_a or b.id in used_b:
            continue
        used_a.add(a.id)
        used_b.add(b.id)
        at_cut = any(a.last_frame < c <= b.first_frame for c in cuts)
        out.append(Fragmentation(a.id, b.id, a.last_frame, b.first_frame, gap, round(d, 1), at_cut))
    return sorted(out, key=lambda p: (p.end_frame, p.ended_id))


def length_summary(spans: dict[int, TrackSpan]) -> tuple[dict[str, float], dict[str, int]]:
    lengths = np.array([s.length for s in spans.values()], dtype=np.float64)
    if len(lengths) == 0:
        stats = dict.fromkeys(("min", "p25", "median", "mean", "p75", "max"), 0.0)
    else:
        p = np.percentile(lengths, [25, 50, 75])
        stats = {"min": float(lengths.min()), "p25": float(p[0]), "median": float(p[1]),
                 "mean": round(float(lengths.mean()), 1), "p75": float(p[2]), "max": float(lengths.max())}
    bins = {}
    for lo, hi in LENGTH_BINS:
        name = f"{lo}+" if hi is None else (str(lo) if lo == hi else f"{lo}-{hi}")
        bins[name] = int(np.sum((lengths >= lo) & (lengths <= (np.inf if hi is None else hi))))
    return stats, bins


def evaluate(per_frame: list[Detections], tracker: Tracker, detect_every: int = 1, max_gap: int = 10,
             max_dist: float = 40.0, cuts: tuple[int, ...] = (), jump_ratio: float = 0.5) -> EvalReport:
    """Run the tracker over ``per_frame`` and measure it (see the module docstring)."""
    reports, seconds = run_tracker(per_frame, tracker, detect_every)
    spans = spans_from_reports(reports, jump_ratio)
    pairs = find_fragmentations(spans, len(per_frame), max_gap, max_dist, cuts)
    stats, bins = length_summary(spans)
    at_cut = sum(p.at_cut for p in pairs)
    ms = 1000.0 * seconds if len(seconds) else np.zeros(1)
    return EvalReport(
        frames=len(per_frame), detections=int(sum(len(d) for d in per_frame)),
        reported=int(sum(len(r) for r in reports)), unique_ids=len(spans), length=stats, length_bins=bins,
        fragmentations=len(pairs), fragmentations_at_cut=at_cut, fragmentations_excl_cut=len(pairs) - at_cut,
        jumps=sum(len(s.jumps) for s in spans.values()),
        ms_per_frame={"mean": round(float(ms.mean()), 3), "p95": round(float(np.percentile(ms, 95)), 3),
                      "max": round(float(ms.max()), 3)},
        settings={"max_gap": max_gap, "max_dist": max_dist, "detect_every": detect_every, "cuts": list(cuts),
                  "jump_ratio": jump_ratio},
        pairs=pairs, jump_list=sorted((s.id, *j) for s in spans.values() for j in s.jumps))


def synthetic_scene(seed: int):
    """Scene set 1 (``bench.worlds.blobs.blob_scene``) as (per-frame Detections, per-frame owners)."""
    scene = blob_scene(seed)
    return scene.detections, scene.owners


identity_scores = tied_scores  # the detection-tied scores, bench.tracking.score


def evaluate_synthetic(seeds, options: dict) -> dict:
    """Run a fresh Tracker(**options) on each seeded scene; summed counts and the IDF1 of all scenes
    pooled (2 * total IDTP / total boxes)."""
    idtp = boxes = 0.0
    out = {"scenes": 0, "persons": 0, "ids": 0, "id_switches": 0, "glued_ids": 0}
    for seed in seeds:
        per_frame, owners = synthetic_scene(seed)
        reports, _ = run_tracker(per_frame, Tracker(**options))
        sc = identity_scores(per_frame, owners, reports)
        idtp += sc.idtp
        boxes += sc.boxes
        out["scenes"] += 1
        for key in ("persons", "ids", "id_switches", "glued_ids"):
            out[key] += getattr(sc, key)
    out["idf1"] = round(2.0 * idtp / boxes, 4) if boxes else 1.0
    return out


def _tracker_options(args) -> dict:
    """The Tracker keyword arguments given on the command line (only those the Tracker accepts)."""
    accepted = TrackerConfig.field_names()
    out = {}
    for kv in args.opt or []:
        key, sep, value = kv.partition("=")
        if not sep or key not in accepted:
            raise HoeError(f"--opt {kv!r}: expected NAME=VALUE with NAME one of {', '.join(accepted)}")
        try:
            out[key] = json.loads(value) if value not in ("True", "False") else value == "True"
        except json.JSONDecodeError:
            try:
                out[key] = float(value)  # "inf"
            except ValueError:
                raise HoeError(f"--opt {kv!r}: the value must be a number or True/False") from None
    return out


def format_report(r: EvalReport, fps: float | None = None) -> str:
    lines = [f"frames {r.frames}, detections {r.detections}, reported {r.reported} "
             f"({r.reported / max(r.detections, 1):.1%} of detections)",
             f"unique ids {r.unique_ids}",
             "track length (frames): " + ", ".join(f"{k} {v:g}" for k, v in r.length.items()),
             "tracks by length: " + ", ".join(f"{k}: {v}" for k, v in r.length_bins.items()),
             f"fragmentations (gap <= {r.settings['max_gap']} frames, <= {r.settings['max_dist']:g} px): "
             f"{r.fragmentations} ({r.fragmentations_at_cut} at a cut, {r.fragmentations_excl_cut} elsewhere)",
             f"jumps (> {r.settings['jump_ratio']:g} box heights between reports of one id): {r.jumps}",
             f"tracker ms/frame: mean {r.ms_per_frame['mean']:.3f}, p95 {r.ms_per_frame['p95']:.3f}, "
             f"max {r.ms_per_frame['max']:.3f}"]
    if fps:
        lines.insert(1, f"duration {r.frames / fps:.1f} s at {fps:g} fps")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = CommandParser(prog="python -m bench.track_eval", description=__doc__.split("\n\n")[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--boxes", help="JSON lines in the hoe-infer --boxes format")
    src.add_argument("--synthetic", type=int, metavar="N", help="N seeded ground-truth scenes instead")
    ap.add_argument("--compare", action="store_true",
                    help="with --synthetic: both scene sets, ours vs before vs ByteTrack, motmetrics scores")
    ap.add_argument("--ablations", action="store_true",
                    help="with --synthetic: each change of issue 15 alone, and all but each")
    ap.add_argument("--video", help="the video the boxes belong to (frame count and fps only)")
    ap.add_argument("--json", help="write the full report (with every fragmentation pair) here")
    ap.add_argument("--max-gap", type=int, default=10, help="fragmentation: frames between end and start")
    ap.add_argument("--max-dist", type=float, default=40.0, help="fragmentation: px between box centres")
    ap.add_argument("--jump-ratio", type=float, default=0.5, help="jump: centre step / box height")
    ap.add_argument("--cut", type=int, action="append", default=[],
                    help="first frame after a splice in the video (repeatable)")
    ap.add_argument("--detect-every", type=int, default=1, help="propagate the tracker between detections")
    ap.add_argument("--opt", action="append", metavar="NAME=VALUE",
                    help="a Tracker keyword argument, e.g. --opt match_iou=0.3 (repeatable)")
    ap.add_argument("--pairs", action="store_true", help="print every fragmentation pair")
    args = ap.parse_args(argv)
    try:
        if args.detect_every < 1 or args.max_gap < 1 or args.max_dist < 0:
            raise HoeError("--detect-every and --max-gap must be >= 1 and --max-dist >= 0")
        options = _tracker_options(args)
        Tracker(**options)  # bad values fail here, before any work
        if args.synthetic is not None:
            if args.synthetic < 1:
                raise HoeError(f"--synthetic needs at least 1 scene, got {args.synthetic}")
            if args.compare or args.ablations:
                from bench.track_compare import ablations, compare, markdown

                rows = ablations(range(args.synthetic)) if args.ablations else compare(
                    range(args.synthetic), ("blobs", "ground"), ("ours", "before", "bytetrack", "bytetrack-rf"))
                print(markdown(rows, first="variant" if args.ablations else "tracker"))
                return 0
            res = evaluate_synthetic(range(args.synthetic), options)
            print(f"synthetic: {res['scenes']} scenes, {res['persons']} persons, {res['ids']} ids, IDF1 "
                  f"{res['idf1']:.3f}, id switches {res['id_switches']}, glued ids {res['glued_ids']}")
            if args.json:
                with open(args.json, "w", encoding="utf-8") as f:
                    json.dump({"synthetic": res, "tracker": options}, f, indent=1)
            return 0
        boxes = ExternalBoxes(args.boxes)
        n_frames = (max(boxes.frames) + 1) if len(boxes) else 0
        fps = None
        if args.video:
            count, fps = video_frame_count(args.video)
            n_frames = max(n_frames, count)
        tracker = Tracker(**options)
    except (HoeError, ValueError, TypeError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    per_frame = [boxes.for_frame(i) for i in range(n_frames)]
    report = evaluate(per_frame, tracker, args.detect_every, args.max_gap, args.max_dist, tuple(args.cut),
                      args.jump_ratio)
    report.settings["tracker"] = options
    print(format_report(report, fps))
    if args.pairs:
        for p in report.pairs:
            print(f"  id {p.ended_id} ends {p.end_frame} -> id {p.new_id} starts {p.start_frame} "
                  f"(gap {p.gap}, {p.distance_px:.1f} px{', at cut' if p.at_cut else ''})")
        for tid, f1, f2, step in report.jump_list:
            print(f"  id {tid} jumps {step:.2f} box heights from frame {f1} to {f2}")
    if args.json:
        try:
            with open(args.json, "w", encoding="utf-8") as f:
                json.dump(asdict(report), f, indent=1)
        except OSError as e:
            print(f"error: cannot write {args.json}: {e}", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(guarded_main(main))
