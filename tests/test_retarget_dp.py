"""Bidirectional DP: known answers against brute force and hand-made cases."""

from __future__ import annotations

import itertools

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.retarget.dp import (
    DPSettings,
    merge_bidirectional,
    transition_costs,
    viterbi,
)


@pytest.fixture(scope="module")
def g1(g1_urdf):
    return pin.buildModelFromUrdf(g1_urdf[0], pin.JointModelFreeFlyer())


def test_viterbi_matches_brute_force(rng):
    T, S = 7, 3
    costs = rng.uniform(0, 1, (T, S))
    trans = rng.uniform(0, 2, (T - 1, S, S))
    path, total = viterbi(costs, trans, 0.3, 0.2)
    best, best_path = np.inf, None
    for p in itertools.product(range(S), repeat=T):
        v = costs[np.arange(T), p].sum()
        v += sum(0.3 * trans[t, p[t], p[t + 1]] + 0.2 * (p[t] != p[t + 1]) for t in range(T - 1))
        if v < best:
            best, best_path = v, p
    assert tuple(path) == best_path
    assert total == pytest.approx(best)


def test_switch_happens_once_where_costs_cross(g1):
    T = 10
    q = np.tile(pin.neutral(g1), (T, 1))
    cf = np.r_[np.zeros(5), np.ones(5)]
    cb = np.r_[np.ones(5), np.zeros(5)]
    res = merge_bidirectional(g1, q, q.copy(), cf, cb)
    np.testing.assert_array_equal(res.choice, np.r_[np.zeros(5), np.ones(5)])
    assert res.switches == 1 and res.cost == pytest.approx(0.01)
    # a switch cost larger than the gain keeps one pass
    res = merge_bidirectional(g1, q, q.copy(), cf, cb, DPSettings(switch_cost=10.0))
    assert res.switches == 0 and res.cost == pytest.approx(5.0)


def test_root_counts_in_the_continuity(g1):
    # identical joints; the backward pass's root is displaced by 1 m on frames 3..5 only
    T = 8
    qf = np.tile(pin.neutral(g1), (T, 1))
    qb = qf.copy()
    qb[3:6, 0] += 1.0
    cf = np.full(T, 0.05)
    cb = np.zeros(T)
    res = merge_bidirectional(g1, qf, qb, cf, cb)
    # switching into the displaced segment costs kappa * 1 m^2 twice: cheaper to stay forward there
    assert list(res.choice[3:6]) == [0, 0, 0]
    np.testing.assert_allclose(res.qpos[3:6, 0], qf[3:6, 0])
    trans = transition_costs(g1, np.stack([qf, qb]))
    assert trans[2, 0, 1] == pytest.approx(1.0) and trans[2, 0, 0] == 0.0


def test_validation(g1):
    q = np.tile(pin.neutral(g1), (4, 1))
    with pytest.raises(InputError, match="costs"):
        merge_bidirectional(g1, q, q, np.zeros(3), np.zeros(4))
