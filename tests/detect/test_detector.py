"""YOLOX detector: letterbox, decoding, person scoring, NMS, model checks (runtime/detect/yolox.py).

References are the YOLOX code's formulas written out by hand (data_augment.preproc, demo_postprocess),
hand-computed anchor rows and boxes, and a stub model built with onnx.helper (tests/yolox_stub.py).
"""
from __future__ import annotations

import math

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from runtime.detect.yolox import YoloxDetector, decode_raw, letterbox, nms, postprocess
from runtime.engine.session import make_session
from runtime.errors import HoeError
from runtime.types import Frame, PersonSource

from yolox_stub import build_yolox_stub, raw_output

# ---------------------------------------------------------------- letterbox

def test_letterbox_wide_image_at_416_pads_bottom_with_114():
    img = np.empty((300, 600, 3), np.uint8)
    img[:] = (10, 20, 30)  # B, G, R
    t, r = letterbox(img, (416, 416))
    assert t.shape == (1, 3, 416, 416) and t.dtype == np.float32
    assert r == pytest.approx(416 / 600)
    # content block: int(600 r) x int(300 r) = 416 x 208, at the top-left; BGR kept, raw 0..255
    assert np.all(t[0, 0, :208, :] == 10) and np.all(t[0, 1, :208, :] == 20) and np.all(t[0, 2, :208, :] == 30)
    assert np.all(t[0, :, 208:, :] == 114)


def test_letterbox_tall_image_pads_right():
    img = np.full((600, 300, 3), 200, np.uint8)
    t, r = letterbox(img, (416, 416))
    assert r == pytest.approx(416 / 600)
    assert np.all(t[0, :, :, :208] == 200)
    assert np.all(t[0, :, :, 208:] == 114)


def test_letterbox_matches_yolox_preproc_written_out():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)
    # YOLOX preproc, step by step: canvas of 114, r = min, resize INTER_LINEAR, top-left, CHW float32
    import cv2
    canvas = np.ones((640, 640, 3), np.uint8) * 114
    r = min(640 / 240, 640 / 320)
    res = cv2.resize(img, (int(320 * r), int(240 * r)), interpolation=cv2.INTER_LINEAR).astype(np.uint8)
    canvas[: int(240 * r), : int(320 * r)] = res
    ref = np.ascontiguousarray(canvas.transpose(2, 0, 1), dtype=np.float32)
    t, r2 = letterbox(img, (640, 640))
    assert r2 == r == 2.0
    np.testing.assert_array_equal(t[0], ref)


def test_letterbox_same_size_is_identity():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (416, 416, 3), dtype=np.uint8)
    t, r = letterbox(img, (416, 416))
    assert r == 1.0
    np.testing.assert_array_equal(t[0], img.transpose(2, 0, 1).astype(np.float32))


# ---------------------------------------------------------------- decoding, scores, NMS

# Anchor rows at 416, computed by hand: stride 8 -> 52x52 rows 0..2703; stride 16 -> 26x26 rows 2704..3379;
# stride 32 -> 13x13 rows 3380..3548; row-major (y outer).
ROW_S8_10_5 = 5 * 52 + 10  # 270
ROW_S8_11_5 = 5 * 52 + 11  # 271
ROW_S16_3_7 = 2704 + 7 * 26 + 3  # 2889
ROW_S32_12_9 = 3380 + 9 * 13 + 12  # 3509
ROW_S32_2_2 = 3380 + 2 * 13 + 2  # 3408


