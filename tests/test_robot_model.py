"""RobotModel: every registry robot loads; MJCF; limits; Jacobians; clear errors for bad input."""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from umr_pin.errors import ConfigError, InputError, RobotNotFoundError
from umr_pin.robot import RobotModel, list_ids, resolve
from umr_pin.robot.kinematics import cross, normals_and_jacobians, points_and_jacobians

REGISTRY = list_ids()


@pytest.fixture(scope="module")
def g1() -> RobotModel:
    return RobotModel.load("g1")


def test_registry_has_at_least_ten_humanoids():
    assert len(REGISTRY) >= 10
    for rid in ("g1", "g1_hands", "talos", "romeo", "icub", "gr1t2", "gr2t2", "gr3", "human", "simple_humanoid"):
        assert rid in REGISTRY


@pytest.mark.parametrize("rid", REGISTRY)
def test_every_registry_robot_loads_upright(rid):
    robot = RobotModel.load(rid)
    assert robot.model.joints[1].shortname() == "JointModelFreeFlyer"
    assert robot.nq == 7 + robot.n_joints and robot.nv == 6 + robot.n_joints
    assert len(set(robot.joint_names)) == robot.n_joints
    assert np.all(robot.lower <= robot.upper)
    q = robot.neutral()
    assert np.all(q[7:] >= robot.lower) and np.all(q[7:] <= robot.upper)
    assert robot.mass > 1.0
    if rid != "simple_humanoid":  # it has no real geometry: its surface comes from the skeleton fallback
        V = robot.geometry_vertices(q)
        extent = V.max(0) - V.min(0)
        # upright: the tallest extent is the world z axis, and the height is a humanoid's
        assert np.argmax(extent) == 2, extent
        assert 0.7 <= extent[2] <= 2.0, extent


def test_human_urdf_is_y_up_and_rotated_to_z_up():
    robot = RobotModel.load("human")
    assert robot.spec.up == "y"
    assert len(robot.collision_model.geometryObjects) == 0
    data = robot.forward(robot.neutral())
    # the description's y axis (its up) is the world z axis
    R = data.oMi[1].rotation
    np.testing.assert_allclose(R @ np.array([0.0, 1.0, 0.0]), [0.0, 0.0, 1.0], atol=1e-12)


def test_limit_overrides_are_intersected(g1):
    i = g1.joint_index("left_knee_joint")
    model_lo = g1.model.lowerPositionLimit[7 + i]
    assert g1.lower[i] == pytest.approx(max(model_lo, 0.1))
    j = g1.joint_index("left_elbow_joint")
    assert g1.upper[j] == pytest.approx(min(g1.model.upperPositionLimit[7 + j], 1.5707963))


def test_point_and_normal_jacobians_match_frames_and_finite_differences(g1, fd_jacobian, rng):
    model, data = g1.model, g1.model.createData()
    q = pin.randomConfiguration(model, np.r_[-np.ones(7), g1.lower], np.r_[np.ones(7), g1.upper])
    jids = rng.integers(1, model.njoints, size=40)
    local = rng.normal(scale=0.1, size=(40, 3))
    nloc = rng.normal(size=(40, 3))
    nloc /= np.linalg.norm(nloc, axis=1, keepdims=True)
    p, J = g1.point_jacobians(q, jids, local, data=data)
    n, Jn = normals_and_jacobians(model, data, jids, nloc)
    # against Pinocchio's own frame Jacobians
    m2 = pin.Model(model)
    fids = [m2.addFrame(pin.Frame(f"p{k}", int(j), pin.SE3(np.eye(3), local[k]), pin.FrameType.OP_FRAME))
            for k, j in enumerate(jids)]
    d2 = m2.createData()
    pin.computeJointJacobians(m2, d2, q)
    pin.updateFramePlacements(m2, d2)
    for k, fid in enumerate(fids):
        np.testing.assert_allclose(p[k], d2.oMf[fid].translation, atol=1e-12)
        Jf = pin.getFrameJacobian(m2, d2, fid, pin.LOCAL_WORLD_ALIGNED)
        np.testing.assert_allclose(J[k], Jf[:3], atol=1e-12)

    def positions(qq):
        dd = model.createData()
        pin.computeJointJacobians(model, dd, qq)
        return points_and_jacobians(model, dd, jids, local)[0]

    def normals(qq):
        dd = model.createData()
        pin.computeJointJacobians(model, dd, qq)
        return normals_and_jacobians(model, dd, jids, nloc)[0]

    plus = lambda qq, v: pin.integrate(model, qq, v)  # noqa: E731
    Jfd = fd_jacobian(positions, q, eps=1e-6, plus=plus, ndx=model.nv)
    np.testing.assert_allclose(J.reshape(-1, model.nv), Jfd, atol=1e-6)
    Jnfd = fd_jacobian(normals, q, eps=1e-6, plus=plus, ndx=model.nv)
    np.testing.assert_allclose(Jn.reshape(-1, model.nv), Jnfd, atol=1e-6)


