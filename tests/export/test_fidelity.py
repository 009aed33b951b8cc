"""Fidelity of reduced-precision files: the AUROC, export/fidelity.py's comparison and tolerance against
hand-computed cases, the decoder heads found structurally, and python -m bench.fidelity end to end on the
tiny random model (structure only: the numbers of a trained model come from the real run, bench/README.md)."""
import json

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from export.fidelity import ModelOutputs, Tolerance, compare, verdict_line
from export.quantize import head_nodes, quantize_static_int8
from runtime.hoe.estimator import decode_orientation
from runtime.metrics import confidence_auroc

DECODER_LAYERS = {"/hoe_head/Gemm", "/conf_head/Gemm", "/conv_for_conf1/Conv", "/conv_for_conf2/Conv"}


def outputs(bins, conf) -> ModelOutputs:
    """One-hot rows at ``bins`` (they decode exactly to 5 * bin in both angles)."""
    p = np.zeros((len(bins), 72))
    p[np.arange(len(bins)), bins] = 1.0
    deg, cont = decode_orientation(p)
    return ModelOutputs(p, np.asarray(conf, np.float64), deg, cont, 5.0)


def test_confidence_auroc_hand_computed_and_against_pair_counting():
    # reliable (error <= 20): scores 0.9 and 0.7; unreliable: 0.8 and 0.6. Pairs won: 0.9>0.8, 0.9>0.6, 0.7>0.6
    assert confidence_auroc([0.9, 0.8, 0.7, 0.6], [5, 30, 10, 40]) == pytest.approx(3 / 4)
    assert confidence_auroc([0.5, 0.5], [5, 30]) == pytest.approx(0.5)  # a tie counts one half
    assert confidence_auroc([0.1, 0.2], [20, 20.5]) == 0.0  # 20 is reliable (inclusive), 20.5 is not
    assert confidence_auroc([0.3, 0.4], [1, 2]) is None and confidence_auroc([0.3], [90]) is None
    rng = np.random.default_rng(3)
    s = rng.integers(0, 6, 80) / 5.0  # many ties
    e = rng.uniform(0, 45, 80)
    pos, neg = s[e <= 20], s[e > 20]
    pairs = np.mean([(a > b) + 0.5 * (a == b) for a in pos for b in neg])
    assert confidence_auroc(s, e) == pytest.approx(pairs, abs=1e-12)


def test_compare_and_tolerance_hand_computed():
    gt = np.array([1.0, 50.0, 100.0, 150.0])  # official (floored) ground truth 0, 50, 100, 150
    ref = outputs([0, 10, 20, 30], [0.9, 0.8, 0.7, 0.6])  # 0, 50, 100, 150 deg
    var = outputs([0, 11, 20, 40], [0.9, 0.7, 0.7, 0.9])  # 0, 55, 100, 200 deg
    res = compare(ref, var, gt)
    g = res["agreement"]
    assert g["argmax_equal"] == pytest.approx(0.5) and g["argmax_within_1_bin"] == pytest.approx(0.75)
    assert g["conf_change_mean"] == pytest.approx(0.1) and g["conf_change_max"] == pytest.approx(0.3)
    assert g["conf_distinct"] == 2 and g["conf_distinct_fp32"] == 4
    assert g["continuous_change_mean_deg"] == pytest.approx((0 + 5 + 0 + 50) / 4)
    off, cont = res["accuracy"]["official"], res["accuracy"]["continuous"]
    assert off["fp32"]["mae"] == pytest.approx(0.0) and off["variant"]["mae"] == pytest.approx(55 / 4)
    assert cont["fp32"]["mae"] == pytest.approx(1 / 4) and cont["variant"]["mae"] == pytest.approx(56 / 4)
    assert off["change"]["mae"] == pytest.approx(55 / 4)
    assert off["variant"]["acc_22_5"] == pytest.approx(0.75) and off["change"]["acc_22_5"] == pytest.approx(-0.25)
    # the variant's official errors 0, 5, 0, 50: reliable scores 0.9, 0.7, 0.7 against the unreliable 0.9
    assert off["variant"]["auroc"] == pytest.approx(0.5 / 3)
    assert off["variant"]["recall_at_p1"] == 0.0  # the unreliable one has the top score
    assert off["fp32"]["auroc"] is None and off["change"]["auroc"] is None  # fp32: every crop reliable
    ok, failed = Tolerance().check(res)
    assert not ok and len(failed) == 3  # argmax agreement, official MAE, continuous MAE
    assert verdict_line(res).startswith("OUTSIDE tolerance")
    same = compare(ref, ref, gt)
    assert Tolerance().check(same) == (True, []) and verdict_line(same).startswith("WITHIN tolerance")
    # being better than fp32 is no cost: swapped, only the argmax agreement fails
    assert Tolerance().check(compare(var, ref, gt))[1] == ["argmax within 1 bin of fp32's on 75.0 % < 99 %"]
    # one-bin moves everywhere are no failure of the argmax rule (only of the MAE rule when they add up)
    shifted = outputs([1, 11, 21, 31], [0.9, 0.8, 0.7, 0.6])  # 5, 55, 105, 155 deg: official errors 5 each
    ok, failed = Tolerance().check(compare(ref, shifted, gt))
    assert not ok and failed == ["official MAE +5.00 deg > 0.5", "continuous MAE +4.50 deg > 0.5"]  # 4.75 - 0.25
    assert Tolerance(mae_deg=5.0).check(compare(ref, shifted, gt)) == (True, [])


