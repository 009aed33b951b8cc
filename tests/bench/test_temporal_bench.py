"""bench.temporal / bench.worlds.heading_clips / bench.temporal_rate without a model: the scripts, the replay of the
pipeline's smoothing step and the per-phase table against hand-worked values."""
from __future__ import annotations

import numpy as np
import pytest

from bench.temporal import oracle_headings, replay
from bench.temporal_rate import replay_crowd
from bench.worlds.heading_clips import PHASES, make_script, script_rows, walk_yaw
from export.synthetic.figure import facing_vector
from runtime.heading.temporal import TrackSmoother
from runtime.metrics import format_phase_table, phase_mae_table


def test_phase_table_by_hand():
    t = phase_mae_table(["a", "a", "b"], [0.0, 350.0, 90.0], {"raw": [10.0, 10.0, None], "sm": [0.0, 0.0, 80.0]})
    assert t["a"] == {"n": 2, "raw": 15.0, "sm": 5.0}  # |10 - 0| and |10 - 350| = 20 across the wrap
    assert t["b"]["raw"] is None and t["b"]["sm"] == 10.0 and t["b"]["n_raw"] == 0
    assert t["all"]["raw"] == 15.0 and t["all"]["n_raw"] == 2 and t["all"]["sm"] == pytest.approx(20.0 / 3)
    text = format_phase_table(t)
    assert "| a | 15.0 | 5.0 | 2 |" in text and "| **all** | **15.0** | **6.7** | 3 |" in text
    with pytest.raises(ValueError):
        phase_mae_table(["a"], [0.0, 1.0], {"raw": [0.0, 1.0]})


def test_walk_yaw_faces_the_way_it_walks():
    for dx, dz in [(1.0, 0.0), (0.0, 1.0), (-1.0, -1.0), (0.3, -2.0)]:
        f = facing_vector(walk_yaw(dx, dz))
        np.testing.assert_allclose([f[0], f[2]], np.array([dx, dz]) / np.hypot(dx, dz), atol=1e-12)
    assert walk_yaw(0.0, 1.0) == 0.0 and walk_yaw(1.0, 0.0) == 270.0  # away = back to camera; image-right


def test_scripts_cover_every_phase_and_are_seeded():
    for seed in range(4):
        segs = make_script(seed)
        assert {s[6] for s in segs} == set(PHASES)
        assert all(s[0] > 0 for s in segs)
        assert segs == make_script(seed)
        rates = [abs(s[4] - s[3]) / s[0] for s in segs if s[6] in ("turn", "turn_fast", "spin")]
        assert min(rates) >= 45.0 - 1e-9 and max(rates) <= 360.0 + 1e-9
    rows = script_rows(make_script(0), 10.0)
    assert rows[1][0] == pytest.approx(0.1) and all(0.0 <= r[3] < 360.0 for r in rows)


def record_of(persons_per_frame, fps=10.0):
    """A bench.temporal record: per frame a list of (id, cont, conf) and the removed ids."""
    frames = []
    for k, (persons, removed) in enumerate(persons_per_frame):
        frames.append({"frame": k, "removed": removed, "persons": [
            {"id": i, "cont": c, "conf": q, "probs": None} for i, c, q in persons]})
    return {"fps": fps, "bins": 72, "bin_offset_deg": 0.0, "frames": frames}


def test_replay_is_the_pipelines_smoothing_step():
    # id 1 estimated, then reported without an estimate (coasts), then removed; id 2 born after
    rec = record_of([([(1, 100.0, 0.9)], []), ([(1, None, None)], []), ([], []), ([(2, 300.0, 0.5)], [1]),
                     ([(2, 310.0, 0.6)], [])])
    rows = replay(rec, "paper")
    ref = TrackSmoother(dt=0.1)
    assert rows[0][1] == (100.0, *ref.update(100.0, 0.9), pytest.approx(ref.std_deg))
    assert rows[1][1][:2] == (None, None) and rows[1][1][2] == pytest.approx(ref.coast())
    assert rows[2] == {}
    fresh = TrackSmoother(dt=0.1)  # id 2 shares nothing with id 1
    assert rows[3][2][2] == fresh.update(300.0, 0.5)[1]
    assert rows[4][2][2] == pytest.approx(fresh.update(310.0, 0.6)[1])


def test_crowd_replay_all_equals_replay_and_rr_alternates():
    a = record_of([([(1, 10.0 * k, 0.8)], []) for k in range(6)])
    b = record_of([([(1, 200.0 + 5.0 * k, 0.7)], []) for k in range(6)])
    assert replay_crowd([a, b], "grid", "all") == [replay(a, "grid"), replay(b, "grid")]
    rows = replay_crowd([a, b], "grid", "rr:1")
    used = [(rows[0][k][1][0] is not None, rows[1][k][1][0] is not None) for k in range(6)]
    assert used[0] == (True, False) and used[1] == (False, True) and used[2] == (True, False)
    assert all(r[1][2] is not None for r in rows[0])  # clip 0's person is predicted when skipped


def test_oracle_averages_the_errors_of_the_last_window_by_hand():
    # truth turning 10 deg a frame through the wrap; raw errors +20, -20, +20, +20 (frame 2 has no estimate)
    gt = [350.0, 0.0, 10.0, 20.0, 30.0]
    raw = [10.0, 340.0, None, 40.0, 50.0]
    # 10 fps, 0.2 s: the last 2 scored frames. Frame 0: +20 alone; frame 1: mean of +20 and -20 = 0; frame 2:
    # only -20 is left (its own estimate is missing); frame 3: frames 2 and 3, frame 2 skipped, so +20 alone;
    # frame 4: +20 and +20
    got = oracle_headings(gt, raw, fps=10.0, seconds=0.2)
    want = [10.0, 0.0, 350.0, 40.0, 50.0]
    np.testing.assert_allclose([(g - w + 180) % 360 - 180 for g, w in zip(got, want)], 0.0, atol=1e-9)
    # a flip (180 deg) in a 3-frame window of zeros pulls the circular mean nowhere (two zeros win)
    assert oracle_headings([0.0] * 3, [0.0, 180.0, 0.0], 10.0, 0.3)[2] == pytest.approx(0.0, abs=1e-9)
    assert oracle_headings([0.0], [None], 10.0, 1.0) == [None]


def test_cadence_by_phase_all_is_the_per_clip_replay(tmp_path):
    # one clip, 8 frames, two phases; truth 0 deg; raw estimates 10 deg (frames 0-3) and 350 deg (4-7)
    import json

    from bench.temporal_rate import cadence_by_phase

    rec = record_of([([(1, 10.0 if k < 4 else 350.0, 0.8)], []) for k in range(8)])
    gt = [{"frame": k, "box": [0, 0, 1, 1], "deg": 0.0, "phase": "a" if k < 4 else "b"} for k in range(8)]
    (tmp_path / "gt.json").write_text(json.dumps({"frames": gt}))
    table = cadence_by_phase([("c", tmp_path, rec)], "grid", ("all", "every:2"))
    smoothed = [row[1][2] for row in replay(rec, "grid")]
    want_a = float(np.mean([abs((s + 180.0) % 360.0 - 180.0) for s in smoothed[:4]]))
    assert table["a"]["all"] == pytest.approx(want_a)
    assert table["a"]["raw"] == pytest.approx(10.0) and table["all"]["raw"] == pytest.approx(10.0)
    assert table["all"]["every:2"] is not None and table["a"]["n"] == 4
