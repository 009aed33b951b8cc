"""ONNX estimator: decoding against hand-computed vectors, and refusal of wrong models."""
import logging
import math

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from export import to_onnx
from runtime.errors import HoeError
from runtime.hoe.estimator import HoeEstimator, decode_orientation, read_model_meta


def onehot(i, n=72):
    p = np.zeros(n)
    p[i] = 1.0
    return p


def test_decode_one_hot_and_official_value():
    deg, cont = decode_orientation(np.stack([onehot(0), onehot(10), onehot(71)]))
    assert deg.tolist() == [0.0, 50.0, 355.0]
    assert np.allclose(cont, [0.0, 50.0, 355.0])


def test_decode_wraps_around_zero():
    p = np.zeros(72)
    p[0], p[71] = 0.5, 0.5  # halfway between 0 and 355
    deg, cont = decode_orientation(p)
    assert deg[0] == 0.0  # first maximum, as numpy/torch argmax
    assert cont[0] == pytest.approx(357.5, abs=1e-9)
    p = np.zeros(72)
    p[71], p[1] = 0.6, 0.4  # 355 and 5 degrees
    ang = math.degrees(math.atan2(0.6 * math.sin(math.radians(-5)) + 0.4 * math.sin(math.radians(5)),
                                  0.6 * math.cos(math.radians(-5)) + 0.4 * math.cos(math.radians(5)))) % 360
    assert decode_orientation(p)[1][0] == pytest.approx(ang)
    assert 358.0 < ang < 360.0


def test_decode_between_bins_and_far_mass_ignored():
    p = np.zeros(72)
    p[1], p[2] = 0.6, 0.4
    ang = math.degrees(math.atan2(0.6 * math.sin(math.radians(5)) + 0.4 * math.sin(math.radians(10)),
                                  0.6 * math.cos(math.radians(5)) + 0.4 * math.cos(math.radians(10))))
    assert decode_orientation(p)[1][0] == pytest.approx(ang)
    q = np.zeros(72)
    q[10], q[46] = 0.55, 0.45  # a front/back ambiguity: 50 vs 230 degrees; the far mode is outside +-30
    deg, cont = decode_orientation(q)
    assert deg[0] == 50.0 and cont[0] == pytest.approx(50.0)
    r = np.zeros(72)
    r[10], r[16], r[17] = 0.5, 0.3, 0.2  # 30 deg away is inside the window, 35 is not
    ang = math.degrees(math.atan2(0.5 * math.sin(math.radians(50)) + 0.3 * math.sin(math.radians(80)),
                                  0.5 * math.cos(math.radians(50)) + 0.3 * math.cos(math.radians(80))))
    assert decode_orientation(r)[1][0] == pytest.approx(ang)


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("est") / "tiny.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(out)]) == 0
    return out


def test_estimator_runs_batches_and_warns_on_random_init(tiny_model, caplog):
    with caplog.at_level(logging.WARNING):
        est = HoeEstimator(tiny_model)
    assert "RANDOM-INIT" in caplog.text
    assert est.provider == "CPUExecutionProvider" and not est.meta.trained and est.meta.input_hw == (256, 192)
    x = np.random.default_rng(0).standard_normal((3, 3, 256, 192)).astype(np.float32)
    ests = est.estimate(x)
    raw = est.infer(x)
    assert len(ests) == 3
    for e, probs, conf in zip(ests, raw.orientation, raw.confidence):
        assert e.deg == 5.0 * int(np.argmax(probs)) and 0 <= e.deg_continuous < 360 and 0 < e.confidence < 1
        assert abs(float(probs.sum()) - 1.0) < 1e-4 and e.confidence == pytest.approx(float(conf))
    assert est.estimate(np.zeros((0, 3, 256, 192), np.float32)) == []


def test_estimate_boxes_crops_at_the_model_size_and_keeps_box_order(tiny_model):
    """estimate_boxes == crop each valid box alone (second formulation) then estimate; invalid boxes are None."""
    from runtime.hoe.crop import crop_batch

    est = HoeEstimator(tiny_model, warn_untrained=False)
    rng = np.random.default_rng(1)
    img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8)
    boxes = [[10, 20, 60, 200], [np.nan, 0, 5, 5], [150, 30, 230, 220], [5, 5, 5, 50]]
    out = est.estimate_boxes(img, boxes)
    assert [o is None for o in out] == [False, True, False, True]
    for i in (0, 2):
        single = crop_batch(img, [boxes[i]], est.normalizer, output_hw=(256, 192))
        (ref,) = est.estimate(single.images)
        assert out[i].deg == ref.deg and out[i].confidence == pytest.approx(ref.confidence, abs=1e-6)


def plain_model(path, in_shape, metadata=None, out_name="output", out_shape=(1, 3549, 85)):
    """A one-node ONNX model with a chosen input shape and optional metadata (e.g. a YOLOX look-alike)."""
    x = helper.make_tensor_value_info("images", TensorProto.FLOAT, list(in_shape))
    y = helper.make_tensor_value_info(out_name, TensorProto.FLOAT, list(out_shape))
    shape = helper.make_tensor("shape", TensorProto.INT64, [len(out_shape)], list(out_shape))
    zeros = helper.make_node("ConstantOfShape", ["shape"], [out_name])
    g = helper.make_graph([zeros], "g", [x], [y], initializer=[shape])
    m = helper.make_model(g, opset_imports=[helper.make_opsetid("", 17)])
    for k, v in (metadata or {}).items():
        m.metadata_props.add(key=k, value=v)
    onnx.save(m, str(path))
    return path


def test_estimator_refuses_wrong_models(tmp_path, tiny_model):
    yolox = plain_model(tmp_path / "yolox_nano.onnx", (1, 3, 416, 416))
    with pytest.raises(HoeError, match="not a Part-HOE orientation model.*--detector"):
        HoeEstimator(yolox)
    meta = {p.key: p.value for p in onnx.load(str(tiny_model), load_external_data=False).metadata_props}
    wrong = plain_model(tmp_path / "wrong.onnx", ("N", 3, 224, 224), meta, "orientation", (1, 72))
    with pytest.raises(HoeError, match=r"input 'images' has shape .*224.*expected \[N,3,256,192\]"):
        HoeEstimator(wrong)
    partial = dict(meta)
    partial.pop("weights")
    with pytest.raises(HoeError, match="lacks weights"):
        read_model_meta(plain_model(tmp_path / "nometa.onnx", ("N", 3, 256, 192), partial, "orientation", (1, 72)))
    with pytest.raises(HoeError, match="model not found"):
        HoeEstimator(tmp_path / "absent.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\x00not onnx")
    with pytest.raises(HoeError, match="junk.onnx is not an ONNX Part-HOE model"):
        HoeEstimator(junk)


def test_bin_offset_shifts_only_the_continuous_angle():
    deg, cont = decode_orientation(np.stack([onehot(0), onehot(71)]), 5.0, 2.5)
    assert deg.tolist() == [0.0, 355.0]  # the official value is unchanged
    assert cont == pytest.approx([2.5, 357.5])
    p = np.zeros(72)
    p[71], p[0] = 0.5, 0.5  # between 357.5 and 2.5 with floor labels: 0
    assert decode_orientation(p, 5.0, 2.5)[1][0] % 360 == pytest.approx(0.0, abs=1e-9)