def _hand_raw() -> np.ndarray:
    raw = np.zeros((3549, 85), np.float32)
    # A: person at stride 8 cell (10, 5): cx = 10.5*8 = 84, cy = 5.25*8 = 42, w = 4*8 = 32, h = 8*8 = 64
    raw[ROW_S8_10_5, :5] = [0.5, 0.25, math.log(4), math.log(8), 0.9]
    raw[ROW_S8_10_5, 5] = 0.8  # person score 0.72
    # A': duplicate of A shifted 2 px right (cx = (11 - 0.25)*8 = 86), lower score 0.8*0.8 = 0.64
    raw[ROW_S8_11_5, :5] = [-0.25, 0.25, math.log(4), math.log(8), 0.8]
    raw[ROW_S8_11_5, 5] = 0.8
    # B: a chair (class 56) outscores the person on this anchor; person score 0.9*0.6 = 0.54 must win
    # stride 16 cell (3, 7): cx = 3.5*16 = 56, cy = 7.5*16 = 120, w = 2*16 = 32, h = 5*16 = 80
    raw[ROW_S16_3_7, :5] = [0.5, 0.5, math.log(2), math.log(5), 0.9]
    raw[ROW_S16_3_7, 5] = 0.6
    raw[ROW_S16_3_7, 5 + 56] = 0.95
    # C: a car (class 2) with high objectness and a weak person column: 0.95*0.1 = 0.095, below threshold
    raw[ROW_S32_2_2, :5] = [0.5, 0.5, math.log(3), math.log(3), 0.95]
    raw[ROW_S32_2_2, 5] = 0.1
    raw[ROW_S32_2_2, 5 + 2] = 0.99
    # D: person at stride 32 cell (12, 9), reaching past the frame: cx = 400, cy = 304, w = h = 64
    raw[ROW_S32_12_9, :5] = [0.5, 0.5, math.log(2), math.log(2), 0.5]
    raw[ROW_S32_12_9, 5] = 0.9  # 0.45
    return raw


def test_decode_raw_grid_and_stride():
    out = decode_raw(_hand_raw(), (416, 416))
    np.testing.assert_allclose(out[ROW_S8_10_5], [84, 42, 32, 64], atol=1e-4)
    np.testing.assert_allclose(out[ROW_S16_3_7], [56, 120, 32, 80], atol=1e-4)
    np.testing.assert_allclose(out[ROW_S32_12_9], [400, 304, 64, 64], atol=1e-4)
    # an all-zero anchor decodes to the cell corner (gx*s, gy*s) with size s: last row = stride 32 cell (12, 12)
    np.testing.assert_allclose(out[-1], [384, 384, 32, 32], atol=1e-4)


def test_decode_raw_does_not_modify_its_input():
    raw = _hand_raw()
    before = raw.copy()
    decode_raw(raw, (416, 416))
    np.testing.assert_array_equal(raw, before)


def test_postprocess_person_column_nms_rescale_and_clip():
    frame_hw = (480, 640)
    r = min(416 / 480, 416 / 640)  # 0.65
    dets = postprocess(_hand_raw()[None], r, frame_hw, score_thr=0.3, nms_thr=0.45)
    expected = np.array([
        [68 / r, 10 / r, 100 / r, 74 / r, 0.72],  # A (A' suppressed: IoU 30/34 = 0.88)
        [40 / r, 80 / r, 72 / r, 160 / r, 0.54],  # B: person kept although the chair wins the argmax
        [368 / r, 272 / r, 639, 479, 0.45],  # D: x2 = 664.6 and y2 = 516.9 clipped to the 640x480 frame
    ], np.float32)
    assert dets.shape == (3, 5) and dets.dtype == np.float32
    np.testing.assert_allclose(dets, expected, rtol=1e-5, atol=1e-3)


def test_postprocess_duplicate_survives_a_loose_nms_and_threshold_filters():
    r = 1.0
    dets = postprocess(_hand_raw(), r, (416, 416), score_thr=0.3, nms_thr=0.9)
    assert len(dets) == 4  # A' (IoU 0.88) is kept when the NMS threshold is 0.9
    np.testing.assert_allclose(dets[1], [70, 10, 102, 74, 0.64], atol=1e-3)
    assert len(postprocess(_hand_raw(), r, (416, 416), score_thr=0.6, nms_thr=0.45)) == 1
    assert len(postprocess(_hand_raw(), r, (416, 416), score_thr=0.09, nms_thr=0.45)) == 4  # + the car anchor
    assert postprocess(np.zeros((3549, 85), np.float32), r, (416, 416), 0.3, 0.45).shape == (0, 5)