def _g1_urdf() -> Path:
    return resolve("g1").description


def test_cross_is_numpys_row_wise_cross_product(rng):
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    np.testing.assert_array_equal(cross(a, b), np.cross(a, b))
    np.testing.assert_array_equal(cross(a, b[0]), np.cross(a, b[0]))  # broadcast
    np.testing.assert_array_equal(cross(a[:0], b[:0]), np.zeros((0, 3)))


def test_g1_loads_from_mjcf_written_by_mujoco(tmp_path, g1):
    mujoco = pytest.importorskip("mujoco", reason="the [mujoco] extra writes the test MJCF")
    urdf = _g1_urdf()
    meshes = urdf.parent.parent / "meshes"
    text = re.sub(r'filename="package://[^"]*/meshes/', f'filename="{meshes}/', urdf.read_text())
    text = re.sub(r"(<robot [^>]*>)", r'\1<mujoco><compiler discardvisual="false" strippath="false" '
                  r'fusestatic="false"/></mujoco>', text, count=1)
    src = tmp_path / "g1.urdf"
    src.write_text(text)
    mj = mujoco.MjModel.from_xml_path(str(src))
    mjcf = tmp_path / "g1.xml"
    mujoco.mj_saveLastXML(str(mjcf), mj)
    robot = RobotModel.load(mjcf)
    assert robot.spec.format == "mjcf"
    assert set(robot.joint_names) == set(g1.joint_names)
    assert len(robot.visual_model.geometryObjects) > 0
    # same configuration (mapped by joint name) -> same joint placements
    rng = np.random.default_rng(1)
    qu = g1.neutral()
    qu[7:] = rng.uniform(np.maximum(g1.lower, -1), np.minimum(g1.upper, 1))
    qm = robot.configuration({n: qu[7 + g1.joint_index(n)] for n in g1.joint_names})
    du, dm = g1.forward(qu), robot.forward(qm)
    for name in g1.joint_names:
        a = du.oMi[g1.model.getJointId(name)].translation
        b = dm.oMi[robot.model.getJointId(name)].translation
        np.testing.assert_allclose(a, b, atol=1e-6)


