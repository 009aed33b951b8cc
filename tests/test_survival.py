"""Every output survives every ending: docs/runtime.md's table "Outputs under every ending", cell by cell.

Each test runs the real command (a subprocess) with the outputs named, ends it one way, and opens every file
with a real reader (tests/output_readers.py: json, cv2.VideoCapture and an ISO box check, rosbags' AnyReader,
the mcap library's reader and tests/mcap_spec.py). The disk filling up "at any point" is swept writer by writer
in tests/survival_sweep.py (a subprocess, since RLIMIT_FSIZE limits every file of the process)."""
from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time

import cv2
import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("foxglove")
pytest.importorskip("mcap")

from runtime.errors import EXIT_BROKEN, EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK

from conftest import REPO, run_cli_under_file_size_limit, small_video_frame, write_small_video_boxes, write_video
from output_readers import bag_counts, json_frames, mcap_counts, video_frames

CLI = [sys.executable, "-m", "runtime.cli"]


def outputs(tmp_path) -> list:
    return ["--output-json", tmp_path / "o.jsonl", "--output-video", tmp_path / "o.mp4",
            "--output-bag", tmp_path / "bag", "--output-mcap", tmp_path / "o.mcap"]


def frames_in_each(tmp_path) -> dict:
    """Frames each of the four files holds, each read with its real reader."""
    bag = bag_counts(tmp_path / "bag")
    mcap = mcap_counts(tmp_path / "o.mcap")
    assert len(set(bag.values())) <= 1 and len(set(mcap.values())) <= 1, (bag, mcap)  # whole frames only
    return {"json": json_frames(tmp_path / "o.jsonl"), "video": video_frames(tmp_path / "o.mp4"),
            "bag": bag.get("/hoe/detections", 0), "mcap": mcap.get("/hoe/annotations", 0)}


def error_lines(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.startswith("error: ")]


def no_traceback(stderr: str) -> None:
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr


@pytest.fixture(scope="module")
def long_input(tmp_path_factory):
    d = tmp_path_factory.mktemp("survival")
    n = 300
    return write_video(d / "long.mp4", (small_video_frame(i % 20) for i in range(n))), \
        write_small_video_boxes(d / "boxes.jsonl", n), n


