"""bench/worlds/motion_clips.py: the scripts are seeded, keep the held-out family out of tuning, stay on the
stage, and move as each phase kind says (checked from the rows' own positions and yaws)."""
from __future__ import annotations

import math

import numpy as np

from bench.worlds.motion_clips import HELD_OUT, KINDS, X_SLOPE, Z_RANGE, make_rows


def test_seeded_and_held_out_family_only_in_report_clips():
    assert make_rows(3, 15.0) == make_rows(3, 15.0)
    assert make_rows(3, 15.0) != make_rows(4, 15.0)
    with_held_out = 0
    for seed in range(10):
        assert not {r[6] for r in make_rows(seed, 10.0, tuning=True)} & set(HELD_OUT)
        with_held_out += bool({r[6] for r in make_rows(seed, 10.0)} & set(HELD_OUT))
    assert with_held_out >= 6  # drawn in every report clip; kept where it fits the stage


def test_every_kind_appears_over_twenty_clips_and_frames_are_spaced_by_dt():
    seen = set()
    for seed in range(20):
        rows = make_rows(seed, 30.0)
        seen |= {r[6] for r in rows}
        t = np.array([r[0] for r in rows])
        assert np.allclose(np.diff(t), 1 / 30.0)
    assert seen == set(KINDS)


def test_people_stay_on_the_stage():
    for seed in range(20):
        for _t, x, z, _yaw, _g, _w, kind in make_rows(seed, 10.0):
            assert Z_RANGE[0] - 1e-9 <= z <= Z_RANGE[1] + 1e-9
            assert abs(x) <= (0.8 if kind == "partial" else X_SLOPE) * z + 1e-9


def _walk_offsets(kind):
    """|body yaw - walking direction| of every moving frame of ``kind`` (direction from the position step)."""
    out = []
    for seed in range(40):
        rows = make_rows(seed, 30.0)
        for a, b in zip(rows, rows[1:]):
            if b[6] == kind and a[6] == kind and b[5]:
                dx, dz = b[1] - a[1], b[2] - a[2]
                psi = math.degrees(math.atan2(-dx, dz))
                out.append(abs((b[3] - psi + 180.0) % 360.0 - 180.0))
    return np.array(out)


def test_side_steps_backwards_and_drift_do_not_face_the_way_they_walk():
    assert np.median(_walk_offsets("walk")) < 1.0
    assert abs(np.median(_walk_offsets("side_step")) - 90.0) < 1.0
    assert np.median(_walk_offsets("backwards")) > 179.0
    drift = _walk_offsets("drift")
    assert drift.max() > 60.0 and np.median(drift) > 20.0