def test_nms_greedy_order():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30], [0, 0, 10, 5]], np.float32)
    scores = np.array([0.9, 0.8, 0.7, 0.95], np.float32)
    # order by score: 3, 0, 1, 2. keep 3; drop 0 (IoU 0.5 > 0.45); keep 1 (IoU with 3 = 0.43); keep 2
    assert nms(boxes, scores, 0.45).tolist() == [3, 1, 2]
    # at 0.5 the IoU-0.5 box is kept (suppression needs IoU > thr); then 1 vs 0 = 0.818 drops 1
    assert nms(boxes, scores, 0.5).tolist() == [3, 0, 2]
    assert nms(np.zeros((0, 4)), np.zeros(0), 0.45).tolist() == []


# ---------------------------------------------------------------- end to end on the stub model

def test_detector_on_stub_model_finds_the_placed_persons(tmp_path):
    frame = np.zeros((240, 320, 3), np.uint8)
    persons = [(100, 40, 180, 220, 0.9), (200, 30, 260, 200, 0.8), (10, 10, 20, 30, 0.2)]
    path = build_yolox_stub(tmp_path / "det.onnx", 416, persons=persons, frame_hw=(240, 320))
    det = YoloxDetector(path, score_thr=0.3, nms_thr=0.45)
    assert det.input_size == (416, 416)
    out = det.detect_array(frame)
    np.testing.assert_allclose(out, np.array(persons[:2], np.float32), atol=1e-3)
    d = det(Frame(image=frame, index=0, time_s=0.0))  # the PersonSource call
    assert isinstance(det, PersonSource)
    assert len(d) == 2 and d.scores[0] >= d.scores[1]
    np.testing.assert_allclose(d.boxes[1], [200, 30, 260, 200], atol=1e-3)


def test_detector_reads_640_input_and_accepts_a_shared_session_and_dynamic_batch(tmp_path):
    frame = np.zeros((720, 1280, 3), np.uint8)
    path = build_yolox_stub(tmp_path / "s.onnx", 640, persons=[(600, 100, 700, 600, 0.7)],
                            frame_hw=(720, 1280), dynamic_batch=True)
    sess = make_session(path, "cpu")
    det = YoloxDetector(path, session=sess)
    assert det.input_size == (640, 640) and det.session is sess
    np.testing.assert_allclose(det.detect_array(frame), [[600, 100, 700, 600, 0.7]], atol=1e-2)


def test_detector_one_class_model(tmp_path):
    path = build_yolox_stub(tmp_path / "p.onnx", 416, persons=[(50, 60, 90, 200, 0.6)], num_classes=1)
    np.testing.assert_allclose(YoloxDetector(path).detect_array(np.zeros((416, 416, 3), np.uint8)),
                               [[50, 60, 90, 200, 0.6]], atol=1e-3)


def test_detector_empty_frame_gives_empty_array(tmp_path):
    path = build_yolox_stub(tmp_path / "e.onnx", 416)
    out = YoloxDetector(path).detect_array(np.zeros((100, 100, 3), np.uint8))
    assert out.shape == (0, 5) and out.dtype == np.float32


# ---------------------------------------------------------------- refusals

