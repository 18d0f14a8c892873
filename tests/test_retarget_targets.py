"""Stage II targets: barycentric transport, scaling about the floor, T-pose-offset normals."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from umr_pin.retarget.targets import TargetMap, triangle_frames
from umr_pin.sources.segments import INDEX


def _body():
    """A lumpy closed mesh standing on z = 0 with hips / left / right labels by position."""
    m = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(m.vertices) * np.array([0.2, 0.35, 0.9])
    v[:, 2] -= v[:, 2].min()
    return v, np.asarray(m.faces)


def _corr(v, f, rng, n=60, segmented=True):
    faces = rng.integers(0, len(f), n)
    bary = rng.dirichlet(np.ones(3), n)
    pts = np.einsum("nk,nkd->nd", bary, v[f[faces]])
    seg = np.full(n, -1)
    if segmented:
        seg[:] = INDEX["torso"]
        seg[pts[:, 2] < 0.6] = INDEX["hips"]
        seg[(pts[:, 2] < 0.4) & (pts[:, 1] > 0)] = INDEX["leftUpLeg"]
        seg[(pts[:, 2] < 0.4) & (pts[:, 1] <= 0)] = INDEX["rightUpLeg"]
    nr = rng.normal(size=(n, 3))
    nr /= np.linalg.norm(nr, axis=1, keepdims=True)
    return SimpleNamespace(key="k", human_faces=faces, human_bary=bary, human_points=pts, segments=seg,
                           robot_normals=nr, scale=1.0)


def _rot(yaw, pitch=0.0, roll=0.0):
    return pin.utils.rpyToMatrix(roll, pitch, yaw)


def test_triangle_frames_are_rotations(rng):
    t = rng.normal(size=(50, 3, 3))
    F = triangle_frames(t[:, 0], t[:, 1], t[:, 2])
    assert np.allclose(F @ np.swapaxes(F, 1, 2), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(F), 1.0)
    n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    assert np.allclose(F[:, :, 2], n / np.linalg.norm(n, axis=1, keepdims=True))


def test_rigidly_moved_template_gives_moved_targets(rng):
    v, f = _body()
    corr = _corr(v, f, rng)
    idx = np.arange(0, 60, 2)
    tm = TargetMap.from_correspondence(corr, f, v, idx, scale_about="origin")
    Rs = [_rot(0.3 * k, 0.2 * np.sin(k), 0.1 * k) for k in range(5)]
    ts = [np.array([0.1 * k, -0.05 * k, 0.02 * k]) for k in range(5)]
    V = np.stack([v @ R.T + t for R, t in zip(Rs, ts)])
    out = tm.chunk(V)
    for k, (R, t) in enumerate(zip(Rs, ts)):
        assert np.allclose(out.points[k], corr.human_points[idx] @ R.T + t, atol=1e-12)
        assert np.allclose(out.normals[k], corr.robot_normals[idx] @ R.T, atol=1e-12)


def test_tpose_gives_the_robots_own_normals_and_direct_mode_the_triangle_normals(rng):
    v, f = _body()
    corr = _corr(v, f, rng)
    idx = np.arange(60)
    out = TargetMap.from_correspondence(corr, f, v, idx).chunk(v[None])
    assert np.allclose(out.normals[0], corr.robot_normals, atol=1e-12)
    direct = TargetMap.from_correspondence(corr, f, v, idx, normal_mode="direct").chunk(v[None])
    tri = v[f[corr.human_faces]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    assert np.allclose(direct.normals[0], n / np.linalg.norm(n, axis=1, keepdims=True))


def test_scaling_about_the_floor_under_the_first_pelvis(rng):
    v, f = _body()
    corr = _corr(v, f, rng)
    corr.scale = 0.7
    idx = np.arange(60)
    shift = np.array([2.0, -1.0, 0.0])
    V = np.stack([v + shift, v + shift + [0.5, 0.0, 0.0]])  # walks 0.5 m forward
    tm = TargetMap.from_correspondence(corr, f, v, idx)
    out = tm.chunk(V)
    pelvis0 = corr.human_points[corr.segments == INDEX["hips"]].mean(axis=0) + shift
    c = np.array([pelvis0[0], pelvis0[1], 0.0])
    assert np.allclose(tm.centre, c)
    assert np.allclose(out.points[0], c + 0.7 * (corr.human_points + shift - c))
    assert np.isclose(out.lowest[0], 0.0, atol=1e-12)  # the floor stays at z = 0
    # travel is scaled with the body: 0.5 m of source travel -> 0.35 m
    assert np.allclose(out.points[1] - out.points[0], [0.35, 0.0, 0.0])
    # origin mode (the reference) moves the clip's start
    o = TargetMap.from_correspondence(corr, f, v, idx, scale_about="origin").chunk(V)
    assert np.allclose(o.points[0], 0.7 * (corr.human_points + shift))


def test_chunks_agree_with_one_pass_and_heading(rng):
    v, f = _body()
    corr = _corr(v, f, rng)
    idx = np.arange(60)
    yaws = np.linspace(0.0, 2.5, 7)
    V = np.stack([v @ _rot(y).T for y in yaws])
    whole = TargetMap.from_correspondence(corr, f, v, idx).chunk(V)
    tm = TargetMap.from_correspondence(corr, f, v, idx)
    parts = [tm.chunk(V[s:s + 3]) for s in range(0, 7, 3)]
    assert np.allclose(np.concatenate([p.points for p in parts]), whole.points)
    assert np.allclose(np.concatenate([p.normals for p in parts]), whole.normals)
    # left hip - right hip turns with the body
    assert whole.left[0, 1] > 0.1 and np.allclose(whole.left, np.stack([_rot(y) @ whole.left[0] for y in yaws]), atol=1e-12)
    expect = np.stack([-np.sin(yaws), np.cos(yaws), np.zeros_like(yaws)], axis=1)
    # unsegmented: the yaw is fitted from the template layout
    un = _corr(v, f, np.random.default_rng(1), segmented=False)
    fit = TargetMap.from_correspondence(un, f, v, idx).chunk(V)
    assert np.allclose(fit.left, expect, atol=1e-9)


@pytest.mark.parametrize("segmented", [True, False])
def test_restricted_map_on_its_vertices_equals_the_whole_map(rng, segmented):
    v, f = _body()
    corr = _corr(v, f, rng, segmented=segmented)
    idx = np.arange(0, 60, 2)
    yaws = np.linspace(0.0, 1.5, 4)
    V = np.stack([v @ _rot(y, 0.2).T for y in yaws])
    V[:, :, 0] += 0.3
    whole = TargetMap.from_correspondence(corr, f, v, idx)
    lowest_ids = np.flatnonzero(v[:, 2] < 0.3)  # the low part holds every frame's lowest vertex here
    sub, ids = whole.restricted(lowest_ids)
    assert len(ids) < len(v) and np.all(np.diff(ids) > 0)
    a, b = whole.chunk(V), sub.chunk(V[:, ids])
    for name in ("points", "normals", "lowest", "pelvis", "left"):
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-12, err_msg=name)
    assert np.allclose(sub.centre, whole.centre)


def test_wrong_template_is_refused(rng):
    v, f = _body()
    corr = _corr(v, f, rng)
    with pytest.raises(Exception, match="human_faces"):
        TargetMap.from_correspondence(corr, f[:10], v, np.arange(5))
