"""``runtime.detect.load.load_detector``: which kind a file is, refusals of files it does not know, and the one
contract of every kind (the same persons in a frame come back as the same Detections, whatever the file).

Each kind's stand-in encodes the same frame-pixel persons through that kind's own documented geometry,
written out here by hand: YOLOX (tests/yolox_stub.py: ratio r, top-left), ultralytics (x r + left,
y r + top, centred pad), RTMDet (x ratio, y ratio, top-left).
"""
from __future__ import annotations

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from bench.detector_standins import constant_model, mmdeploy_standin, standin_paths, ultralytics_standin
from runtime.detect.load import load_detector
from runtime.detect.rtmdet import RtmdetDetector
from runtime.detect.ultralytics import UltralyticsDetector
from runtime.detect.yolox import YoloxDetector
from runtime.errors import HoeError
from runtime.pipeline import Pipeline, PipelineConfig
from runtime.types import Frame, PersonSource

from yolox_stub import build_yolox_stub

FRAME_HW = (576, 768)
PERSONS = [(100, 40, 180, 300, 0.9), (400, 120, 470, 500, 0.7), (700, 300, 767, 575, 0.5)]  # x1 y1 x2 y2 score


def standins(tmp_path) -> dict[str, object]:
    """One file per kind holding PERSONS (plus a chair outscoring nothing) for a 768 x 576 frame."""
    # ultralytics at 640: r = 640/768, content 640 x 480, top = 80
    r = 640 / 768
    raw = np.zeros((1, 84, 8400), np.float32)
    rows = np.zeros((1, 300, 6), np.float32)
    for i, (x1, y1, x2, y2, s) in enumerate(PERSONS):
        bx = [x1 * r, y1 * r + 80, x2 * r, y2 * r + 80]
        raw[0, :4, 100 + i] = [(bx[0] + bx[2]) / 2, (bx[1] + bx[3]) / 2, bx[2] - bx[0], bx[3] - bx[1]]
        raw[0, 4, 100 + i] = s
        rows[0, i] = [*bx, s, 0]
    raw[0, :4, 50], raw[0, 4 + 56, 50] = [320, 320, 50, 50], 0.99  # a chair
    rows[0, 3] = [300, 300, 350, 350, 0.99, 56]
    # RTMDet at 640: ratio = 640/768, top-left
    dets = np.zeros((10, 5), np.float32)
    labels = np.full(10, 56, np.int64)
    for i, (x1, y1, x2, y2, s) in enumerate(PERSONS):
        dets[i], labels[i] = [x1 * r, y1 * r, x2 * r, y2 * r, s], 0
    dets[5] = [10, 10, 60, 60, 0.99]  # a chair
    (tmp_path / "rtmdet").mkdir()
    return {
        "yolox": build_yolox_stub(tmp_path / "yolox_s.onnx", 640, persons=PERSONS, frame_hw=FRAME_HW),
        "ultralytics": ultralytics_standin(tmp_path / "yolo11n.onnx", raw),
        "ultralytics-nms": ultralytics_standin(tmp_path / "yolo11n_nms.onnx", rows, nms=True),
        "rtmdet": mmdeploy_standin(tmp_path / "rtmdet" / "end2end.onnx", dets, labels),
    }


def test_each_kind_is_recognised_and_gives_the_same_detections(tmp_path):
    frame = Frame(image=np.zeros((*FRAME_HW, 3), np.uint8), index=0, time_s=0.0)
    classes = {"yolox": YoloxDetector, "ultralytics": UltralyticsDetector, "ultralytics-nms": UltralyticsDetector,
               "rtmdet": RtmdetDetector}
    for kind, path in standins(tmp_path).items():
        det = load_detector(path, score_thr=0.1, nms_thr=0.45)
        assert type(det) is classes[kind] and det.kind == kind and isinstance(det, PersonSource), kind
        d = det(frame)
        np.testing.assert_allclose(d.to_array(), np.array(PERSONS, np.float32), atol=2e-3, err_msg=kind)
        assert d.boxes.dtype == np.float32 and np.all(np.diff(d.scores) <= 0)


def test_the_pipeline_takes_every_kind_by_path(tmp_path, hoe_model_tiny):
    for kind, path in standins(tmp_path).items():  # shared_pool off: onnxruntime's global pool is process state
        pipe = Pipeline(hoe_model_tiny, path, config=PipelineConfig(shared_pool=False), warn_untrained=False)
        assert pipe.source.kind == kind and pipe.source.score_thr == PipelineConfig().low_score_thr
        for i in range(2):  # the tracker confirms a person at its second detection
            r = pipe.process(Frame(image=np.zeros((*FRAME_HW, 3), np.uint8), index=i, time_s=i / 10))
        # 0.5 is under the birth score (score_thr 0.5 + the tracker's margin 0.2): never a track
        assert sorted(round(p.score, 3) for p in r.persons) == [0.7, 0.9], kind


