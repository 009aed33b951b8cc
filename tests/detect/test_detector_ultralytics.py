"""ultralytics YOLO detect files (runtime/detect/ultralytics.py): letterbox, tensor, raw and nms=True decoding,
metadata checks.

References are ultralytics' own steps written out by hand in each test (``LetterBox(auto=False, center=True)``:
r = min, Python ``round`` for the content size, top/left = round(pad/2 - 0.1); ``BasePredictor.preprocess``:
BGR -> RGB, /255; ``non_max_suppression``: xywh -> xyxy, score > thr, torchvision NMS; ``scale_boxes`` with the
letterbox's own pad: minus (left, top), / r), hand-computed boxes, and stand-in ONNX files with the exporter's
real names, shapes and metadata (bench/detector_standins.py).
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from bench.detector_standins import constant_model, ultralytics_metadata, ultralytics_standin
from runtime.detect.load import load_detector
from runtime.detect.ultralytics import (
    UltralyticsDetector,
    decode_nms,
    letterbox,
    letterbox_geometry,
    postprocess,
)
from runtime.engine.session import make_session
from runtime.errors import HoeError
from runtime.types import Frame, PersonSource

from conftest import RecordingSession

WIDE = (576, 768)  # frame h, w: into 640 x 640, r = 5/6, content 640 x 480, top = bottom = 80
R = 640 / 768
CHAIR, CAR = 56, 2


# ---------------------------------------------------------------- letterbox and tensor

def test_letterbox_geometry_by_hand():
    g = letterbox_geometry(WIDE, (640, 640))
    assert (g.r, g.new_hw, g.top, g.bottom, g.left, g.right) == (R, (480, 640), 80, 80, 0, 0)
    # tall frame: the pad is left and right
    g = letterbox_geometry((768, 576), (640, 640))
    assert (g.new_hw, g.top, g.bottom, g.left, g.right) == ((640, 480), 0, 0, 80, 80)
    # 1000 x 751: r = 0.64, content height round(480.64) = 481, dh = 79.5 -> top round(79.4) = 79, bottom 80
    g = letterbox_geometry((751, 1000), (640, 640))
    assert (g.r, g.new_hw, g.top, g.bottom, g.left, g.right) == (0.64, (481, 640), 79, 80, 0, 0)
    # a rectangular input (imgsz 384 x 640): r = min(384/576, 640/768) = 2/3, content 512 x 384, left = right = 64
    g = letterbox_geometry(WIDE, (384, 640))
    assert (g.new_hw, g.top, g.bottom, g.left, g.right) == ((384, 512), 0, 0, 64, 64)


def test_letterbox_tensor_matches_ultralytics_steps_written_out():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (751, 1000, 3), dtype=np.uint8)
    t, g = letterbox(img, (640, 640))
    # LetterBox: resize to (640, 481) INTER_LINEAR, pad top 79 / bottom 80 with 114; predictor: BGR->RGB, CHW, /255
    ref = cv2.resize(img, (640, 481), interpolation=cv2.INTER_LINEAR)
    ref = cv2.copyMakeBorder(ref, 79, 80, 0, 0, cv2.BORDER_CONSTANT, value=(114, 114, 114))
    ref = ref[..., ::-1].transpose(2, 0, 1)[None].astype(np.float32) / np.float32(255)
    assert t.shape == (1, 3, 640, 640) and t.dtype == np.float32
    np.testing.assert_array_equal(t, ref)
    assert np.all(t[0, :, :79] == np.float32(114) / 255) and np.all(t[0, :, 560:] == np.float32(114) / 255)


def test_letterbox_is_rgb_and_keeps_a_same_size_frame():
    img = np.empty((640, 640, 3), np.uint8)
    img[:] = (10, 20, 30)  # B, G, R
    t, g = letterbox(img, (640, 640))
    assert (g.top, g.left, g.r) == (0, 0, 1.0)
    np.testing.assert_array_equal(t[0, :, 0, 0], np.float32([30, 20, 10]) / np.float32(255))


# ---------------------------------------------------------------- raw output [1, 4+nc, N]

def hand_raw(n: int = 8400) -> np.ndarray:
    """Raw output [84, N] in input pixels for the WIDE frame (x_in = x r, y_in = y r + 80)."""
    raw = np.zeros((84, n), np.float32)
    # A: person cx, cy, w, h = 320, 320, 100, 200 -> xyxy 270, 220, 370, 420 -> frame 324, 168, 444, 408
    raw[:4, 10], raw[4, 10] = [320, 320, 100, 200], 0.9
    # A': A shifted 4 px right, score 0.8: IoU 96/104 = 0.92 with A
    raw[:4, 11], raw[4, 11] = [324, 320, 100, 200], 0.8
    # B: a chair outscores the person on this anchor (0.95 > 0.6); the person column is read: kept
    raw[:4, 500], raw[4, 500], raw[4 + CHAIR, 500] = [100, 200, 60, 120], 0.6, 0.95
    # C: a car with a weak person score 0.05: below the threshold
    raw[:4, 900], raw[4, 900], raw[4 + CAR, 900] = [400, 400, 50, 50], 0.05, 0.99
    # D: past the bottom-right corner: 580, 490, 660, 590 -> frame 696, 492, 792 -> 767, 612 -> 575
    raw[:4, 8000], raw[4, 8000] = [620, 540, 80, 100], 0.5
    # E: into the top padding: 180, 70, 220, 110 -> frame 216, -12 -> 0, 264, 36
    raw[:4, 4000], raw[4, 4000] = [200, 90, 40, 40], 0.4
    return raw


EXPECTED_WIDE = np.array([
    [324, 168, 444, 408, 0.9],  # A (A' suppressed)
    [84, 72, 156, 216, 0.6],  # B: 70, 140, 130, 260 -> x 1.2, (y - 80) 1.2
    [696, 492, 767, 575, 0.5],  # D clipped to the 768 x 576 frame
    [216, 0, 264, 36, 0.4],  # E clipped at the top
], np.float32)


def test_raw_decoding_person_column_letterbox_offset_nms_and_clip():
    g = letterbox_geometry(WIDE, (640, 640))
    dets = postprocess(hand_raw()[None], g, WIDE, person=0, score_thr=0.3, nms_thr=0.45, nms_export=False)
    assert dets.dtype == np.float32
    np.testing.assert_allclose(dets, EXPECTED_WIDE, atol=1e-3)
    # a loose NMS keeps A' (324 + 4 * 1.2 = 328.8), a high threshold only A
    loose = postprocess(hand_raw(), g, WIDE, 0, 0.3, 0.95, False)
    np.testing.assert_allclose(loose[1], [328.8, 168, 448.8, 408, 0.8], atol=1e-3)
    assert len(postprocess(hand_raw(), g, WIDE, 0, 0.85, 0.45, False)) == 1
    assert len(postprocess(hand_raw(), g, WIDE, 0, 0.01, 0.45, False)) == 5  # + the car anchor's person column


def test_raw_decoding_tall_frame_left_offset():
    raw = np.zeros((84, 8400), np.float32)
    raw[:4, 7], raw[4, 7] = [300, 320, 100, 200], 0.7  # 250, 220, 350, 420 in the input; left pad 80
    g = letterbox_geometry((768, 576), (640, 640))
    dets = postprocess(raw, g, (768, 576), 0, 0.3, 0.45, False)
    np.testing.assert_allclose(dets, [[204, 264, 324, 504, 0.7]], atol=1e-3)  # (x - 80) * 1.2, y * 1.2


def test_raw_decoding_undoes_the_pad_the_letterbox_placed():
    """1000 x 751: the letterbox puts the content at top = 79; ultralytics' predictor recomputes 80 in
    scale_boxes (round((640 - 480.64) / 2 - 0.1)). The box the model sees at y = 79 + 0.64 * 100 is at y = 100."""
    raw = np.zeros((84, 8400), np.float32)
    x1, y1, x2, y2 = 200 * 0.64, 79 + 100 * 0.64, 400 * 0.64, 79 + 300 * 0.64
    raw[:4, 3], raw[4, 3] = [(x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1], 0.8
    g = letterbox_geometry((751, 1000), (640, 640))
    np.testing.assert_allclose(postprocess(raw, g, (751, 1000), 0, 0.3, 0.45, False),
                               [[200, 100, 400, 300, 0.8]], atol=1e-3)


def test_rect_input_imgsz_384x640():
    n = 48 * 80 + 24 * 40 + 12 * 20  # anchors of a 384 x 640 input
    raw = np.zeros((84, n), np.float32)
    # frame box 300, 150, 450, 450 -> x 2/3 + 64, y 2/3: 264, 100, 364, 300
    raw[:4, 42], raw[4, 42] = [314, 200, 100, 200], 0.9
    g = letterbox_geometry(WIDE, (384, 640))
    np.testing.assert_allclose(postprocess(raw, g, WIDE, 0, 0.3, 0.45, False), [[300, 150, 450, 450, 0.9]],
                               atol=1e-3)


# ---------------------------------------------------------------- nms=True output [1, max_det, 6]

def hand_nms_rows() -> np.ndarray:
    rows = np.zeros((300, 6), np.float32)  # zero rows after the last detection, as the exporter pads
    rows[0] = [270, 220, 370, 420, 0.9, 0]  # A
    rows[1] = [70, 140, 130, 260, 0.95, CHAIR]  # the chair: not a person
    rows[2] = [290, 220, 390, 420, 0.7, 0]  # overlaps A: IoU 80/120 = 0.67
    rows[3] = [580, 490, 660, 590, 0.5, 0]  # D, past the corner
    rows[4] = [10, 100, 50, 200, 0.2, 0]  # below the threshold
    return rows


def test_nms_export_rows_class_filter_threshold_and_the_projects_nms():
    rows = hand_nms_rows()
    boxes, scores = decode_nms(rows[None], person=0, score_thr=0.3)
    np.testing.assert_array_equal(scores, np.float32([0.9, 0.7, 0.5]))
    g = letterbox_geometry(WIDE, (640, 640))
    dets = postprocess(rows, g, WIDE, 0, 0.3, 0.45, nms_export=True)
    np.testing.assert_allclose(dets, [[324, 168, 444, 408, 0.9], [696, 492, 767, 575, 0.5]], atol=1e-3)
    # at nms_thr 0.7 (the export's own default IoU) the overlapping person stays: 290 * 1.2 = 348
    dets = postprocess(rows, g, WIDE, 0, 0.3, 0.7, nms_export=True)
    np.testing.assert_allclose(dets[1], [348, 168, 468, 408, 0.7], atol=1e-3)


# ---------------------------------------------------------------- end to end through stand-in files

def test_detector_on_a_raw_export_standin(tmp_path):
    path = ultralytics_standin(tmp_path / "yolo11n.onnx", hand_raw()[None])
    det = load_detector(path, score_thr=0.3, nms_thr=0.45)
    assert isinstance(det, UltralyticsDetector) and isinstance(det, PersonSource)
    assert det.kind == "ultralytics" and det.input_size == (640, 640) and not det.file.nms_export
    d = det(Frame(image=np.zeros((*WIDE, 3), np.uint8), index=0, time_s=0.0))
    np.testing.assert_allclose(d.to_array(), EXPECTED_WIDE, atol=1e-3)


def test_the_session_is_fed_the_letterboxed_rgb_tensor(tmp_path):
    path = ultralytics_standin(tmp_path / "y.onnx", hand_raw()[None])
    sess = RecordingSession(make_session(path))
    det = UltralyticsDetector(path, session=sess)
    img = np.random.default_rng(3).integers(0, 256, (*WIDE, 3), dtype=np.uint8)
    det(img)
    (feed,) = sess.feeds
    ref = cv2.copyMakeBorder(cv2.resize(img, (640, 480)), 80, 80, 0, 0, cv2.BORDER_CONSTANT, value=(114,) * 3)
    np.testing.assert_array_equal(feed["images"], ref[..., ::-1].transpose(2, 0, 1)[None].astype(np.float32) / 255)


def test_detector_on_an_nms_export_standin_with_and_without_args_metadata(tmp_path):
    rows = hand_nms_rows()[None]
    path = ultralytics_standin(tmp_path / "yolo11n_nms.onnx", rows, nms=True)
    det = load_detector(path, score_thr=0.3, nms_thr=0.45)
    assert det.file.nms_export and det.kind == "ultralytics-nms"
    np.testing.assert_allclose(det.detect_array(np.zeros((*WIDE, 3), np.uint8)),
                               [[324, 168, 444, 408, 0.9], [696, 492, 767, 575, 0.5]], atol=1e-3)
    # an end-to-end head (YOLOv10 / YOLO26) writes no nms argument: the [1, 300, 6] shape says it
    meta = ultralytics_metadata()
    del meta["args"]
    path = ultralytics_standin(tmp_path / "yolo26n.onnx", rows, metadata=meta)
    assert load_detector(path).file.nms_export
    # a YOLOv10-style end-to-end head is exported with nms=False in args, yet gives rows of 6
    path = ultralytics_standin(tmp_path / "yolov10n.onnx", rows, nms=False)
    det = UltralyticsDetector(path, score_thr=0.3)  # built from the path alone
    assert det.file.nms_export
    np.testing.assert_allclose(det.detect_array(np.zeros((*WIDE, 3), np.uint8)),
                               [[324, 168, 444, 408, 0.9], [696, 492, 767, 575, 0.5]], atol=1e-3)


def test_dynamic_export_runs_at_its_imgsz(tmp_path):
    n = 48 * 80 + 24 * 40 + 12 * 20
    raw = np.zeros((1, 84, n), np.float32)
    raw[0, :4, 42], raw[0, 4, 42] = [314, 200, 100, 200], 0.9
    path = ultralytics_standin(tmp_path / "dyn.onnx", raw, imgsz=(384, 640), dynamic=True)
    sess = RecordingSession(make_session(path))
    det = UltralyticsDetector(path, session=sess)
    assert det.input_size == (384, 640)
    np.testing.assert_allclose(det.detect_array(np.zeros((*WIDE, 3), np.uint8)), [[300, 150, 450, 450, 0.9]],
                               atol=1e-3)
    assert sess.feeds[0]["images"].shape == (1, 3, 384, 640)


def test_person_is_the_class_named_person(tmp_path):
    raw = np.zeros((1, 6, 8400), np.float32)  # names {0: car, 1: person}: 4 box rows, car, person
    raw[0, :4, 5], raw[0, 4, 5] = [320, 320, 100, 200], 0.9  # a car
    raw[0, :4, 6], raw[0, 5, 6] = [100, 200, 60, 120], 0.6  # a person
    path = ultralytics_standin(tmp_path / "two.onnx", raw, names=("car", "person"))
    det = load_detector(path)
    assert det.file.person == 1
    np.testing.assert_allclose(det.detect_array(np.zeros((*WIDE, 3), np.uint8)), [[84, 72, 156, 216, 0.6]],
                               atol=1e-3)


def test_half_precision_input(tmp_path):
    path = constant_model(tmp_path / "half.onnx", "images", [1, 3, 640, 640], {"output0": hand_raw()[None]},
                          ultralytics_metadata(), input_dtype=np.float16)
    det = load_detector(path)
    assert det.file.half
    np.testing.assert_allclose(det.detect_array(np.zeros((*WIDE, 3), np.uint8)), EXPECTED_WIDE, atol=1e-3)


# ---------------------------------------------------------------- refusals

@pytest.mark.parametrize("task", ["segment", "pose", "obb", "classify"])
def test_refuses_other_tasks_naming_the_task(tmp_path, task):
    path = ultralytics_standin(tmp_path / f"{task}.onnx", hand_raw()[None], task=task)
    with pytest.raises(HoeError) as e:
        load_detector(path)
    msg = str(e.value)
    assert f"ultralytics {task} model" in msg and "detect model" in msg and "yolo export" in msg and "\n" not in msg


def test_refuses_a_model_without_persons(tmp_path):
    path = ultralytics_standin(tmp_path / "cars.onnx", np.zeros((1, 6, 8400), np.float32), names=("car", "truck"))
    with pytest.raises(HoeError, match=r"cars.onnx: this ultralytics model has no 'person' class .*car, truck"):
        load_detector(path)


def test_refuses_bad_metadata_batch_and_shapes(tmp_path):
    meta = ultralytics_metadata()
    meta["names"] = "__import__('os').system('true')"  # not a literal: never evaluated
    path = ultralytics_standin(tmp_path / "n.onnx", hand_raw()[None], metadata=meta)
    with pytest.raises(HoeError, match="metadata 'names'"):
        load_detector(path)
    path = constant_model(tmp_path / "b4.onnx", "images", [4, 3, 640, 640], {"output0": hand_raw()[None]},
                          ultralytics_metadata())
    with pytest.raises(HoeError, match="batch=4"):
        load_detector(path)
    path = ultralytics_standin(tmp_path / "nc.onnx", np.zeros((1, 20, 8400), np.float32))  # 80 names
    with pytest.raises(HoeError, match=r"does not fit its 80 class names \(expected \[1, 84, N\]\)"):
        load_detector(path)
    path = ultralytics_standin(tmp_path / "says_nms.onnx", hand_raw()[None], nms=True)
    with pytest.raises(HoeError, match="nms=True"):
        load_detector(path)
