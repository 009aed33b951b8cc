"""The priced assignment of stage 2 (issue 35, ``unmatched_cost``): ``cost.assign`` against a brute-force
enumeration of every partial matching, a 2 x 2 case by hand, and the tracker case it changes: a person
hidden behind another no longer hands its id to a neighbour to match one more pair."""
from __future__ import annotations

import itertools

import numpy as np
import pytest

from runtime.errors import HoeError
from runtime.track.cost import INFEASIBLE, assign
from runtime.track.tracker import Tracker
from runtime.types import Detections


def brute_force(cost, unmatched):
    """The least ``sum of pairs + unmatched * (rows + cols left)`` over every partial matching of feasible
    pairs, by enumeration."""
    n_t, n_d = cost.shape
    best = (float("inf"), None)
    for k in range(min(n_t, n_d) + 1):
        for rows in itertools.combinations(range(n_t), k):
            for cols in itertools.permutations(range(n_d), k):
                if any(cost[i, j] >= INFEASIBLE for i, j in zip(rows, cols)):
                    continue
                total = sum(cost[i, j] for i, j in zip(rows, cols)) + unmatched * (n_t + n_d - 2 * k)
                if total < best[0] - 1e-12:
                    best = (total, sorted(zip(rows, cols)))
    return best


def test_assign_with_a_price_is_the_brute_force_optimum():
    rng = np.random.default_rng(0)
    for _ in range(60):
        n_t, n_d = rng.integers(1, 5, size=2)
        cost = rng.uniform(0.0, 1.0, (n_t, n_d))
        cost[rng.random((n_t, n_d)) < 0.3] = INFEASIBLE
        u = float(rng.uniform(0.1, 0.7))
        pairs, rows_left, cols_left = assign(cost, u)
        total = sum(cost[i, j] for i, j in pairs) + u * (len(rows_left) + len(cols_left))
        want, _ = brute_force(cost, u)
        assert total == pytest.approx(want, abs=1e-9)
        assert sorted(rows_left + [i for i, _ in pairs]) == list(range(n_t))
        assert sorted(cols_left + [j for _, j in pairs]) == list(range(n_d))


def test_assign_by_hand():
    # two pairs cost 0.7 + 0.75 = 1.45; one pair (0.1) plus a row and a column left: 0.1 + 2u
    cost = np.array([[0.1, 0.7], [0.75, INFEASIBLE]])
    assert assign(cost)[0] == [(0, 1), (1, 0)]  # no price: as many pairs as possible
    assert assign(cost, 0.6)[0] == [(0, 0)]  # 0.1 + 1.2 = 1.3 < 1.45
    assert assign(cost, 0.4)[0] == [(0, 0)]  # ByteTrack's price: 0.9
    assert assign(cost, 0.8)[0] == [(0, 1), (1, 0)]  # 0.1 + 1.6 = 1.7 > 1.45


def box(x):
    return [x, 0.0, x + 40.0, 100.0]


def run(**kw):
    """A at x 100 and B at x 124 stand still, seen for 6 frames; then B is hidden behind A, and N appears at
    x 80, beside A. Fused costs (score 0.9): A-A's box 1 - 0.9 = 0.1, B-A's box 1 - 0.9 * 1600 / 6400 = 0.775,
    A-N 1 - 0.9 * 2000 / 6000 = 0.7, B-N infeasible. Returns who got which box on the last frame."""
    trk = Tracker(**kw)
    for _ in range(6):
        out = trk.update(Detections(np.array([box(100.0), box(124.0)], np.float32), np.full(2, 0.9, np.float32)))
    ids = {float(t.box[0]): t.id for t in out}
    a, b = ids[100.0], ids[124.0]
    out = trk.update(Detections(np.array([box(100.0), box(80.0)], np.float32), np.full(2, 0.9, np.float32)))
    names = {a: "A", b: "B"}
    return {names.get(t.id, "new"): float(t.box[0]) for t in out}


def test_a_hidden_person_does_not_hand_its_id_to_a_neighbour():
    # priced (0.6): A keeps its own box (0.1 + 2 x 0.6 = 1.3 < 0.7 + 0.775); B goes lost, N starts a track
    assert run() == {"A": 100.0}
    # unpriced (before issue 35): two pairs beat one, A takes N's box and B takes A's
    assert run(unmatched_cost=0.0) == {"A": 80.0, "B": 100.0}


def test_unmatched_cost_must_be_in_range():
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(HoeError, match="unmatched_cost"):
            Tracker(unmatched_cost=bad)
