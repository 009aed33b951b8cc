"""bench.rpf_sim: the scripted walks, the controller-only error floor, and the properties the study must show."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

import runtime.heading.temporal
import runtime.robot.follow
from bench import rpf_sim
from bench.rpf_sim import MODES, SOURCES, SimConfig, run_study, simulate
from bench.worlds import following
from bench.worlds.following import SCENARIOS, Controller, HoeNoise, Segment, hoe_stream, person_path


def _paper_pose(x, y, th, mode):
    """The paper's eq. 7 (behind) and eq. 8 (front) at 1 m, written out."""
    if mode == "behind":
        return x - math.cos(th), y - math.sin(th)
    return x + math.cos(th), y + math.sin(th)


@pytest.fixture(scope="module")
def study():
    """The default study (25 Hz, 3 repeats, seed 0), run once for the property tests."""
    cfg = SimConfig(seed=0)
    rows, first = run_study(cfg)
    return cfg, {(r.scenario, r.mode, r.source): r for r in rows}, first


def test_reuses_the_runtime_modules_not_copies():
    assert rpf_sim.follow_pose is runtime.robot.follow.follow_pose
    assert rpf_sim.hoe_to_robot_yaw is runtime.robot.follow.hoe_to_robot_yaw
    assert following.ConfidenceGate is runtime.heading.temporal.ConfidenceGate  # the sources of the simulated world
    assert following.TrackSmoother is runtime.heading.temporal.TrackSmoother


def test_person_paths_follow_the_script():
    # constant speed straight: x = v t exactly
    p = person_path((Segment(2.0, 1.0, 1.0),), rate_hz=10)
    assert len(p) == 21
    np.testing.assert_allclose(p.x, 0.1 * np.arange(21), atol=1e-12)
    np.testing.assert_allclose(p.y, 0.0, atol=1e-12)
    # a spin in place: the heading turns a full 360 degrees, the position does not move
    spin = person_path((Segment(6.0, 0.0, 0.0, 60.0),), rate_hz=25)
    assert spin.heading[-1] == pytest.approx(2 * math.pi)
    np.testing.assert_allclose([spin.x.max(), spin.y.max()], 0.0, atol=1e-12)
    # the scenarios: turns left then right end facing +x; walking backward never changes the heading
    turn = person_path(SCENARIOS["walk_turn"], 25)
    assert turn.heading.max() == pytest.approx(math.pi / 2, abs=1e-9) and turn.heading[-1] == pytest.approx(0, abs=1e-9)
    back = person_path(SCENARIOS["walk_backward"], 25)
    np.testing.assert_allclose(back.heading, 0.0)
    dx = np.diff(back.x)
    assert (dx < -0.02).sum() >= 4 * 25  # 4 s at -0.6 m/s (0.024 m per frame)
    spin = person_path(SCENARIOS["stop_spin"], 25)
    moving = np.hypot(np.diff(spin.x), np.diff(spin.y)) > 1e-9
    turning = np.abs(np.diff(spin.heading)) > 1e-9
    assert turning.sum() == 6 * 25 and not (moving & turning).any()  # the spin is in place


def test_ideal_pose_is_the_papers_equation():
    person = person_path(SCENARIOS["stop_spin"], 25)
    stream = hoe_stream(len(person), 25, HoeNoise(), np.random.default_rng(0))
    for mode in MODES:
        tr = simulate(person, stream, "perfect", mode, 25)
        want = np.array([_paper_pose(x, y, h, mode) for x, y, h in zip(person.x, person.y, person.heading)])
        np.testing.assert_allclose(tr.ideal[:, :2], want, atol=1e-9)
        np.testing.assert_allclose(tr.person_dist_m[0], 1.0)  # the robot starts at the ideal pose


def test_perfect_orientation_leaves_only_the_controller_error():
    """A dead-beat controller (gain * dt = 1, no speed limit, no feedforward) reaches each target in one
    frame, so with the true heading the error at frame k+1 is exactly how far the ideal pose moved."""
    rate = 25.0
    person = person_path(SCENARIOS["walk_turn"], rate)
    stream = hoe_stream(len(person), rate, HoeNoise(), np.random.default_rng(1))
    deadbeat = Controller(gain=rate, max_speed=math.inf, yaw_gain=rate, max_yaw_rate=math.inf, feedforward=False)
    for mode in MODES:
        ideal = np.array([_paper_pose(x, y, h, mode) for x, y, h in zip(person.x, person.y, person.heading)])
        step = np.r_[0.0, np.hypot(*np.diff(ideal, axis=0).T)]
        tr = simulate(person, stream, "perfect", mode, rate, controller=deadbeat)
        np.testing.assert_allclose(tr.error_m, step, atol=1e-9)
        assert tr.ate_m == pytest.approx(math.sqrt(np.mean(step ** 2)))
        # any other source is only worse than that floor
        for source in SOURCES[1:]:
            assert simulate(person, stream, source, mode, rate, controller=deadbeat).ate_m > tr.ate_m