def test_normal_end_every_file_holds_every_frame(make_video, hoe_model_tiny, tmp_path):
    video = make_video(tmp_path / "in.mp4", n_frames=14)
    proc = subprocess.run(CLI + ["--video", str(video), "--boxes", str(write_small_video_boxes(tmp_path / "b", 14)),
                                 "--model", str(hoe_model_tiny), "--quiet", *map(str, outputs(tmp_path))],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_OK, proc.stderr
    no_traceback(proc.stderr)
    assert error_lines(proc.stderr) == []
    assert frames_in_each(tmp_path) == dict.fromkeys(("json", "video", "bag", "mcap"), 14)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_finishes_the_frame_and_every_file(sig, long_input, hoe_model_tiny, tmp_path):
    video, boxes, n = long_input
    proc = subprocess.Popen(CLI + ["--video", str(video), "--boxes", str(boxes), "--model", str(hoe_model_tiny),
                                   "--quiet", *map(str, outputs(tmp_path))],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        out = tmp_path / "o.jsonl"
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 5:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be interrupted"
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == EXIT_INTERRUPTED, err
    no_traceback(err)
    assert error_lines(err) == [] and f"({sig.name})" in err
    kept = frames_in_each(tmp_path)
    k = int(re.search(r"interrupted after (\d+) frames", err).group(1))
    assert 5 <= k < n and kept == dict.fromkeys(kept, k)


def test_input_breaking_mid_way_keeps_every_frame_before_it(hoe_model_tiny, tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    for i in range(12):
        path = images / f"{i:03d}.png"
        if i == 8:
            path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(200))  # a PNG signature and nothing decodable
        else:
            cv2.imwrite(str(path), small_video_frame(i))
    proc = subprocess.run(CLI + ["--images", str(images), "--fps", "10", "--boxes",
                                 str(write_small_video_boxes(tmp_path / "b", 12)), "--model", str(hoe_model_tiny),
                                 "--quiet", *map(str, outputs(tmp_path))],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_BROKEN, proc.stderr
    no_traceback(proc.stderr)
    (line,) = error_lines(proc.stderr)
    assert "008.png" in line and "frame 8" in line
    assert frames_in_each(tmp_path) == dict.fromkeys(("json", "video", "bag", "mcap"), 8)


def run_with_fault(tmp_path, model, video, boxes, patch: str) -> subprocess.CompletedProcess:
    """hoe-infer in a subprocess after ``patch`` (Python source) has replaced one stage."""
    argv = ["--video", str(video), "--boxes", str(boxes), "--model", str(model), "--quiet",
            *map(str, outputs(tmp_path))]
    code = f"import sys\n{patch}\nfrom runtime.cli import main\nsys.exit(main({argv!r}))"
    return subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)


def test_a_bug_in_a_stage_keeps_its_traceback_and_every_file(make_video, hoe_model_tiny, tmp_path):
    """A non-HoeError (a bug) mid-run: Python's own exit code 1 and its traceback (bugs keep theirs), and every
    file finished with the 6 frames before it."""
    video = make_video(tmp_path / "in.mp4", n_frames=14)
    patch = ("from runtime.pipeline import Pipeline\n_p = Pipeline.process\n"
             "def process(self, frame, **kw):\n"
             "    if frame.index == 6: raise RuntimeError('a bug in a stage')\n"
             "    return _p(self, frame, **kw)\n"
             "Pipeline.process = process")
    proc = run_with_fault(tmp_path, hoe_model_tiny, video, write_small_video_boxes(tmp_path / "b", 14), patch)
    assert proc.returncode == EXIT_ERROR
    assert "RuntimeError: a bug in a stage" in proc.stderr and "Traceback" in proc.stderr
    assert frames_in_each(tmp_path) == dict.fromkeys(("json", "video", "bag", "mcap"), 6)


def test_an_error_in_a_later_writer_stops_the_run_and_the_others_finish(make_video, hoe_model_tiny, tmp_path):
    """The last writer (the MCAP file) fails on frame 6 with an expected error: one line, exit 1; the writers
    before it had written frame 6 already, so they hold 7 frames; the MCAP file the 6 before it."""
    video = make_video(tmp_path / "in.mp4", n_frames=14)
    patch = ("from runtime.errors import HoeError\nfrom runtime.ros.foxglove import FoxgloveWriter\n"
             "_w = FoxgloveWriter.write\n"
             "def write(self, frame, result):\n"
             "    if result.frame == 6: raise HoeError('cannot write --output-mcap: injected at frame 6')\n"
             "    return _w(self, frame, result)\n"
             "FoxgloveWriter.write = write")
    proc = run_with_fault(tmp_path, hoe_model_tiny, video, write_small_video_boxes(tmp_path / "b", 14), patch)
    assert proc.returncode == EXIT_ERROR, proc.stderr
    no_traceback(proc.stderr)
    (line,) = error_lines(proc.stderr)
    assert "injected at frame 6" in line
    assert frames_in_each(tmp_path) == {"json": 7, "video": 7, "bag": 7, "mcap": 6}


@pytest.mark.parametrize("writer, limit", [("video", 700_000), ("bag", 300_000), ("mcap", 300_000)])
def test_cli_disk_full_one_line_naming_the_file_and_a_readable_file(writer, limit, hoe_model_tiny, tmp_path):
    """The disk fills (RLIMIT_FSIZE) while one output grows: one error line naming that file, the cause and the
    frames it kept, exit 1; the file opens with its real reader and holds exactly those frames; the JSON
    lines (small, under the limit) hold every frame up to the failing one."""
    path = {"video": tmp_path / "o.mp4", "bag": tmp_path / "bag", "mcap": tmp_path / "o.mcap"}[writer]
    flag = {"video": ["--output-video"], "bag": ["--output-bag-images", "--output-bag"],
            "mcap": ["--output-mcap"]}[writer]
    proc = run_cli_under_file_size_limit(tmp_path, hoe_model_tiny,
                                         [*flag, path, "--output-json", tmp_path / "o.jsonl"], limit=limit)
    assert proc.returncode == EXIT_ERROR, proc.stderr
    no_traceback(proc.stderr)
    (line,) = error_lines(proc.stderr)
    assert str(path) in line and "File too large" in line, line
    at = int(re.search(r"at frame (\d+)", line).group(1))
    kept = int(re.search(r"(?:holds|with) the (\d+) frames", line).group(1))
    read = {"video": video_frames, "bag": lambda p: bag_counts(p)["/hoe/detections"],
            "mcap": lambda p: mcap_counts(p)["/hoe/annotations"]}[writer](path)
    assert read == kept > 0
    if writer == "video":  # a frame's fragment leaves with the next frame: the frame before the failing one is lost
        assert kept == at - 1
    else:  # bag and MCAP: every frame before the failing one
        assert kept == at
    assert json_frames(tmp_path / "o.jsonl") == at + 1  # the JSON writer comes first: it has the failing frame


@pytest.mark.parametrize("kind", ["json", "video", "video.mov", "video.mkv", "video.avi", "bag", "mcap"])
def test_disk_full_at_any_point_leaves_a_readable_file(kind, tmp_path):
    """tests/survival_sweep.py: the limit at 10 points from the header to the closing index. Whenever the
    writer kept a frame, the file opens with its real reader and holds exactly what the error says; bag, MCAP,
    JSON lines and an AVI video keep every frame before the failing one; an MP4, MOV or MKV video all but the
    last of them."""
    proc = subprocess.run([sys.executable, str(REPO / "tests" / "survival_sweep.py"), kind, str(tmp_path), "30"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    full, *cuts = [json.loads(x) for x in proc.stdout.splitlines()]
    assert full["error"] is None and full["read"] == 30
    assert len(cuts) >= 8
    for c in cuts:
        assert c["error"] is not None and "File too large" in c["error"], c  # never silent
        said = re.search(r"the (\d+) (?:frames|lines)", c["error"])
        n = int(said.group(1)) if said else 0
        if c["read"] is None:  # unreadable only when nothing could be kept
            # MP4, MOV, MKV: a frame's bytes leave with the next frame's (the sample's duration needs its time)
            assert n == 0 and c["ok"] <= (1 if kind.startswith("video") else 0), c
            continue
        assert c["read"] == n, c
        if kind.startswith("video"):
            assert c["read"] == c["kept"] == c["ok"] - (kind != "video.avi"), c
        else:
            assert c["read"] == c["ok"], c
    assert any(0 < c["read"] < 30 for c in cuts if c["read"] is not None)  # some cut mid-run kept frames
    # only the closing index failed: every frame kept (MP4, MOV, MKV: the last one goes out with that ending)
    assert any(c["read"] == 30 for c in cuts if c["read"] is not None) or kind in ("json", "video", "video.mov",
                                                                                  "video.mkv")


def test_sweep_and_readers_catch_an_unfinished_file(tmp_path):
    """The readers themselves: a fragmented MP4 cut inside a fragment and an MCAP file without its ending are
    refused by the checks the tests above rely on (a check that cannot fail proves nothing)."""
    from runtime.io.writers import AnnotatedVideoWriter
    from runtime.ros.foxglove import FoxgloveWriter
    from runtime.types import Frame

    from output_readers import mp4_container
    from robot_results import image_only

    w = AnnotatedVideoWriter(tmp_path / "a.mp4", 10.0, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(30):
        w.write_image(rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
    w.close()
    data = (tmp_path / "a.mp4").read_bytes()
    (tmp_path / "cut.mp4").write_bytes(data[:len(data) // 2])
    with pytest.raises(AssertionError, match="runs past the end"):
        mp4_container(tmp_path / "cut.mp4")
    with FoxgloveWriter(mcap_path=tmp_path / "a.mcap") as fw:
        for i in range(3):
            fw.write(Frame(image=np.zeros((60, 80, 3), np.uint8), index=i, time_s=i / 10), image_only(i))
    data = (tmp_path / "a.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:-100])
    with pytest.raises(Exception):  # noqa: B017 (any reader error: the point is that it does not pass)
        mcap_counts(tmp_path / "cut.mcap")


@pytest.mark.parametrize("suffix", [".mp4", ".mkv", ".avi"])
def test_sigkill_leaves_a_video_that_still_plays(suffix, long_input, hoe_model_tiny, tmp_path):
    """No writer runs on SIGKILL: the video still opens and holds every frame that reached the disk: each frame's
    bytes are handed to the OS as it is written (AVI), or with the next frame (MP4's fragment, MKV's cluster),
    and the JSON line of a frame is written just before its video frame."""
    video, boxes, _ = long_input
    out, path = tmp_path / "o.jsonl", tmp_path / f"o{suffix}"
    proc = subprocess.Popen(CLI + ["--video", str(video), "--boxes", str(boxes), "--model", str(hoe_model_tiny),
                                   "--quiet", "--output-json", str(out), "--output-video", str(path)],
                            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 40:
                break
            time.sleep(0.02)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.kill()
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    written = len(out.read_text().splitlines())
    n = video_frames(path)  # OpenCV decodes them; the MP4's boxes tile the file
    assert written - 2 <= n <= written, (n, written)
