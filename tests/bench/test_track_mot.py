"""The MOTChallenge benchmark (bench.track_mot) on small hand-made MOTChallenge folders written here: its
preprocessing and scores against motmetrics' own MOTChallenge path (``motmetrics.utils.CLEAR_MOT_M``, which
drops reports on distractors and keeps class-1 flag-1 ground truth), hand-counted cases, the folder reader
and the command's one-line errors; the synthetic camera motion (--camera-motion) against hand-warped boxes
and its stated statistics. No MOT17 data is needed."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import warnings

import numpy as np
import pytest

from bench import track_mot
from bench.track_mot import find_sequences, load_sequence, main, mot_preprocess, score
from bench.tracking import camera_warp
from runtime.errors import HoeError, guarded_main
from runtime.types import Track

mm = pytest.importorskip("motmetrics")


def write_seq(root, name="SEQ-01", fps=30, length=6, gt=(), det=(), width=640, height=480):
    """A MOTChallenge sequence folder: rows are tuples of the file's columns."""
    d = root / name
    (d / "gt").mkdir(parents=True)
    (d / "det").mkdir()
    (d / "seqinfo.ini").write_text(f"[Sequence]\nname={name}\nimDir=img1\nframeRate={fps}\nseqLength={length}\n"
                                   f"imWidth={width}\nimHeight={height}\nimExt=.jpg\n")
    (d / "gt" / "gt.txt").write_text("".join(",".join(str(v) for v in r) + "\n" for r in gt))
    (d / "det" / "det.txt").write_text("".join(",".join(str(v) for v in r) + "\n" for r in det))
    return d


# ground truth over 6 frames: pedestrian 1 walking right, pedestrian 2 standing, a static person (class 7,
# a distractor) at x=400, a flag-0 pedestrian at x=520 and a flag-0 car (class 3)
def gt_rows():
    rows = []
    for f in range(1, 7):
        rows.append((f, 1, 10 + 10 * f, 50, 40, 100, 1, 1, 1.0))
        rows.append((f, 2, 200, 60, 40, 100, 1, 1, 0.8))
        rows.append((f, 3, 400, 50, 40, 100, 0, 7, 1.0))
        rows.append((f, 4, 520, 50, 40, 100, 0, 1, 0.1))
        rows.append((f, 5, 300, 300, 120, 60, 0, 3, 1.0))
    return rows


# a tracker's output in the same format: id 7 on person 1 (frames 1-3), then id 8 (frames 4-6: one switch);
# id 9 on person 2 except frame 5 (a miss), slightly off; id 10 on the static person (dropped); id 11 on the
# flag-0 pedestrian (a false positive); id 12 on nobody in frame 2 (a false positive); id 13 on the car (FP)
def hyp_rows():
    rows = []
    for f in range(1, 7):
        rows.append((f, 7 if f <= 3 else 8, 12 + 10 * f, 52, 40, 98, 1, -1, -1, -1))
        if f != 5:
            rows.append((f, 9, 203, 62, 38, 100, 1, -1, -1, -1))
        rows.append((f, 10, 402, 51, 40, 100, 1, -1, -1, -1))
        rows.append((f, 11, 521, 50, 40, 100, 1, -1, -1, -1))
        rows.append((f, 13, 302, 300, 118, 60, 1, -1, -1, -1))
    rows.append((2, 12, 600, 400, 30, 70, 1, -1, -1, -1))
    return rows


def reports_of(rows, length=6):
    out = [[] for _ in range(length)]
    for f, i, x, y, w, h, *_ in rows:
        out[f - 1].append(Track(id=i, box=np.array([x, y, x + w, y + h], np.float32), score=1.0))
    return out


def motmetrics_reference(folder, hyp_file, monkeypatch):
    # motmetrics 1.4.0's iou_matrix still calls np.asfarray, which NumPy 2 removed: give it back, for this test
    monkeypatch.setattr(np, "asfarray", lambda a, dtype=np.float64: np.asarray(a, dtype=dtype), raising=False)
    gt = mm.io.loadtxt(str(folder / "gt" / "gt.txt"), fmt="mot15-2D")
    dt = mm.io.loadtxt(str(hyp_file), fmt="mot15-2D")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        acc, _ = mm.utils.CLEAR_MOT_M(gt, dt, str(folder / "seqinfo.ini"), "iou", distth=0.5)
        return mm.metrics.create().compute(acc, metrics=["idf1", "num_switches", "mota", "num_false_positives",
                                                          "num_misses"], name="x").iloc[0]


