"""Hand-built Part-HOE-contract ONNX models whose outputs are known functions of the crop (no training, no torch):
tests/test_gate_pipeline.py drives the confidence gate with one, tests/bench/test_soak_mutations.py uses one as
an almost free HOE stage so the soak's own checks, not the engine, dominate the frame time."""
from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper

from runtime.contract import build_meta


def brightness_model(path):
    """A Part-HOE-contract model: m = mean of the normalised crop; confidence = sigmoid(4 m); orientation =
    softmax(-(i - (36 + 12 m))^2) over bins i, peaked at bin round(36 + 12 m): both grow with brightness."""
    bins = helper.make_tensor("bins", TensorProto.FLOAT, [1, 72], np.arange(72, dtype=np.float32))
    consts = [helper.make_tensor(n, TensorProto.FLOAT, [], [v]) for n, v in (("four", 4.0), ("twelve", 12.0),
                                                                               ("c36", 36.0), ("neg", -1.0))]
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], axes=[1, 2, 3], keepdims=0),
             helper.make_node("Unsqueeze", ["m", "one"], ["m1"]),
             helper.make_node("Mul", ["m1", "four"], ["m4"]),
             helper.make_node("Sigmoid", ["m4"], ["confidence"]),
             helper.make_node("Mul", ["m1", "twelve"], ["m12"]),
             helper.make_node("Add", ["m12", "c36"], ["centre"]),
             helper.make_node("Sub", ["bins", "centre"], ["d"]),
             helper.make_node("Mul", ["d", "d"], ["d2"]),
             helper.make_node("Mul", ["d2", "neg"], ["logits"]),
             helper.make_node("Softmax", ["logits"], ["orientation"], axis=1)]
    one = helper.make_tensor("one", TensorProto.INT64, [1], [1])
    graph = helper.make_graph(nodes, "bright", [helper.make_tensor_value_info("images", TensorProto.FLOAT,
                                                                                ["N", 3, 256, 192])],
                              [helper.make_tensor_value_info("orientation", TensorProto.FLOAT, ["N", 72]),
                               helper.make_tensor_value_info("confidence", TensorProto.FLOAT, ["N", 1])],
                              initializer=[bins, one, *consts])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    for k, v in build_meta("sha256:test", ["orientation", "confidence"], "test").items():
        model.metadata_props.add(key=k, value=v)
    onnx.save(model, str(path))
    return path


class AnsweringSession:
    """A HOE Session (runtime/engine/session.py's protocol) wrapping a real one: the file's inputs, outputs and
    metadata, but ``run`` answers ``answer(n)`` -> (probs (n, bins), confidence (n,)) for a call of n crops.
    Subclasses script the answer (tests/test_gate_pipeline.py, tests/test_walk_cue_pipeline.py)."""

    def __init__(self, inner):
        self.inner, self.path = inner, inner.path

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def answer(self, n: int):
        raise NotImplementedError

    def run(self, names, feeds):
        n = int(next(iter(feeds.values())).shape[0])
        if n == 0:
            return self.inner.run(names, feeds)
        probs, conf = self.answer(n)
        out = {"orientation": np.asarray(probs, np.float32),
               "confidence": np.asarray(conf, np.float32).reshape(n, 1)}
        return [out[name] for name in names]

    def prepare(self, batch_sizes):
        pass
