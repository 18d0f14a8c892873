"""Retargeter end to end on G1: a source made of the robot's OWN surface along a known trajectory
must give that trajectory back (identity correspondence, scale 1)."""

from __future__ import annotations

import dataclasses
import sys
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.io.result import RetargetResult
from umr_pin.retarget.constraints import FloorPoints
from umr_pin.retarget.retargeter import Retargeter, _OncePerFrame, held_in_time_order, link_hull_corners
from umr_pin.retarget.settings import PostprocessSettings, RetargetSettings
from umr_pin.sources.motion import SurfaceMotion

T = 20


@pytest.fixture(scope="module")
def scene(registry_robot, identity_correspondence):
    from umr_pin.robot.collision import CollisionSet

    robot = registry_robot("g1")
    surf, corr = identity_correspondence(robot)
    # known smooth trajectory: every joint a sinusoid about the T-pose, root walking and turning
    rng = np.random.default_rng(0)
    nj = robot.nq - 7
    amp, phase, freq = rng.uniform(0.1, 0.3, nj), rng.uniform(0, 2 * np.pi, nj), rng.uniform(0.5, 1.5, nj)
    t = np.arange(T) / 30.0
    Q = np.tile(robot.tpose, (T, 1))
    Q[:, 7:] += amp * (np.sin(2 * np.pi * freq * t[:, None] + phase) - np.sin(phase))
    Q[:, 7:] = np.clip(Q[:, 7:], robot.lower + 0.02, robot.upper - 0.02)
    Q[:, 0] += 0.3 * t
    Q[:, 2] += 0.05
    for k in range(T):
        Q[k, 3:7] = pin.Quaternion(pin.utils.rpyToMatrix(0.0, 0.0, 0.3 * t[k])).coeffs()
    data = robot.model.createData()
    mesh = np.stack([surf.mesh_at(robot, q, data) for q in Q])
    motion = SurfaceMotion(template=surf.mesh_vertices, faces=surf.mesh_faces, segments=None, fps=30.0, n_frames=T,
                           pose_fn=lambda ids: mesh[ids],
                           provenance={"path": "robot-surface", "format": "synthetic", "hash": "abc"})
    cs = CollisionSet(robot)
    hull = link_hull_corners(robot)
    return SimpleNamespace(robot=robot, surf=surf, corr=corr, Q=Q, mesh=mesh, motion=motion, cs=cs, hull=hull)


def _errors(scene, qpos):
    model = scene.robot.model
    dq = np.stack([pin.difference(model, a, b) for a, b in zip(scene.Q, qpos)])
    joint_rms = float(np.sqrt(np.mean(dq[:, 6:] ** 2)))
    P = np.stack([scene.surf.posed(scene.robot, q)[0] for q in qpos])
    P0 = np.stack([scene.surf.posed(scene.robot, q)[0] for q in scene.Q])
    return joint_rms, float(np.linalg.norm(P - P0, axis=2).max())


@pytest.fixture(scope="module")
def sequential(scene):
    rt = Retargeter(scene.robot, scene.corr, RetargetSettings(), collision_set=scene.cs, floor_hull=scene.hull)
    return rt, rt.run(scene.motion, progress=False)


def test_recovers_a_known_trajectory(scene, sequential):
    rt, res = sequential
    joint_rms, point_max = _errors(scene, res.qpos)
    assert joint_rms < 0.05 and point_max < 0.01, (joint_rms, point_max)
    assert res.qpos.shape == (T, scene.robot.nq) and (res.frame_flags & 1 == 0).all()
    assert np.all(res.frame_cost >= 0) and np.all(np.isfinite(res.frame_cost))
    # result provenance
    assert res.joint_names == scene.robot.joint_names and res.fps == 30.0
    assert res.source_path == "robot-surface" and res.source_format == "synthetic" and res.source_hash == "abc"
    assert res.correspondence_hash == "identity-test" and res.robot_hash == scene.robot.description_hash
    assert np.array_equal(res.frame_ids, np.arange(T))
    assert RetargetSettings.from_dict(res.settings) == rt.settings
    assert np.all(res.qpos[:, 7:] >= scene.robot.lower - 1e-12) and np.all(res.qpos[:, 7:] <= scene.robot.upper + 1e-12)


