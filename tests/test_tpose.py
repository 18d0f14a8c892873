"""Automatic T-pose (umr_pin.robot.tpose): geometric checks on every registry robot, solver agreement,
registry joints kept, determinism, the residual Jacobian, and the error when no T-pose is reachable.

The geometric checks recompute everything from forward kinematics (not from ``tpose_report``), so a
wrong report cannot hide a wrong pose.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import InputError
from umr_pin.robot import RobotModel, list_ids, resolve
from umr_pin.robot.limbs import find_limbs
from umr_pin.robot.tpose import (
    TPoseSettings,
    _residual,
    _subtree_ids,
    build_targets,
    hand_frame,
    solve_tpose,
    thigh_top,
    tpose_report,
)


@pytest.fixture(scope="module")
def robots(registry_robot):
    """Registry robots, loaded lazily once per session (``-k`` only loads what it needs)."""
    return registry_robot


def _elevation(v):
    return np.degrees(np.arcsin(v[2] / np.linalg.norm(v)))


def _angle(a, b):
    return np.degrees(np.arccos(np.clip(np.dot(a, b) / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))


@pytest.mark.parametrize("rid", list_ids())
def test_tpose_geometry(robots, rid):
    robot = robots(rid)
    q = robot.tpose
    limbs = find_limbs(robot)
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    ref = model.createData()
    pin.framesForwardKinematics(model, ref, robot.neutral())

    def p(name):
        fid = model.getFrameId(name, pin.FrameType.JOINT) if model.existFrame(name, pin.FrameType.JOINT) \
            else model.getFrameId(name)
        return data.oMf[fid].translation

    report = tpose_report(robot, q)
    height = report["height_m"]
    assert 0.7 <= height <= 2.0, height

    # upright, facing +x: the root keeps the neutral orientation
    np.testing.assert_allclose(q[3:7], robot.neutral()[3:7], atol=1e-12)
    for arm in limbs.arms:
        S, E, W = p(arm.root), p(arm.middle), p(arm.end)
        hand = hand_frame(robot, arm)
        H = p(hand) if hand else W
        for seg in (E - S, W - E):
            assert abs(_elevation(seg)) <= 15.0, (arm.name, _elevation(seg))
            assert _angle(seg, arm.side * np.array([0.0, 1.0, 0.0])) <= 30.0  # sideways (Romeo: 25, yaw limits)
        assert abs(H[2] - S[2]) <= 0.05 * height, arm.name
        assert report[arm.name]["clearance_m"] > 0.02  # hands far from the body
    # standing on z = 0 (the geometry of every link: meshes, or skeleton capsules for simple_humanoid)
    assert abs(robot.geometry_vertices(q)[:, 2].min()) < 1e-6
    for leg in limbs.legs:
        Hh, K, A = p(thigh_top(robot, leg)), p(leg.middle), p(leg.end)
        for seg in (K - Hh, A - K):
            assert _angle(seg, [0, 0, -1.0]) <= 15.0, leg.name
        fid = model.getFrameId(leg.end_link)
        R = data.oMf[fid].rotation @ ref.oMf[fid].rotation.T
        assert _angle(R @ [0, 0, 1.0], [0, 0, 1.0]) <= 10.0  # foot flat
        assert A[2] < 0.15 * height  # ankles near the floor, not a hand or a foot in the air
    # both feet touch the floor: each foot's lowest point is the robot's lowest (within 1 cm)
    for leg in limbs.legs:
        assert report[leg.name]["foot_lowest_z"] < 0.01, leg.name
    # joint limits hold, except registry values given outside them on purpose
    free = np.array([n not in robot.spec.tpose for n in robot.joint_names])
    j = q[7:]
    assert np.all((j[free] >= robot.lower[free] - 1e-9) & (j[free] <= robot.upper[free] + 1e-9))


@pytest.mark.parametrize("rid", list_ids())
def test_faces_plus_x(robots, rid):
    """Knees bend backwards: flexing a knee (towards its larger range) moves the ankle to -x.

    A description whose left and right knee ranges are not mirror images (simple_humanoid's left
    knee has another joint's limits) only needs one leg to agree.
    """
    robot = robots(rid)
    q = robot.tpose
    limbs = find_limbs(robot)
    data = robot.model.createData()
    backwards, ranges = [], []
    for leg in limbs.legs:
        i = robot.joint_index(leg.middle)
        lo, hi, v = robot.lower[i], robot.upper[i], q[7 + i]
        step = 0.3 if hi - v > v - lo else -0.3
        a = robot.model.getJointId(leg.end)
        pin.forwardKinematics(robot.model, data, q)
        x0 = data.oMi[a].translation[0]
        q2 = q.copy()
        q2[7 + i] += step
        pin.forwardKinematics(robot.model, data, q2)
        backwards.append(data.oMi[a].translation[0] < x0 - 0.01)
        ranges.append(sorted(abs(x) for x in (lo, hi)))
    mirrored = np.allclose(ranges[0], ranges[1])
    assert all(backwards) if mirrored else any(backwards), backwards


def test_registry_joints_are_kept_and_solution_is_deterministic(robots):
    robot = robots("g1")
    a, b = solve_tpose(robot), solve_tpose(robot)
    np.testing.assert_array_equal(a.q, b.q)
    for name, value in robot.spec.tpose.items():
        assert a.q[7 + robot.joint_index(name)] == pytest.approx(value, abs=1e-12)
    assert a.report["solver"] == "placo"


def test_placo_and_dls_agree(robots):
    robot = robots("g1")
    placo_res = solve_tpose(robot, TPoseSettings(solver="placo"))
    dls_res = solve_tpose(robot, TPoseSettings(solver="dls"))
    assert dls_res.report["solver"] == "dls"
    np.testing.assert_allclose(placo_res.q, dls_res.q, atol=2e-3)
    assert dls_res.report["residual"] == pytest.approx(placo_res.report["residual"], rel=1e-2)


def test_residual_jacobian(robots, fd_jacobian, rng):
    """Position and posture rows of the DLS residual match finite differences (orientation rows are
    Gauss-Newton approximations, exact only at the solution, and are not compared)."""
    robot = robots("g1")
    limbs = find_limbs(robot)
    settings = TPoseSettings()
    targets = build_targets(robot, limbs, settings)
    q = robot.clip_joints(robot.neutral() + np.concatenate([np.zeros(7), rng.uniform(-0.3, 0.3, robot.n_joints)]))
    data = robot.model.createData()
    r, J = _residual(robot, targets, settings, q, data)
    n_pos = 3 * len(targets.positions)
    n_ori = 3 * len(targets.orientations)
    rows = np.r_[0:n_pos, n_pos + n_ori:len(r)]

    def f(qq):
        return _residual(robot, targets, settings, qq, robot.model.createData(), with_jacobian=False)[0][rows]

    Jfd = fd_jacobian(f, q, plus=lambda x, d: pin.integrate(robot.model, x, d), ndx=robot.nv)
    np.testing.assert_allclose(J[rows][:, 6:], Jfd[:, 6:], atol=1e-6)


def test_unreachable_tpose_is_refused(tmp_path):
    """A G1 whose shoulder-roll limits forbid raising the arms sideways gets a clear InputError."""
    spec = resolve("g1")
    root = ET.parse(spec.description).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for e in link.findall(tag):
                link.remove(e)
    (tmp_path / "g1.urdf").write_text(ET.tostring(root, encoding="unicode"))
    cfg = tmp_path / "g1_stiff.toml"
    cfg.write_text('id = "g1_stiff"\n[description]\nfile = "g1.urdf"\n[joint_limits]\n'
                   "left_shoulder_roll_joint = [-0.2, 0.2]\nright_shoulder_roll_joint = [-0.2, 0.2]\n")
    robot = RobotModel.load(cfg)
    with pytest.raises(InputError, match=r"g1_stiff\.toml: no T-pose is reachable.*left_arm"):
        _ = robot.tpose
    # the same robot with free shoulders is accepted (the error comes from the limits)
    cfg.write_text('id = "g1_free"\n[description]\nfile = "g1.urdf"\n')
    q = RobotModel.load(cfg).tpose
    assert np.isfinite(q).all()


def test_arm_targets_point_sideways(robots):
    """Every arm target lies on the line shoulder + t * side * y, t > 0 (talos: no registry values)."""
    robot = robots("talos")
    model = robot.model
    limbs = find_limbs(robot)
    targets = build_targets(robot, limbs)
    data = model.createData()
    pin.framesForwardKinematics(model, data, targets.q0)
    seen = 0
    for arm in limbs.arms:
        S = data.oMf[model.getFrameId(arm.root)].translation
        on_arm = set(_subtree_ids(model, model.getJointId(arm.joints[0])))
        for frame, p, _ in targets.positions:
            if model.frames[model.getFrameId(frame)].parentJoint in on_arm:
                off = p - S
                np.testing.assert_allclose(off[[0, 2]], 0.0, atol=1e-12)
                assert arm.side * off[1] > 0.05
                seen += 1
    assert seen == 6  # elbow, wrist and hand of each arm


@pytest.mark.parametrize("rid", ["talos", "simple_humanoid"])
def test_no_new_self_collision(robots, rid):
    """The coal check (convex hulls) finds no link pair overlapping in the T-pose that was apart in neutral.

    (Two robots whose hulls build fast; iCub fails this because its Y_UP DAE meshes are loaded
    rotated, see robots/README.md.)
    """
    from umr_pin.robot.collision import CollisionSet
    from umr_pin.robot.tpose import tpose_self_collisions

    robot = robots(rid)
    cs = CollisionSet(robot, q_reference=robot.neutral())
    assert tpose_self_collisions(robot, collision_set=cs) == []
    # and the check can fail: the first three arm joints at their limits (left at the lower, right at
    # the upper ones) swing the arms into the body
    limbs = find_limbs(robot)
    q = robot.neutral()
    for arm in limbs.arms:
        for name in arm.joints[:3]:
            i = robot.joint_index(name)
            q[7 + i] = robot.lower[i] if arm.side > 0 else robot.upper[i]
    hits = tpose_self_collisions(robot, q, collision_set=cs)
    assert hits and all(phi < 0 for _, _, phi in hits)


def _stick_mjcf(radian: bool = True) -> str:
    """A box-and-sphere MJCF humanoid, one hinge per body (Pinocchio merges joints sharing a body)."""

    def arm(s, n):
        rng = "-0.2 3" if s > 0 else "-3 0.2"
        return (f'<body name="{n}_shoulder" pos="0 {0.2 * s} 0.35"><joint name="{n}_shoulder_roll" type="hinge" '
                f'axis="1 0 0" range="{rng}"/><geom type="sphere" size="0.04"/>'
                f'<body name="{n}_upper"><joint name="{n}_shoulder_pitch" type="hinge" axis="0 1 0" range="-3 3"/>'
                f'<geom type="box" size="0.03 0.03 0.12" pos="0 0 -0.12"/>'
                f'<body name="{n}_fore" pos="0 0 -0.25"><joint name="{n}_elbow" type="hinge" axis="0 1 0" '
                f'range="-2.5 0"/><geom type="box" size="0.025 0.025 0.11" pos="0 0 -0.11"/>'
                f'<body name="{n}_hand" pos="0 0 -0.23"><joint name="{n}_wrist" type="hinge" axis="1 0 0" '
                f'range="-1 1"/><geom type="box" size="0.02 0.04 0.05" pos="0 0 -0.05"/>'
                f'</body></body></body></body>')

    def leg(s, n):
        return (f'<body name="{n}_hip" pos="0 {0.09 * s} -0.08"><joint name="{n}_hip_roll" type="hinge" '
                f'axis="1 0 0" range="-1 1"/><geom type="sphere" size="0.05"/>'
                f'<body name="{n}_thigh"><joint name="{n}_hip_pitch" type="hinge" axis="0 1 0" range="-2 1"/>'
                f'<geom type="box" size="0.05 0.05 0.18" pos="0 0 -0.2"/>'
                f'<body name="{n}_shin" pos="0 0 -0.42"><joint name="{n}_knee" type="hinge" axis="0 1 0" '
                f'range="0 2.5"/><geom type="box" size="0.04 0.04 0.18" pos="0 0 -0.2"/>'
                f'<body name="{n}_foot" pos="0 0 -0.42"><joint name="{n}_ankle" type="hinge" axis="0 1 0" '
                f'range="-1 1"/><geom type="box" size="0.1 0.05 0.03" pos="0.04 0 -0.03"/>'
                f'</body></body></body></body>')

    compiler = '<compiler angle="radian"/>' if radian else ""
    return (f'<mujoco model="stick">{compiler}<worldbody><body name="pelvis" pos="0 0 1"><freejoint name="root"/>'
            f'<geom type="box" size="0.08 0.12 0.06"/>'
            f'<body name="torso" pos="0 0 0.1"><joint name="waist" type="hinge" axis="0 0 1" range="-1 1"/>'
            f'<geom type="box" size="0.08 0.14 0.2" pos="0 0 0.2"/>'
            f'<body name="head" pos="0 0 0.45"><joint name="neck" type="hinge" axis="0 1 0" range="-1 1"/>'
            f'<geom type="sphere" size="0.1" pos="0 0 0.1"/></body>'
            f'{arm(1, "left")}{arm(-1, "right")}</body>{leg(1, "left")}{leg(-1, "right")}</body></worldbody></mujoco>')


def test_mjcf_uses_the_least_squares_fallback(tmp_path):
    """An MJCF robot (placo reads only URDF) is solved by the fallback: arms out, on the floor."""
    path = tmp_path / "stick.xml"
    path.write_text(_stick_mjcf())
    robot = RobotModel.load(path)
    res = solve_tpose(robot)
    assert res.report["solver"] == "dls"
    q = robot.tpose
    np.testing.assert_allclose(q, res.q)
    for side, name in ((1, "left"), (-1, "right")):
        roll = q[7 + robot.joint_index(f"{name}_shoulder_roll")]
        assert roll == pytest.approx(side * np.pi / 2, abs=1e-3)  # the only way to hold this arm sideways
        assert abs(res.report[f"{name}_arm"]["hand_height_error"]) < 1e-3
    assert robot.geometry_vertices(q)[:, 2].min() == pytest.approx(0.0, abs=1e-9)
    # MuJoCo's default angle unit is degrees: the same ranges then forbid raising the arms
    path.write_text(_stick_mjcf(radian=False))
    with pytest.raises(InputError, match="no T-pose is reachable"):
        _ = RobotModel.load(path).tpose