def _hoe_like_model(path, with_meta=True):
    """A tiny model with the Part-HOE interface: images [1,3,256,192] -> orientation [1,72], confidence [1,1]."""
    nodes = [
        helper.make_node("GlobalAveragePool", ["images"], ["g"]),
        helper.make_node("Flatten", ["g"], ["f"]),
        helper.make_node("MatMul", ["f", "w"], ["logits"]),
        helper.make_node("Softmax", ["logits"], ["orientation"], axis=1),
        helper.make_node("MatMul", ["f", "wc"], ["c"]),
        helper.make_node("Sigmoid", ["c"], ["confidence"]),
    ]
    graph = helper.make_graph(
        nodes, "hoe_like",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 256, 192])],
        [helper.make_tensor_value_info("orientation", TensorProto.FLOAT, [1, 72]),
         helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [1, 1])],
        initializer=[numpy_helper.from_array(np.ones((3, 72), np.float32), "w"),
                     numpy_helper.from_array(np.ones((3, 1), np.float32), "wc")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)], ir_version=7)
    if with_meta:
        model.metadata_props.add(key="model_kind", value="part-hoe")
    onnx.save(model, str(path))
    return path


@pytest.mark.parametrize("with_meta", [True, False])
def test_refuses_a_part_hoe_model(tmp_path, with_meta):
    path = _hoe_like_model(tmp_path / "hoe.onnx", with_meta)
    with pytest.raises(HoeError) as e:
        YoloxDetector(path)
    msg = str(e.value)
    assert str(path) in msg and "Part-HOE" in msg and "YOLOX" in msg and "\n" not in msg


def test_refuses_a_non_onnx_file_and_a_missing_file(tmp_path):
    bad = tmp_path / "video.onnx"
    bad.write_bytes(b"this is not a protobuf \x00\xff" * 10)
    with pytest.raises(HoeError, match="video.onnx"):
        YoloxDetector(bad)
    with pytest.raises(HoeError, match="not found.*missing.onnx"):
        YoloxDetector(tmp_path / "missing.onnx")


def _const_model(path, input_shape, out):
    """images [input_shape] -> output = out + 0 * mean(images) (a constant of any shape)."""
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["z", "raw"], ["output"])]
    graph = helper.make_graph(
        nodes, "const",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, list(input_shape))],
        [helper.make_tensor_value_info("output", TensorProto.FLOAT, list(out.shape))],
        initializer=[numpy_helper.from_array(out.astype(np.float32), "raw"),
                     numpy_helper.from_array(np.zeros((), np.float32), "zero")])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)], ir_version=7), str(path))
    return path


def test_refuses_wrong_anchor_count_wrong_input_and_baked_in_nms(tmp_path):
    # 640-sized raw output (8400 anchors) behind a 416 input
    path = _const_model(tmp_path / "wrong_n.onnx", [1, 3, 416, 416], raw_output(640)[None])
    with pytest.raises(HoeError, match=r"wrong_n.onnx.*N = 3549"):
        YoloxDetector(path)
    # an input that is not [1, 3, S, S] with S a multiple of 32
    path = _const_model(tmp_path / "wrong_in.onnx", [1, 3, 250, 416], raw_output(416)[None])
    with pytest.raises(HoeError, match=r"wrong_in.onnx.*input"):
        YoloxDetector(path)
    path = _const_model(tmp_path / "gray.onnx", [1, 1, 416, 416], raw_output(416)[None])
    with pytest.raises(HoeError, match=r"gray.onnx.*input"):
        YoloxDetector(path)
    # MMDeploy end2end: dets [1, N, 5]
    path = _const_model(tmp_path / "e2e.onnx", [1, 3, 416, 416], np.zeros((1, 100, 5)))
    with pytest.raises(HoeError, match=r"e2e.onnx.*NMS inside"):
        YoloxDetector(path)
    # another tool's metadata
    path = build_yolox_stub(tmp_path / "k.onnx", 416, metadata={"model_kind": "segmenter"})
    with pytest.raises(HoeError, match=r"k.onnx is a 'segmenter' model"):
        YoloxDetector(path)


def test_stub_raw_output_matches_the_model(tmp_path):
    persons = [(10, 20, 50, 120, 0.9)]
    path = build_yolox_stub(tmp_path / "d.onnx", 416, persons=persons)
    import onnxruntime as ort
    out = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(
        None, {"images": np.zeros((1, 3, 416, 416), np.float32)})[0]
    np.testing.assert_array_equal(out[0], raw_output(416, persons))