def test_same_output_twice_and_round_trip(scene, sequential, tmp_path):
    _, res = sequential
    again = Retargeter(scene.robot, scene.corr, RetargetSettings(), collision_set=scene.cs, floor_hull=scene.hull).run(
        scene.motion, progress=False)
    # bit for bit: ProxSuite's portable build (umr_pin/retarget/proxsuite_build.py); with its
    # AVX-512 build two Retargeters in one process differed by up to 7.5e-7 rad here
    assert np.array_equal(res.qpos, again.qpos)
    assert np.array_equal(res.frame_cost, again.frame_cost) and np.array_equal(res.frame_flags, again.frame_flags)
    loaded = RetargetResult.load(res.save(tmp_path / "r.npz"))
    assert np.array_equal(loaded.qpos, res.qpos) and loaded.settings_json == res.settings_json
    assert np.array_equal(loaded.frame_flags, res.frame_flags)


def test_the_daqp_backend_recovers_the_known_trajectory_and_repeats(scene, sequential):
    base = RetargetSettings()
    s = dataclasses.replace(base, solver=dataclasses.replace(
        base.solver, qp=dataclasses.replace(base.solver.qp, backend="daqp")))
    a, b = (Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull).run(
        scene.motion, progress=False) for _ in range(2))
    joint_rms, point_max = _errors(scene, a.qpos)
    assert joint_rms < 0.05 and point_max < 0.01, (joint_rms, point_max)
    assert np.array_equal(a.qpos, b.qpos) and (a.frame_flags & 1 == 0).all()
    assert a.settings["solver"]["qp"]["backend"] == "daqp"
    # the same steps as ProxSuite's to its tolerances
    assert np.abs(a.qpos[:, 7:] - sequential[1].qpos[:, 7:]).max() < 1e-3


def test_bidirectional_recovers_and_frame_subset(scene):
    s = RetargetSettings(mode="bidirectional")
    rt = Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull)
    frames = np.arange(2, 14)
    res = rt.run(scene.motion, frames=frames, progress=False)
    sub = SimpleNamespace(**{**vars(scene), "Q": scene.Q[frames]})
    joint_rms, point_max = _errors(sub, res.qpos)
    assert joint_rms < 0.05 and point_max < 0.01, (joint_rms, point_max)
    assert np.array_equal(res.frame_ids, frames) and res.extras["choice"].shape == (len(frames),)
    assert res.fps == scene.motion.fps  # consecutive frames keep the source rate


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the forked backward pass is Linux-only")
def test_the_forked_backward_pass_gives_the_serial_result_to_the_bit(scene, monkeypatch):
    import umr_pin.retarget.retargeter as rmod

    forks = []

    class Counted(rmod.ForkedCall):
        def __init__(self, *a, **k):
            forks.append(1)
            super().__init__(*a, **k)

    monkeypatch.setattr(rmod, "ForkedCall", Counted)
    rt = Retargeter(scene.robot, scene.corr, RetargetSettings(mode="bidirectional"), collision_set=scene.cs,
                    floor_hull=scene.hull)
    frames = np.arange(2, 12)
    par = rt.run(scene.motion, frames=frames, progress=False, parallel=True)
    assert forks == [1]
    ser = rt.run(scene.motion, frames=frames, progress=False, parallel=False)
    assert forks == [1]
    assert np.array_equal(par.qpos, ser.qpos) and np.array_equal(par.frame_cost, ser.frame_cost)
    assert np.array_equal(par.frame_flags, ser.frame_flags)
    assert par.extras.keys() == ser.extras.keys()
    assert all(np.array_equal(par.extras[k], ser.extras[k]) for k in par.extras)


