"""hoe-infer end to end on a generated video: --boxes and the stand-in YOLOX detector, the JSON lines and
the annotated video, every bad input's one-line message and exit code, a broken stream, Ctrl-C.

Runs that build a Pipeline go through a subprocess (``python -m runtime.cli``): the CLI uses
onnxruntime's process-wide thread pool, which would break later per-session-threads sessions of the
pytest process. Failures that happen before any model is loaded are checked in-process with main().
"""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import onnxruntime as ort
import pytest

from runtime.cli import main
from runtime.errors import EXIT_BROKEN, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_USAGE

from conftest import REPO, SMALL_VIDEO_FRAMES, STUB_PERSON_BOX, small_video_box

PERSON_KEYS = {"id", "box", "score", "cut_by_edge", "deg", "deg_continuous", "confidence", "gated_deg",
               "smoothed_deg", "smoothed_std_deg", "flags"}


def run_cli(*args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "runtime.cli", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)


def write_boxes(path: Path, frames) -> Path:
    """--boxes file with the moving rectangle of small_video on the given frames."""
    path.write_text("".join(json.dumps({"frame": i, "boxes": [[*small_video_box(i), 0.95]]}) + "\n"
                            for i in frames))
    return path


def read_jsonl(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def count_frames(path: Path) -> tuple[int, int, int]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened()
    n = 0
    while cap.read()[0]:
        n += 1
    return n, int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))


def one_error_line(stderr: str, *fragments: str) -> str:
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1, stderr
    for f in fragments:
        assert f in errors[0], errors[0]
    return errors[0]


def check_person_schema(p: dict) -> None:
    assert set(p) == PERSON_KEYS  # every field present; null, never absent
    for key in ("deg", "deg_continuous", "gated_deg", "smoothed_deg"):
        assert p[key] is None or 0.0 <= p[key] < 360.0
    assert p["confidence"] is None or 0.0 < p["confidence"] < 1.0
    assert isinstance(p["flags"], list) and isinstance(p["cut_by_edge"], bool)


# ------------------------------------------------------------------------------------------ end to end


def test_boxes_end_to_end_json_and_video(small_video, hoe_model_tiny, tmp_path):
    boxes = write_boxes(tmp_path / "boxes.jsonl", range(SMALL_VIDEO_FRAMES))
    out_json, out_video = tmp_path / "out.jsonl", tmp_path / "out.mp4"
    proc = run_cli("--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny,
                   "--output-json", out_json, "--output-video", out_video)
    assert proc.returncode == 0, proc.stderr
    lines = read_jsonl(out_json)
    assert [r["frame"] for r in lines] == list(range(SMALL_VIDEO_FRAMES))
    assert [r["time_s"] for r in lines] == pytest.approx([i / 10 for i in range(SMALL_VIDEO_FRAMES)])
    assert lines[0]["persons"] == []  # a person is reported from its second detection (docs/tracking.md)
    for i, r in enumerate(lines[1:], start=1):
        assert set(r) == {"frame", "time_s", "persons"}
        (p,) = r["persons"]
        check_person_schema(p)
        assert p["id"] == 1  # one moving box: one stable id
        assert p["box"] == pytest.approx(list(small_video_box(i)), abs=0.05)
        assert p["deg"] is not None and p["deg"] % 5 == 0 and p["smoothed_deg"] is not None
        assert p["score"] == pytest.approx(0.95)
    assert count_frames(out_video) == (SMALL_VIDEO_FRAMES, 320, 240)
    assert "UNTRAINED" in proc.stderr
    assert f"{SMALL_VIDEO_FRAMES} frames, 1 persons" in proc.stderr
    for stage in ("decode", "detect", "track", "crop", "hoe", "smooth", "draw", "write"):
        assert f"{stage} " in proc.stderr


def test_yolox_stub_detector_to_stdout_quiet(small_video, hoe_model_tiny, yolox_stub_model):
    proc = run_cli("--video", small_video, "--detector", yolox_stub_model, "--model", hoe_model_tiny,
                   "--output-json", "-", "--quiet", "--max-frames", 7)
    assert proc.returncode == 0, proc.stderr
    lines = [json.loads(s) for s in proc.stdout.splitlines()]  # stdout holds nothing but the JSON lines
    assert [r["frame"] for r in lines] == list(range(7))
    assert lines[0]["persons"] == []  # confirmed at its second detection
    for r in lines[1:]:
        (p,) = r["persons"]
        check_person_schema(p)
        assert p["id"] == 1 and p["box"] == pytest.approx(list(STUB_PERSON_BOX[:4]), abs=0.05)
        assert p["score"] == pytest.approx(0.9, abs=1e-3)
    assert "UNTRAINED" in proc.stderr  # the warning survives --quiet
    assert "mean per call" not in proc.stderr