def test_scores_match_motmetrics_motchallenge_path(tmp_path, monkeypatch):
    folder = write_seq(tmp_path, gt=gt_rows())
    hyp = tmp_path / "hyp.txt"
    hyp.write_text("".join(",".join(str(v) for v in r) + "\n" for r in hyp_rows()))
    ref = motmetrics_reference(folder, hyp, monkeypatch)
    got = score([load_sequence(folder)], [reports_of(hyp_rows())])
    assert got["idf1"] == pytest.approx(float(ref["idf1"]), abs=1e-4)
    assert got["mota"] == pytest.approx(float(ref["mota"]), abs=1e-4)
    assert got["id_switches"] == int(ref["num_switches"])
    assert got["false_positives"] == int(ref["num_false_positives"])
    assert got["missed"] == int(ref["num_misses"])
    # by hand: 12 gt boxes, 1 miss; FP = 6 (flag-0 pedestrian) + 6 (car) + 1 (stray) = 13; the static
    # person's 6 reports are dropped; MOTA = 1 - (1 + 13 + 1) / 12
    assert (got["gt_boxes"], got["missed"], got["false_positives"], got["id_switches"]) == (12, 1, 13, 1)
    assert got["mota"] == pytest.approx(1 - 15 / 12, abs=1e-4)


def test_preprocess_drops_only_reports_on_distractors(tmp_path):
    seq = load_sequence(write_seq(tmp_path, gt=gt_rows()))
    kept_gt, kept = mot_preprocess(seq, reports_of(hyp_rows()))
    assert [sorted(t.id for t in r) for r in kept][1] == [7, 9, 11, 12, 13]  # 10 (static person) gone
    assert all(sorted(ids) == [1, 2] for ids in kept_gt.gt_ids)  # class 1 with flag 1 only
    # a report under IoU 0.5 with the static person is not paired with it: kept (and a false positive)
    off = reports_of([(1, 10, 420, 51, 40, 100)])
    assert [t.id for t in mot_preprocess(seq, off)[1][0]] == [10]


def test_perfect_tracker_scores_one(tmp_path):
    seq = load_sequence(write_seq(tmp_path, gt=gt_rows()))
    rep = reports_of([r for r in gt_rows() if r[7] == 1 and r[6] == 1])
    got = score([seq], [rep])
    assert (got["hota"], got["idf1"], got["mota"], got["id_switches"]) == (1.0, 1.0, 1.0, 0)


def test_reader_and_trackers_on_a_folder(tmp_path):
    det = [(f, -1, 10 + 10 * f, 50, 40, 100, 0.9) for f in range(1, 7)]
    det += [(f, -1, 200, 60, 40, 100, 0.3 if f == 3 else 0.8) for f in range(1, 7)]
    write_seq(tmp_path, "A-01", fps=14, gt=gt_rows(), det=det)
    write_seq(tmp_path, "B-02", fps=25, gt=gt_rows(), det=det[::-1])  # rows in any order
    paths = find_sequences(tmp_path)
    assert [p.name for p in paths] == ["A-01", "B-02"]
    seqs = [load_sequence(p) for p in paths]
    assert (seqs[0].fps, seqs[1].fps, len(seqs[0].detections)) == (14.0, 25.0, 6)
    d = seqs[1].detections[2]  # frame 3: boxes in xyxy, highest score first
    np.testing.assert_allclose(d.boxes, [[40, 50, 80, 150], [200, 60, 240, 160]])
    np.testing.assert_allclose(d.scores, [0.9, 0.3])
    rows = track_mot.evaluate(seqs, ["ours", "bytetrack"])
    assert [r["sequence"] for r in rows] == ["A-01", "B-02", "combined"] * 2
    ours = rows[2]
    # both persons held from their second frame with one id each; the pooled rows sum the two sequences
    assert ours["id_switches"] == 0 and ours["gt_boxes"] == 24 and ours["missed"] <= 4


