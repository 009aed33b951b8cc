"""Sessions: the process-wide thread pool must not break sessions made after it (checked in a subprocess,
because onnxruntime's global pool cannot be undone inside one process)."""
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from export import to_onnx
from runtime.engine.session import make_session, providers_for
from runtime.errors import HoeError


def test_sessions_after_the_shared_pool_still_open(tmp_path):
    model = tmp_path / "t.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(model)]) == 0
    code = textwrap.dedent(f"""
        import numpy as np
        from runtime.engine.session import make_session
        a = make_session({str(model)!r}, shared_pool=True)
        b = make_session({str(model)!r}, shared_pool=False)   # a robot's own session, made afterwards
        x = np.zeros((1, 3, 256, 192), np.float32)
        ra = a.run(["orientation"], {{"images": x}})[0]
        rb = b.run(["orientation"], {{"images": x}})[0]
        assert np.array_equal(ra, rb)
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"


def test_device_errors():
    with pytest.raises(HoeError, match="unknown device 'tpu'"):
        providers_for("tpu")
    import onnxruntime as ort
    if "CUDAExecutionProvider" not in ort.get_available_providers():
        with pytest.raises(HoeError, match="no CUDA provider"):
            make_session(Path(__file__).parents[2] / "models" / "demo_tiny.onnx", device="cuda")
    with pytest.raises(HoeError, match="test_session.py is not an ONNX model"):
        make_session(__file__)


def test_openvino_device_matches_onnxruntime(tmp_path):
    pytest.importorskip("openvino")
    import numpy as np

    from runtime.hoe.estimator import HoeEstimator

    model = tmp_path / "t.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(model)]) == 0
    x = np.random.default_rng(0).standard_normal((2, 3, 256, 192)).astype(np.float32)
    ref = HoeEstimator(model).infer(x)
    ov = HoeEstimator(model, device="openvino-f32")
    assert ov.provider != "CPUExecutionProvider"
    got = ov.infer(x)
    assert np.abs(got.orientation - ref.orientation).max() < 1e-4
    assert np.abs(got.confidence - ref.confidence).max() < 1e-4


def test_threads_reach_onnxruntime(tmp_path):
    """``threads`` sets the session's own pool before the shared pool exists, and the shared pool's size when
    it is made (read back from onnxruntime, in a fresh process)."""
    model = tmp_path / "t.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(model)]) == 0
    code = textwrap.dedent(f"""
        from runtime.engine.session import make_session, _POOL
        own = make_session({str(model)!r}, shared_pool=False, threads=1)
        print(own.ort.get_session_options().intra_op_num_threads)
        make_session({str(model)!r}, shared_pool=True, threads=2)
        print(_POOL.threads)
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["1", "2"]


def test_threads_must_be_positive():
    from runtime.pipeline import PipelineConfig
    with pytest.raises(HoeError, match="threads must be >= 1"):
        PipelineConfig(threads=0)


def test_a_refused_device_does_not_create_the_shared_pool(tmp_path):
    """The device is checked before any thread pool is made: a refused --device cuda must leave the process able
    to open per-session-threads sessions (found in the suite: it broke every later test that opens its own)."""
    model = tmp_path / "t.onnx"
    assert to_onnx.main(["--random-init", "--config", "tiny", "--output", str(model)]) == 0
    code = textwrap.dedent(f"""
        import onnxruntime as ort
        from runtime.errors import HoeError
        from runtime.engine.session import make_session, _POOL
        if "CUDAExecutionProvider" not in ort.get_available_providers():
            try:
                make_session({str(model)!r}, "cuda", shared_pool=True)
            except HoeError:
                pass
        print(_POOL.threads)
        ort.InferenceSession({str(model)!r}, providers=["CPUExecutionProvider"])  # per-session threads
        print("ok")
    """)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["None", "ok"]
