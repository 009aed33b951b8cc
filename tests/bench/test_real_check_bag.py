"""bench.real_check --bag end to end: a bag (written here with rosbags, tests/ros's writers) of a robot turning in
place, its camera_info and its odometry, with a person walking across; the walking reference must come from the
odometry frame (without --odom-topic the turning camera hides the walk)."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "ros"))  # tests/ros's bag writers (not a package)
from test_bag_source import T0_NS, Bag  # noqa: E402  (skips this module without the [ros] extra)
from test_odom_bags import odometry  # noqa: E402

from bench.real_check.__main__ import main  # noqa: E402
from bench.real_check.report import wrapped  # noqa: E402
from runtime.errors import guarded_main  # noqa: E402

H, W, F, HEIGHT = 480, 640, 500.0, 1.2  # level camera 1.2 m up, focal 500 px
FPS, N, OMEGA = 10.0, 24, 0.3  # colour at 10 Hz; the robot turns left at 0.3 rad/s


def _box(x: float, y: float) -> list[float]:
    """A 1.7 m x 0.5 m person standing at (x, y) in the robot frame (x forward, y left), by the pinhole."""
    u, v_foot, v_head = W / 2 - F * y / x, H / 2 + F * HEIGHT / x, H / 2 - F * (1.7 - HEIGHT) / x
    return [u - 0.25 * F / x, v_head, u + 0.25 * F / x, v_foot, 0.95]


def _bag_and_boxes(tmp_path) -> tuple[Path, Path]:
    bag = Bag(tmp_path / "walk", "mcap")
    bag.camera_info("/info", [F, 0, W / 2, 0, F, H / 2, 0, 0, 1], [0.0] * 5, W, H)
    lines = []
    for i in range(N):
        stamp = T0_NS + i * 100_000_000
        bag.image("/cam", np.zeros((H, W, 3), np.uint8), "bgr8", stamp)
        yaw, wx, wy = -0.36 + OMEGA * i / FPS, 4.0, -0.6 + 1.0 * i / FPS  # the person walks +y at 1 m/s
        c, s = math.cos(yaw), math.sin(yaw)
        lines.append(json.dumps({"frame": i, "boxes": [_box(c * wx + s * wy, -s * wx + c * wy)]}))
    for j in range(N * 5 + 1):  # odometry at 50 Hz
        odometry(bag, "/odom", T0_NS + j * 20_000_000, 0.0, 0.0, -0.36 + OMEGA * j * 0.02)
    (tmp_path / "b.jsonl").write_text("\n".join(lines) + "\n")
    return bag.close(), tmp_path / "b.jsonl"


def test_bag_with_odometry_gives_the_walk(tmp_path, hoe_model_tiny, capsys):
    bag, boxes = _bag_and_boxes(tmp_path)
    common = ["--bag", str(bag), "--topic", "/cam", "--camera-info-topic", "/info", "--camera-height", str(HEIGHT),
              "--boxes", str(boxes), "--model", str(hoe_model_tiny), "--pose", "off"]
    rows = tmp_path / "rows.jsonl"
    assert guarded_main(main, [*common, "--odom-topic", "/odom", "--json", str(rows)]) == 0, capsys.readouterr().err
    out = capsys.readouterr()
    assert "walking direction from ground positions (odometry frame)" in out.out
    walk = [r["walking_deg"] for r in map(json.loads, rows.read_text().splitlines()) if r["walking_deg"] is not None]
    assert len(walk) >= 8 and all(abs(wrapped(d, 90.0)) < 20.0 for d in walk)  # walking image-left: 90
    # without odometry the person barely moves in the turning robot's frame: no walker, and the error says why
    assert guarded_main(main, common) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("error: no reference") and "0.5 m/s on the ground" in err
