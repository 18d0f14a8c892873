"""Interaction demos retargeted through the Retargeter with a scene, on G1 and GR1T2.

Stage I uses a small correspondence (1024 points, 40 training steps; built once per robot into a
temporary cache) and the clips run at 15 fps (every second frame) without the trajectory filter, so
that the file stays fast.  Checked: no robot collision object goes more than 5 mm into the box (and
without the scene terms G1 does), each foot stands on the box top while the source's does (since
Stage I's proportional alignment maps the human feet onto the robot feet), the hands stay within
3 cm of the carried box's sides.  GR1T2's long cylinder feet are the hard case for the penetration
rows: with the four deepest vertices all on one rim the heel went 16 mm into the box; the rows now
take spread vertices (:func:`umr_pin.retarget.environment.spread_deepest`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.sources.segments import INDEX

ROBOTS = ["g1", "gr1t2"]
STRIDE = 2


@pytest.fixture(scope="module")
def body():
    from umr_pin.sources.anny_body import AnnyBody

    try:
        return AnnyBody.load()
    except InputError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def demos(body):
    from umr_pin.sources.interaction_demo import carry_box, step_box

    return {"step_box": step_box(body), "carry_box": carry_box(body)}


@pytest.fixture(scope="module")
def corr_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("corr")


def _setup(robot_id, registry_robot, body, corr_dir):
    from umr_pin.correspondence.build import build_correspondence
    from umr_pin.correspondence.train import TrainSettings

    robot = registry_robot(robot_id)
    small = dataclasses.replace(TrainSettings.fast(), num_points=1024, steps=40)
    return robot, build_correspondence(robot, body, small, cache_dir=corr_dir, progress=False)


def _run(robot, corr, demo, scene=True, stride=STRIDE):
    from umr_pin.retarget.retargeter import Retargeter
    from umr_pin.retarget.settings import PostprocessSettings, RetargetSettings

    rt = Retargeter(robot, corr, RetargetSettings(postprocess=PostprocessSettings(filter=False, project=False)),
                    scene=demo.scene if scene else None)
    ids = np.arange(0, demo.motion.n_frames, stride)
    return rt, rt.run(demo.motion, frames=ids, progress=False), ids


def _robot_points(rt, qpos, segment):
    """(T, K, 3) world positions of the correspondence points of ``segment`` (robot side)."""
    seg = np.asarray(rt.corr.segments)
    sub = rt.all_points.subset(seg == INDEX[segment])
    data = rt.model.createData()
    out = []
    import pinocchio as pin

    for q in qpos:
        pin.forwardKinematics(rt.model, data, q)
        out.append(sub.positions(data))
    return np.stack(out)


@pytest.fixture(scope="module")
def step_runs(registry_robot, body, demos, corr_dir):
    """Per robot: (Retargeter, result, frame ids) of ``step_box`` with the scene (run once)."""
    cache = {}

    def get(robot_id):
        if robot_id not in cache:
            robot, corr = _setup(robot_id, registry_robot, body, corr_dir)
            cache[robot_id] = _run(robot, corr, demos["step_box"])
        return cache[robot_id]

    return get


def _feet_on_box(rt, res, ids, demo, side):
    """(lowest foot point z (F,), foot centre xy (F, 2)) over the frames where source foot ``side``
    stands on the box, the box's (top z, xy lo, xy hi)."""
    box = rt._scene_terms.scene.objects[0].world_vertices(0)
    mask, height = demo.stance[side]
    on = (mask & (height > 0))[ids]
    feet = _robot_points(rt, res.qpos[on], f"{side[0].lower()}{side[1:]}Foot")
    return feet[:, :, 2].min(axis=1), feet[:, :, :2].mean(axis=1), (box[:, 2].max(), box[:, :2].min(0), box[:, :2].max(0))


@pytest.mark.parametrize("robot_id", ROBOTS)
def test_step_box_never_enters_the_box(robot_id, step_runs, demos):
    from umr_pin.evaluate.interaction import scene_penetration

    rt, res, ids = step_runs(robot_id)
    pen = scene_penetration(rt.model, res.qpos, rt.collision_set, rt._scene_terms.geometry, ids)
    assert pen.max() <= 5e-3
    if robot_id == "g1":  # without the scene terms it does (7.5 fps to keep the file fast)
        _, free, fids = _run(rt.robot, rt.corr, demos["step_box"], scene=False, stride=2 * STRIDE)
        pen_free = scene_penetration(rt.model, free.qpos, rt.collision_set, rt._scene_terms.geometry, fids)
        assert pen_free.max() > 0.02


def test_projection_lifts_a_foot_out_of_the_box(step_runs, demos):
    rt, res, ids = step_runs("g1")
    mask, height = demos["step_box"].stance["Left"]
    t = int(np.flatnonzero((mask & (height > 0))[ids])[0])  # left foot on the box
    q = res.qpos[t].copy()
    q[2] -= 0.02                                              # sink the robot 2 cm into it
    assert rt.violations(q, int(ids[t])) > 0.01
    assert rt.violations(q) < rt.violations(q, int(ids[t]))  # without the frame id the box is not checked
    fixed, mask_t = rt.project(q[None], ids[t:t + 1])
    assert mask_t[0] and rt.violations(fixed[0], int(ids[t])) <= 2e-3


@pytest.mark.parametrize("robot_id", ROBOTS)
def test_step_box_left_foot_stands_on_the_box(robot_id, step_runs, demos):
    rt, res, ids = step_runs(robot_id)
    lowest, centre, (top, lo, hi) = _feet_on_box(rt, res, ids, demos["step_box"], "Left")
    assert np.all((centre >= lo) & (centre <= hi))
    assert lowest.min() >= top - 5e-3 and lowest.max() <= top + 0.03


@pytest.mark.parametrize("robot_id", ROBOTS)
def test_step_box_right_foot_stands_on_the_box(robot_id, step_runs, demos):
    rt, res, ids = step_runs(robot_id)
    lowest, centre, (top, lo, hi) = _feet_on_box(rt, res, ids, demos["step_box"], "Right")
    assert np.all((centre >= lo) & (centre <= hi))
    assert lowest.min() >= top - 5e-3 and lowest.max() <= top + 0.03


@pytest.mark.parametrize("robot_id", ROBOTS)
def test_carry_box_hands_on_the_sides(robot_id, registry_robot, body, demos, corr_dir):
    from umr_pin.evaluate.interaction import held_pose_error, object_distances

    robot, corr = _setup(robot_id, registry_robot, body, corr_dir)
    demo = demos["carry_box"]
    rt, res, ids = _run(robot, corr, demo, stride=3)  # 10 fps: the hold is steady
    scene = rt._scene_terms.scene
    for hand in ("leftHand", "rightHand"):
        pts = _robot_points(rt, res.qpos, hand)
        d = object_distances(scene, pts, ids)[:, :, 0].min(axis=1)
        assert d.max() <= 0.03, f"{hand} leaves the box by {d.max():.3f} m"
    both = np.concatenate([_robot_points(rt, res.qpos, h) for h in ("leftHand", "rightHand")], axis=1)
    trans, rot = held_pose_error(scene.objects[0], both, ids)
    assert trans.max() < 0.05 and rot.max() < 0.3