def test_frames_without_persons_are_empty_lists(small_video, hoe_model_tiny, tmp_path):
    # frames 0-2, then even frames only: confirmed at frame 1, then re-found after every one-frame gap
    boxes = write_boxes(tmp_path / "b.jsonl", [0, 1, 2] + list(range(4, SMALL_VIDEO_FRAMES, 2)))
    out = tmp_path / "o.jsonl"
    proc = run_cli("--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny, "--output-json", out,
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    lines = read_jsonl(out)
    assert len(lines) == SMALL_VIDEO_FRAMES
    assert lines[0]["persons"] == []
    for r in lines[1:]:
        if r["frame"] % 2 and r["frame"] > 2:
            assert r["persons"] == []
        else:
            assert [p["id"] for p in r["persons"]] == [1]  # re-found after a one-frame gap: same id


def test_round_robin_flag_through_the_cli(small_video, hoe_model_tiny, tmp_path):
    three = [[10, 20, 60, 120], [120, 20, 170, 120], [230, 20, 280, 120]]
    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": three}) + "\n" for i in range(6)))
    out = tmp_path / "o.jsonl"
    proc = run_cli("--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny, "--output-json", out,
                   "--max-crops", 1, "--max-frames", 6, "--quiet")
    assert proc.returncode == 0, proc.stderr
    lines = read_jsonl(out)
    assert lines[0]["persons"] == []  # all three are confirmed at frame 1
    for r in lines[1:]:
        estimated = [p["id"] for p in r["persons"] if "no_estimate_this_frame" not in p["flags"]]
        assert estimated == [(r["frame"] - 1) % 3 + 1]


def test_track_recovery_flag_turns_the_recovery_stage_on(small_video, hoe_model_tiny, tmp_path):
    # a narrow person (14 x 45 px) walks right 3 px a frame for 10 frames, stops, is undetected on frames
    # 10-12 and is seen again standing there: the coasted prediction walked on about 12 px (IoU 2/26), so
    # without the recovery stage (the default, docs/tracking.md) it comes back under a new id (the case of
    # tests/track/test_tracker.py's narrow walker); --track-recovery keeps its id
    frames = []
    for f in range(20):
        x = 100 + 3 * min(f, 9)
        frames.append([] if 10 <= f <= 12 else [[x, 80, x + 14, 125]])
    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(json.dumps({"frame": i, "boxes": b}) + "\n" for i, b in enumerate(frames)))
    ids = {}
    for flag in ((), ("--track-recovery",)):
        out = tmp_path / f"o{len(flag)}.jsonl"
        proc = run_cli("--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny, "--output-json", out,
                       "--max-frames", 20, "--quiet", *flag)
        assert proc.returncode == 0, proc.stderr
        ids[flag] = {p["id"] for r in read_jsonl(out) for p in r["persons"]}
    assert ids[()] == {1, 2} and ids[("--track-recovery",)] == {1}


# ------------------------------------------------------------------------------------------ broken stream


def test_stream_broken_mid_way_keeps_every_frame_written(make_video, hoe_model_tiny, tmp_path):
    full = make_video(tmp_path / "full.avi", SMALL_VIDEO_FRAMES, fourcc="MJPG")
    cut = tmp_path / "cut.avi"
    cut.write_bytes(full.read_bytes()[: int(full.stat().st_size * 0.5)])
    boxes = write_boxes(tmp_path / "b.jsonl", range(SMALL_VIDEO_FRAMES))
    out_json, out_video = tmp_path / "o.jsonl", tmp_path / "o.mp4"
    proc = run_cli("--video", cut, "--boxes", boxes, "--model", hoe_model_tiny, "--output-json", out_json,
                   "--output-video", out_video)
    assert proc.returncode == EXIT_BROKEN
    line = one_error_line(proc.stderr, "broke at frame")
    k = int(line.split("broke at frame ")[1].split()[0])
    assert 0 < k < SMALL_VIDEO_FRAMES
    lines = read_jsonl(out_json)  # every line complete JSON
    assert [r["frame"] for r in lines] == list(range(k))
    assert count_frames(out_video)[0] == k
    assert proc.stderr.strip().splitlines()[-1] == line  # the error is the last word


