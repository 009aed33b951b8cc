"""Property-based tests (hypothesis) on every function that takes data from outside: whatever comes in, the
result is a valid value, an explicit null, or one HoeError line, never a crash. Example counts are kept small
so the suite stays fast; a failure hypothesis finds is kept below as an explicit regression example."""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from runtime.contract import build_meta, parse_meta
from runtime.detect.boxes import ExternalBoxes
from runtime.errors import HoeError
from runtime.heading.temporal import AngleKalman, ConfidenceGate, TrackSmoother
from runtime.hoe.crop import crop_batch
from runtime.hoe.estimator import decode_orientation
from runtime.robot.camera import CameraIntrinsics
from runtime.track.tracker import Tracker
from runtime.types import Detections

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
WILD = st.one_of(ANY_FLOAT, st.floats(-1e12, 1e12), st.sampled_from([0.0, -0.0, 1e30, -1e30, np.nan, np.inf]))


# ---------------------------------------------------------------- crops


@FAST
@given(boxes=arrays(np.float64, st.tuples(st.integers(0, 6), st.just(4)), elements=WILD))
@example(boxes=np.array([[1e30, 0, 2e30, 10], [np.nan, 0, 1, 1], [-5, -5, -1, -1]]))
def test_crop_never_crashes_and_counts_what_it_drops(boxes):
    img = np.full((60, 80, 3), 100, np.uint8)
    batch = crop_batch(img, boxes)
    assert len(batch.kept) + batch.dropped == len(boxes)
    assert batch.images.shape == (len(batch.kept), 3, 256, 192) and np.isfinite(batch.images).all()


# ---------------------------------------------------------------- decoding


@FAST
@given(p=arrays(np.float64, st.tuples(st.integers(1, 4), st.just(72)), elements=WILD))
@example(p=np.zeros((1, 72)))
@example(p=np.full((1, 72), 7.0))
def test_decoding_gives_an_angle_or_an_explicit_null(p):
    deg, cont = decode_orientation(p, 5.0, 2.5)
    assert deg.shape == cont.shape == (len(p),)
    for d, c in zip(deg, cont):
        assert (math.isnan(d) and math.isnan(c)) or (0.0 <= d < 360.0 and 0.0 <= c < 360.0)
    usable = np.isfinite(p).all(axis=1) & (p >= 0).all(axis=1) & (p.sum(axis=1) > 0)
    assert (np.isfinite(cont) == usable).all()


# ---------------------------------------------------------------- temporal filters

READINGS = st.lists(st.tuples(st.one_of(WILD, st.floats(-720, 720)), st.one_of(WILD, st.floats(0, 1))),
                    min_size=1, max_size=40)


@FAST
@given(seq=READINGS, gate=st.sampled_from([None, 3.84]))
@example(seq=[(359.9, 0.9), (0.1, 0.9), (180.0, 1e-9), (np.nan, 0.5), (10.0, np.inf)], gate=3.84)
@example(seq=[(-1.0, 1.0)], gate=None)  # found by this test: the gate handed back -1.0 unwrapped
def test_gate_and_kalman_outputs_are_angles_or_nulls(seq, gate):
    sm = TrackSmoother(window=5, min_confidence=0.1, dt=0.1, gate_chi2=gate)
    k = AngleKalman(dt=0.1, gate_chi2=gate)
    g = ConfidenceGate(5)
    for i, (deg, conf) in enumerate(seq):
        out = sm.coast() if i % 7 == 6 else sm.update(deg, conf)
        for v in (out if isinstance(out, tuple) else (out,)):
            assert v is None or 0.0 <= v < 360.0
        kv = k.update(deg, conf)
        assert math.isnan(kv) or 0.0 <= kv < 360.0
        if k.kf is not None:
            assert k.kf.P[0, 0] >= 0 and k.kf.P[1, 1] >= 0 and np.isfinite(k.kf.P).all()
        assert sm.kalman.std_deg is None or sm.kalman.std_deg >= 0
        pick = g.update(deg, conf)
        assert pick is None or (math.isfinite(pick[0]) and math.isfinite(pick[1]))


