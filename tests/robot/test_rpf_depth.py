"""bench.rpf_sim with depth positions: the measurement model by hand, no noise = exact positions, the exact
rows unchanged by adding the depth ones, and noise only costing ATE for the true heading."""
from __future__ import annotations

import numpy as np
import pytest

from bench import rpf_sim
from bench.rpf_sim import MODES, SOURCES, SimConfig, run_study, simulate
from bench.worlds.following import SCENARIOS, DepthPosition, HoeNoise, hoe_stream, person_path


def test_depth_position_moves_along_the_ray_by_k_rho_squared():
    # person at (3, 4) from a camera at the origin: rho = 5, 1-sigma 0.01 * 25 = 0.25 along (0.6, 0.8)
    assert DepthPosition(0.01).measure((3.0, 4.0), (0.0, 0.0), 1.0) == pytest.approx((3.15, 4.2))
    assert DepthPosition(0.01).measure((1.0, 2.0), (1.0, 0.0), -2.0) == pytest.approx((1.0, 2.0 - 0.08))
    assert DepthPosition(0.0).measure((3.0, 4.0), (0.0, 0.0), 5.0) == (3.0, 4.0)
    normals = np.random.default_rng(0).standard_normal(20_000)
    errs = [DepthPosition(0.02).measure((2.0, 0.0), (0.0, 0.0), z)[0] - 2.0 for z in normals]
    assert np.std(errs) == pytest.approx(0.02 * 4, rel=0.02)


def test_noise_free_depth_is_the_exact_position():
    person = person_path(SCENARIOS["walk_turn"], 25, 150)
    stream = hoe_stream(len(person), 25, HoeNoise(), np.random.default_rng(0))
    for source in ("perfect", "velocity", "hoe_gate_kalman"):
        a = simulate(person, stream, source, "behind", 25)
        b = simulate(person, stream, source, "behind", 25, depth=DepthPosition(0.0))
        assert np.array_equal(a.robot, b.robot)


def test_depth_rows_beside_unchanged_exact_rows_and_noise_costs_ate():
    base = SimConfig(seed=1, repeats=2, max_steps=200)
    exact, _ = run_study(base)
    both, _ = run_study(SimConfig(seed=1, repeats=2, max_steps=200, positions=("exact", "depth")))
    assert len(both) == 2 * len(exact) == 2 * len(SCENARIOS) * len(MODES) * len(SOURCES)
    got = {(r.scenario, r.mode, r.source, r.position): r.ate_m for r in both}
    assert all(got[(r.scenario, r.mode, r.source, "exact")] == r.ate_m for r in exact)
    for name in SCENARIOS:  # the true heading: what is left is the controller and the position noise
        for mode in MODES:
            assert got[(name, mode, "perfect", "depth")] > got[(name, mode, "perfect", "exact")]
    table = rpf_sim.format_table(both, SimConfig(positions=("exact", "depth"), max_steps=200, repeats=2, seed=1))
    assert "position" in table.splitlines()[1] and table.count(" depth ") == len(SCENARIOS) * len(MODES)


def test_cli_positions_and_bad_noise(capsys):
    assert rpf_sim.main(["--max-steps", "40", "--repeats", "1", "--positions", "exact", "depth",
                         "--scenarios", "stop_spin"]) == 0
    out = capsys.readouterr().out
    assert "position" in out and "depth" in out
    assert rpf_sim.main(["--positions", "depth", "--depth-noise", "-1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --depth-noise") and len(err.strip().splitlines()) == 1
