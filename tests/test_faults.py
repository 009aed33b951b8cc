"""Faults the command must survive with every finished frame on disk: a full disk, a file-size limit hit
mid-run, a pipe closed early, library chatter on stdout, SIGTERM, corrupt model files, corrupt video frames,
a model that yields NaN. Each runs the real command (a subprocess) or the real Pipeline."""
from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import time

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from runtime.errors import EXIT_ERROR, EXIT_INTERRUPTED, EXIT_OK
from runtime.pipeline import Pipeline, PipelineConfig
from runtime.types import Detections, Frame

from conftest import REPO, small_video_box

HOE = [sys.executable, "-m", "runtime.cli"]


def boxes_file(path, n, box=None):
    path.write_text("".join(json.dumps({"frame": i, "boxes": [list(box or small_video_box(i % 20)) + [0.9]]}) + "\n"
                            for i in range(n)))
    return path


def error_lines(stderr):
    assert "Traceback" not in stderr and "Exception ignored" not in stderr, stderr
    return [line for line in stderr.splitlines() if line.startswith("error: ")]


def complete_lines(path):
    """Every line parses as JSON and the frames run 0, 1, 2, ... without a gap."""
    text = path.read_text()
    assert text == "" or text.endswith("\n"), "the file ends inside a line"
    lines = [json.loads(x) for x in text.splitlines()]
    assert [r["frame"] for r in lines] == list(range(len(lines)))
    return lines


@pytest.fixture(scope="module")
def long_video(tmp_path_factory):
    from conftest import small_video_frame, write_video

    path = tmp_path_factory.mktemp("faults") / "long.mp4"
    return write_video(path, (small_video_frame(i % 20) for i in range(300)))


