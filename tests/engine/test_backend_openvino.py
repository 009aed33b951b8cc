"""runtime/engine/openvino.py against onnxruntime on the same files (skipped without openvino)."""
import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.hoe.estimator import HoeEstimator

ov = pytest.importorskip("openvino")

from runtime.engine.openvino import PROVIDER, OpenVinoSession  # noqa: E402
from runtime.engine.session import Session, make_session  # noqa: E402


def smooth_batch(n, seed=0):
    rng = np.random.default_rng(seed)
    if n == 0:
        return np.zeros((0, 3, 256, 192), np.float32)
    yy, xx = np.mgrid[0:256, 0:192] / 64.0
    return np.stack([np.stack([np.sin(xx * rng.uniform(1, 3)), np.cos(yy * rng.uniform(1, 3)), xx - yy])
                     for _ in range(n)]).astype(np.float32)


def test_session_offers_the_session_protocol_like_onnxruntime(hoe_model_tiny):
    s = OpenVinoSession(hoe_model_tiny)
    ref = make_session(hoe_model_tiny)
    assert isinstance(s, Session) and isinstance(ref, Session)
    def static(infos):  # dynamic dimensions are named differently by the two engines
        return [(i.name, [d if isinstance(d, int) else "dyn" for d in i.shape], i.type) for i in infos]

    assert static(s.get_outputs()) == static(ref.get_outputs()) and static(s.get_inputs()) == static(ref.get_inputs())
    assert s.metadata() == ref.metadata()
    (inp,) = s.get_inputs()
    assert inp.name == "images" and inp.type == "tensor(float)"
    assert isinstance(inp.shape[0], str) and inp.shape[1:] == [3, 256, 192]
    assert [o.name for o in s.get_outputs()] == ["orientation", "confidence"]
    meta = s.metadata()
    assert meta["model_kind"] == "part-hoe" and meta["weights"] == "random-init"
    assert s.provider == PROVIDER
    out = s.run(["confidence", "orientation"], {"images": smooth_batch(2)})  # the order asked for
    assert out[0].shape == (2, 1) and out[1].shape == (2, 72)


def test_f32_matches_onnxruntime_at_every_batch_size(hoe_model_tiny):
    ref = HoeEstimator(hoe_model_tiny, warn_untrained=False)
    est = HoeEstimator(hoe_model_tiny, device="openvino-f32", warn_untrained=False)
    est.warmup([1])
    assert est.provider == PROVIDER and est.meta == ref.meta
    for n in (1, 3, 2, 3, 0):  # static compilations per size, reused, and the empty batch
        x = smooth_batch(n, seed=n)
        a, b = ref.infer(x), est.infer(x)
        assert b.orientation.shape == (n, 72) and b.confidence.shape == (n,)
        if n:
            assert np.abs(a.orientation - b.orientation).max() < 1e-5
            assert np.abs(a.confidence - b.confidence).max() < 1e-5
    ea, eb = ref.estimate(smooth_batch(2)), est.estimate(smooth_batch(2))
    assert [e.deg for e in ea] == [e.deg for e in eb]


def test_results_are_copies_not_views_of_the_request_buffers(hoe_model_tiny):
    s = OpenVinoSession(hoe_model_tiny)
    first = s.run(["orientation"], {"images": smooth_batch(1, seed=1)})[0]
    keep = first.copy()
    s.run(["orientation"], {"images": smooth_batch(1, seed=2)})
    assert np.array_equal(first, keep)


def test_bf16_runs_close_to_f32(hoe_model_tiny):
    x = smooth_batch(2)
    a = OpenVinoSession(hoe_model_tiny, precision="f32").run(["orientation"], {"images": x})[0]
    b = OpenVinoSession(hoe_model_tiny, precision="bf16").run(["orientation"], {"images": x})[0]
    assert np.allclose(b.sum(1), 1.0, atol=1e-3)
    assert np.abs(a - b).max() < 0.01


def test_detector_runs_on_an_openvino_session(yolox_stub_model):
    from runtime.detect.yolox import YoloxDetector

    from conftest import SMALL_VIDEO_HW, STUB_PERSON_BOX

    det = YoloxDetector(yolox_stub_model, session=OpenVinoSession(yolox_stub_model))
    boxes = det(np.zeros((*SMALL_VIDEO_HW, 3), np.uint8)).to_array()
    assert boxes.shape == (1, 5)
    assert np.allclose(boxes[0], STUB_PERSON_BOX, atol=1e-3)


def test_errors_are_hoe_errors(tmp_path):
    with pytest.raises(HoeError, match="not found"):
        OpenVinoSession(tmp_path / "missing.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(HoeError, match="could not be opened"):
        OpenVinoSession(bad)
    with pytest.raises(HoeError, match="precision"):
        OpenVinoSession(bad, precision="int4")


def test_memory_bounded_compile_policy(hoe_model_tiny):
    s = OpenVinoSession(hoe_model_tiny)  # default: batch 1 static, one dynamic compilation for the rest
    for n in (1, 3, 2, 5, 1):
        assert s.run(["orientation"], {"images": smooth_batch(n, seed=n)})[0].shape == (n, 72)
    assert set(s._requests) == {1, None}
    s2 = OpenVinoSession(hoe_model_tiny, max_static_batches=2)
    s2.prepare(range(1, 4))  # 1 and 2 static, 3 on the dynamic compilation, all ahead of use
    assert set(s2._requests) == {1, 2, None}
    s0 = OpenVinoSession(hoe_model_tiny, max_static_batches=0)
    s0.prepare([1])
    assert set(s0._requests) == {None}
    s3 = make_session(hoe_model_tiny, "openvino", max_static_batches=0)  # the one place that picks the engine
    assert isinstance(s3, OpenVinoSession) and s3.precision == "bf16" and s3.max_static_batches == 0
