"""The live node's parts that need no ROS install (runtime/ros/node_params.py, node_io.py): these run everywhere.

References: the documented rules (a flag name becomes the parameter name; one warning per cause and then at
most one per period; the diagnostics levels' thresholds), checked on hand-made inputs.
"""
from __future__ import annotations

import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.ros import node_io
from runtime.ros.node_params import DYNAMIC, PARAMETERS, StaticParameters, param_message, read_parameters, robot_stage


def test_flag_names_become_parameter_names():
    assert param_message("--camera-pose takes 6 values") == "camera_pose takes 6 values"
    assert param_message("give --camera-info FILE") == "give camera_info_file FILE"
    assert param_message("--follow-id needs --follow behind|front") == "follow_id needs follow behind|front"


def test_every_parameter_has_a_typed_default_and_only_robot_frame_id_is_dynamic():
    assert DYNAMIC == {"robot_frame_id"}
    for name, (default, text) in PARAMETERS.items():
        assert isinstance(default, (bool, int, float, str, list)) and text, name


def test_warnings_once_per_cause_then_rate_limited_and_recovery_resets(monkeypatch):
    clock = [100.0]
    monkeypatch.setattr(node_io.time, "monotonic", lambda: clock[0])
    said, infos = [], []
    w = node_io.Warnings(said.append, every_s=10.0)
    for _ in range(5):  # a burst: one line
        w.warn("image", "bad")
    assert said == ["bad"]
    clock[0] += 11.0  # after the period: one line with the count held back
    w.warn("image", "bad")
    assert said == ["bad", "bad (4 more since the last warning)"]
    w.recovered("image", "good again", infos.append)
    w.recovered("image", "good again", infos.append)  # said once
    assert infos == ["good again"]
    w.warn("image", "bad")  # a new failure after recovery is said at once
    w.warn("other", "other cause")  # another cause is not held back by this one
    assert said[-2:] == ["bad", "other cause"]


@pytest.mark.parametrize("received, dropped_w, received_w, since, level", [
    (0, 0.0, 0.0, None, 2),  # nothing yet
    (10, 0.0, 10.0, 2.5, 2),  # the camera stopped 2.5 s ago
    (10, 6.0, 10.0, 0.1, 1),  # 60 % dropped
    (10, 5.0, 10.0, 0.1, 0),  # exactly half: not more than half
    (10, 0.0, 10.0, 1.9, 0),
])
def test_diagnostic_levels(received, dropped_w, received_w, since, level):
    assert node_io.diagnostic_level(received, dropped_w, received_w, since)[0] == level


def test_rate_and_latency_windows():
    r = node_io.RateWindow(window_s=5.0)
    for t in np.arange(0.0, 10.0, 0.1):  # 10 Hz for 10 s
        r.add(float(t))
    assert r.rate(now=10.0) == pytest.approx(10.0, abs=0.3)
    lat = node_io.LatencyWindow(n=100)
    assert lat.percentiles_ms() is None
    for v in range(1, 101):
        lat.add(v / 1000.0)
    p50, p99 = lat.percentiles_ms()
    assert p50 == pytest.approx(50.5) and p99 == pytest.approx(99.01)


def test_json_line_is_the_writers_line(tmp_path):
    """The results topic's string equals the line JsonLinesWriter writes (without its newline)."""
    from runtime.io.writers import JsonLinesWriter
    from runtime.types import FrameResult, PersonResult

    r = FrameResult(frame=3, time_s=0.3, persons=[PersonResult(id=1, box=(1.0, 2.0, 3.0, 4.0), score=0.9,
                                                               cut_by_edge=False, flags=[])])
    with JsonLinesWriter(tmp_path / "o.jsonl") as w:
        w.write(None, r)
    assert (tmp_path / "o.jsonl").read_text() == node_io.json_line(r) + "\n"