def test_result_fps_follows_the_frame_step():
    from umr_pin.retarget.retargeter import _even_step

    assert _even_step(np.arange(0, 24, 3)) == 3 and _even_step(np.arange(5)) == 1
    assert _even_step(np.array([0, 1, 3])) == 1 and _even_step(np.array([7])) == 1
    assert _even_step(np.array([6, 3, 0])) == 1  # a reversed selection is not a stride


def test_streaming_step_equals_the_unfiltered_run(scene):
    s = RetargetSettings(postprocess=PostprocessSettings(filter=False, project=False))
    rt = Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull)
    frames = np.arange(6)
    batch = rt.run(scene.motion, frames=frames, progress=False).qpos
    rt.begin(scene.motion.template, scene.motion.faces, fps=scene.motion.fps)
    streamed = np.stack([rt.step(scene.mesh[k]) for k in frames])
    assert np.allclose(streamed, batch, atol=1e-12)


def test_rows_reused_within_a_frame_are_first_order(scene, rng):
    """_OncePerFrame: rows built at q0 and shifted to q = q0 (+) d agree with rows built at q to O(|d|^2)."""
    robot = scene.robot
    model = robot.model
    data = model.createData()
    rt = Retargeter(robot, scene.corr, RetargetSettings(), collision_set=scene.cs, floor_hull=scene.hull)
    n = len(rt.all_points)
    block = FloorPoints(rt.all_points, band=10.0, max_rows=n)  # every point a row

    def by_id(rows):
        out = np.empty(n)
        out[rows.ids] = rows.lower
        return out

    q0 = scene.Q[5]
    errs = []
    d0 = rng.normal(size=model.nv)
    for eps in (1e-2, 5e-3):
        q = pin.integrate(model, q0, d0 * eps / np.linalg.norm(d0))
        cached = _OncePerFrame(block)
        cached.rows(model, data, q0)
        errs.append(np.abs(by_id(cached.rows(model, data, q)) - by_id(block.rows(model, data, q))).max())
    assert errs[0] < 1e-3 and errs[1] < errs[0] / 3  # second order: halving the step quarters the error


def test_projection_lifts_a_pose_out_of_the_floor(scene, sequential):
    rt, res = sequential
    q = res.qpos[3].copy()
    data = rt.model.createData()
    pin.forwardKinematics(rt.model, data, q)
    lowest = float(rt.all_points.positions(data)[:, 2].min())
    q[2] -= lowest + 0.03  # 3 cm into the floor
    assert rt.violations(q) > 0.02
    fixed, mask = rt.project(q[None])
    assert mask[0] and rt.violations(fixed[0]) <= rt.settings.postprocess.project_tol
    # the projection is a small change: joints move little, the root mostly up
    dq = pin.difference(rt.model, q, fixed[0])
    assert 0.02 < dq[2] < 0.05 and np.abs(dq[6:]).max() < 0.1


def test_settings_change_the_solver(scene):
    s = dataclasses.replace(RetargetSettings(), contacts=dataclasses.replace(RetargetSettings().contacts, anchors=False))
    rt = Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull)
    assert rt.run(scene.motion, frames=np.arange(3), progress=False).settings["contacts"]["anchors"] is False