def test_head_nodes_are_the_decoder_layers(hoe_model_tiny):
    # export/model.py: hoe_head feeds only the orientation, conv_for_conf1/2 and conf_head only the confidence
    assert set(head_nodes(onnx.load(str(hoe_model_tiny)))) == DECODER_LAYERS
    # a hand-built two-output graph: A feeds both outputs, B only Y1, C only Y2
    w = numpy_helper.from_array(np.ones((4, 4), np.float32), "W")
    nodes = [helper.make_node("MatMul", ["X", "W"], ["a"], name="A"),
             helper.make_node("MatMul", ["a", "W"], ["b"], name="B"),
             helper.make_node("Relu", ["b"], ["Y1"], name="R"),
             helper.make_node("Gemm", ["a", "W"], ["Y2"], name="C")]
    g = helper.make_graph(nodes, "g", [helper.make_tensor_value_info("X", TensorProto.FLOAT, [4, 4])],
                          [helper.make_tensor_value_info(n, TensorProto.FLOAT, [4, 4]) for n in ("Y1", "Y2")], [w])
    assert head_nodes(helper.make_model(g)) == ["B", "C"]
    g1 = helper.make_graph(nodes[:3], "g1", g.input, [g.output[0]], [w])
    assert head_nodes(helper.make_model(g1)) == []  # one output: nothing is a branch


def test_static_int8_keeps_the_heads_fp32_by_default(hoe_model_tiny, tmp_path):
    x = np.random.default_rng(0).standard_normal((2, 3, 256, 192)).astype(np.float32)
    for keep, name in ((True, "keep.onnx"), (False, "quant.onnx")):
        m = onnx.load(str(quantize_static_int8(hoe_model_tiny, tmp_path / name, x, keep_heads_fp32=keep)))
        producers = {o: n.op_type for n in m.graph.node for o in n.output}
        consumers = {i: n.op_type for n in m.graph.node for i in n.input}
        heads = [n for n in m.graph.node if n.name in DECODER_LAYERS]
        assert len(heads) == 4
        dq_inputs = {n.name: any(producers.get(i) == "DequantizeLinear" for i in n.input) for n in heads}
        q_output = {n.name: consumers.get(n.output[0]) == "QuantizeLinear" for n in heads}
        if keep:  # fp32 weights and activations in and out: the softmax and sigmoid see unrounded logits
            assert not any(dq_inputs.values()) and not any(q_output.values())
            assert "heads fp32" in {p.key: p.value for p in m.metadata_props}["quantization"]
        else:  # the previous default: the logits of both heads are requantized before softmax / sigmoid
            assert all(dq_inputs.values()) and q_output["/hoe_head/Gemm"] and q_output["/conf_head/Gemm"]
        backbone = [n for n in m.graph.node if n.op_type in ("Conv", "MatMul") and n.name.startswith(
            ("/patch_embed", "/blocks.0/mlp"))]
        assert backbone and all(any(producers.get(i) == "DequantizeLinear" for i in n.input) for n in backbone)


def test_bench_fidelity_end_to_end(hoe_model_tiny, small_video, tmp_path):
    from bench import fidelity
    from bench.accuracy import build_report, predict_samples
    from export.annotations import load_dataset
    from export.synthetic import generate_dataset
    from runtime.hoe.estimator import HoeEstimator

    from conftest import small_video_box

    data = generate_dataset(tmp_path / "val", 4, seed=5, style="plain")
    boxes = tmp_path / "b.jsonl"
    boxes.write_text("".join(f'{{"frame": {i}, "boxes": [{list(small_video_box(i))}]}}\n' for i in range(20)))
    rep, md = tmp_path / "f.json", tmp_path / "f.md"
    assert fidelity.main(["--model", str(hoe_model_tiny), "--data", str(data), "--video", str(small_video),
                          "--boxes", str(boxes), "--video-crops", "3", "--calibration-count", "2",
                          "--devices", "cpu", "--work", str(tmp_path / "w"), "--json", str(rep),
                          "--markdown", str(md)]) == 0
    report = json.loads(rep.read_text())
    assert report["sets"] == {"labelled": 4, "video": 3}
    rows = {r["key"]: r for r in report["rows"]}
    assert set(rows) == {"ort_fp32", "ort_int8_dyn", "ort_qdq", "ort_qdq_video", "ort_fp16"}
    for r in rows.values():
        assert set(r["sets"]) == {"labelled", "video"} and isinstance(r["within_tolerance"], bool)
        assert set(r["sets"]["labelled"]["accuracy"]) == {"official", "continuous"}
    ref = rows["ort_fp32"]["sets"]
    assert ref["labelled"]["agreement"]["argmax_equal"] == 1.0 and ref["video"]["agreement"]["conf_change_max"] == 0
    assert rows["ort_fp32"]["within_tolerance"] is True
    # the fp32 MAE is bench.accuracy's on the same set (its own crop and decode path)
    est = HoeEstimator(hoe_model_tiny, warn_untrained=False)
    preds, _ = predict_samples(est, load_dataset(data), protocol="full", show_progress=False)
    want = build_report(preds)["metrics"]
    for angle in ("official", "continuous"):
        got = ref["labelled"]["accuracy"][angle]["fp32"]["mae"]
        assert got == pytest.approx(want[angle]["all"]["mae"], abs=1e-3)
    text = md.read_text()
    assert all(r["label"] in text for r in rows.values()) and "Recommended" in text
    assert report["recommended"] in (None, *report["speed_order"])


