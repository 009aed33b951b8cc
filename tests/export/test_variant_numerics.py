"""fp16 and dynamic int8 against fp32 on a model trained here (not random weights, whose flat outputs make
argmax comparisons meaningless): 10 steps of export.train (cross-entropy HOE loss, lr 1e-2) of the narrow
tiny model on 4 synthetic images, exported by export.to_onnx, converted by export.quantize; the three files
run on the same 24 crops of rendered figures through the runtime's own estimator (onnxruntime CPU).

Measured here (AMD EPYC, AVX2, no VNNI; onnxruntime CPU): the top bin's median probability 0.056 (flat:
0.014); fp16 max |p - p32| 1e-5, max |conf - conf32| 6e-5, argmax equal on all 24, continuous angle within
0.0012 deg; int8 max |p - p32| 1.9e-3, max |conf - conf32| 5e-4, argmax equal on all 24, continuous angle
within 0.046 deg (mean 0.012). Stated tolerances, a few times those (int8 kernels differ between CPUs):
- fp16 (the CPU provider runs the fp16 file, computing most of it in fp32 after the casts): |p - p32| <= 1e-4
  for every probability, |conf - conf32| <= 3e-4, argmax equal on every crop, continuous angle within 0.05 deg;
- dynamic int8 (MatMul/Gemm weights int8, activations quantised on the fly): |p - p32| <= 0.01,
  |conf - conf32| <= 5e-3, argmax equal on >= 90% of the crops and within one bin on all, mean
  continuous-angle error <= 0.5 deg.
The distributions are checked to be peaked first (the top bin holds clearly more than the 1/72 of a flat
one), or the argmax figures would say nothing."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from export.quantize import calibration_crops_synthetic, convert_fp16, drift, quantize_int8  # noqa: E402
from runtime.hoe.estimator import HoeEstimator  # noqa: E402

TINY = dict(embed_dim=32, depth=1, num_heads=2, deconv_channels=16, conf_channels=16)


@pytest.fixture(scope="module")
def variants(tmp_path_factory):
    import torch

    from export.model import part_hoe
    from export.synthetic import generate_dataset
    from export.to_onnx import export_onnx, metadata
    from export.train import TrainConfig, train
    from runtime.contract import output_names

    root = tmp_path_factory.mktemp("numerics")
    generate_dataset(root / "train", 4, seed=11)
    train(TrainConfig(data=str(root / "train"), out=str(root / "run"), epochs=10, batch_size=4,
                      model_overrides=dict(TINY), crop_policy="full", flip=False, scale_jitter=0.0, progress=False,
                      seed=5, lr=1e-2, amp="off", hoe_loss="ce"))
    model = part_hoe("tiny", **TINY)  # export.to_onnx builds a checkpoint's named config, not these overrides
    model.load_state_dict(torch.load(root / "run" / "model_best.pth", weights_only=True))
    model.eval()
    fp32 = root / "fp32.onnx"
    export_onnx(model, fp32, False, metadata("sha256:trained-in-test", output_names(False), "tiny"))
    return {"fp32": fp32, "fp16": convert_fp16(fp32, root / "fp16.onnx"),
            "int8": quantize_int8(fp32, root / "int8.onnx")}


def outputs(path, crops):
    est = HoeEstimator(path, warn_untrained=False)
    assert est.trained, "the model must carry trained weights"
    out = est.infer(crops)
    return out.orientation, out.confidence


@pytest.fixture(scope="module")
def crops(variants):
    est = HoeEstimator(variants["fp32"], warn_untrained=False)
    return calibration_crops_synthetic(24, seed=3, normalizer=est.normalizer)


def test_the_trained_model_is_peaked_enough_to_compare(variants, crops):
    p, _ = outputs(variants["fp32"], crops)
    assert np.median(p.max(axis=1)) > 2.0 / 72, np.median(p.max(axis=1))


def test_fp16_against_fp32(variants, crops):
    p32, c32 = outputs(variants["fp32"], crops)
    try:
        p16, c16 = outputs(variants["fp16"], crops)
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"onnxruntime's CPU provider does not run this fp16 file: {e}")
    d = drift(p32, p16, c32, c16)
    assert d["max_abs_prob"] <= 1e-4 and d["max_abs_conf"] <= 3e-4, d
    assert d["argmax_equal"] == 1.0, d
    assert d["continuous_deg_max"] <= 0.05, d


def test_dynamic_int8_against_fp32(variants, crops):
    p32, c32 = outputs(variants["fp32"], crops)
    p8, c8 = outputs(variants["int8"], crops)
    d = drift(p32, p8, c32, c8)
    assert d["max_abs_prob"] <= 0.01 and d["max_abs_conf"] <= 5e-3, d
    assert d["argmax_equal"] >= 0.9 and d["argmax_within_1_bin"] == 1.0, d
    assert d["continuous_deg_mean"] <= 0.5, d
    assert not np.allclose(p8, p32, atol=1e-7), "the int8 file computes exactly fp32: it was not quantised"