# ---------------------------------------------------------------- tracker

FRAME = st.lists(st.tuples(st.floats(-50, 700), st.floats(-50, 500), st.floats(-5, 200), st.floats(-5, 300),
                           st.floats(0, 1)), max_size=8)


@settings(max_examples=40, deadline=None)
@given(frames=st.lists(st.tuples(FRAME, st.booleans()), min_size=1, max_size=40))
def test_tracker_ids_unique_never_reused_and_always_set(frames):
    t = Tracker()
    removed: set[int] = set()
    for dets, detect in frames:
        arr = np.array([[x, y, x + w, y + h, s] for x, y, w, h, s in dets], np.float32).reshape(-1, 5)
        tracks = t.update(Detections.from_array(arr)) if detect else t.propagate()
        ids = [tr.id for tr in tracks]
        assert all(isinstance(i, int) and i >= 1 for i in ids)
        assert len(ids) == len(set(ids))
        assert not removed & set(ids), "an id came back after it was removed"
        removed.update(t.removed_ids)
        assert not removed & set(t.active_ids)


# ---------------------------------------------------------------- parsers

LINE = st.one_of(st.text(max_size=60), st.builds(json.dumps, st.dictionaries(
    st.sampled_from(["frame", "boxes", "x"]), st.one_of(st.integers(-3, 5), st.floats(allow_nan=True),
                                                       st.lists(st.lists(WILD, max_size=6), max_size=3),
                                                       st.text(max_size=5)), max_size=3)))


@FAST
@given(lines=st.lists(LINE, min_size=1, max_size=6))
def test_boxes_file_is_read_or_refused_naming_the_line(lines, tmp_path_factory):
    path = tmp_path_factory.mktemp("b") / "b.jsonl"
    path.write_text("\n".join(line.replace("\n", " ") for line in lines) + "\n", encoding="utf-8")
    try:
        eb = ExternalBoxes(path)
    except HoeError as e:
        msg = str(e)
        assert "\n" not in msg and f"{path}:" in msg  # one line naming the file and the line
        lineno = int(msg.split(f"{path}:")[1].split(":")[0])
        assert 1 <= lineno <= len(lines)
        return
    for i in eb.frames:
        d = eb.for_frame(i)
        assert np.isfinite(d.boxes).all() and (d.boxes[:, 2] > d.boxes[:, 0]).all()


YAML_VALUE = st.one_of(st.integers(-5, 2000), st.floats(allow_nan=True), st.text(max_size=8), st.none(),
                       st.fixed_dictionaries({"data": st.lists(st.one_of(st.floats(allow_nan=True),
                                                                           st.integers(-3, 900)), max_size=10)}))


@FAST
@given(doc=st.dictionaries(st.sampled_from(["image_width", "image_height", "camera_matrix", "distortion_model",
                                            "distortion_coefficients"]), YAML_VALUE, max_size=5))
def test_camera_info_is_read_or_refused_in_one_line(doc, tmp_path_factory):
    import yaml

    path = tmp_path_factory.mktemp("c") / "cam.yaml"
    path.write_text(yaml.safe_dump(doc))
    try:
        c = CameraIntrinsics.from_yaml(path)
    except HoeError as e:
        assert "\n" not in str(e)
        return
    assert c.fx > 0 and c.fy > 0 and c.width > 0 and c.height > 0


GOOD = build_meta("random-init", ["orientation", "confidence"], "tiny")


@FAST
@given(edits=st.dictionaries(st.sampled_from(sorted(GOOD)), st.one_of(st.text(max_size=12), st.sampled_from(
    ["nan,1,2", "256,", "0,0", "-1,2", "inf", "72.5", "1e400", "RGB", "part-hoe", ""])), max_size=4),
       drop=st.sets(st.sampled_from(sorted(GOOD)), max_size=2))
