"""export/filter_calibration.py: the tempering fit against a closed form, and the metadata round trip.

Reference for the fit: with a negligible floor, a model distribution p_j ~ exp(-d_j^2 / (2 s_p^2)) around its
estimate, tempered by beta c, is a Gaussian of variance s_p^2 / (beta c); if the true heading lies N(0, s_e^2)
from the estimate, the expected log score is largest where that variance equals s_e^2, so
beta* = s_p^2 / (c s_e^2) (the maximum-likelihood variance of a Gaussian is the data's variance).
"""
from __future__ import annotations

import numpy as np
import pytest

from export.filter_calibration import METADATA_KEY, SOURCE_KEY, fit_temper, write_metadata


def gaussian_model(n, s_p, s_e, conf, seed=0):
    rng = np.random.default_rng(seed)
    est = rng.uniform(0, 360, n)
    truth = (est + rng.normal(0, s_e, n)) % 360.0
    th = np.arange(72) * 5.0
    d = (th[None, :] - est[:, None] + 180.0) % 360.0 - 180.0
    p = np.exp(-0.5 * (d / s_p) ** 2)
    return p / p.sum(axis=1, keepdims=True), np.full(n, conf), truth


@pytest.mark.parametrize("s_p, s_e, conf", [(20.0, 10.0, 1.0), (12.0, 12.0, 0.5), (30.0, 21.2, 0.8)])
def test_fit_matches_the_gaussian_closed_form(s_p, s_e, conf):
    probs, c, truth = gaussian_model(4000, s_p, s_e, conf)
    beta, scores = fit_temper(probs, c, truth, floor=1e-9, min_conf=0.0, grid=np.geomspace(0.3, 20, 201))
    want = s_p ** 2 / (conf * s_e ** 2)
    assert beta == pytest.approx(want, rel=0.12)  # 5 deg bins and 4000 samples: about 10 % from the closed form
    assert scores.argmax() not in (0, len(scores) - 1)  # a true interior maximum, not the grid's edge


def test_overconfident_model_gets_a_small_temper():
    sharp, c, truth = gaussian_model(2000, 8.0, 40.0, 1.0, seed=1)
    blurred, c2, truth2 = gaussian_model(2000, 40.0, 8.0, 1.0, seed=1)
    assert fit_temper(sharp, c, truth)[0] < 0.5 < 5.0 < fit_temper(blurred, c2, truth2)[0]


def test_metadata_round_trip(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
    model = helper.make_model(graph)
    model.metadata_props.add(key="bins", value="72")
    model.metadata_props.add(key=METADATA_KEY, value="1.0")
    path = tmp_path / "m.onnx"
    onnx.save(model, str(path))
    write_metadata(path, {METADATA_KEY: "3.5", SOURCE_KEY: "test"})
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    assert props == {"bins": "72", METADATA_KEY: "3.5", SOURCE_KEY: "test"}


def test_filter_temper_rule_by_hand():
    from export.filter_calibration import filter_temper

    assert filter_temper(1.6) == pytest.approx(2.5)
    assert filter_temper(3.0) == pytest.approx(2.5)  # never sharper than the shipped model's setting
    assert filter_temper(0.8) == pytest.approx(2.5 * 0.25)
    assert filter_temper(0.0) == pytest.approx(0.05) and filter_temper(-1.0) == pytest.approx(0.05)


def test_runtime_reads_the_stored_temper_and_refuses_nonsense():
    from runtime.heading.temporal_filters import grid_settings, make_smoother

    assert grid_settings({METADATA_KEY: "0.42"}) == {"temper": 0.42}
    assert grid_settings({}) == {} and grid_settings({METADATA_KEY: "x"}) == {}
    assert grid_settings({METADATA_KEY: "-1"}) == {} and grid_settings({METADATA_KEY: "nan"}) == {}
    assert make_smoother("grid", **grid_settings({METADATA_KEY: "0.42"})).grid.temper == 0.42


def test_weak_models_are_marked_raw_and_grid_then_passes_the_estimate_through():
    from export.filter_calibration import filter_kind
    from runtime.heading.temporal_filters import HEADING_FILTER_KEY, RawSmoother, grid_settings, make_smoother

    assert filter_kind(0.67) == "raw" and filter_kind(1.63) == "grid"
    kw = grid_settings({HEADING_FILTER_KEY: "raw", METADATA_KEY: "0.44"})
    assert kw == {"model_filter": "raw", "temper": 0.44}
    sm = make_smoother("grid", **kw)
    assert isinstance(sm, RawSmoother) and not isinstance(make_smoother("kalman", **kw), RawSmoother)
    # the raw estimate itself, held while coasting; 1-sigma by hand: a two-bin distribution p = (.., 1 at 90,
    # 0.5 at 95, ..) with temper 0.44 and confidence 1: q = (1, 0.5^0.44) at d = (0, 5) deg around 90
    p = np.zeros(72)
    p[18], p[19] = 1.0, 0.5
    assert sm.update(90.0, 1.0, p) == (90.0, 90.0) and sm.coast() == 90.0
    q = 0.5 ** 0.44
    assert sm.std_deg == pytest.approx(np.sqrt(q * 25.0 / (1 + q) + 25.0 / 12.0))


def test_the_pipeline_reads_the_models_filter_settings(tmp_path):
    # a hand-built Part-HOE file (tests/tiny_models.py) marked raw: the pipeline's default grid smoother is the
    # raw pass-through, so smoothed_deg is this frame's deg_continuous; unmarked, it is the grid filter
    from runtime.pipeline import Pipeline, PipelineConfig
    from runtime.types import Detections, Frame
    from tests.tiny_models import brightness_model

    class OnePerson:
        def __call__(self, frame):
            return Detections(np.array([[100, 40, 180, 220]], np.float32), np.array([0.9], np.float32))

        def warmup(self, frame_hw, runs=2):
            pass

    def run(path):
        pipe = Pipeline(path, OnePerson(), warn_untrained=False, config=PipelineConfig(shared_pool=False))
        rng = np.random.default_rng(0)
        out = []
        for i in range(8):
            img = np.full((240, 320, 3), int(rng.integers(40, 200)), np.uint8)
            persons = pipe.process(Frame(image=img, index=i, time_s=i / 10)).persons
            out += [(p.deg_continuous, p.smoothed_deg) for p in persons if p.deg_continuous is not None]
        return pipe, out

    plain = brightness_model(tmp_path / "plain.onnx")
    marked = brightness_model(tmp_path / "marked.onnx")
    write_metadata(marked, {"heading_filter": "raw", METADATA_KEY: "1.0"})
    pipe, out = run(marked)
    assert out and all(abs(s - c) < 1e-9 for c, s in out)
    _, grid_out = run(plain)
    assert any(abs(s - c) > 0.5 for c, s in grid_out)