def test_demo_end_to_end_respects_floor_limits_and_self_collision(registry_robot, tmp_path):
    """Stage I (small and fast) + Stage II on the built-in demo for G1, checked with the evaluator."""
    from umr_pin.correspondence.build import build_correspondence
    from umr_pin.correspondence.train import TrainSettings
    from umr_pin.evaluate.floor import floor_penetration
    from umr_pin.evaluate.geometry import hull_points
    from umr_pin.evaluate.limits import limit_violations
    from umr_pin.evaluate.self_collision import self_penetration
    from umr_pin.sources.demo import demo_motion

    robot = registry_robot("g1")
    motion = demo_motion()
    small = dataclasses.replace(TrainSettings.fast(), num_points=1024, steps=40)
    corr = build_correspondence(robot, motion, small, cache_dir=tmp_path, progress=False)
    rt = Retargeter(robot, corr, RetargetSettings())
    frames = np.arange(0, motion.n_frames, 2)
    res = rt.run(motion, frames=frames, progress=False)
    assert len(rt.selection) > 300 and rt.mapper.enabled  # segmented: per-segment selection, self-contact on
    assert limit_violations(res.qpos[:, 7:], robot.lower, robot.upper, robot.joint_names)["count"] == 0
    hp = hull_points(robot)
    data = robot.model.createData()
    lowest = np.array([hp.world(robot.model, data, q)[:, 2].min() for q in res.qpos])
    assert floor_penetration(lowest)["max_depth"] <= 0.002
    assert self_penetration(robot, res.qpos, checker=rt.collision_set)["max_depth"] <= 0.005
    # it follows the source: the root travels with the scaled pelvis
    travel = np.linalg.norm(res.qpos[-1, :2] - res.qpos[0, :2])
    assert np.isfinite(res.frame_cost).all() and travel > 0.05


def test_a_broken_source_frame_is_held_and_flagged(scene):
    bad = scene.mesh[:6].copy()
    bad[3, :10] = np.nan
    motion = SurfaceMotion(template=scene.motion.template, faces=scene.motion.faces, segments=None, fps=30.0,
                           n_frames=6, pose_fn=lambda ids: bad[ids])
    s = RetargetSettings(postprocess=PostprocessSettings(filter=False, project=False))
    res = Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull).run(motion, progress=False)
    assert res.frame_flags[3] & 1 and not (res.frame_flags[[2, 4]] & 1).any()
    assert np.array_equal(res.qpos[3], res.qpos[2]) and np.isfinite(res.qpos).all()
    assert _errors(SimpleNamespace(**{**vars(scene), "Q": scene.Q[[5]]}), res.qpos[[5]])[1] < 0.01
    # frames the source marks invalid are held the same way
    marked = dataclasses.replace(scene.motion.with_frames(np.arange(6)), valid=np.array([1, 1, 0, 1, 1, 1], bool))
    res = Retargeter(scene.robot, scene.corr, s, collision_set=scene.cs, floor_hull=scene.hull).run(marked, progress=False)
    assert res.frame_flags[2] & 1 and np.array_equal(res.qpos[2], res.qpos[1])


def test_hull_corners_find_the_lowest_point_of_the_geometry(scene, rng):
    from umr_pin.evaluate.geometry import hull_points

    robot = scene.robot
    hp = hull_points(robot)
    data = robot.model.createData()
    corners, vertices = scene.hull.corners, scene.hull.vertices
    assert len(corners) < len(hp.local) / 4  # a subsample
    for j, r in scene.hull.coverage.items():  # every vertex within its link's coverage of a corner
        v, c = vertices.local_positions[vertices.joint_ids == j], corners.local_positions[corners.joint_ids == j]
        assert np.linalg.norm(v[:, None] - c[None], axis=2).min(axis=1).max() == pytest.approx(r, abs=1e-12)
    rt = Retargeter(robot, scene.corr, RetargetSettings(), collision_set=scene.cs, floor_hull=scene.hull)
    for k in range(5):
        q = scene.Q[4 * k].copy()
        q[7:] = np.clip(q[7:] + rng.normal(scale=0.5, size=robot.nq - 7), robot.lower, robot.upper)
        exact = hp.world(robot.model, data, q)[:, 2].min()
        pin.forwardKinematics(robot.model, data, q)
        assert 0.0 <= corners.positions(data)[:, 2].min() - exact < 2e-3
        assert vertices.positions(data)[:, 2].min() == pytest.approx(exact, abs=1e-12)  # the hull's own
        # the floor block's exact lowest height, with the floor a little above the robot (links
        # farther above it are not read): the vertices' minimum, not the corners'
        floor = dataclasses.replace(rt.constraints[0], z_floor=exact + 0.01)
        assert floor.lowest(data) == pytest.approx(min(exact, rt.all_points.positions(data)[:, 2].min()), abs=1e-12)


