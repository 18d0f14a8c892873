"""The selected set I of Stage II and its per-point costs (reference section 2.4).

Segmented source (correspondence ``segments`` >= 0): for every segment s of
:data:`~umr_pin.sources.segments.SEGMENTS`, in that order, draw ``sample_points(s)`` of its points
uniformly without replacement (all of them when fewer) from ONE ``np.random.default_rng(seed)``
(seed 0); every chosen point takes the segment's point_cost / normal_cost.  With the default table
|I| <= 456.

Unsegmented source (all labels -1, the reference's "uniform" mode): I is a joint farthest-point
sample over the 6-D pairs x_i = [h_i / H_h, r_i / H_r] (human template point over the human height,
robot T-pose point over the robot height), ``uniform_points`` (456) of them; every point gets the
count-weighted mean costs sum_s n_s c_s / sum_s n_s; self-contact is disabled.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from umr_pin.errors import InputError
from umr_pin.sources.segments import DEFAULT_COSTS, INDEX, SEGMENTS, SegmentCost


@dataclass(frozen=True)
class Selection:
    """The selected correspondence points.

    Attributes:
        index: (K,) int64 indices into the correspondence points, sorted by segment then index.
        segments: (K,) int64 segment labels (-1 in uniform mode).
        point_cost: (K,) quadratic weight of the position rows.
        normal_cost: (K,) quadratic weight of the normal rows.
        segmented: whether the source is segmented (self-contact allowed).
    """

    index: np.ndarray
    segments: np.ndarray
    point_cost: np.ndarray
    normal_cost: np.ndarray
    segmented: bool

    def __len__(self) -> int:
        return len(self.index)


def farthest_point_sampling_nd(x: np.ndarray, count: int, start: int = 0) -> np.ndarray:
    """Greedy farthest-point sample of ``count`` rows of ``x`` (M, D), starting at row ``start``.

    d_i = min over chosen s of ||x_i - x_s||^2; each step takes argmax d.  O(M count).
    """
    # Hand-written: umr_pin.sampling.farthest_point_sampling is 3-D only and no
    # installed library offers CPU FPS; this is the same greedy rule in D dimensions.
    x = np.asarray(x, dtype=float)
    m = len(x)
    if not 0 < count <= m:
        raise InputError(f"farthest-point sampling needs 0 < count <= {m}, got {count}")
    out = np.empty(count, dtype=np.int64)
    out[0] = start
    d = np.sum((x - x[start]) ** 2, axis=1)
    for i in range(1, count):
        out[i] = int(np.argmax(d))
        np.minimum(d, np.sum((x - x[out[i]]) ** 2, axis=1), out=d)
    return out


def mean_costs(costs: Mapping[str, SegmentCost] = DEFAULT_COSTS) -> tuple[float, float]:
    """Count-weighted mean (point_cost, normal_cost) of a segment table."""
    n = np.array([c.sample_points for c in costs.values()], dtype=float)
    p = np.array([c.point_cost for c in costs.values()])
    q = np.array([c.normal_cost for c in costs.values()])
    return float(n @ p / n.sum()), float(n @ q / n.sum())


#: Segments (thighs, shins) whose normal cost ``segment_costs(leg_normal_scale)`` multiplies.
LEG_NORMAL_SEGMENTS = ("leftUpLeg", "rightUpLeg", "leftLeg", "rightLeg")


def segment_costs(leg_normal_scale: float = 1.0,
                  costs: Mapping[str, SegmentCost] = DEFAULT_COSTS) -> dict[str, SegmentCost]:
    """``costs`` with the normal cost of :data:`LEG_NORMAL_SEGMENTS` times ``leg_normal_scale``.

    Counts and point costs are unchanged, so the selected set I (the seeded draws) stays the same;
    unsegmented sources take the count-weighted mean of the scaled table.
    """
    return {name: dataclasses.replace(c, normal_cost=c.normal_cost * float(leg_normal_scale))
            if name in LEG_NORMAL_SEGMENTS else c for name, c in costs.items()}


def select_points(corr, costs: Mapping[str, SegmentCost] = DEFAULT_COSTS, seed: int = 0,
                  uniform_points: int = 456) -> Selection:
    """The selected set I of ``corr`` (a Correspondence; reads segments, human/robot points and heights)."""
    seg = np.asarray(corr.segments, dtype=np.int64)
    unknown = sorted(set(costs) - set(SEGMENTS))
    if unknown:
        raise InputError(f"segment costs name unknown segments {unknown}; expected names of SEGMENTS")
    if (seg >= 0).any():
        rng = np.random.default_rng(seed)
        idx, lab, pc, nc = [], [], [], []
        for name in SEGMENTS:
            if name not in costs:
                continue
            c = costs[name]
            members = np.flatnonzero(seg == INDEX[name])
            if c.sample_points <= 0 or len(members) == 0:
                continue
            take = members if len(members) <= c.sample_points else np.sort(
                rng.choice(members, size=c.sample_points, replace=False))
            idx.append(take)
            lab.append(np.full(len(take), INDEX[name]))
            pc.append(np.full(len(take), c.point_cost))
            nc.append(np.full(len(take), c.normal_cost))
        if not idx:
            raise InputError("select_points: no correspondence point lies on a segment with sample_points > 0")
        return Selection(np.concatenate(idx), np.concatenate(lab), np.concatenate(pc), np.concatenate(nc), True)
    x = np.concatenate([np.asarray(corr.human_points, dtype=float) / float(corr.human_height),
                        np.asarray(corr.robot_points, dtype=float) / float(corr.robot_height)], axis=1)
    k = min(int(uniform_points), len(x))
    start = int(np.random.default_rng(seed).integers(len(x)))
    index = np.sort(farthest_point_sampling_nd(x, k, start))
    p, n = mean_costs(costs)
    return Selection(index, np.full(k, -1, dtype=np.int64), np.full(k, p), np.full(k, n), False)
