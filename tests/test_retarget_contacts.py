"""Stage II contact maps: ground contact / anchors and self-contact pairs (known answers, brute force)."""

from __future__ import annotations

import itertools

import numpy as np

from umr_pin.retarget.contacts import SelfContactMapper, ground_map
from umr_pin.retarget.settings import ContactSettings
from umr_pin.sources.segments import ADJACENT, INDEX, SEGMENTS


def test_ground_map_known_answer():
    z = np.array([0.30, 0.004, 0.05, -0.01, 0.09, 0.11, 0.002])
    g = ground_map(z, z_min=-0.01)
    # h_tgt = max(z, 0) snapped below 5 mm; active h_tgt <= 0.1, lowest h_rel first
    assert g.index.tolist() == [3, 6, 1, 2, 4]
    assert np.allclose(g.heights, [0.0, 0.0, 0.0, 0.05, 0.09])
    h_rel = z[g.index] + 0.01
    assert np.allclose(g.strength, np.clip((0.1 - h_rel) / 0.1, 0.05, 1.0))
    assert g.anchor_index.tolist() == [3, 6, 1]
    assert np.allclose(g.anchor_strength, g.strength[:3])
    # the caps keep the lowest points; anchors can be switched off
    few = ground_map(z, -0.01, ContactSettings(max_ground=2, anchors=False))
    assert few.index.tolist() == [3, 6] and len(few.anchor_index) == 0
    # a raised floor shifts everything
    up = ground_map(z + 1.0, 0.99, z_floor=1.0)
    assert up.index.tolist() == g.index.tolist() and np.allclose(up.heights, g.heights + 1.0)


def test_planted_anchors_near_the_frame_ground_and_slow():
    # a body standing 3.6 cm above the floor (as BVH-driven bodies do): nothing snaps to the floor
    z = np.array([0.036, 0.04, 0.07, 0.2])
    assert ground_map(z, 0.036).anchor_index.tolist() == [0, 1, 2]           # within 5 cm of the lowest
    two = ContactSettings(anchor_height=0.02)
    assert ground_map(z, 0.036, two).anchor_index.tolist() == [0, 1]         # within 2 cm
    slow = ground_map(z, 0.036, speed=np.array([0.1, 0.5, 0.0, 0.0]))
    assert slow.anchor_index.tolist() == [0, 2]                               # the 0.5 m/s point slides
    ref = ContactSettings(anchor_height=-1.0, anchor_speed=float("inf"))
    assert ground_map(z, 0.036, ref).anchor_index.tolist() == []             # the reference rule
    # a point skimming the floor fast is not planted, even snapped
    assert ground_map(np.array([0.001, 0.3]), 0.001, speed=np.array([1.4, 0.0])).anchor_index.tolist() == []
    # in flight (every point above tau) nothing is planted
    assert ground_map(np.array([0.15, 0.16]), 0.15).anchor_index.tolist() == []


def _brute(points, seg, st: ContactSettings):
    adj = {tuple(sorted(p)) for p in ADJACENT}
    allowed = lambda a, b: seg[a] != seg[b] and tuple(sorted((seg[a], seg[b]))) not in adj
    pairs = [(a, b) for a, b in itertools.combinations(range(len(points)), 2) if allowed(a, b)]
    d = {p: float(np.linalg.norm(points[p[0]] - points[p[1]])) for p in pairs}
    glob = sorted([p for p in pairs if d[p] <= st.tau], key=lambda p: d[p])[: st.self_topk]
    out = {p: 1.0 for p in glob}
    best = {}
    for p in pairs:
        key = tuple(sorted((seg[p[0]], seg[p[1]])))
        if key not in best or d[p] < d[best[key]]:
            best[key] = p
    closest = sorted(best.values(), key=lambda p: d[p])
    for r, p in enumerate(closest):
        w = 1.0 - (1.0 - st.self_rank_min) * r / max(len(closest) - 1, 1)
        out[p] = max(out.get(p, 0.0), w)
    return out, d


def test_self_contact_map_matches_brute_force(rng):
    n = 120
    seg = rng.integers(0, len(SEGMENTS), n)
    points = rng.uniform(-0.3, 0.3, size=(n, 3))
    st = ContactSettings(self_topk=40)
    m = SelfContactMapper(seg, st)(points)
    expect, d = _brute(points, seg, st)
    got = {tuple(sorted(p)): (w, dd) for p, w, dd in zip(m.pairs.tolist(), m.weights, m.distances)}
    assert set(got) == set(expect)
    for p, w in expect.items():
        assert np.isclose(got[p][0], w) and np.isclose(got[p][1], d[p])
    a, b = m.pairs.T
    assert np.allclose(m.directions, (points[a] - points[b]) / m.distances[:, None])


def test_touching_pair_and_disabled_modes():
    seg = np.array([INDEX["leftHand"]] * 3 + [INDEX["rightHand"]] * 3 + [INDEX["leftForeArm"]] * 2)
    pts = np.array([[0, 0, 1.0], [0, 0.2, 1], [0, 0.4, 1], [0.001, 0, 1], [0.5, 0, 1], [0.6, 0, 1],
                    [0, 0.001, 1.0], [0.9, 0.9, 1]])
    m = SelfContactMapper(seg)(pts)
    pairs = {tuple(sorted(p)) for p in m.pairs.tolist()}
    assert (0, 3) in pairs  # the touching hands
    assert not any({a, b} <= {0, 1, 2, 6, 7} for a, b in pairs)  # hand-forearm is adjacent, same segment never
    k = [tuple(sorted(p)) for p in m.pairs.tolist()].index((0, 3))
    assert np.isclose(m.distances[k], 0.001) and m.weights[k] == 1.0
    assert not SelfContactMapper(np.full(8, -1)).enabled
    assert len(SelfContactMapper(seg, ContactSettings(self_contact=False))(pts)) == 0
