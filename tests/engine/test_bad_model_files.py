"""Bad model files are refused before any engine sees them (runtime/engine/onnx_file.py, the detect and hoe
wings' role checks): one ``error:`` line on stderr under the default ``--device auto``, nothing else.

The references are files written by the real ``onnx`` library (a model, a bare tensor) and plain text."""
from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from runtime.engine.onnx_file import check_onnx_file, onnx_problem
from runtime.errors import HoeError

from conftest import REPO
from yolox_stub import build_yolox_stub

DEMO = REPO / "models" / "demo_tiny.onnx"


def _identity_model(path):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 2])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 2])
    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g", [x], [y])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_onnx_problem_tells_models_from_other_files(tmp_path):
    assert onnx_problem(_identity_model(tmp_path / "m.onnx")) is None
    assert onnx_problem(DEMO) is None
    (tmp_path / "readme.onnx").write_text("# A title\n\nSome text.\n")
    (tmp_path / "empty.onnx").write_bytes(b"")
    (tmp_path / "conf.onnx").write_text('{"a": 1}')
    (tmp_path / "noise.onnx").write_bytes(np.random.default_rng(0).bytes(4096))
    # a valid protobuf of another message: a TensorProto has fields 1 (dims) and 2 (data_type) but no graph (7)
    (tmp_path / "tensor.onnx").write_bytes(numpy_helper.from_array(np.ones(3, np.float32)).SerializeToString())
    assert "text" in onnx_problem(tmp_path / "readme.onnx")
    assert onnx_problem(tmp_path / "empty.onnx") == "an empty file"
    assert "JSON" in onnx_problem(tmp_path / "conf.onnx")
    assert onnx_problem(tmp_path / "noise.onnx") is not None
    assert "ir_version and graph" in onnx_problem(tmp_path / "tensor.onnx")
    with pytest.raises(HoeError, match="is not an ONNX model"):
        check_onnx_file(tmp_path / "readme.onnx")


def _hoe_infer(*args):
    env = dict(os.environ, PARTHOE_DEVICE="auto")
    return subprocess.run([sys.executable, "-m", "runtime.cli", *map(str, args)], cwd=REPO, capture_output=True,
                          text=True, timeout=120, env=env)


@pytest.fixture(scope="module")
def det(tmp_path_factory):
    return build_yolox_stub(tmp_path_factory.mktemp("det") / "det.onnx", 416, persons=[(10, 10, 60, 200, 0.9)])


@pytest.mark.parametrize("case", ["text as model", "text as detector", "detector as model", "hoe as detector"])
def test_hoe_infer_says_one_line_before_any_engine(tmp_path, small_video, det, case):
    text = REPO / "README.md"
    model, detector, want = {"text as model": (text, det, "is not an ONNX Part-HOE model"),
                             "text as detector": (DEMO, text, "is not an ONNX person detector"),
                             "detector as model": (det, det, "is not a Part-HOE orientation model"),
                             "hoe as detector": (DEMO, DEMO, "is a Part-HOE orientation model")}[case]
    out = tmp_path / "o.jsonl"
    proc = _hoe_infer("--video", small_video, "--model", model, "--detector", detector, "--output-json", out)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and want in lines[0], proc.stderr
    assert "--device auto" not in proc.stderr and not out.exists()