def test_held_sets_in_time_order_take_the_backward_set_of_the_frame_before():
    a = lambda *v: np.array(v, dtype=np.int64)
    fwd = [a(), a(1), a(1, 2), a(2), a()]
    bwd = [a(7), a(8), a(9), a(6), a(5)]
    got = held_in_time_order(fwd, bwd, np.array([1, 1, 0, 1, 0]))
    # frame 0 (backward): nothing against a frame before it; frame 1 (backward): the backward set
    # of frame 0 (held against frame 1); frame 2 (forward): its own; frame 3 (backward): frame 2's
    assert [g.tolist() for g in got] == [[], [7], [1, 2], [9], []]


def test_a_recorded_held_set_gives_the_rows_the_pass_chose(sequential):
    """The pass records each frame's no-slip points (HeldSet); the filter rows and the contact lock
    rebuild the same NoSlipRows from it without choosing them again (no second spread)."""
    from umr_pin.retarget.retargeter import HeldSet

    rt, res = sequential
    model, data = rt.model, rt.model.createData()
    q = res.qpos[5].copy()
    pin.forwardKinematics(model, data, q)
    q[2] += rt.settings.constraints.z_floor + 0.002 - rt.floor_points.heights(data).min()  # a foot on the floor
    pin.forwardKinematics(model, data, q)
    foot = rt.points.joint_ids[int(np.argmin(rt.points.positions(data)[:, 2]))]
    idx = np.flatnonzero(rt.points.joint_ids == foot)
    chosen = rt._no_slip(data, idx, rt.points.positions(data, idx), 3e-4)
    assert len(chosen) == 2 and len(chosen[0].index) < len(idx)  # a spread subset and the sole's corners
    held = HeldSet(chosen[0].index, chosen[1].index)
    assert len(held) == len(chosen[0].index) + len(chosen[1].index)
    again = rt._held_rows(data, held, 3e-4)
    for a, b in zip(chosen, again, strict=True):
        assert a.points is b.points and np.array_equal(a.index, b.index) and a.tol == b.tol
        np.testing.assert_array_equal(a.start, b.start)
    # anchored points given as an index array are chosen as the pass does
    assert all(np.array_equal(a.index, b.index) for a, b in zip(chosen, rt._held_rows(data, idx, 3e-4), strict=True))
    # and the filter rows of the recorded set are those of the points chosen again (a still pose)
    # (coal's per-pair state forgotten before each: its witness points depend on the queries before)
    Q, none = np.tile(q, (3, 1)), np.zeros(0, np.int64)
    rt.collision_set.reset()
    recorded = rt.filter_rows(Q, [none, held, held])
    rt.collision_set.reset()
    chosen_again = rt.filter_rows(Q, [none, idx, idx])
    assert len(recorded) == len(chosen_again) and sum(r.B is not None for r in recorded) == 4  # 2 frames x 2 sets
    for a, b in zip(recorded, chosen_again, strict=True):
        assert a.t == b.t
        for x, y in ((a.r, b.r), (a.A, b.A), (a.B, b.B)):
            assert (x is None) == (y is None) and (x is None or np.array_equal(x, y))


