"""Tests of the built-in demo motion: it stands on the floor, its stance feet do not slide, it holds
the authored content (walk, turn, squat, reach, touch, wave), and hands/forearms stay out of the torso.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull, cKDTree

from umr_pin.sources import segments
from umr_pin.sources.anny_body import AnnyBody
from umr_pin.sources.demo import FPS, demo_motion, stance_masks

pytest.importorskip("anny")

I = segments.INDEX


@pytest.fixture(scope="module")
def body() -> AnnyBody:
    return AnnyBody.load()


@pytest.fixture(scope="module")
def clip(body):
    motion = demo_motion(body)
    verts = np.concatenate([v for _, v in motion.chunks(chunk_size=64)])
    joints = motion.joints(np.arange(motion.n_frames))
    return motion, verts, joints


def _frames(t0: float, t1: float) -> slice:
    return slice(round(t0 * FPS), round(t1 * FPS) + 1)


def test_metadata(clip, body):
    motion, verts, _ = clip
    assert motion.provenance["format"] == "demo" and motion.provenance["body_model"] == "anny"
    assert motion.fps == FPS and abs(motion.duration - 8.0) < 0.1
    assert verts.shape == (motion.n_frames, len(body.template), 3) and np.isfinite(verts).all()
    np.testing.assert_array_equal(motion.segments, body.segment_labels())


def test_hash_is_the_content_hash(clip, body):
    from umr_pin.sources.anny_body import anny_surface_motion
    from umr_pin.sources.demo import demo_arrays

    motion = clip[0]
    h = motion.provenance["hash"]
    assert len(h) == 16 and int(h, 16) >= 0
    L, p = demo_arrays(body)
    assert anny_surface_motion(body, L, p, FPS).provenance["hash"] == h      # same content, same hash
    p[5, 0] += 1e-6
    assert anny_surface_motion(body, L, p, FPS).provenance["hash"] != h      # an edited clip differs
    assert anny_surface_motion(body, L, p, FPS, {"hash": "given"}).provenance["hash"] == "given"


def test_lowest_point_on_floor(clip):
    _, verts, _ = clip
    lowest = verts[..., 2].min(axis=1)
    assert np.abs(lowest).max() < 1e-6


def test_stance_feet_on_floor_and_not_sliding(clip):
    motion, verts, _ = clip
    masks = stance_masks(motion.n_frames)
    for side in ("Left", "Right"):
        foot = np.flatnonzero(motion.segments == I[side.lower() + "Foot"])
        idx = np.flatnonzero(masks[side])
        assert len(idx) > 30
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1):
            first = verts[run[0], foot]
            lowest = foot[np.argsort(first[:, 2])[:30]]          # the sole at touch-down
            sole = verts[run][:, lowest]
            assert sole[..., 2].max() < 0.01, (side, run[0])
            slide = np.linalg.norm(sole[..., :2] - sole[:1, :, :2], axis=-1).max()
            assert slide < 0.01, (side, run[0], slide)
    # at every frame at least one foot is in stance
    assert (masks["Left"] | masks["Right"]).all()


def test_motion_is_smooth(clip):
    _, verts, _ = clip
    step = np.linalg.norm(np.diff(verts, axis=0), axis=-1).max()
    assert step < 3.0 / FPS  # no vertex faster than 3 m/s between frames


def test_authored_content(clip, body):
    motion, verts, joints = clip
    hips = joints[:, body.bone_index("Hips")]
    left = joints[:, body.bone_index("LeftUpLeg")] - joints[:, body.bone_index("RightUpLeg")]
    left /= np.linalg.norm(left, axis=-1, keepdims=True)
    # walking: about four steps along +x, facing +x (left = +y)
    walk = hips[_frames(0.0, 3.2)]
    assert walk[-1, 0] - walk[0, 0] > 1.2 and np.abs(walk[:, 1]).max() < 0.1
    assert left[0] @ [0, 1, 0] > 0.95
    # the turn: facing +y afterwards (left = -x)
    assert (left[_frames(4.5, 8.0)] @ np.array([-1.0, 0, 0]) > 0.95).all()
    # the squat lowers the hips by more than 30 cm
    standing = hips[0, 2]
    assert standing - hips[_frames(4.5, 5.4), 2].min() > 0.3
    # the reach brings the hands within 10 cm of the floor
    hands = np.isin(motion.segments, [I["leftHand"], I["rightHand"]])
    assert verts[_frames(5.4, 6.45)][:, hands, 2].min() < 0.1
    # hands touch (within 1 cm) in front of the chest
    f = _frames(6.8, 7.0).start
    lh, rh = verts[f, motion.segments == I["leftHand"]], verts[f, motion.segments == I["rightHand"]]
    assert cKDTree(rh).query(lh)[0].min() < 0.01
    chest = verts[f, motion.segments == I["torso"]]
    front = np.array([0.0, 1.0, 0.0])  # facing +y after the turn
    assert (lh.mean(axis=0) - chest.mean(axis=0)) @ front > 0.1
    assert chest[:, 2].min() - 0.1 < lh[:, 2].mean() < chest[:, 2].max() + 0.05
    # the wave: the right hand above the head, swinging sideways
    wave = _frames(7.2, 8.0)
    rhand = verts[wave][:, motion.segments == I["rightHand"]].mean(axis=1)
    head_top = verts[wave][:, motion.segments == I["head"], 2].max(axis=1)
    assert (rhand[:, 2] > head_top - 0.15).all()
    assert np.ptp(rhand[:, 0]) > 0.1  # sideways (x) after the turn


def test_hands_and_forearms_stay_out_of_the_torso(clip):
    """Penetration depth of hand/forearm vertices into the torso's convex hull (a closed proxy that
    covers more than the torso, so this is stricter than the true mesh) stays under 1 cm."""
    motion, verts, _ = clip
    arms = np.isin(motion.segments, [I[n] for n in ("leftHand", "rightHand", "leftForeArm", "rightForeArm")])
    torso = motion.segments == I["torso"]
    worst = 0.0
    for v in verts[::3]:
        eq = ConvexHull(v[torso]).equations
        depth = -(v[arms] @ eq[:, :3].T + eq[:, 3]).max(axis=1)  # > 0 inside the hull
        worst = max(worst, float(depth.max()))
    assert worst < 0.01
