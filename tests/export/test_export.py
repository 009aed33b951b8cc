"""python -m export.to_onnx: the ONNX contract, parity, metadata, variants and the errors users meet."""
import hashlib

import numpy as np
import onnx
import pytest
import torch

from export import to_onnx
from export.model import part_hoe
from runtime.engine.session import make_session


def export(tmp_path, *args):
    return to_onnx.main([*args])


@pytest.fixture(scope="module")
def tiny_ckpt(tmp_path_factory):
    torch.manual_seed(11)
    model = part_hoe("tiny")
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pth"
    torch.save({"model": model.state_dict(), "config": "tiny"}, path)
    return path, model.eval()


def test_checkpoint_export_contract_metadata_and_parity(tmp_path, tiny_ckpt, capsys):
    ckpt, model = tiny_ckpt
    out = tmp_path / "m.onnx"
    assert to_onnx.main(["--checkpoint", str(ckpt), "--output", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "parity onnxruntime vs PyTorch" in printed
    proto = onnx.load(str(out))
    onnx.checker.check_model(proto)
    meta = {p.key: p.value for p in proto.metadata_props}
    assert meta["weights"] == "sha256:" + hashlib.sha256(ckpt.read_bytes()).hexdigest()
    assert meta["model_kind"] == "part-hoe" and meta["input_size"] == "256,192" and meta["bins"] == "72"
    assert meta["mean"] == "0.485,0.456,0.406" and meta["std"] == "0.229,0.224,0.225"
    assert meta["color_order"] == "RGB" and meta["bin_width_deg"] == "5.0" and meta["config"] == "tiny"
    assert meta["outputs"] == "orientation,confidence" and meta["exporter"].startswith("parthoe-edge")
    assert [i.name for i in proto.graph.input] == ["images"]
    assert [o.name for o in proto.graph.output] == ["orientation", "confidence"]
    # no heatmap branch in the graph without --keypoints
    assert not any(n.op_type == "ConvTranspose" for n in proto.graph.node)
    sess = make_session(out)
    for n in (1, 5):  # dynamic batch, compared with PyTorch independently of the exporter's own check
        x = np.random.default_rng(n).standard_normal((n, 3, 256, 192)).astype(np.float32)
        probs, conf = sess.run(["orientation", "confidence"], {"images": x})
        with torch.no_grad():
            _, p_ref, c_ref = model(torch.from_numpy(x))
        assert probs.shape == (n, 72) and conf.shape == (n, 1)
        assert np.abs(probs - p_ref.numpy()).max() < 1e-5 and np.abs(conf - c_ref.numpy()).max() < 1e-5


def test_keypoints_int8_and_fp16_variants(tmp_path):
    out = tmp_path / "k.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--keypoints", "--int8", "--fp16",
                         "--output", str(out)]) == 0
    proto = onnx.load(str(out))
    assert [o.name for o in proto.graph.output] == ["orientation", "confidence", "heatmaps"]
    sess = make_session(out)
    heat = sess.run(["heatmaps"], {"images": np.zeros((2, 3, 256, 192), np.float32)})[0]
    assert heat.shape == (2, 23, 64, 48)
    for tag, precision in (("int8", "int8"), ("fp16", "fp16")):
        var = tmp_path / f"k.{tag}.onnx"
        meta = {p.key: p.value for p in onnx.load(str(var), load_external_data=False).metadata_props}
        assert meta["precision"] == precision and meta["weights"] == "random-init"
    int8 = onnx.load(str(tmp_path / "k.int8.onnx"))
    assert any("Integer" in n.op_type or "Quant" in n.op_type for n in int8.graph.node)


def test_bad_inputs_give_one_line_errors(tmp_path, capsys, tiny_ckpt):
    assert to_onnx.main(["--checkpoint", str(tmp_path / "missing.pth"), "--output", str(tmp_path / "a.onnx")]) == 1
    assert "checkpoint not found" in capsys.readouterr().err
    junk = tmp_path / "junk.pth"
    junk.write_text("hello")
    assert to_onnx.main(["--checkpoint", str(junk), "--output", str(tmp_path / "a.onnx")]) == 1
    assert "not a readable PyTorch checkpoint" in capsys.readouterr().err
    ckpt, _ = tiny_ckpt
    assert to_onnx.main(["--checkpoint", str(ckpt), "--config", "vits", "--output", str(tmp_path / "a.onnx")]) == 1
    err = capsys.readouterr().err
    assert "does not match the Part-HOE model" in err and err.count("\n") == 1
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(blocker / "m.onnx")]) == 1
    assert "cannot create the output folder" in capsys.readouterr().err
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(tmp_path)]) == 1
    assert "is a directory" in capsys.readouterr().err