def test_ctrl_c_finishes_the_frame_and_exits_130(make_video, hoe_model_tiny, tmp_path):
    video = make_video(tmp_path / "long.mp4", 400)
    out = tmp_path / "o.jsonl"
    proc = subprocess.Popen([sys.executable, "-m", "runtime.cli", "--video", str(video), "--boxes",
                             str(write_boxes(tmp_path / "b.jsonl", range(20))), "--model", str(hoe_model_tiny),
                             "--output-json", str(out)], cwd=REPO, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or out.read_text().count("\n") < 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, stderr
    assert "Traceback" not in stderr and "interrupted after" in stderr and "frames, " in stderr
    lines = read_jsonl(out)
    assert 3 <= len(lines) < 400 and [r["frame"] for r in lines] == list(range(len(lines)))


# ------------------------------------------------------------------------------------------ bad input


def test_wrong_model_kinds(small_video, hoe_model_tiny, yolox_stub_model, tmp_path):
    out = tmp_path / "o.jsonl"
    proc = run_cli("--video", small_video, "--detector", yolox_stub_model, "--model", yolox_stub_model,
                   "--output-json", out)
    assert proc.returncode == EXIT_ERROR
    one_error_line(proc.stderr, "is not a Part-HOE orientation model")
    proc = run_cli("--video", small_video, "--detector", hoe_model_tiny, "--model", hoe_model_tiny,
                   "--output-json", out)
    assert proc.returncode == EXIT_ERROR
    one_error_line(proc.stderr, "is a Part-HOE orientation model", "--detector")


def _bad(capsys, argv, *fragments, code=EXIT_ERROR):
    rc = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert rc == code, err
    one_error_line(err, *fragments)


def test_bad_sources(capsys, tmp_path, hoe_model_tiny):
    boxes = write_boxes(tmp_path / "b.jsonl", [0])
    common = ["--boxes", boxes, "--model", hoe_model_tiny, "--output-json", tmp_path / "o.jsonl"]
    _bad(capsys, ["--video", tmp_path / "missing.mp4", *common], "video not found")
    text = tmp_path / "text.mp4"
    text.write_text("no video here\n" * 100)
    _bad(capsys, ["--video", text, *common], "not a video file")
    empty = tmp_path / "empty.avi"
    w = cv2.VideoWriter(str(empty), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    w.release()
    _bad(capsys, ["--video", empty, *common], "empty video (0 frames)")
    (tmp_path / "imgs").mkdir()
    _bad(capsys, ["--images", tmp_path / "imgs", *common], "no images")
    _bad(capsys, ["--camera", 97, *common], "camera 97 could not be opened")


def test_unwritable_outputs_are_refused_before_processing(capsys, small_video, hoe_model_tiny, tmp_path):
    boxes = write_boxes(tmp_path / "b.jsonl", [0])
    base = ["--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny]
    _bad(capsys, [*base, "--output-json", tmp_path / "nodir" / "o.jsonl"], "folder", "does not exist")
    ok_json = tmp_path / "o.jsonl"
    _bad(capsys, [*base, "--output-json", ok_json, "--output-video", tmp_path / "nodir" / "o.mp4"],
         "does not exist")
    assert not ok_json.exists()  # nothing written: checked before any frame
    _bad(capsys, [*base, "--output-json", tmp_path], "is a directory")
    _bad(capsys, [*base, "--output-video", small_video], "same file as the input")
    _bad(capsys, [*base, "--max-frames", 0], "--max-frames", code=EXIT_USAGE)  # a usage error


@pytest.mark.skipif("CUDAExecutionProvider" in ort.get_available_providers(), reason="CUDA present")
def test_cuda_without_provider(capsys, small_video, hoe_model_tiny, tmp_path):
    boxes = write_boxes(tmp_path / "b.jsonl", [0])
    _bad(capsys, ["--video", small_video, "--boxes", boxes, "--model", hoe_model_tiny, "--device", "cuda"],
         "no CUDA provider")


# ------------------------------------------------------------------------------------------ bench.bg_boxes


def test_bg_boxes_finds_a_moving_textured_blob(tmp_path):
    """A noise-textured 30x100 'person' crossing a flat background in a lossless (FFV1) video: after the
    first two frames (the primed model still holds frame 0) the box is the drawn rectangle."""
    import numpy as np

    from bench.bg_boxes import main as bg_main
    from runtime.detect.boxes import ExternalBoxes

    tex = np.random.default_rng(0).integers(0, 255, (100, 30, 3), dtype=np.uint8)
    bg = np.full((160, 240, 3), (90, 120, 90), np.uint8)
    frames, truth = [], []
    for i in range(50):
        f = bg.copy()
        x = 10 + 4 * i
        f[30:130, x:x + 30] = tex
        frames.append(f)
        truth.append((x, 30, x + 30, 130))
    from conftest import write_video

    video = write_video(tmp_path / "walk.avi", frames, fourcc="FFV1")
    out = tmp_path / "boxes.jsonl"
    assert bg_main(["--video", str(video), "--output", str(out)]) == 0
    boxes = ExternalBoxes(out)  # the --boxes format, read by the runtime's own reader
    assert boxes.frames == list(range(50))
    for i in range(2, 50):
        dets = boxes.for_frame(i)
        assert len(dets) == 1, (i, dets.boxes)
        assert dets.boxes[0] == pytest.approx(truth[i], abs=1.0)
        assert dets.scores[0] == pytest.approx(1.0)
