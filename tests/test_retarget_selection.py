"""Stage II selected set I: per-segment uniform draws and the uniform (FPS) mode."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from umr_pin.retarget.selection import (
    farthest_point_sampling_nd,
    mean_costs,
    segment_costs,
    select_points,
)
from umr_pin.sources.segments import DEFAULT_COSTS, INDEX, SEGMENTS


def _corr(seg, rng):
    n = len(seg)
    return SimpleNamespace(segments=seg, human_points=rng.normal(size=(n, 3)), robot_points=rng.normal(size=(n, 3)),
                           human_height=1.7, robot_height=1.3)


def test_segment_counts_costs_and_seed(rng):
    seg = rng.integers(0, len(SEGMENTS), 4096)
    seg[seg == INDEX["leftForeArm"]] = INDEX["torso"]
    seg[:5] = INDEX["leftForeArm"]  # fewer than its 8 samples: all taken
    corr = _corr(seg, rng)
    s = select_points(corr)
    for name, c in DEFAULT_COSTS.items():
        mine = s.index[s.segments == INDEX[name]]
        assert len(mine) == min(c.sample_points, int((seg == INDEX[name]).sum()))
        assert (seg[mine] == INDEX[name]).all() and len(np.unique(mine)) == len(mine)
        assert np.all(s.point_cost[s.segments == INDEX[name]] == c.point_cost)
        assert np.all(s.normal_cost[s.segments == INDEX[name]] == c.normal_cost)
    assert len(s) == 456 - 8 + 5 and s.segmented
    again = select_points(corr)
    assert np.array_equal(s.index, again.index)
    assert not np.array_equal(s.index, select_points(corr, seed=1).index)


def test_leg_normal_scale_scales_only_thigh_and_shin_normals_and_keeps_the_draws(rng):
    seg = rng.integers(0, len(SEGMENTS), 4096)
    corr = _corr(seg, rng)
    base, scaled = select_points(corr), select_points(corr, segment_costs(0.25))
    assert np.array_equal(base.index, scaled.index)
    assert np.array_equal(base.point_cost, scaled.point_cost)
    legs = np.isin(base.segments, [INDEX[n] for n in ("leftUpLeg", "rightUpLeg", "leftLeg", "rightLeg")])
    assert legs.any() and (~legs).any()
    assert np.allclose(scaled.normal_cost[legs], 0.25 * base.normal_cost[legs])
    assert np.array_equal(scaled.normal_cost[~legs], base.normal_cost[~legs])
    assert segment_costs(1.0) == dict(DEFAULT_COSTS)


def test_uniform_mode_is_a_joint_fps_with_mean_costs(rng):
    corr = _corr(np.full(1000, -1), rng)
    s = select_points(corr, uniform_points=100)
    assert len(s) == 100 and not s.segmented and (s.segments == -1).all()
    p, n = mean_costs()
    counts = np.array([c.sample_points for c in DEFAULT_COSTS.values()])
    assert np.isclose(p, counts @ [c.point_cost for c in DEFAULT_COSTS.values()] / counts.sum())
    assert np.allclose(s.point_cost, p) and np.allclose(s.normal_cost, n)
    # FPS property: every new point is the farthest from those chosen before it
    x = np.concatenate([corr.human_points / 1.7, corr.robot_points / 1.3], axis=1)
    order = farthest_point_sampling_nd(x, 30, start=7)
    for k in range(1, 30):
        d = np.min(np.linalg.norm(x[:, None] - x[order[:k]][None], axis=2), axis=1)
        assert np.isclose(d[order[k]], d.max())