def test_filter_rows_keep_a_held_foot_still_and_the_floor_points_at_their_height(sequential):
    """The root creeps 2 mm a frame out and back (both ends at the same pose): the column filter
    moves a held foot with it, the filter with :meth:`Retargeter.filter_rows` keeps it still; the
    kept rows start with the near-floor points' heights (their Jacobian's z row, checked by differences)."""
    from umr_pin.retarget.filter import filter_trajectory

    rt, res = sequential
    model, data = rt.model, rt.model.createData()
    n = 13
    Q = np.tile(res.qpos[5], (n, 1))
    Q[:, 0] += 0.002 * np.minimum(np.arange(n), n - 1 - np.arange(n))
    pin.forwardKinematics(model, data, Q[0])
    Q[:, 2] += rt.settings.constraints.z_floor + 0.002 - rt.floor_points.heights(data).min()  # on the floor
    pin.forwardKinematics(model, data, Q[0])
    z = rt.points.positions(data)[:, 2]
    idx = np.flatnonzero(rt.points.joint_ids == rt.points.joint_ids[int(np.argmin(z))])
    held = [np.zeros(0, np.int64)] + [idx] * (n - 1)
    rows = rt.filter_rows(Q, held)
    assert {r.t for r in rows if r.B is not None} == set(range(1, n))
    steps = []
    for out in (filter_trajectory(model, Q, rt.settings.filter, rt.limits),
                filter_trajectory(model, Q, rt.settings.filter, rt.limits, rows=rows)):
        P = []
        for q in out:
            pin.forwardKinematics(model, data, q)
            P.append(rt.points.positions(data, idx))
        steps.append(np.linalg.norm(np.diff(np.array(P)[:, :, :2], axis=0), axis=2).max())
    assert steps[0] > 1e-3 and steps[1] < 0.1 * steps[0]
    # a height row: sqrt(c_k) times the z row of a floor point's Jacobian, zero at the pass's pose
    fr = next(r for r in rows if r.B is None)
    t = fr.t
    sv = np.sqrt(rt.settings.postprocess.filter_keep_cost)
    pin.forwardKinematics(model, data, Q[t])
    base = rt.floor_points.heights(data)
    hits = np.flatnonzero(base < rt.settings.constraints.z_floor + rt.settings.postprocess.filter_keep_band)
    if len(hits) > 64:  # the 64 lowest, in index order
        hits = np.sort(hits[np.argsort(base[hits])[:64]])
    assert len(fr.r) >= len(hits) > 0  # the heights first, then the near collision distances
    np.testing.assert_array_equal(fr.r[:len(hits)], 0.0)  # clear of the floor: kept, not pushed
    eps = 1e-7
    for i in range(model.nv):
        dq = np.zeros(model.nv)
        dq[i] = eps
        pin.forwardKinematics(model, data, pin.integrate(model, Q[t], dq))
        np.testing.assert_allclose(fr.A[:len(hits), i] / sv, (rt.floor_points.heights(data)[hits] - base[hits]) / eps,
                                   atol=1e-5)