def test_bench_fidelity_speed_order_per_isa_class():
    from bench import fidelity

    # AMX (measured): OpenVINO static int8 + bf16 first; AVX2 (measured): onnxruntime dynamic int8 first and
    # OpenVINO's static int8 last (slower than onnxruntime fp32 there)
    amx = fidelity.fastest_first("amx")
    assert amx[:3] == ("ov_int8_bf16", "ov_bf16", "ov_int8_f32") and amx[-1] == "ort_fp32"
    avx2 = fidelity.fastest_first("avx2")
    assert avx2[0] == "ort_int8_dyn" and avx2.index("ov_int8_f32") > avx2.index("ort_fp32")
    rows = [{"key": k, "within_tolerance": k != "ort_int8_dyn"} for k in ("ort_fp32", "ort_int8_dyn", "ov_f32",
                                                                          "ov_int8_f32")]
    assert fidelity.recommended(rows, "avx2") == avx2[1]


def test_record_verdict_merges_into_the_metadata(hoe_model_tiny, tmp_path):
    import shutil

    from export.fidelity import judged_device, record_verdict
    from runtime.contract import FIDELITY

    path = tmp_path / "m.int8.onnx"
    shutil.copyfile(hoe_model_tiny, path)
    assert record_verdict(path, "cpu", True) == {"cpu": "pass"}
    assert record_verdict(path, "openvino-f32", False) == {"cpu": "pass", "openvino-f32": "fail"}
    assert record_verdict(path, "cpu", False) == {"cpu": "fail", "openvino-f32": "fail"}
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props[FIDELITY] == "cpu=fail,openvino-f32=fail" and props["model_kind"] == "part-hoe"
    assert judged_device("openvino", native_bf16=False) == "openvino-f32"
    assert judged_device("openvino", native_bf16=True) == "openvino" and judged_device("cpu", False) == "cpu"
    assert judged_device("cpu", False, "avx2") == "cpu@avx2"
    assert judged_device("openvino", False, "avx2") == "openvino-f32@avx2"


def test_to_onnx_check_data_writes_the_verdict_auto_reads(tmp_path, capsys):
    from export import to_onnx
    from export.synthetic import generate_dataset
    from runtime.engine.auto import candidates, read_metadata
    from runtime.engine.isa import host_cpu

    data = generate_dataset(tmp_path / "val", 3, seed=2, style="plain")
    out = tmp_path / "m.onnx"
    rc = to_onnx.main(["--random-init", "--config", "tiny", "--int8", "--output", str(out), "--check-data", str(data)])
    line = next(t for t in capsys.readouterr().out.splitlines() if t.startswith("fidelity of m.int8.onnx on cpu"))
    verdict = "pass" if "WITHIN tolerance" in line else "fail"
    assert rc == (0 if verdict == "pass" else 4)
    cls = host_cpu().isa_class  # the verdict names the class of the CPU it was judged on
    assert read_metadata(tmp_path / "m.int8.onnx")["fidelity"] == f"cpu@{cls}={verdict}"
    got, _ = candidates(out, ["cpu"], cls)
    assert {c.path.name for c in got} == ({"m.onnx", "m.int8.onnx"} if verdict == "pass" else {"m.onnx"})
    # the heading filter's settings, measured on the same labelled set, in the fp32 file and the variant made from
    # it: a random-init model tells nothing about the heading (well under 1 nat a crop), so it is marked raw
    for name in ("m.onnx", "m.int8.onnx"):
        meta = read_metadata(tmp_path / name)
        assert meta["heading_filter"] == "raw" and float(meta["heading_temper"]) < 0.5, (name, meta)
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(out), "--check-data", str(data),
                         "--check-device", "gpu"]) == 1
    assert "--check-device takes cpu, openvino" in capsys.readouterr().err
