"""export/quantize.py: static int8 files (structure, metadata, outputs against the fp32 file), offline
optimisation, and drift() against hand-computed cases."""
import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from export.quantize import (
    attention_matmuls,
    calibration_crops_from_video,
    drift,
    optimize_offline,
    quantize_static_int8,
)
from runtime.errors import HoeError
from runtime.hoe.estimator import HoeEstimator


def onehot(i, n=72, on=1.0):
    p = np.full(n, (1.0 - on) / (n - 1))
    p[i] = on
    return p


@pytest.fixture(scope="module")
def calib():
    """Smooth image-like inputs (normalised gradients and blobs), not noise: calibration sees the value range
    a real crop has."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:256, 0:192] / 255.0
    out = []
    for _ in range(6):
        img = np.stack([np.sin(xx * rng.uniform(2, 9) + rng.uniform(0, 6)), yy * rng.uniform(-2, 2),
                        np.cos(yy * rng.uniform(2, 9))]) * 1.5
        out.append(img)
    return np.asarray(out, np.float32)


def ort_probs(path, x):
    est = HoeEstimator(path, warn_untrained=False)
    out = est.infer(x)
    return out.orientation, out.confidence, est


def test_static_qdq_structure_metadata_and_outputs(hoe_model_tiny, calib, tmp_path):
    q = quantize_static_int8(hoe_model_tiny, tmp_path / "q.onnx", calib)
    m = onnx.load(str(q))
    props = {p.key: p.value for p in m.metadata_props}
    assert props["precision"] == "int8" and props["model_kind"] == "part-hoe"
    assert props["quantization"].startswith("static qdq s8") and "6 crops" in props["quantization"]
    inits = {i.name: numpy_helper.to_array(i) for i in m.graph.initializer}
    producers = {o: n for n in m.graph.node for o in n.output}
    heads = {"/conv_for_conf1/Conv", "/conv_for_conf2/Conv"}  # the confidence branch stays fp32 by default
    convs = [n for n in m.graph.node if n.op_type == "Conv"]
    assert {n.name for n in convs} >= heads and len(convs) > len(heads), "the tiny model has convolutions"
    for conv in convs:  # every backbone conv reads a dequantized int8 weight with one scale per output channel
        if conv.name in heads:
            assert conv.input[1] in inits and inits[conv.input[1]].dtype == np.float32
            continue
        dq = producers[conv.input[1]]
        assert dq.op_type == "DequantizeLinear"
        w, scale = inits[dq.input[0]], inits[dq.input[1]]
        assert w.dtype == np.int8 and scale.shape == (w.shape[0],)
    # attention products (two activations) keep fp32 inputs: no DequantizeLinear feeds them
    names = set(attention_matmuls(onnx.load(str(hoe_model_tiny))))  # found on the fp32 graph
    att = [n for n in m.graph.node if n.name in names]
    assert len(att) == len(names) == 2 * 4  # two per block, 4 blocks in the tiny config
    assert all(producers.get(i) is None or producers[i].op_type != "DequantizeLinear"
                       for n in att for i in n.input)
    # the file runs, gives probabilities, and stays near the fp32 file on the same inputs
    p32, c32, _ = ort_probs(hoe_model_tiny, calib)
    p8, c8, est = ort_probs(q, calib)
    assert est.meta.precision == "int8"
    assert np.allclose(p8.sum(1), 1.0, atol=1e-4) and (p8 >= 0).all()
    assert np.abs(p8 - p32).max() < 0.02 and np.abs(c8 - c32).max() < 0.02
    assert not np.array_equal(p8, p32)  # it really is a different (quantized) computation


def test_attention_can_be_quantized_and_qoperator_format(hoe_model_tiny, calib, tmp_path):
    q = quantize_static_int8(hoe_model_tiny, tmp_path / "qa.onnx", calib[:2], exclude_attention=False)
    m = onnx.load(str(q))
    producers = {o: n for n in m.graph.node for o in n.output}
    names = set(attention_matmuls(onnx.load(str(hoe_model_tiny))))
    att = [n for n in m.graph.node if n.name in names]
    assert len(att) == 8 and all(producers[i].op_type == "DequantizeLinear" for n in att for i in n.input)
    qop = quantize_static_int8(hoe_model_tiny, tmp_path / "qo.onnx", calib[:2], quant_format="qoperator",
                               activation="u8")
    ops = {n.op_type for n in onnx.load(str(qop)).graph.node}
    assert "QLinearConv" in ops and "QLinearMatMul" in ops
    p, _, _ = ort_probs(qop, calib[:2])
    assert np.allclose(p.sum(1), 1.0, atol=1e-4)


def test_static_quantization_refuses_empty_calibration(hoe_model_tiny, tmp_path):
    with pytest.raises(HoeError, match="calibration"):
        quantize_static_int8(hoe_model_tiny, tmp_path / "q.onnx", np.zeros((0, 3, 256, 192), np.float32))
    with pytest.raises(ValueError):
        quantize_static_int8(hoe_model_tiny, tmp_path / "q.onnx", np.zeros((1, 3, 256, 192), np.float32),
                             activation="int4")


def test_attention_matmuls_finds_only_activation_products():
    w = numpy_helper.from_array(np.ones((4, 4), np.float32), "W")
    nodes = [
        helper.make_node("MatMul", ["X", "W"], ["a"], name="weight_mm"),
        helper.make_node("Constant", [], ["C"], name="const",
                         value=numpy_helper.from_array(np.ones((4, 4), np.float32))),
        helper.make_node("MatMul", ["a", "C"], ["b"], name="const_mm"),
        helper.make_node("Transpose", ["b"], ["bt"], name="t"),
        helper.make_node("MatMul", ["b", "bt"], ["Y"], name="act_mm"),
    ]
    g = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("X", TensorProto.FLOAT, [4, 4])],
                          [helper.make_tensor_value_info("Y", TensorProto.FLOAT, [4, 4])], [w])
    assert attention_matmuls(helper.make_model(g)) == ["act_mm"]


def test_optimize_offline_keeps_metadata_and_outputs(hoe_model_tiny, calib, tmp_path):
    out = optimize_offline(hoe_model_tiny, tmp_path / "opt.onnx")
    src, opt = onnx.load(str(hoe_model_tiny)), onnx.load(str(out))
    assert {p.key: p.value for p in opt.metadata_props} == {p.key: p.value for p in src.metadata_props}
    assert len(opt.graph.node) < len(src.graph.node)  # fusions happened
    assert {n.op_type for n in opt.graph.node} & {"FusedMatMul", "BiasGelu", "FusedConv", "FusedGemm"}
    p0, c0, _ = ort_probs(hoe_model_tiny, calib[:2])
    p1, c1, _ = ort_probs(out, calib[:2])
    assert np.abs(p1 - p0).max() < 1e-5 and np.abs(c1 - c0).max() < 1e-5


def test_drift_hand_computed():
    ref = np.stack([onehot(10), onehot(10), onehot(10), onehot(0)])
    var = np.stack([onehot(10), onehot(11), onehot(46), onehot(71)])  # same, +1 bin, +180 deg, -1 bin (wraps)
    ref_conf = np.array([[0.5], [0.5], [0.5], [0.5]])
    conf = np.array([0.5, 0.6, 0.45, 0.5])
    d = drift(ref, var, ref_conf, conf)
    assert set(d) == {"max_abs_prob", "argmax_equal", "argmax_within_1_bin", "continuous_deg_max",
                      "continuous_deg_mean", "max_abs_conf"}
    assert d["max_abs_prob"] == pytest.approx(1.0)
    assert d["argmax_equal"] == pytest.approx(0.25)
    assert d["argmax_within_1_bin"] == pytest.approx(0.75)  # bin 0 vs 71 is one bin apart, not 71
    # one-hot rows decode exactly to their bin angles: 0, 5, 180 and 5 (355 vs 0) degrees apart
    assert d["continuous_deg_max"] == pytest.approx(180.0)
    assert d["continuous_deg_mean"] == pytest.approx((0 + 5 + 180 + 5) / 4)
    assert d["max_abs_conf"] == pytest.approx(0.1)


def test_drift_of_identical_and_slightly_perturbed_outputs():
    rng = np.random.default_rng(1)
    logits = rng.standard_normal((8, 72)) * 3
    p = np.exp(logits) / np.exp(logits).sum(1, keepdims=True)
    d = drift(p, p, np.ones((8, 1)), np.ones(8))
    assert d["max_abs_prob"] == 0 and d["argmax_equal"] == 1 and d["continuous_deg_max"] == 0
    q = p * (1 + 1e-3 * rng.standard_normal(p.shape))
    q /= q.sum(1, keepdims=True)
    d = drift(p, q, np.ones(8), np.ones(8))
    assert 0 < d["max_abs_prob"] <= 1e-3 * p.max() * 1.5
    assert 0 <= d["continuous_deg_max"] < 1.0


def test_calibration_crops_from_video_and_boxes(small_video, tmp_path):
    from conftest import small_video_box

    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(f'{{"frame": {i}, "boxes": [{list(small_video_box(i))}]}}\n' for i in range(0, 20, 2)))
    crops = calibration_crops_from_video(small_video, boxes, count=4, every=2)
    assert crops.shape == (4, 3, 256, 192) and crops.dtype == np.float32
    # the crop centre is the box centre: the rectangle's colour (B, G, R) = (200, 180, 160), normalised as RGB
    centre = crops[:, :, 128, 96].mean(0)
    want = (np.array([160, 180, 200]) / 255 - np.array([0.485, 0.456, 0.406])) / np.array([0.229, 0.224, 0.225])
    assert np.abs(centre - want).max() < 0.15  # mp4v compression moves colours by a few levels
    with pytest.raises(HoeError, match="no calibration crops"):
        empty = tmp_path / "e.jsonl"
        empty.write_text('{"frame": 0, "boxes": []}\n')
        calibration_crops_from_video(small_video, empty, count=4)


def test_file_drift_against_the_fp32_file(hoe_model_tiny, calib, tmp_path):
    from export.quantize import file_drift
    same = file_drift(hoe_model_tiny, hoe_model_tiny, calib)
    assert same["max_abs_prob"] == 0.0 and same["argmax_equal"] == 1.0 and same["continuous_deg_max"] == 0.0
    q = quantize_static_int8(hoe_model_tiny, tmp_path / "q.onnx", calib)
    d = file_drift(hoe_model_tiny, q, calib)
    p32, _, _ = ort_probs(hoe_model_tiny, calib)
    p8, _, _ = ort_probs(q, calib)
    assert d["max_abs_prob"] == pytest.approx(float(np.abs(p8 - p32).max()), abs=1e-5)  # batch 1 vs batch 6
    assert 0.0 < d["max_abs_prob"] < 0.02


def _weights(path):
    """The int8/uint8 weight initializers of a dynamic file, and its scale initializers, by name."""
    m = onnx.load(str(path))
    inits = {t.name: numpy_helper.to_array(t) for t in m.graph.initializer}
    q = {k: v for k, v in inits.items() if k.endswith("_quantized")}
    s = {k: v for k, v in inits.items() if k.endswith("_scale")}
    return q, s, {p.key: p.value for p in m.metadata_props}


def test_dynamic_int8_knobs_change_the_weights_as_named(hoe_model_tiny, tmp_path):
    from export.quantize import quantize_int8

    base_q, base_s, meta = _weights(quantize_int8(hoe_model_tiny, tmp_path / "d.onnx"))
    assert all(v.dtype == np.int8 for v in base_q.values()) and all(v.size == 1 for v in base_s.values())
    assert meta["quantization"] == "dynamic u8 activations, int8 weights per tensor, ops MatMul/Gemm"
    assert max(int(np.abs(v.astype(np.int32)).max()) for v in base_q.values()) > 64  # 8-bit range used
    # reduce_range: 7-bit weights, |w| <= 64
    rr_q, _, meta = _weights(quantize_int8(hoe_model_tiny, tmp_path / "rr.onnx", reduce_range=True))
    assert max(int(np.abs(v.astype(np.int32)).max()) for v in rr_q.values()) <= 64 and "7-bit" in meta["quantization"]
    # per channel: one scale per output column of each weight
    pc_q, pc_s, _ = _weights(quantize_int8(hoe_model_tiny, tmp_path / "pc.onnx", per_channel=True))
    assert any(v.size > 1 for v in pc_s.values())
    for name, w in pc_q.items():
        scale = pc_s.get(name.replace("_quantized", "_scale"))
        if scale is not None and scale.size > 1:
            assert scale.size == w.shape[-1]
    u8_q, _, meta = _weights(quantize_int8(hoe_model_tiny, tmp_path / "u8.onnx", weight_type="u8"))
    assert all(v.dtype == np.uint8 for v in u8_q.values()) and "uint8 weights" in meta["quantization"]
    with pytest.raises(ValueError):
        quantize_int8(hoe_model_tiny, tmp_path / "x.onnx", weight_type="s4")
    # the attention products: float MatMuls of two activations by default, all integer with quantize_attention
    attn = attention_matmuls(onnx.load(str(hoe_model_tiny)))
    ops = [n.op_type for n in onnx.load(str(tmp_path / "d.onnx")).graph.node]
    assert ops.count("MatMul") == len(attn) > 0
    quantize_int8(hoe_model_tiny, tmp_path / "a.onnx", quantize_attention=True)
    ops_a = [n.op_type for n in onnx.load(str(tmp_path / "a.onnx")).graph.node]
    assert "MatMul" not in ops_a and ops_a.count("MatMulInteger") == ops.count("MatMulInteger") + len(attn)


def test_to_onnx_int8_7bit_writes_the_reduce_range_file(tmp_path):
    from export import to_onnx
    from runtime.engine.auto import family

    out = tmp_path / "m.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--int8-7bit", "--output", str(out)]) == 0
    q, _, meta = _weights(tmp_path / "m.int8r.onnx")
    assert max(int(np.abs(v.astype(np.int32)).max()) for v in q.values()) <= 64 and "7-bit" in meta["quantization"]
    assert [p.name for p in family(out)] == ["m.onnx", "m.int8r.onnx"]
