"""RTMDet end2end files (MMDeploy, as rtmlib ships them; runtime/detect/rtmdet.py): letterbox, normalisation,
``dets`` / ``labels`` decoding, the SDK pipeline.json, recognition by names and by shapes.

References are rtmlib's ``RTMDet.preprocess`` / ``postprocess`` steps written out by hand in each test
(canvas of 114, ratio = min, int() truncation, top-left paste, (x - mean) / std in BGR order in float64 then
float32; boxes / ratio, score >= thr, NMS), hand-computed boxes, and stand-in ONNX files with MMDeploy's
real names and shapes (bench/detector_standins.py).
"""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from bench.detector_standins import constant_model, mmdeploy_standin
from runtime.detect.load import load_detector
from runtime.detect.rtmdet import Preprocess, RtmdetDetector, letterbox, postprocess
from runtime.engine.session import make_session
from runtime.errors import HoeError
from runtime.types import Frame

from conftest import RecordingSession

MEAN = np.array([103.53, 116.28, 123.675])  # mmdet RTMDet data_preprocessor, BGR order
STD = np.array([57.375, 57.12, 58.395])
FRAME = (751, 1000)  # h, w: into 640 x 640, ratio 0.64, content int(640.0) x int(480.64) = 640 x 480


def rtmlib_reference(img, in_hw=(640, 640), mean=MEAN, std=STD):
    """rtmlib RTMDet.preprocess + BaseTool.inference, step by step."""
    canvas = np.ones((*in_hw, 3), np.uint8) * 114
    ratio = min(in_hw[0] / img.shape[0], in_hw[1] / img.shape[1])
    resized = cv2.resize(img, (int(img.shape[1] * ratio), int(img.shape[0] * ratio)),
                         interpolation=cv2.INTER_LINEAR).astype(np.uint8)
    canvas[: int(img.shape[0] * ratio), : int(img.shape[1] * ratio)] = resized
    norm = (canvas - np.array(mean)) / np.array(std)  # float64, as rtmlib
    return np.ascontiguousarray(norm.transpose(2, 0, 1), dtype=np.float32)[None], ratio


# ---------------------------------------------------------------- letterbox and normalisation

def test_letterbox_matches_rtmlib_written_out():
    img = np.random.default_rng(0).integers(0, 256, (*FRAME, 3), dtype=np.uint8)
    t, ratio = letterbox(img, (640, 640))
    ref, ref_ratio = rtmlib_reference(img)
    assert ratio == ref_ratio == 0.64 and t.dtype == np.float32 and t.shape == (1, 3, 640, 640)
    np.testing.assert_array_equal(t, ref)
    # the content is truncated to 480 rows (int(480.64)) at the top-left; row 480 on is normalised padding
    np.testing.assert_allclose(t[0, :, 480:, :].reshape(3, -1).T, np.broadcast_to((114 - MEAN) / STD, (160 * 640, 3)),
                               rtol=1e-6)
    tall, _ = letterbox(img.transpose(1, 0, 2).copy(), (640, 640))  # 1000 x 751: padding right of column 480
    assert np.all(tall[0, 0, :, 480:] == np.float32((114 - 103.53) / 57.375))


def test_normalisation_is_bgr_per_channel():
    img = np.empty((640, 640, 3), np.uint8)
    img[:] = (10, 20, 30)  # B, G, R
    t, ratio = letterbox(img, (640, 640))
    assert ratio == 1.0
    np.testing.assert_allclose(t[0, :, 5, 5], [(10 - 103.53) / 57.375, (20 - 116.28) / 57.12, (30 - 123.675) / 58.395],
                               rtol=1e-6)


# ---------------------------------------------------------------- dets / labels

def hand_dets():
    dets = np.zeros((100, 5), np.float32)  # later rows: zero score
    labels = np.zeros(100, np.int64)
    dets[0] = [64, 32, 192, 288, 0.9]  # person -> frame 100, 50, 300, 450
    dets[1], labels[1] = [64, 32, 192, 288, 0.95], 56  # a chair on the same spot: not a person
    dets[2] = [70.4, 32, 198.4, 288, 0.8]  # person, frame 110..310: IoU 190/210 = 0.90 with the first
    dets[3] = [608, 320, 672, 416, 0.5]  # person past the right edge: frame 950, 500, 1050 -> 999, 650
    dets[4] = [300, 300, 340, 380, 0.2]  # below the threshold
    dets[5] = [0, 448, 64, 512, 0.3]  # exactly at the threshold (rtmlib keeps score >= thr); y2 800 -> 750
    return dets, labels


