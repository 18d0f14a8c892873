"""Built-in interaction demos (source side): the body touches the box where authored and never goes into it."""

from __future__ import annotations

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.sources.demo import _sole_vertices
from umr_pin.sources.segments import INDEX


@pytest.fixture(scope="module")
def body():
    from umr_pin.sources.anny_body import AnnyBody

    try:
        return AnnyBody.load()
    except InputError as exc:
        pytest.skip(str(exc))


def _box_local(demo, t, V):
    o = demo.scene.objects[0]
    R, p = o.pose(t)
    return (V - p) @ R, np.ptp(o.vertices, axis=0) / 2


def _depth_and_gap(demo, V, ids):
    """Per frame: deepest penetration of vertices ``ids`` into the box and their distance to it (m)."""
    depth, gap = np.zeros(len(V)), np.zeros(len(V))
    for t in range(len(V)):
        loc, h = _box_local(demo, t, V[t, ids])
        inside = np.all(np.abs(loc) < h, axis=1)
        depth[t] = np.min(h - np.abs(loc[inside]), axis=1).max() if inside.any() else 0.0
        gap[t] = np.linalg.norm(loc - np.clip(loc, -h, h), axis=1).min()
    return depth, gap


@pytest.mark.parametrize("name", ["step_box", "sit_box", "carry_box"])
def test_body_never_enters_the_box(body, name):
    from umr_pin.sources.interaction_demo import interaction_demo

    d = interaction_demo(name, body)
    V = d.motion.vertices(np.arange(d.motion.n_frames))
    depth, gap = _depth_and_gap(d, V, np.arange(V.shape[1]))
    assert depth.max() < 2e-3
    assert V[:, :, 2].min() > -1e-6  # nothing below the floor (float32 skinning)
    assert gap[d.contact].max() < 2e-3 and d.contact.any()  # touching it while in contact
    if name != "carry_box":
        assert gap[~d.contact].min() > 0.0  # a free frame exists


def test_step_box_soles_on_their_support(body):
    from umr_pin.sources.interaction_demo import STEP_HEIGHT, step_box

    d = step_box(body)
    V = d.motion.vertices(np.arange(d.motion.n_frames))
    for side, (mask, height) in d.stance.items():
        low = V[:, _sole_vertices(body, side), 2].min(axis=1)
        np.testing.assert_allclose(low[mask], height[mask], atol=1e-3)
        assert (height[mask] == STEP_HEIGHT).sum() >= 20  # both feet stand on the box for a while
    top = d.scene.objects[0].world_vertices(0)[:, 2].max()
    assert top == pytest.approx(STEP_HEIGHT)


def test_carry_box_follows_the_hands(body):
    from umr_pin.sources.interaction_demo import carry_box

    d = carry_box(body)
    V = d.motion.vertices(np.arange(d.motion.n_frames))
    seg = body.segment_labels()
    for s in ("leftHand", "rightHand"):
        _, gap = _depth_and_gap(d, V, np.flatnonzero(seg == INDEX[s]))
        assert gap.max() < 2e-3
    P = d.scene.objects[0].poses
    assert np.ptp(P[:, 0]) > 0.8  # it is carried forward with the walk


def test_unknown_demo_name(body):
    from umr_pin.sources.interaction_demo import interaction_demo

    with pytest.raises(InputError, match="unknown interaction demo 'dance'"):
        interaction_demo("dance", body)