def test_folder_errors_are_one_line(tmp_path, capsys):
    d = write_seq(tmp_path, gt=gt_rows())
    (d / "det" / "det.txt").unlink()
    with pytest.raises(HoeError, match="det.txt is missing"):
        load_sequence(d)
    assert guarded_main(main, [str(d), "--trackers", "ours"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")
    assert guarded_main(main, [str(tmp_path), "--seqs", "NOPE"]) == 2
    bad = write_seq(tmp_path / "x", gt=[(9, 1, 0, 0, 1, 1, 1, 1, 1)], det=[])
    with pytest.raises(HoeError, match="1..seqLength"):
        load_sequence(bad)
    assert guarded_main(main, [str(bad), "--set", "max_misses=-1"]) == 1


# --camera-motion: bench.tracking.camera_warp


def test_warp_moves_detections_and_truth_by_the_hand_set_similarity(tmp_path):
    # 640 x 480: the centre is (320, 240); frame 1 unmoved, frame 2 scaled 2x about the centre, then +10, -5
    gt = [(f, 4, 300, 200, 40, 80, 1, 1, 1.0) for f in (1, 2)]
    det = [(f, -1, 300, 200, 40, 80, 0.7) for f in (1, 2)]
    seq = load_sequence(write_seq(tmp_path, length=2, gt=gt, det=det))
    out = camera_warp.warp_sequence(seq, 7, motion=[(1.0, 0.0, 0.0), (2.0, 10.0, -5.0)])
    assert out.name == "SEQ-01-w7" and seq.name == "SEQ-01"
    # x1 = 2 (300 - 320) + 320 + 10 = 290, x2 = 2 (340 - 320) + 330 = 370; y1 = 2 (200 - 240) + 235 = 155, y2 = 315
    np.testing.assert_allclose(out.detections[1].boxes, [[290, 155, 370, 315]])
    np.testing.assert_allclose(out.gt_boxes[1], [[290, 155, 370, 315]])
    np.testing.assert_allclose(out.detections[0].boxes, [[300, 200, 340, 280]])
    np.testing.assert_allclose(out.detections[1].scores, [0.7])
    assert list(out.gt_ids[1]) == [4] and list(out.gt_flags[1]) == [1]
    np.testing.assert_allclose(seq.gt_boxes[1], [[300, 200, 340, 280]])  # the input is left as it was


def test_camera_motion_velocities_have_the_stated_statistics():
    n = 60_000
    m = camera_warp.camera_motion(n, 30.0, 1920, np.random.default_rng(0))
    assert tuple(m[0]) == (1.0, 0.0, 0.0)  # frame 0 unwarped
    v = np.diff(np.column_stack([m[:, 1], m[:, 2], np.log(m[:, 0])]), axis=0)[300:]  # past the 1 s warm-up
    # about 1000 correlation times: the sample std is within a few per cent of the stated one
    np.testing.assert_allclose(v.std(axis=0), [4.0, 1.2, 0.1 / 30], rtol=0.08)
    a = np.exp(-1 / 30)  # lag-1 autocorrelation of an AR(1) with correlation time 1 s at 30 fps
    lag1 = [np.corrcoef(v[:-1, i], v[1:, i])[0, 1] for i in range(3)]
    np.testing.assert_allclose(lag1, a, atol=0.01)
    # 640 px wide at 15 fps: the pan std scales by 640 / 1920 * 30 / 15; the zoom per second stays 0.1
    m = camera_warp.camera_motion(n, 15.0, 640, np.random.default_rng(1))
    v = np.diff(np.column_stack([m[:, 1], np.log(m[:, 0])]), axis=0)[150:]
    np.testing.assert_allclose(v.std(axis=0), [4.0 * 640 / 1920 * 2, 0.1 / 15], rtol=0.08)


def test_a_sequences_motion_depends_on_its_seed_and_name_only(tmp_path):
    det = [(f, -1, 10 + 10 * f, 50, 40, 100, 0.9) for f in range(1, 7)]
    a = load_sequence(write_seq(tmp_path, "A-01", gt=gt_rows(), det=det))
    b = load_sequence(write_seq(tmp_path, "B-02", gt=gt_rows(), det=det))
    alone = camera_warp.warp_sequences([a], [3])
    both = camera_warp.warp_sequences([b, a], [3, 4])
    assert [s.name for s in both] == ["B-02-w3", "B-02-w4", "A-01-w3", "A-01-w4"]
    np.testing.assert_array_equal(alone[0].detections[5].boxes, both[2].detections[5].boxes)
    assert not np.allclose(both[0].detections[5].boxes, both[2].detections[5].boxes)  # another name
    assert not np.allclose(both[2].detections[5].boxes, both[3].detections[5].boxes)  # another seed
    # the same in a fresh interpreter with another string-hash seed (no use of Python's hash())
    code = ("from bench.tracking.camera_warp import camera_motion, sequence_rng; "
            "print(*camera_motion(6, 30.0, 640, sequence_rng(3, 'A-01'))[5].tolist())")
    env = {**os.environ, "PYTHONHASHSEED": "12345"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True)
    s, dx, dy = (float(v) for v in out.stdout.split())
    x1, y1, x2, y2 = a.detections[5].boxes[0]  # frame 6 of A-01, about the centre (320, 240)
    want = [s * (x1 - 320) + 320 + dx, s * (y1 - 240) + 240 + dy, s * (x2 - 320) + 320 + dx, s * (y2 - 240) + 240 + dy]
    np.testing.assert_allclose(alone[0].detections[5].boxes[0], want, atol=1e-3)


def test_camera_motion_option(tmp_path, capsys):
    det = [(f, -1, 10 + 10 * f, 50, 40, 100, 0.9) for f in range(1, 7)]
    write_seq(tmp_path, "A-01", gt=gt_rows(), det=det)
    write_seq(tmp_path, "B-02", gt=gt_rows(), det=det)
    out = tmp_path / "rows.json"
    assert main([str(tmp_path), "--camera-motion", "0", "5", "--trackers", "ours", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert [r["sequence"] for r in rows] == ["A-01-w0", "A-01-w5", "B-02-w0", "B-02-w5", "combined"]
    assert rows[-1]["gt_boxes"] == 4 * 12
    capsys.readouterr()
    for bad in ("x", "1.5"):
        assert guarded_main(main, [str(tmp_path), "--camera-motion", bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("error: --camera-motion")