def test_contact_lock_holds_a_creeping_foot_and_keeps_the_hard_rows(scene, sequential):
    """A pose whose root creeps 2 mm per frame slides both feet at 6 cm/s; locking the points of one
    foot keeps them within lock_speed x dt of the previous (locked) frame, frame after frame."""
    rt, res = sequential
    model, data = rt.model, rt.model.createData()
    fps, n = 30.0, 8
    Q = np.tile(res.qpos[5], (n, 1))
    Q[:, 0] += 0.002 * np.arange(n)
    pin.forwardKinematics(model, data, Q[0])
    z = rt.points.positions(data)[:, 2]
    foot = rt.points.joint_ids[int(np.argmin(z))]
    idx = np.flatnonzero(rt.points.joint_ids == foot)
    held = [np.zeros(0, np.int64)] + [idx] * (n - 1)
    out, mask = rt.lock_contacts(Q, held, np.arange(n), fps)
    assert not mask[0] and mask[1:].all()
    tol = rt.settings.postprocess.lock_speed / fps
    for t in range(1, n):
        pin.forwardKinematics(model, data, out[t - 1])
        rows = rt._no_slip(data, idx, rt.points.positions(data, idx), tol)  # the held subset, at t - 1
        pin.forwardKinematics(model, data, out[t])
        assert max(r.violation(data) for r in rows) <= 2e-5  # the unlocked creep is 2 mm per frame
    P = []
    for q in out:
        pin.forwardKinematics(model, data, q)
        P.append(rt.points.positions(data, idx))
    step = np.abs(np.diff(np.array(P)[:, :, :2], axis=0)).max()
    assert step < 0.25 * 0.002  # every point of the foot, held or not, moves far less than the creep
    assert all(rt.violations(q) <= rt.settings.postprocess.project_tol for q in out)
    assert out[-1, 0] - out[0, 0] > 0.005  # the root still moves: the legs absorb the creep
    # a still pose is inside every band: nothing is re-solved
    still, mask = rt.lock_contacts(np.tile(res.qpos[5], (n, 1)), held, np.arange(n), fps)
    assert not mask.any() and np.array_equal(still, np.tile(res.qpos[5], (n, 1)))
    # a frame out of its band by up to one more half-width is kept (LOCK_SLACK_BANDS), beyond is re-solved
    for creep, resolved in ((1.8 * tol, False), (2.2 * tol, True)):
        Qc = np.tile(res.qpos[5], (n, 1))
        Qc[:, 0] += creep * np.arange(n)
        _, mask = rt.lock_contacts(Qc, held, np.arange(n), fps)
        assert (mask[1:] == resolved).all() and not mask[0]


def test_the_pass_records_the_self_gaps_the_filter_rows_would_ask_coal_for(scene):
    """A sequential pass reads each frame's collision rows at its solved q (the feasibility test)
    and records the self pairs within the keep band there (SelfGaps); filter_rows uses them where
    its q is that q, and asks coal again where it is not."""
    from umr_pin.retarget.collision import self_distances
    from umr_pin.retarget.retargeter import SelfGaps

    band = 0.05  # the rows' collision threshold: most pairs the rows have are within it
    settings = RetargetSettings(postprocess=PostprocessSettings(filter_keep_band=band))
    rt = Retargeter(scene.robot, scene.corr, settings, collision_set=scene.cs, floor_hull=scene.hull)
    ids = np.arange(12)
    tmap = rt.target_map(scene.motion)
    tmap.set_centre(scene.motion.vertices(ids[:1])[0])
    p = rt._pass(scene.motion, tmap, ids, False, False)
    margin, n_pairs = rt.settings.constraints.self_margin, 0
    assert p.self_gaps[0] is None  # the first frame's plain blocks keep no rows
    for t in range(1, len(ids)):
        g = p.self_gaps[t]
        np.testing.assert_array_equal(g.q, p.qpos[t])
        D = self_distances(rt.collision_set, p.qpos[t], margin + band)
        np.testing.assert_allclose(np.sort(g.gaps), np.sort(D.phi - margin), atol=1e-6)  # coal: ~1e-7
        n_pairs += len(g.gaps)
    assert n_pairs >= len(ids)  # the test reads pairs, not empty sets
    asked = rt.filter_rows(p.qpos, p.held)
    kept = rt.filter_rows(p.qpos, p.held, self_gaps=p.self_gaps)
    assert [len(r.r) for r in kept] == [len(r.r) for r in asked]
    for a, b in zip(asked, kept):
        np.testing.assert_allclose(np.sort(a.r), np.sort(b.r), atol=1e-3)  # sqrt(1e5) x 1e-6 m
    # gaps read at another q are not used
    moved = [None if g is None else SelfGaps(g.q + 1e-3, g.gaps - 1.0, g.A) for g in p.self_gaps]
    again = rt.filter_rows(p.qpos, p.held, self_gaps=moved)
    for a, b in zip(asked, again):
        np.testing.assert_allclose(np.sort(a.r), np.sort(b.r), atol=1e-3)