_TINY_MJCF = """<mujoco model="tiny">
  <compiler angle="radian"/>
  <worldbody>
    <body name="pelvis" pos="0 0 1">
      <geom type="box" size="0.1 0.15 0.1"/>
      <body name="thigh" pos="0 0.1 -0.1">
        <joint name="hip" type="hinge" axis="0 1 0" range="-1 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.8" size="0.05"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_small_handwritten_mjcf_gets_a_free_flyer(tmp_path):
    """MJCF angles default to degrees; the file says radian, so the limits are +-1 rad."""
    path = tmp_path / "tiny.xml"
    path.write_text(_TINY_MJCF)
    robot = RobotModel.load(path)
    assert robot.joint_names == ("hip",)
    assert robot.nq == 8
    np.testing.assert_allclose([robot.lower[0], robot.upper[0]], [-1, 1])


# ------------------------------------------------------------------------------------- bad input
def test_unknown_robot_id_names_it():
    with pytest.raises(RobotNotFoundError, match="no_such_robot"):
        RobotModel.load("no_such_robot")


def test_missing_description_file_names_it(tmp_path):
    with pytest.raises(RobotNotFoundError, match="absent.urdf"):
        RobotModel.load(tmp_path / "absent.urdf")


def test_malformed_urdf_names_the_file(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text('<robot name="x"><link name="a"/><joint name="j" type="revolute"')
    with pytest.raises(InputError, match="broken.urdf"):
        RobotModel.load(bad)


def test_missing_mesh_names_the_mesh_and_the_file(tmp_path):
    bad = tmp_path / "nomesh.urdf"
    bad.write_text('<robot name="x"><link name="base"><visual><geometry><mesh filename="gone.stl"/>'
                   '</geometry></visual></link></robot>')
    with pytest.raises(InputError, match=r"nomesh\.urdf.*gone\.stl"):
        RobotModel.load(bad)


def _write_cfg(tmp_path: Path, extra: str) -> Path:
    urdf = _g1_urdf()
    cfg = tmp_path / "myg1.toml"
    cfg.write_text(f'id = "myg1"\n[description]\nfile = "{urdf}"\n{extra}')
    return cfg


def test_unknown_joint_in_config_is_an_error_naming_it(tmp_path):
    cfg = _write_cfg(tmp_path, '[joint_limits]\nleft_knee_jont = [0.1, inf]\n')
    with pytest.raises(ConfigError, match=r"myg1\.toml.*left_knee_jont"):
        RobotModel.load(cfg)


def test_unknown_config_key_is_an_error(tmp_path):
    cfg = _write_cfg(tmp_path, 'colour = "red"\n')
    with pytest.raises(ConfigError, match="colour"):
        RobotModel.load(cfg)


def test_empty_limit_intersection_is_an_error(tmp_path):
    cfg = _write_cfg(tmp_path, '[joint_limits]\nleft_knee_joint = [5.0, 6.0]\n')
    with pytest.raises(ConfigError, match="left_knee_joint"):
        RobotModel.load(cfg)


def test_file_description_relative_to_the_toml(tmp_path):
    urdf = _g1_urdf()
    local = tmp_path / "desc"
    shutil.copytree(urdf.parent.parent, local)
    text = (local / "urdf" / urdf.name).read_text()
    (local / "urdf" / urdf.name).write_text(
        re.sub(r'filename="package://[^"]*/meshes/', 'filename="../meshes/', text))
    cfg = tmp_path / "copy.toml"
    cfg.write_text(f'id = "copy"\n[description]\nfile = "desc/urdf/{urdf.name}"\n')
    robot = RobotModel.load(cfg)
    assert robot.n_joints == 29
    assert len(robot.visual_model.geometryObjects) == len(RobotModel.load("g1").visual_model.geometryObjects)


def test_description_hash_changes_with_the_file(tmp_path, g1):
    urdf = _g1_urdf()
    copy = tmp_path / "g1.urdf"
    copy.write_text(urdf.read_text().replace('effort="88"', 'effort="89"', 1))
    other = RobotModel(dataclasses.replace(resolve(copy), package_dirs=g1.spec.package_dirs))
    assert other.description_hash != g1.description_hash


def test_hull_points_are_computed_once_per_robot_and_read_only(monkeypatch):
    import umr_pin.evaluate.geometry as geometry
    from umr_pin.evaluate.report import RobotEvaluator
    from umr_pin.retarget.retargeter import link_hull_corners

    calls = []
    compute = geometry.compute_hull_points
    monkeypatch.setattr(geometry, "compute_hull_points", lambda r: calls.append(1) or compute(r))
    robot = RobotModel.load("icub")
    link_hull_corners(robot)
    RobotEvaluator(robot)
    assert calls == [1]
    hp = geometry.hull_points(robot)
    assert hp is robot.hull_points
    fresh = compute(robot)
    assert np.array_equal(hp.local, fresh.local) and np.array_equal(hp.joint, fresh.joint)
    with pytest.raises(ValueError, match="read-only"):
        hp.local[0, 0] = 1.0