EXPECTED = np.array([[100, 50, 300, 450, 0.9], [950, 500, 999, 650, 0.5], [0, 700, 100, 750, 0.3]], np.float32)


def test_decode_label_filter_ratio_threshold_nms_and_clip():
    dets, labels = hand_dets()
    out = postprocess(dets[None], labels[None], 0.64, FRAME, score_thr=0.3, nms_thr=0.45)
    np.testing.assert_allclose(out, EXPECTED, atol=1e-3)
    loose = postprocess(dets, labels, 0.64, FRAME, 0.3, 0.95)  # the overlapping person survives a loose NMS
    np.testing.assert_allclose(loose[1], [110, 50, 310, 450, 0.8], atol=1e-3)
    assert len(postprocess(dets, labels, 0.64, FRAME, 0.1, 0.45)) == 4  # + the 0.2 person
    assert postprocess(np.zeros((0, 5)), np.zeros(0), 0.64, FRAME, 0.3, 0.45).shape == (0, 5)


# ---------------------------------------------------------------- end to end through stand-in files

def test_detector_on_an_end2end_standin(tmp_path):
    dets, labels = hand_dets()
    path = mmdeploy_standin(tmp_path / "end2end.onnx", dets, labels)
    sess = RecordingSession(make_session(path))
    det = RtmdetDetector(path, score_thr=0.3, nms_thr=0.45, session=sess)
    img = np.random.default_rng(1).integers(0, 256, (*FRAME, 3), dtype=np.uint8)
    d = det(Frame(image=img, index=0, time_s=0.0))
    np.testing.assert_allclose(d.to_array(), EXPECTED, atol=1e-3)
    np.testing.assert_array_equal(sess.feeds[0]["input"], rtmlib_reference(img)[0])
    assert isinstance(load_detector(path), RtmdetDetector)


def test_an_instance_model_masks_output_is_not_read_and_the_path_alone_builds_it(tmp_path):
    dets, labels = hand_dets()
    path = constant_model(tmp_path / "rtmdet-ins.onnx", "input", [1, 3, 640, 640],
                          {"dets": dets[None], "labels": labels[None], "masks": np.zeros((1, 100, 8, 8), np.float32)})
    det = RtmdetDetector(path, score_thr=0.3)
    assert det.output_names == ["dets", "labels"]
    np.testing.assert_allclose(det.detect_array(np.zeros((*FRAME, 3), np.uint8)), EXPECTED, atol=1e-3)


def test_recognised_by_shapes_when_outputs_have_other_names_and_dynamic_input(tmp_path):
    dets, labels = hand_dets()
    path = mmdeploy_standin(tmp_path / "e2e.onnx", dets, labels, dynamic=True, output_names=("boxes", "classes"))
    det = load_detector(path, score_thr=0.3)
    assert isinstance(det, RtmdetDetector) and det.input_size == (640, 640)  # rtmlib's default size
    np.testing.assert_allclose(det.detect_array(np.zeros((*FRAME, 3), np.uint8)), EXPECTED, atol=1e-3)


def test_static_input_size_is_read_from_the_file(tmp_path):
    dets = np.array([[32, 16, 96, 144, 0.9]], np.float32)  # 320 x 320 input, frame 751 x 1000: ratio 0.32
    path = mmdeploy_standin(tmp_path / "nano.onnx", dets, np.zeros(1, np.int64), input_hw=(320, 320))
    det = load_detector(path)
    assert det.input_size == (320, 320)
    np.testing.assert_allclose(det.detect_array(np.zeros((*FRAME, 3), np.uint8)), [[100, 50, 300, 450, 0.9]],
                               atol=1e-3)


# ---------------------------------------------------------------- the SDK pipeline.json