def test_full_disk_is_one_error_line(long_video, hoe_model_tiny, tmp_path):
    proc = subprocess.run(HOE + ["--video", str(long_video), "--model", str(hoe_model_tiny), "--boxes",
                                 str(boxes_file(tmp_path / "b.jsonl", 300)), "--output-json", "/dev/full", "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_ERROR
    (line,) = error_lines(proc.stderr)
    assert "/dev/full" in line and "No space left" in line


def test_disk_filling_mid_run_keeps_the_lines_before_it(long_video, hoe_model_tiny, tmp_path):
    """RLIMIT_FSIZE makes the kernel refuse writes past a size (EFBIG; Python ignores SIGXFSZ), as a disk
    that fills up mid-run would."""
    out = tmp_path / "o.jsonl"
    limit = 6000

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    proc = subprocess.run(HOE + ["--video", str(long_video), "--model", str(hoe_model_tiny), "--boxes",
                                 str(boxes_file(tmp_path / "b.jsonl", 300)), "--output-json", str(out), "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120, preexec_fn=cap)
    assert proc.returncode == EXIT_ERROR
    (line,) = error_lines(proc.stderr)
    assert str(out) in line and "at frame" in line
    lines = complete_lines(out)
    assert 5 <= len(lines) < 300 and out.stat().st_size <= limit


def test_pipe_closed_early_is_a_quiet_exit(long_video, hoe_model_tiny, tmp_path):
    proc = subprocess.Popen(HOE + ["--video", str(long_video), "--model", str(hoe_model_tiny), "--boxes",
                                   str(boxes_file(tmp_path / "b.jsonl", 300)), "--output-json", "-", "--quiet"],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stdout.readline()  # as `| head -n 1`
    proc.stdout.close()
    _, stderr = proc.communicate(timeout=120)
    assert json.loads(first)["frame"] == 0
    assert proc.returncode == EXIT_OK and error_lines(stderr) == []


def test_stdout_carries_nothing_but_json(long_video, hoe_model_tiny, tmp_path):
    """End to end, every stdout line is a JSON line; and the mechanism behind it: after private_stdout(),
    Python prints, warnings and writes to file descriptor 1 from anywhere land on stderr."""
    proc = subprocess.run(HOE + ["--video", str(long_video), "--model", str(hoe_model_tiny), "--boxes",
                                 str(boxes_file(tmp_path / "b.jsonl", 300)), "--output-json", "-",
                                 "--max-frames", "5"], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_OK, proc.stderr
    assert [json.loads(x)["frame"] for x in proc.stdout.splitlines()] == [0, 1, 2, 3, 4]
    assert "UNTRAINED" in proc.stderr  # the warnings went to stderr
    code = ("import os, sys, warnings\n"
            "from runtime.cli import private_stdout\n"
            "out = private_stdout()\n"
            "print('EP Error: python print')\n"
            "os.write(1, b'EP Error: fd 1 write\\n')\n"
            "warnings.warn('a library warning')\n"
            "out.write('{\"frame\": 0}\\n')\n")
    mech = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert mech.returncode == 0, mech.stderr
    assert mech.stdout == '{"frame": 0}\n'
    assert "python print" in mech.stderr and "fd 1 write" in mech.stderr and "library warning" in mech.stderr


def test_sigterm_finishes_the_frame_and_exits_130(long_video, hoe_model_tiny, tmp_path):
    out = tmp_path / "o.jsonl"
    proc = subprocess.Popen(HOE + ["--video", str(long_video), "--model", str(hoe_model_tiny), "--boxes",
                                   str(boxes_file(tmp_path / "b.jsonl", 300)), "--output-json", str(out)],
                            cwd=REPO, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline and (not out.exists() or out.read_text().count("\n") < 3):
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_INTERRUPTED, stderr
    assert "interrupted after" in stderr and "SIGTERM" in stderr and "frames, " in stderr  # the summary too
    assert error_lines(stderr) == []
    assert 3 <= len(complete_lines(out)) < 300


@pytest.mark.parametrize("kind", ["zero", "truncated", "junk", "directory"])
def test_broken_model_files_are_one_line(kind, small_video, hoe_model_tiny, tmp_path):
    path = tmp_path / "m.onnx"
    if kind == "zero":
        path.write_bytes(b"")
    elif kind == "truncated":
        path.write_bytes(hoe_model_tiny.read_bytes()[:4000])
    elif kind == "junk":
        path.write_bytes(os.urandom(5000))
    else:
        path.mkdir()
    proc = subprocess.run(HOE + ["--video", str(small_video), "--model", str(path), "--boxes",
                                 str(boxes_file(tmp_path / "b.jsonl", 20)), "--output-json", str(tmp_path / "o.jsonl")],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == EXIT_ERROR
    (line,) = error_lines(proc.stderr)
    assert str(path) in line and ("directory" in line if kind == "directory" else "is not an ONNX" in line)
    assert not (tmp_path / "o.jsonl").exists()


def test_corrupt_middle_frames_never_hang(tmp_path, hoe_model_tiny):
    """An MJPG .avi with bytes overwritten in its middle: the command ends (decoding what it can, or with the
    broken-stream code) within a bounded time, with every line it wrote complete."""
    from conftest import small_video_frame, write_video

    video = write_video(tmp_path / "c.avi", (small_video_frame(i % 20) for i in range(60)), fourcc="MJPG")
    data = bytearray(video.read_bytes())
    rng = np.random.default_rng(0)
    a, b = int(len(data) * 0.4), int(len(data) * 0.6)
    data[a:b] = rng.integers(0, 256, b - a, dtype=np.uint8).tobytes()
    video.write_bytes(bytes(data))
    out = tmp_path / "o.jsonl"
    proc = subprocess.run(HOE + ["--video", str(video), "--model", str(hoe_model_tiny), "--boxes",
                                 str(boxes_file(tmp_path / "b.jsonl", 60)), "--output-json", str(out), "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode in (EXIT_OK, 3), proc.stderr
    lines = complete_lines(out)
    assert 10 <= len(lines) <= 60
    if proc.returncode == 3:
        (line,) = error_lines(proc.stderr)
        assert "broke at frame" in line


def nan_model(path):
    """A Part-HOE-contract model that yields NaN for crops whose normalised mean is negative (dark crops):
    m = mean(images); confidence = sigmoid(sqrt(m)); orientation = softmax(sqrt(m) * ramp)."""
    from runtime.contract import build_meta

    ramp = helper.make_tensor("ramp", TensorProto.FLOAT, [1, 72], np.linspace(0, 3, 72).astype(np.float32))
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], axes=[1, 2, 3], keepdims=0),
             helper.make_node("Unsqueeze", ["m", "one"], ["m1"]),
             helper.make_node("Sqrt", ["m1"], ["r"]),
             helper.make_node("Sigmoid", ["r"], ["confidence"]),
             helper.make_node("Mul", ["r", "ramp"], ["logits"]),
             helper.make_node("Softmax", ["logits"], ["orientation"], axis=1)]
    one = helper.make_tensor("one", TensorProto.INT64, [1], [1])
    graph = helper.make_graph(nodes, "nan", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                             ["N", 3, 256, 192])],
                              [helper.make_tensor_value_info("orientation", TensorProto.FLOAT, ["N", 72]),
                               helper.make_tensor_value_info("confidence", TensorProto.FLOAT, ["N", 1])],
                              initializer=[ramp, one])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    for k, v in build_meta("sha256:test", ["orientation", "confidence"], "test").items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
    return path


class TwoPersons:
    """A PersonSource: a bright box on the left, a dark one on the right, every frame."""

    def __call__(self, frame):
        return Detections(np.array([[10, 20, 70, 200], [200, 20, 260, 200]], np.float32), np.array([0.9, 0.9]))

    def warmup(self, frame_hw, runs=2):
        pass


def test_nan_outputs_become_flagged_nulls_and_the_track_survives(tmp_path):
    pipe = Pipeline(nan_model(tmp_path / "nan.onnx"), TwoPersons(),
                    config=PipelineConfig(shared_pool=False, hoe_schedule="all"))  # HOE on every frame
    img = np.zeros((240, 320, 3), np.uint8)
    img[:, :130] = 230  # bright left half, dark right half
    results = [pipe.process(Frame(image=img, index=i, time_s=i / 10)) for i in range(7)]
    assert results[0].persons == []  # tracks are confirmed at their second detection
    for r in results[1:]:
        bright, dark = r.persons
        assert (bright.id, dark.id) == (1, 2)  # both tracks live on
        assert bright.deg is not None and bright.smoothed_deg is not None and "invalid_estimate" not in bright.flags
        assert dark.deg is None and dark.confidence is None and dark.smoothed_deg is None
        assert {"invalid_estimate", "no_estimate_this_frame"} <= set(dark.flags)
        json.dumps(r.to_json(), allow_nan=False)  # the JSON line stays valid
    assert pipe.estimator.invalid == 6  # frames 1-6: the dark person once a frame
