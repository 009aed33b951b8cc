"""bench.track_eval: the fragmentation / jump / length definitions on hand-built reports, IDF1 and id
switches on hand-counted sequences, the CLI on a small boxes file; bench.bg_boxes' wide-blob split on
hand-drawn masks (its end-to-end test on a generated video is in test_cli.py)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from bench.bg_boxes import blob_boxes, split_wide_blob
from bench.track_eval import (
    TrackSpan,
    evaluate_synthetic,
    find_fragmentations,
    identity_scores,
    length_summary,
    main,
    run_tracker,
    spans_from_reports,
    synthetic_scene,
)
from runtime.track.tracker import Tracker
from runtime.types import Detections, Track

PLAIN = [a for kv in ("recover_max_misses=0", "max_coast=inf", "min_hits=1", "birth_margin=0", "match_iou=0.3",
                      "fuse_score=False", "part_aware=False", "recover_motion=False",
                      "max_misses=30", "recover_dist=0.5") for a in ("--opt", kv)]  # before issue 15, no recovery


def span(i, first, last, first_box, last_box=None):
    return TrackSpan(i, first, last, list(first_box), list(last_box or first_box))


# ------------------------------------------------------------------------ definitions


def test_fragmentation_definition():
    b = [100, 100, 120, 160]  # centre (110, 130)
    spans = {s.id: s for s in [
        span(1, 0, 10, b),  # ends at 10 ...
        span(2, 13, 30, [130, 100, 150, 160]),  # ... 3 frames later, 30 px away: a candidate with 1
        span(3, 12, 40, [100, 100, 120, 200]),  # 2 frames after 1, 20 px (centre y 150): closer in time
        span(4, 41, 50, [100, 100, 120, 160]),  # 1 frame after 3 ended, 20 px from 3's box
        span(5, 52, 60, [300, 300, 320, 360]),  # far from everything before it
        span(6, 61, 99, [300, 300, 320, 360]),  # gap 1 after 5, 0 px, runs to the last frame (99)
        span(7, 71, 80, [300, 300, 320, 360]),  # starts 11 frames after 5 ended: gap > 10
    ]}
    pairs = find_fragmentations(spans, n_frames=100, max_gap=10, max_dist=40.0, cuts=(45,))
    got = [(p.ended_id, p.new_id, p.gap, p.distance_px, p.at_cut) for p in pairs]
    # 1 -> 3 (gap 2) wins over 1 -> 2 (gap 3): one-to-one, smallest gap first; 2 is then no pair (nothing
    # starts within 10 frames after 30); the cut at 45 is not in (40, 41], so 3 -> 4 is not at a cut
    assert got == [(1, 3, 2, 20.0, False), (3, 4, 1, 20.0, False), (5, 6, 1, 0.0, False)]
    pairs = find_fragmentations(spans, n_frames=100, cuts=(41,))
    assert [p.at_cut for p in pairs] == [False, True, False]
    # a track that ends on the last frame has not ended; a shorter distance gate drops the 20 px pairs
    assert [(p.ended_id, p.new_id) for p in find_fragmentations(spans, 100, max_dist=10.0)] == [(5, 6)]
    assert find_fragmentations({6: spans[6], 7: spans[7]}, 100) == []


def test_spans_lengths_and_jumps_from_reports():
    def tr(i, x, h=100):
        return Track(id=i, box=np.array([x, 0, x + 40, h], np.float32), score=1.0)
    reports = [[tr(1, 0)], [tr(1, 10)], [], [tr(1, 70), tr(2, 300)], [tr(2, 330, h=50)]]
    spans = spans_from_reports(reports, jump_ratio=0.5)
    assert (spans[1].first_frame, spans[1].last_frame, spans[1].reported, spans[1].length) == (0, 3, 3, 4)
    # id 1: 10 px then 60 px over height 100 -> 0.6 > 0.5 is a jump; id 2: centre (320, 50) -> (350, 25),
    # hypot(30, 25) = 39.05 over the mean height 75 = 0.52 -> a jump
    assert spans[1].jumps == [(1, 3, 0.6)]
    assert spans[2].jumps == [(3, 4, round(np.hypot(30, 25) / 75, 2))]
    assert spans[2].last_box == [330.0, 0.0, 370.0, 50.0]
    stats, bins = length_summary({1: spans[1], 2: spans[2]})  # lengths 4 and 2
    assert stats == {"min": 2.0, "p25": 2.5, "median": 3.0, "mean": 3.0, "p75": 3.5, "max": 4.0}
    assert bins == {"1": 0, "2-4": 2, "5-9": 0, "10-49": 0, "50-99": 0, "100+": 0}


def test_run_tracker_detects_every_kth_frame():
    class Counting(Tracker):
        calls: list

        def update(self, dets):
            self.calls.append("u")
            return super().update(dets)

        def propagate(self):
            self.calls.append("p")
            return super().propagate()

    t = Counting(min_hits=1)
    t.calls = []
    per = [Detections(np.array([[0, 0, 10, 30]], np.float32), np.array([0.9], np.float32))] * 7
    reports, seconds = run_tracker(per, t, detect_every=3)
    assert "".join(t.calls) == "uppuppu" and len(seconds) == 7 and (seconds >= 0).all()
    assert [len(r) for r in reports] == [1] * 7


def test_identity_scores_hand_counted():
    # person A in frames 0-3 always id 1; person B in frames 0-3 has ids 2, 2, 3, 3; a merged box
    # (owner None) in frame 4 carries id 1 and is ignored. Best one-to-one: A-1 (4) + B-2 or B-3 (2):
    # IDTP 6 of 8 ground-truth and 8 reported boxes: IDF1 = 12 / 16. One switch (B: 2 -> 3).
    boxes = {"A": [0, 0, 10, 30], "B": [50, 0, 60, 30], "AB": [0, 0, 60, 30]}
    per, owners, reports = [], [], []
    for f, b_id in enumerate([2, 2, 3, 3]):
        per.append(Detections(np.array([boxes["A"], boxes["B"]], np.float32), np.ones(2, np.float32)))
        owners.append(["A", "B"])
        reports.append([Track(1, np.array(boxes["A"], np.float32), 1.0),
                        Track(b_id, np.array(boxes["B"], np.float32), 1.0)])
    per.append(Detections(np.array([boxes["AB"]], np.float32), np.ones(1, np.float32)))
    owners.append([None])
    reports.append([Track(1, np.array(boxes["AB"], np.float32), 1.0)])
    sc = identity_scores(per, owners, reports)
    assert (sc.idf1, sc.idtp, sc.boxes, sc.id_switches, sc.glued_ids, sc.persons, sc.ids) == \
        (0.75, 6.0, 16, 1, 0, 2, 3)
    # now id 3 is B's in frame 2 but A's in frame 3 (A and B swap): glued, and A switches 1 -> 3
    reports[3] = [Track(3, np.array(boxes["A"], np.float32), 1.0), Track(2, np.array(boxes["B"], np.float32), 1.0)]
    sc = identity_scores(per, owners, reports)
    assert sc.glued_ids == 1 and sc.id_switches == 3  # B 2->3, A 1->3, B 3->2


def test_synthetic_scenes_are_seeded_and_the_new_tracker_beats_the_old_there():
    a, oa = synthetic_scene(3)
    b, ob = synthetic_scene(3)
    assert oa == ob and all(np.array_equal(x.boxes, y.boxes) for x, y in zip(a, b))
    assert any(None in own for own in oa) and sum(len(d) for d in a) > 500  # merged boxes, busy scene
    from bench.tracking.peers import BEFORE

    new = evaluate_synthetic(range(3), {})
    old = evaluate_synthetic(range(3), BEFORE)
    plain = evaluate_synthetic(range(3), {**BEFORE, "recover_max_misses": 0, "max_coast": float("inf")})
    assert new["persons"] == old["persons"] == plain["persons"] == 30
    assert old["idf1"] > plain["idf1"] + 0.03 and old["id_switches"] < plain["id_switches"]  # recovery
    assert new["idf1"] > old["idf1"] and new["id_switches"] < old["id_switches"]


# ------------------------------------------------------------------------ command line


def write_boxes(path, frames):
    with open(path, "w", encoding="utf-8") as f:
        for i, boxes in enumerate(frames):
            f.write(json.dumps({"frame": i, "boxes": boxes}) + "\n")
    return str(path)


def narrow_walker_file(tmp_path):
    """A 14 px wide person walking right, stopping, undetected for frames 10-12, then standing there;
    a second person far away all along (frames 0-19)."""
    frames = []
    for f in range(20):
        x = 300 + 3 * min(f, 9)
        person = [[x, 80, x + 14, 125, 0.9]] if not 10 <= f <= 12 else []
        frames.append(person + [[50, 300, 90, 400, 0.9]])
    return write_boxes(tmp_path / "b.jsonl", frames)


def test_cli_report_and_json(tmp_path, capsys):
    boxes = narrow_walker_file(tmp_path)
    out = tmp_path / "r.json"
    # with the recovery stage (an option since issue 26's fourth round) the walker keeps its id
    assert main(["--boxes", boxes, "--json", str(out), "--pairs", "--opt", "recover_max_misses=10"]) == 0
    text = capsys.readouterr().out
    assert "unique ids 2" in text and "fragmentations (gap <= 10 frames, <= 40 px): 0" in text
    r = json.loads(out.read_text())
    # each person's first box is not reported: a track is confirmed at its second match (min_hits 2)
    assert r["frames"] == 20 and r["detections"] == 37 and r["reported"] == 35 and r["unique_ids"] == 2
    assert r["length"]["max"] == 19.0 and r["pairs"] == []  # reported from frame 1 to 19
    # the plain two-stage tracker: the walker gets a second id 4 frames after its last report, 0 px away
    assert main(["--boxes", boxes, "--json", str(out), "--pairs"] + PLAIN) == 0
    text = capsys.readouterr().out
    assert "id 1 ends 9 -> id 3 starts 13 (gap 4, 0.0 px)" in text
    r = json.loads(out.read_text())
    assert r["unique_ids"] == 3 and r["fragmentations"] == 1 and r["settings"]["tracker"]["max_coast"] == float("inf")


def test_cli_counts_trailing_empty_frames_of_the_video(tmp_path, capsys, small_video):
    # small_video (conftest) has more frames than the boxes file: they are empty frames, still counted
    import cv2

    cap = cv2.VideoCapture(str(small_video))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    boxes = write_boxes(tmp_path / "b.jsonl", [[[0, 0, 10, 30]]])
    out = tmp_path / "r.json"
    assert main(["--boxes", boxes, "--video", str(small_video), "--json", str(out)]) == 0
    assert n > 1 and json.loads(out.read_text())["frames"] == n


@pytest.mark.parametrize("args, message", [
    (["--opt", "foo=1"], "expected NAME=VALUE with NAME one of"),
    (["--opt", "max_coast=far"], "must be a number"),
    (["--opt", "low_thr=0.9"], "low_thr <= high_thr"),
    (["--max-gap", "0"], "--max-gap must be >= 1"),
])
def test_cli_bad_options(tmp_path, capsys, args, message):
    boxes = write_boxes(tmp_path / "b.jsonl", [[]])
    assert main(["--boxes", boxes] + args) == 1
    assert message in capsys.readouterr().err


def test_cli_missing_boxes_file(tmp_path, capsys):
    assert main(["--boxes", str(tmp_path / "nope.jsonl")]) == 1
    assert "boxes file not found" in capsys.readouterr().err


# ------------------------------------------------------------------------ bench.bg_boxes blob split


def test_wide_blob_of_two_people_is_split_at_the_gap():
    mask = np.zeros((200, 200), np.uint8)
    mask[40:140, 50:80] = 255  # person 1: 30 x 100
    mask[45:140, 86:116] = 255  # person 2: 30 x 95, 6 px to the right
    mask[100:104, 80:86] = 255  # hands bridging them: one contour, 66 x 100 (wider than 0.5 heights)
    # column counts 100 | 4 x 6 | 95: the 5 px running mean is 4 at columns 82 and 83, the first minimum
    # (82) is the cut, so the bridge columns 80-81 stay left and 82-85 go right
    parts = split_wide_blob(mask, 50, 40, 66, 100)
    assert sorted(parts) == [(50, 40, 32, 100), (82, 45, 34, 95)]
    boxes = blob_boxes(mask, min_area=500, min_height=40, min_aspect=1.1, max_aspect=5.0, split_ratio=0.5)
    assert sorted(b[:4] for b in boxes) == [[50, 40, 82, 140], [82, 45, 116, 140]]
    assert [b[:4] for b in blob_boxes(mask, 500, 40, 1.1, 5.0)] == [[50, 40, 116, 140]]  # unsplit: one box


def test_single_or_solid_blobs_are_not_split():
    mask = np.zeros((200, 200), np.uint8)
    mask[40:140, 50:85] = 255  # one person 35 x 100: narrower than 0.5 heights
    assert split_wide_blob(mask, 50, 40, 35, 100) == [(50, 40, 35, 100)]
    mask[40:140, 50:120] = 255  # a solid 70 x 100 blob has no valley to cut at
    assert split_wide_blob(mask, 50, 40, 70, 100) == [(50, 40, 70, 100)]
    mask[:] = 0  # legs apart: the gap between them is under the torso, every column is half full
    mask[40:100, 50:100] = 255
    mask[100:140, 50:65] = 255
    mask[100:140, 85:100] = 255
    assert split_wide_blob(mask, 50, 40, 50, 100) == [(50, 40, 50, 100)]


def test_box_scores_hand_counted():
    # persons A and B in frames 0-2. Frame 0: ids 1 on A, 2 on B. Frame 1: 1 on A, 2 on a box with IoU
    # 0.4 with B (< 0.5: a false positive and a miss). Frame 2: 3 on A (A switches 1 -> 3), 2 on B, and a
    # false box 4. Switches 1, FP 2, missed 1 of 6: MOTA 1 - 4/6. IDF1: best pairs A-1 (2 boxes) and B-2
    # (2 boxes): IDTP 4 over 6 true and 7 reported boxes: 8 / 13.
    pytest.importorskip("motmetrics")
    from bench.tracking.score import box_scores
    from bench.worlds.blobs import Scene

    a, b = [0, 0, 10, 30], [50, 0, 60, 30]
    b_off = [50, 0, 60, 30 * 0.4]  # inside B, 40 % of its area: IoU 0.4
    far = [200, 0, 210, 30]
    gt = np.array([a, b], float)
    scene = Scene(detections=[Detections.empty()] * 3, owners=[[]] * 3, gt_ids=[[101, 102]] * 3,
                  gt_boxes=[gt] * 3)

    def t(i, box):
        return Track(i, np.array(box, np.float32), 1.0)
    reports = [[t(1, a), t(2, b)], [t(1, a), t(2, b_off)], [t(3, a), t(2, b), t(4, far)]]
    got = box_scores([scene], [reports])
    assert (got["id_switches"], got["false_positives"], got["missed"], got["gt_boxes"]) == (1, 2, 1, 6)
    assert got["mota"] == pytest.approx(1 - 4 / 6, abs=1e-4) and got["idf1"] == pytest.approx(8 / 13, abs=1e-4)


def test_track_compare_takes_the_seeds_from_first_seed(capsys):
    from bench.track_compare import main as compare_main
    from bench.track_compare import run_set
    assert compare_main(["1", "--first-seed", "3", "--sets", "blobs", "--trackers", "ours"]) == 0
    row = capsys.readouterr().out.strip().splitlines()[-1].split("|")
    want = {s: run_set("blobs", [s], "ours")["hota"] for s in (0, 3)}
    assert want[0] != want[3]  # otherwise the check below could not tell the seeds apart
    assert float(row[3]) == pytest.approx(want[3], abs=5e-4)
    from runtime.errors import UsageError
    with pytest.raises(UsageError, match="first-seed"):
        compare_main(["2", "--first-seed", "-1", "--sets", "blobs", "--trackers", "ours"])