def sdk_pipeline(normalize: dict | None, size=(320, 320), pad=(114, 114, 114)) -> dict:
    """The layout of MMDeploy's SDK pipeline.json (the file rtmlib's zips carry next to end2end.onnx)."""
    transforms = [{"type": "LoadImageFromFile"}, {"type": "Resize", "keep_ratio": True, "size": list(size)},
                  {"type": "Pad", "size": list(size), "pad_val": {"img": list(pad)}}]
    if normalize is not None:
        transforms.append({"type": "Normalize", **normalize})
    transforms += [{"type": "Pad", "size_divisor": 1}, {"type": "DefaultFormatBundle"},
                   {"type": "Collect", "keys": ["img"], "meta_keys": ["ori_shape", "scale_factor"]}]
    return {"pipeline": {"input": ["img"], "output": ["post_output"], "tasks": [
        {"type": "Task", "module": "Transform", "name": "Preprocess", "input": ["img"], "output": ["prep_output"],
         "transforms": transforms},
        {"name": "rtmdet", "type": "Task", "module": "Net", "input": ["prep_output"], "output": ["infer_output"]},
        {"type": "Task", "module": "mmdet", "name": "postprocess", "component": "ResizeBBox"}]}}


def test_pipeline_json_gives_size_of_a_dynamic_input_and_its_normalisation(tmp_path):
    dets, labels = hand_dets()
    path = mmdeploy_standin(tmp_path / "end2end.onnx", dets * np.float32([0.5, 0.5, 0.5, 0.5, 1]), labels,
                            dynamic=True)
    rgb = {"to_rgb": True, "mean": [123.675, 116.28, 103.53], "std": [58.395, 57.12, 57.375]}
    (tmp_path / "pipeline.json").write_text(json.dumps(sdk_pipeline(rgb)))
    sess = RecordingSession(make_session(path))
    det = RtmdetDetector(path, score_thr=0.3, session=sess)
    assert det.input_size == (320, 320) and det.file.pre.to_rgb
    img = np.empty((*FRAME, 3), np.uint8)
    img[:] = (10, 20, 30)
    np.testing.assert_allclose(det.detect_array(img), EXPECTED, atol=1e-3)  # ratio 0.32, boxes halved
    np.testing.assert_allclose(sess.feeds[0]["input"][0, :, 0, 0],
                               [(30 - 123.675) / 58.395, (20 - 116.28) / 57.12, (10 - 103.53) / 57.375], rtol=1e-6)


def test_pipeline_json_without_normalize_means_raw_pixels(tmp_path):
    """MMDeploy's YOLOX files (rtmlib ships them too) have the same interface and take raw pixels."""
    dets, labels = hand_dets()
    path = mmdeploy_standin(tmp_path / "end2end.onnx", dets, labels)
    (tmp_path / "pipeline.json").write_text(json.dumps(sdk_pipeline(None, size=(640, 640), pad=(0, 0, 0))))
    sess = RecordingSession(make_session(path))
    RtmdetDetector(path, session=sess)(np.full((*FRAME, 3), 200, np.uint8))
    t = sess.feeds[0]["input"]
    assert np.all(t[0, :, :480] == 200) and np.all(t[0, :, 480:] == 0)


def test_a_broken_pipeline_json_is_one_error_line(tmp_path):
    path = mmdeploy_standin(tmp_path / "end2end.onnx", *hand_dets())
    (tmp_path / "pipeline.json").write_text("{not json")
    with pytest.raises(HoeError, match=r"pipeline.json is not an MMDeploy SDK pipeline") as e:
        load_detector(path)
    assert "\n" not in str(e.value)
    (tmp_path / "pipeline.json").write_text(json.dumps(sdk_pipeline({"mean": [1, 2], "std": [1, 1, 1]})))
    with pytest.raises(HoeError, match="Normalize mean should be three numbers"):
        load_detector(path)


def test_preprocess_defaults_are_rtmlibs():
    p = Preprocess()
    assert p.mean == (103.53, 116.28, 123.675) and p.std == (57.375, 57.12, 58.395) and not p.to_rgb
    assert p.pad == (114, 114, 114)