def test_noise_free_hoe_is_perfect_through_the_camera_frame():
    """With no noise, outliers or occlusions the HOE angle that goes camera -> rpf.hoe_to_robot_yaw -> world
    is the true heading, so the raw HOE robot drives exactly the perfect one's path."""
    clean = HoeNoise(sigma_deg=0.0, outlier_rate_hz=0.0, occlusion_rate_hz=0.0)
    person = person_path(SCENARIOS["stop_spin"], 25)
    stream = hoe_stream(len(person), 25, clean, np.random.default_rng(0))
    assert not stream.outlier.any() and not stream.occluded.any()
    for mode in MODES:
        a = simulate(person, stream, "perfect", mode, 25)
        b = simulate(person, stream, "hoe_raw", mode, 25)
        np.testing.assert_allclose(b.robot, a.robot, atol=1e-9)


def test_noise_model_rates():
    st = hoe_stream(50_000, 25, HoeNoise(), np.random.default_rng(0))
    # outliers about 14 % of frames, always under the gate's 0.5; good frames 0.45..0.95
    assert 0.10 < st.outlier.mean() < 0.18
    assert st.confidence[st.outlier].max() <= 0.5 and st.confidence[~st.outlier].min() >= 0.45
    assert 0.10 < st.occluded.mean() < 0.20
    # a run of outliers keeps its offset: a front/back flip stays near 180 for the whole episode
    err = (st.error_deg[st.outlier] + 180) % 360 - 180
    assert (np.abs(np.abs(err) - 180) < 30).mean() > 0.5


def test_controller_output_obeys_its_limits(study):
    cfg, rows, first = study
    c = cfg.controller
    dt = 1 / cfg.rate_hz
    for tr in first["runs"].values():
        speed = np.hypot(*np.diff(tr.robot[:, :2], axis=0).T) / dt
        yaw_rate = np.abs((np.diff(tr.robot[:, 2]) + math.pi) % (2 * math.pi) - math.pi) / dt
        assert speed.max() <= c.max_speed + 1e-9 and yaw_rate.max() <= c.max_yaw_rate + 1e-9


def test_perfect_orientation_is_best_everywhere(study):
    cfg, rows, _ = study
    for name in SCENARIOS:
        for mode in MODES:
            perfect = rows[(name, mode, "perfect")].ate_m
            assert all(perfect <= rows[(name, mode, s)].ate_m for s in SOURCES[1:]), (name, mode)
            assert rows[(name, mode, "perfect")].heading_mae_deg == 0.0


def test_velocity_heading_fails_when_walking_backward_and_spinning(study):
    _, rows, _ = study
    for mode in MODES:
        v = rows[("walk_backward", mode, "velocity")]
        assert v.ate_m > 1.0  # on the wrong side of the person for seconds
        assert all(v.ate_m > rows[("walk_backward", mode, s)].ate_m for s in SOURCES if s != "velocity")
        # spinning in place: the walking direction says nothing, every HOE source does better
        v = rows[("stop_spin", mode, "velocity")]
        assert all(v.ate_m > rows[("stop_spin", mode, s)].ate_m for s in ("hoe_raw", "hoe_gate", "hoe_gate_kalman"))
        # walking forward and turning is where the traditional system works
        assert rows[("walk_turn", mode, "velocity")].ate_m < rows[("walk_turn", mode, "hoe_raw")].ate_m


def test_confidence_gating_beats_raw_hoe(study):
    """The paper's point: filtering by confidence removes the outliers' cost. Seed 0 shown; over seeds 0-19
    the Kalman row beats raw HOE in every cell in 18 of 20 seeds (the exceptions: walk_turn, behind, where
    a flip pushes the target along the walking direction and costs little)."""
    _, rows, _ = study
    for name in SCENARIOS:
        for mode in MODES:
            raw = rows[(name, mode, "hoe_raw")]
            for gated in ("hoe_gate", "hoe_gate_kalman"):
                g = rows[(name, mode, gated)]
                assert g.ate_m < raw.ate_m, (name, mode, gated)
                assert g.heading_mae_deg < raw.heading_mae_deg / 2, (name, mode, gated)
                assert g.min_person_dist_m > 0.5, (name, mode, gated)  # never drives into the person
    # front mode: a flip puts the target behind the person, 2 m away from where the robot is
    for name in SCENARIOS:
        assert rows[(name, "front", "hoe_raw")].ate_m > 2 * rows[(name, "front", "hoe_gate_kalman")].ate_m