def test_metadata_is_parsed_or_refused_in_one_line(edits, drop):
    props = {k: v for k, v in {**GOOD, **edits}.items() if k not in drop}
    try:
        meta = parse_meta(props, "m.onnx")
    except HoeError as e:
        assert "\n" not in str(e) and "m.onnx" in str(e)
        return
    assert meta.input_hw[0] >= 1 and meta.bins >= 2 and all(s > 0 for s in meta.std)
    assert abs(meta.bins * meta.bin_width_deg - 360.0) < 1e-6


def test_parse_meta_refuses_a_non_finite_mean():  # float('nan') parses: the contract checks finiteness
    with pytest.raises(HoeError, match="finite"):
        parse_meta({**GOOD, "mean": "nan,0,0"}, "m.onnx")


# ---------------------------------------------------------------- raw bytes where a file is expected


@FAST
@given(blob=st.one_of(st.binary(max_size=200), st.text(max_size=200).map(lambda t: t.encode("utf-8", "replace"))),
       good_before=st.integers(0, 3))
@example(blob=b"\xff\xfe\x00garbage", good_before=2)  # not UTF-8
@example(blob=b'{"frame": 1e999, "boxes": []}', good_before=1)  # an infinite frame number
@example(blob=b'{"frame": 3, "boxes": [[1, 2, 3]]}', good_before=0)  # a box of three numbers
def test_boxes_file_with_any_bytes_is_one_line_naming_the_line(blob, good_before, tmp_path_factory):
    """Good lines, then any bytes: the file is read (the bytes happened to be valid lines) or refused in one
    HoeError line that names the file and a line number after the good ones."""
    path = tmp_path_factory.mktemp("bb") / "b.jsonl"
    good = "".join(json.dumps({"frame": i, "boxes": [[1.0, 2.0, 30.0, 40.0, 0.9]]}) + "\n" for i in range(good_before))
    path.write_bytes(good.encode() + blob)
    try:
        eb = ExternalBoxes(path)
    except HoeError as e:
        msg = str(e)
        assert "\n" not in msg and str(path) in msg, msg
        line = re.search(re.escape(f"{path}:") + r"(\d+):", msg)  # bytes that are not UTF-8: no line number
        if line:
            assert int(line.group(1)) > good_before
        return
    for i in range(good_before):
        assert len(eb.for_frame(i)) == 1  # the good lines' boxes are all there


@FAST
@given(text=st.one_of(st.text(max_size=300), st.binary(max_size=200).map(lambda b: b.decode("latin-1"))))
@example(text="image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [1, 0]}\n")
@example(text="camera_matrix: &a [*a]\n")  # a YAML alias loop
@example(text="!!python/object/apply:os.system ['true']\n")  # a tag safe_load must refuse
def test_camera_info_with_any_text_is_one_line(text, tmp_path_factory):
    path = tmp_path_factory.mktemp("cy") / "cam.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        c = CameraIntrinsics.from_yaml(path)
    except HoeError as e:
        assert "\n" not in str(e) and str(e)
        return
    assert c.fx > 0 and c.fy > 0 and c.width > 0 and c.height > 0


@FAST
@given(extra=st.dictionaries(st.text(max_size=20), st.text(max_size=40), max_size=5),
       values=st.dictionaries(st.sampled_from(sorted(GOOD)), st.text(max_size=40), max_size=6))
def test_metadata_with_any_text_is_parsed_or_refused_in_one_line(extra, values):
    props = {**GOOD, **extra, **values}
    try:
        meta = parse_meta(props, "m.onnx")
    except HoeError as e:
        assert "\n" not in str(e) and "m.onnx" in str(e)
        return
    assert meta.input_hw[0] >= 1 and meta.input_hw[1] >= 1 and meta.bins >= 2 and all(s > 0 for s in meta.std)
    assert all(math.isfinite(v) for v in (*meta.mean, *meta.std, meta.bin_width_deg, meta.bin_offset_deg))
