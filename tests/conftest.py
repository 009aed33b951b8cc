"""Shared fixtures: a random-init tiny HOE model, a small generated video, a stand-in YOLOX detector.

Everything is built in pytest's temporary folders at test time (no model or video is committed, nothing
needs /work/shared). The expensive ones are session-scoped, so the whole test run pays for them once:
- ``hoe_model_tiny``: ``python -m export.to_onnx --random-init --config tiny`` (a subprocess, so torch is
  never imported into the test process; ~5-10 s on 2 cores);
- ``small_video``: SMALL_VIDEO_FRAMES frames of SMALL_VIDEO_HW at SMALL_VIDEO_FPS (mp4v), a grey
  background with one bright rectangle "person" moving right; ``small_video_box(i)`` is its box in frame i;
- ``yolox_stub_model``: tests/yolox_stub.py's YOLOX-format ONNX that always "detects" STUB_PERSON_BOX
  in a frame of SMALL_VIDEO_HW.
``make_video`` is a factory for tests that need their own video (another codec, length, or content).
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
# hoe-infer's default engine is --device auto (a timed probe, runtime/engine/auto.py): the suite pins onnxruntime so
# every test sees one engine whatever the machine; tests/engine/test_device_auto.py tests auto itself. Probe times
# never go to the user's cache.
os.environ.setdefault("PARTHOE_DEVICE", "cpu")
os.environ.setdefault("PARTHOE_CACHE_DIR", tempfile.mkdtemp(prefix="parthoe-test-cache-"))
SMALL_VIDEO_FRAMES = 20
SMALL_VIDEO_HW = (240, 320)
SMALL_VIDEO_FPS = 10.0
BACKGROUND = 60
STUB_PERSON_BOX = (100.0, 50.0, 180.0, 230.0, 0.9)  # x1, y1, x2, y2, score in SMALL_VIDEO_HW pixels


def small_video_box(i: int) -> tuple[float, float, float, float]:
    """The moving rectangle of frame i of ``small_video`` (x1, y1, x2, y2; inclusive pixel corners)."""
    x1 = 20 + 8 * i
    return float(x1), 60.0, float(x1 + 40), 200.0


def small_video_frame(i: int, hw: tuple[int, int] = SMALL_VIDEO_HW) -> np.ndarray:
    img = np.full((*hw, 3), BACKGROUND, np.uint8)
    x1, y1, x2, y2 = (int(v) for v in small_video_box(i))
    cv2.rectangle(img, (x1, y1), (x2, y2), (200, 180, 160), -1)
    cv2.rectangle(img, (x1 + 10, y1 + 5), (x2 - 10, y1 + 30), (90, 120, 220), -1)  # a "head"
    return img


def write_video(path, frames, fps: float = SMALL_VIDEO_FPS, fourcc: str = "mp4v") -> Path:
    """Write BGR frames with cv2.VideoWriter; asserts the writer opened."""
    frames = list(frames)
    h, w = frames[0].shape[:2] if frames else SMALL_VIDEO_HW
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h))
    assert writer.isOpened(), f"cv2.VideoWriter could not open {path} ({fourcc})"
    for f in frames:
        writer.write(f)
    writer.release()
    return Path(path)


class RecordingSession:
    """A Session that records what it is fed (the Session protocol lets a test hand a detector or an estimator
    any object): ``feeds`` (copies), ``batches`` (the first input's batch size per run)."""

    def __init__(self, inner):
        self.inner, self.feeds = inner, []
        self.path = inner.path

    def __getattr__(self, name):
        return getattr(self.inner, name)

    @property
    def batches(self) -> list[int]:
        return [int(next(iter(f.values())).shape[0]) for f in self.feeds]

    def run(self, names, feeds):
        self.feeds.append({k: v.copy() for k, v in feeds.items()})
        return self.inner.run(names, feeds)


def write_small_video_boxes(path, n: int) -> Path:
    """A ``--boxes`` file with ``small_video``'s rectangle in each of n frames (looping every
    SMALL_VIDEO_FRAMES), score 0.95."""
    import json

    Path(path).write_text("".join(json.dumps({"frame": i, "boxes": [[*small_video_box(i % SMALL_VIDEO_FRAMES), 0.95]]})
                                  + "\n" for i in range(n)))
    return Path(path)


def run_cli_under_file_size_limit(tmp_path, model, output_args, limit: int = 300_000, n: int = 120):
    """hoe-infer on n noisy frames (JPEG and zstd cannot shrink them) with RLIMIT_FSIZE = ``limit`` bytes, so
    the kernel refuses writes past that size (EFBIG) as a disk that fills up mid-run would."""
    import resource

    rng = np.random.default_rng(0)
    video = write_video(tmp_path / "noisy.mp4", (cv2.add(small_video_frame(i % SMALL_VIDEO_FRAMES),
                                                         rng.integers(0, 80, (*SMALL_VIDEO_HW, 3), dtype=np.uint8))
                                                 for i in range(n)))
    boxes = write_small_video_boxes(tmp_path / "boxes.jsonl", n)

    def cap():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return subprocess.run([sys.executable, "-m", "runtime.cli", "--video", str(video), "--boxes", str(boxes),
                           "--model", str(model), *map(str, output_args), "--quiet"],
                          cwd=REPO, capture_output=True, text=True, timeout=120, preexec_fn=cap)


@pytest.fixture
def make_video():
    """Factory: make_video(path, n_frames=20, fourcc="mp4v", fps=10) -> path of a small_video-like file."""

    def make(path, n_frames: int = SMALL_VIDEO_FRAMES, fourcc: str = "mp4v", fps: float = SMALL_VIDEO_FPS):
        return write_video(path, (small_video_frame(i % SMALL_VIDEO_FRAMES) for i in range(n_frames)), fps, fourcc)

    return make


@pytest.fixture(scope="session")
def small_video(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("video") / "small.mp4"
    return write_video(path, (small_video_frame(i) for i in range(SMALL_VIDEO_FRAMES)))


@pytest.fixture(scope="session")
def hoe_model_tiny(tmp_path_factory) -> Path:
    """A random-init tiny Part-HOE ONNX model (orientation + confidence outputs)."""
    out = tmp_path_factory.mktemp("hoe") / "tiny.onnx"
    proc = subprocess.run([sys.executable, "-m", "export.to_onnx", "--random-init", "--config", "tiny",
                           "--output", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and out.is_file(), proc.stderr[-2000:]
    return out


@pytest.fixture(scope="session")
def yolox_stub_model(tmp_path_factory) -> Path:
    """A YOLOX-format ONNX (416 input, [1,3549,85] raw output) that finds STUB_PERSON_BOX in every frame."""
    from yolox_stub import build_yolox_stub

    path = tmp_path_factory.mktemp("det") / "yolox_stub.onnx"
    return build_yolox_stub(path, 416, persons=[STUB_PERSON_BOX], frame_hw=SMALL_VIDEO_HW)


# Tests that open sessions with onnxruntime's own default options (onnxruntime.quantization's calibrator,
# InferenceSession in a test) run first: once any test of this process has created onnxruntime's process-wide
# thread pool (every Pipeline does, PipelineConfig.shared_pool), onnxruntime refuses such sessions
# ("use_per_session_threads must be false when using a global thread pool"), and the pool cannot be removed.
PLAIN_SESSIONS_FIRST = ("tests/export/", "tests/detect/", "tests/io/", "tests/hoe/")


def pytest_collection_modifyitems(session, config, items):
    def rank(item):
        rel = str(item.path.relative_to(REPO))
        return next((i for i, p in enumerate(PLAIN_SESSIONS_FIRST) if rel.startswith(p)), len(PLAIN_SESSIONS_FIRST))

    items.sort(key=rank)  # stable: the order within each group is pytest's own