def test_deterministic_for_a_seed():
    cfg = SimConfig(seed=3, repeats=1, max_steps=120)
    a, _ = run_study(cfg)
    b, _ = run_study(cfg)
    assert [r.ate_runs_m for r in a] == [r.ate_runs_m for r in b]
    c, _ = run_study(SimConfig(seed=4, repeats=1, max_steps=120))
    hoe = [i for i, r in enumerate(a) if r.source.startswith("hoe")]
    assert any(a[i].ate_m != c[i].ate_m for i in hoe)
    # perfect and velocity draw nothing at random: the same for every seed
    fixed = [i for i, r in enumerate(a) if r.source in ("perfect", "velocity")]
    assert all(a[i].ate_m == c[i].ate_m for i in fixed)


def test_cli_quick_run_writes_table_json_and_plot(tmp_path, capsys):
    out, png = tmp_path / "sim.json", tmp_path / "sim.png"
    assert rpf_sim.main(["--max-steps", "80", "--repeats", "1", "--rate", "10", "--seed", "7",
                         "--json", str(out), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "ATE (m)" in text and all(s in text for s in SOURCES)
    report = json.loads(out.read_text())
    assert len(report["results"]) == len(SCENARIOS) * len(MODES) * len(SOURCES)
    assert report["config"]["seed"] == 7 and report["config"]["max_steps"] == 80
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # the printed ATE cells are the JSON's
    row = next(r for r in report["results"] if r["scenario"] == "walk_backward" and r["mode"] == "front"
               and r["source"] == "velocity")
    assert f"{row['ate_m']:.3f}" in text


def test_cli_rejects_bad_settings(capsys):
    assert rpf_sim.main(["--repeats", "0"]) == 1  # a user error (runtime/errors.py)
    err = capsys.readouterr().err
    assert err.startswith("error:") and len(err.strip().splitlines()) == 1


# ---------------------------------------------------------------- recorded mode (real model outputs)

def test_shifted_probs_by_hand():
    p = np.zeros(72)
    p[10] = 1.0
    np.testing.assert_allclose(following.shifted_probs(p, 5.0), np.roll(p, 1), atol=1e-12)  # one bin
    np.testing.assert_allclose(following.shifted_probs(p, -360.0 + 5.0), np.roll(p, 1), atol=1e-12)
    half = following.shifted_probs(p, 2.5)  # half a bin: half the mass on each of bins 10 and 11
    assert half[10] == pytest.approx(0.5) and half[11] == pytest.approx(0.5) and half.sum() == pytest.approx(1.0)


def test_recorded_stream_errors_wrap_cycle_and_occlude():
    st = following.recorded_stream(5, gt_deg=[350.0, 10.0, 0.0], est_deg=[10.0, 350.0, np.nan],
                                   confidence=[0.9, 0.2, np.nan], probs=np.ones((3, 72)) / 72)
    np.testing.assert_allclose(st.error_deg, [20.0, -20.0, 0.0, 20.0, -20.0])  # 350 -> 10 is +20, not -340
    assert st.occluded.tolist() == [False, False, True, False, False]
    np.testing.assert_allclose(st.confidence, [0.9, 0.2, 0.0, 0.9, 0.2])
    assert st.probs.shape == (5, 72)


def write_record(tmp_path, n=60, fps=10.0):
    """A clip folder with gt.json and a bench.temporal record of an exact model (its angle is the truth, its
    distribution one bin at the truth), the person visible on every frame."""
    gt = [(7.0 * k) % 360.0 for k in range(n)]
    frames, gts = [], []
    for k, g in enumerate(gt):
        probs = np.zeros(72)
        probs[int(round(g / 5.0)) % 72] = 1.0
        frames.append({"frame": k, "removed": [], "persons": [{"id": 1, "cont": g, "conf": 0.9,
                                                                "probs": probs.tolist()}]})
        gts.append({"frame": k, "box": [0, 0, 1, 1], "deg": g, "phase": "turn"})
    (tmp_path / "gt.json").write_text(json.dumps({"fps": fps, "frames": gts}))
    path = tmp_path / "record-x-grid.json"
    path.write_text(json.dumps({"fps": fps, "bins": 72, "bin_offset_deg": 0.0, "frames": frames}))
    return path


def test_recorded_exact_model_drives_the_perfect_path(tmp_path):
    rec = rpf_sim.load_record(write_record(tmp_path))
    assert rec["rate_hz"] == 10.0 and len(rec["gt_deg"]) == 60
    person = person_path(SCENARIOS["stop_spin"], 10)
    stream = following.recorded_stream(len(person), **{k: v for k, v in rec.items() if k != "rate_hz"})
    assert not stream.occluded.any() and np.abs(stream.error_deg).max() < 1e-9
    for mode in MODES:
        a = simulate(person, stream, "perfect", mode, 10)
        np.testing.assert_allclose(simulate(person, stream, "hoe_raw", mode, 10).robot, a.robot, atol=1e-9)


def test_cli_recorded_mode(tmp_path, capsys):
    path = write_record(tmp_path)
    assert rpf_sim.main(["--recorded", str(path), "--max-steps", "60", "--scenarios", "stop_spin"]) == 0
    text = capsys.readouterr().out
    assert "10 Hz" in text and "hoe_filter" in text