def test_benchmark_standins_load_as_their_kinds(tmp_path):
    paths = standin_paths(tmp_path)
    assert sorted(paths) == ["rtmdet", "ultralytics", "ultralytics-nms", "yolox"]
    frame = np.zeros((576, 768, 3), np.uint8)
    for kind, path in paths.items():
        det = load_detector(path, score_thr=0.1)
        assert det.kind == kind and len(det(frame)) == 5, kind


# ---------------------------------------------------------------- refusals

def _hoe_like(path):
    nodes = [helper.make_node("GlobalAveragePool", ["images"], ["g"]), helper.make_node("Flatten", ["g"], ["f"]),
             helper.make_node("MatMul", ["f", "w"], ["logits"]),
             helper.make_node("Softmax", ["logits"], ["orientation"], axis=1),
             helper.make_node("MatMul", ["f", "wc"], ["c"]), helper.make_node("Sigmoid", ["c"], ["confidence"])]
    graph = helper.make_graph(
        nodes, "hoe_like", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, 256, 192])],
        [helper.make_tensor_value_info("orientation", TensorProto.FLOAT, [1, 72]),
         helper.make_tensor_value_info("confidence", TensorProto.FLOAT, [1, 1])],
        initializer=[numpy_helper.from_array(np.ones((3, 72), np.float32), "w"),
                     numpy_helper.from_array(np.ones((3, 1), np.float32), "wc")])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 11)], ir_version=7), str(path))
    return path


def _one_line_listing_kinds(e) -> str:
    msg = str(e.value)
    assert "\n" not in msg and "YOLOX" in msg and "ultralytics" in msg and "RTMDet" in msg, msg
    return msg


def test_a_part_hoe_model_as_detector_says_so(tmp_path):
    with pytest.raises(HoeError) as e:
        load_detector(_hoe_like(tmp_path / "hoe.onnx"))
    msg = _one_line_listing_kinds(e)
    assert "hoe.onnx is a Part-HOE orientation model" in msg and "--model" in msg and "--detector" in msg


def test_unknown_files_are_refused_listing_the_known_kinds(tmp_path):
    classifier = constant_model(tmp_path / "resnet.onnx", "data", [1, 3, 224, 224],
                                {"logits": np.zeros((1, 1000), np.float32)})
    with pytest.raises(HoeError) as e:
        load_detector(classifier)
    msg = _one_line_listing_kinds(e)
    assert "resnet.onnx is not a detector this runtime knows" in msg and "logits [1, 1000]" in msg
    # an end2end with dets only (no labels), another tool's model_kind, a YOLOX-like output of the wrong size
    only_dets = constant_model(tmp_path / "dets.onnx", "input", [1, 3, 640, 640],
                               {"dets": np.zeros((1, 100, 5), np.float32)})
    with pytest.raises(HoeError) as e:
        load_detector(only_dets)
    assert "dets [1, 100, 5]" in _one_line_listing_kinds(e)
    tagged = build_yolox_stub(tmp_path / "seg.onnx", 416, metadata={"model_kind": "segmenter"})
    with pytest.raises(HoeError) as e:
        load_detector(tagged)
    assert "seg.onnx is a 'segmenter' model" in _one_line_listing_kinds(e)
    wrong_n = constant_model(tmp_path / "n.onnx", "images", [1, 3, 416, 416], {"output": np.zeros((1, 8400, 85),
                                                                                                   np.float32)})
    with pytest.raises(HoeError) as e:
        load_detector(wrong_n)
    _one_line_listing_kinds(e)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(HoeError, match=r"detector model not found: .*nope.onnx \(expected one of: YOLOX"):
        load_detector(tmp_path / "nope.onnx")
    with pytest.raises(HoeError, match="is a directory"):
        load_detector(tmp_path)


def test_ultralytics_segment_and_pose_are_refused_by_load_detector(tmp_path):
    raw = np.zeros((1, 84 + 32, 8400), np.float32)
    seg = ultralytics_standin(tmp_path / "yolo11n-seg.onnx", raw, task="segment")
    with pytest.raises(HoeError, match=r"yolo11n-seg.onnx is an ultralytics segment model \(metadata task=segment\)"):
        load_detector(seg)
    pose = ultralytics_standin(tmp_path / "yolo11n-pose.onnx", np.zeros((1, 56, 8400), np.float32),
                               names=("person",), task="pose")
    with pytest.raises(HoeError, match="ultralytics pose model"):
        load_detector(pose)