def test_parity_above_tolerance_is_a_failed_check(tmp_path, capsys, monkeypatch):
    """A file whose outputs differ from PyTorch by more than the tolerance exits 4 (EXIT_CHECK_FAILED), with
    one error line naming the outputs; the library call reports it in its result instead of raising."""
    out = tmp_path / "m.onnx"
    exported = to_onnx.export_model(out, None, config="tiny", parity_tol=-1.0)  # every difference is >= 0
    assert not exported.parity_ok and set(exported.parity) == {"orientation", "confidence"}
    assert 0.0 <= max(exported.parity.values()) < 1e-4  # the real differences are tiny
    capsys.readouterr()
    monkeypatch.setattr(to_onnx, "PARITY_TOL", -1.0)
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(out)]) == 4
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(err) == 1 and "export parity failed" in err[0] and "orientation" in err[0]


def test_bin_offset_follows_the_label_rule(tmp_path, tiny_ckpt):
    ckpt, model = tiny_ckpt
    official = tmp_path / "official.pth"  # a plain state dict, as the released file: floor labels
    torch.save(model.state_dict(), official)
    ours = tmp_path / "ours.pth"
    torch.save({"model": model.state_dict(), "config": "tiny", "train_config": {"label_rounding": "round"}}, ours)
    offsets = {}
    for name, path in (("official", official), ("ours", ours)):
        out = tmp_path / f"{name}.onnx"
        assert to_onnx.main(["--checkpoint", str(path), "--config", "tiny", "--output", str(out)]) == 0
        offsets[name] = {p.key: p.value for p in onnx.load(str(out)).metadata_props}["bin_offset_deg"]
    assert offsets == {"official": "2.5", "ours": "0.0"}


def test_int8_static_variant_calibrated_on_rendered_figures(tmp_path, capsys):
    import onnx
    out = tmp_path / "m.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--int8-static", "--calibration-count", "4",
                         "--output", str(out)]) == 0
    q = tmp_path / "m.qdq.onnx"
    props = {p.key: p.value for p in onnx.load(str(q)).metadata_props}
    assert props["precision"] == "int8" and props["quantization"].startswith("static qdq s8")
    assert "4 crops" in props["quantization"]
    text = capsys.readouterr().out
    assert "calibrated on 4 rendered figures" in text and "max_abs_prob" in text


def test_int8_static_bad_calibration_inputs(tmp_path, capsys):
    out = tmp_path / "m.onnx"
    args = ["--random-init", "--config", "tiny", "--int8-static", "--output", str(out)]
    assert to_onnx.main(args + ["--calibration-video", str(tmp_path / "v.mp4")]) == 1
    assert "go together" in capsys.readouterr().err
    assert to_onnx.main(args + ["--calibration-video", str(tmp_path / "v.mp4"),
                                "--calibration-boxes", str(tmp_path / "b.jsonl")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: calibration file not found") and err.count("\n") == 1
    assert to_onnx.main(args + ["--calibration-count", "0"]) == 1
    assert "must be positive" in capsys.readouterr().err
    assert not out.exists()  # nothing exported when the calibration input is bad


def test_check_data_prints_each_variants_fidelity_verdict(tmp_path, capsys):
    import re

    from bench.accuracy import build_report, predict_samples
    from export.annotations import load_dataset
    from export.synthetic import generate_dataset
    from runtime.hoe.estimator import HoeEstimator

    data = generate_dataset(tmp_path / "val", 3, seed=2, style="plain")
    out = tmp_path / "m.onnx"
    rc = to_onnx.main(["--random-init", "--config", "tiny", "--int8", "--output", str(out),
                       "--check-data", str(data)])
    text = capsys.readouterr().out
    line = next(t for t in text.splitlines() if t.startswith("fidelity of m.int8.onnx on cpu"))
    assert "on 3 labelled crops" in line
    assert rc == (4 if "OUTSIDE tolerance" in line else 0) and ("WITHIN tolerance" in line) == (rc == 0)
    # the fp32 MAE it prints is bench.accuracy's on the same set (an independent crop and decode path)
    preds, _ = predict_samples(HoeEstimator(out, warn_untrained=False), load_dataset(data), protocol="full",
                               show_progress=False)
    want = build_report(preds)["metrics"]
    for angle in ("official", "continuous"):
        fp32_mae = float(re.search(rf"{angle} MAE ([0-9.]+) ->", line).group(1))
        assert fp32_mae == pytest.approx(want[angle]["all"]["mae"], abs=0.006)
    assert to_onnx.main(["--random-init", "--config", "tiny", "--int8", "--output", str(out),
                         "--check-data", str(tmp_path / "missing")]) == 1
    assert "does not exist" in capsys.readouterr().err