def detection_array_ns(stamp_ns: int, dets):
    """A stand-in vision_msgs/Detection2DArray: (cx, cy, w, h, class_id or None, score)."""
    from types import SimpleNamespace as NS

    def det(cx, cy, w, h, cls, score):
        results = [] if cls is None else [NS(hypothesis=NS(class_id=cls, score=score))]
        return NS(results=results, bbox=NS(center=NS(position=NS(x=cx, y=cy)), size_x=w, size_y=h))

    return NS(header=NS(stamp=NS(sec=stamp_ns // 10**9, nanosec=stamp_ns % 10**9)),
              detections=[det(*d) for d in dets])


def test_boxes_from_a_topic_are_matched_by_stamp():
    from runtime.types import Frame

    src = node_io.TopicBoxes(wait_s=0.05)
    t = 1_734_200_000_123_456_789
    src.add(detection_array_ns(t, [(50.0, 100.0, 20.0, 40.0, "person", 0.6), (10.0, 10.0, 4.0, 4.0, "car", 0.99),
                                   (200.0, 120.0, 30.0, 60.0, None, 0.0)]))
    img = np.zeros((240, 320, 3), np.uint8)
    dets = src(Frame(img, 0, 0.0, stamp_ns=t))
    # highest score first; the car left out; no hypothesis = score 1
    np.testing.assert_allclose(dets.to_array(), [[185.0, 90.0, 215.0, 150.0, 1.0], [40.0, 80.0, 60.0, 120.0, 0.6]])
    assert len(src(Frame(img, 1, 0.1, stamp_ns=t + 1))) == 0 and src.missing == 1  # no array of that stamp


@pytest.mark.parametrize("params, named", [
    ({"detect_every": 0}, "detect_every must be >= 1"),  # PipelineConfig's check
    ({"min_confidence": 1.5}, "min_confidence must be in [0, 1]"),
    ({"score_thr": float("nan")}, "parameter score_thr must be a finite number"),
    ({"device": "tpu"}, "parameter device must be one of"),
    ({"image_transport": "theora"}, "parameter image_transport"),
    ({"queue_depth": 0}, "parameter queue_depth"),
    ({"model": ""}, "parameter model is required"),
    ({"boxes_file": ""}, "exactly one person source"),
    ({"detector": "yolox.onnx"}, "exactly one person source"),
    ({"temporal": "median"}, "temporal must be one of"),
    ({"hoe_schedule": "every:0"}, "hoe_schedule 'every:0' is not one of"),
    ({"target_fps": -5.0}, "target_fps must be a positive number"),
    ({"walk_cue": True, "temporal": "paper"}, "the walking cue is used by the grid filter only"),
    ({"use_odom": True}, "parameter use_odom is read for the walking cue: add -p walk_cue:=true"),
])
def test_a_wrong_parameter_value_is_refused_naming_it(tmp_path, params, named):
    base = {"model": "m.onnx", "boxes_file": str(write_boxes(tmp_path))}
    with pytest.raises(HoeError) as e:
        read_parameters(StaticParameters({**base, **params}))
    assert named in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("params, named", [
    ({"follow": "sideways", "camera_height": 1.2}, "follow must be behind or front"),  # FollowConfig's check
    ({"camera_pose": [0.0, 0.0, 1.0]}, "camera_pose takes 6 values"),  # cli._robot_stage's, renamed
    ({"camera_pose": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0], "camera_height": 1.0}, "camera_height"),
    ({"follow": "behind"}, "need the camera's mounting"),
    ({"walk_cue": True}, "walk_cue need the camera's mounting"),
    ({"follow_distance": -1.0, "camera_height": 1.2, "follow": "behind"}, "follow_distance must be a positive"),
])
def test_a_wrong_geometry_parameter_is_refused_naming_it(tmp_path, params, named):
    from runtime.robot.camera import CameraIntrinsics

    base = {"model": "m.onnx", "boxes_file": str(write_boxes(tmp_path))}
    s = read_parameters(StaticParameters({**base, **params}))
    with pytest.raises(HoeError) as e:
        robot_stage(s, CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0))
    assert named in str(e.value) and "--" not in str(e.value)


def test_parameters_build_the_pipeline_config_hoe_infer_would(tmp_path):
    from runtime.robot.camera import CameraIntrinsics

    s = read_parameters(StaticParameters({"model": "m.onnx", "boxes_file": str(write_boxes(tmp_path)),
                                          "max_crops": 0, "threads": 0, "score_thr": 0.05, "kalman_gate_chi2": 0.0}))
    c = s.config
    assert c.max_crops is None and c.threads is None and c.kalman_gate_chi2 is None  # 0 = hoe-infer's "not given"
    assert c.score_thr == 0.05 and c.low_score_thr == 0.05  # hoe-infer: low = min(0.1, score_thr)
    assert not s.mount_given and robot_stage(s, None) is None
    # hoe-infer's defaults: the grid filter, every person on every frame, no frame budget
    assert (c.temporal, c.hoe_schedule, c.target_fps) == ("grid", "all", None)
    assert (c.recover_max_misses, c.recover_dist) == (None, None)  # the tracker's defaults: recovery off
    s2 = read_parameters(StaticParameters({"model": "m.onnx", "boxes_file": str(write_boxes(tmp_path)),
                                           "temporal": "paper", "hoe_schedule": "all", "target_fps": 25.0,
                                           "track_recovery": True}))
    assert (s2.config.temporal, s2.config.hoe_schedule, s2.config.target_fps) == ("paper", "all", 25.0)
    assert (s2.config.recover_max_misses, s2.config.recover_dist) == (10, 0.4)  # hoe-infer --track-recovery
    assert not c.walk_cue
    s3 = read_parameters(StaticParameters({"model": "m.onnx", "boxes_file": str(write_boxes(tmp_path)),
                                           "walk_cue": True, "use_odom": True, "camera_height": 1.0}))
    assert s3.config.walk_cue and robot_stage(s3, CameraIntrinsics(640, 480, 500.0, 500.0, 320.0, 240.0)) is not None


def write_boxes(tmp_path):
    p = tmp_path / "boxes.jsonl"
    p.write_text('{"frame": 0, "boxes": [[1, 2, 30, 40]]}\n')
    return p
