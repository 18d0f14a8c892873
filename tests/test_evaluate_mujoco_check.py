"""MuJoCo cross-check: a G1 MJCF written by MuJoCo from the URDF agrees; edited copies are reported."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from umr_pin.errors import InputError
from umr_pin.evaluate.mujoco_check import FK_TOLERANCE, format_check, mujoco_fk_check
from umr_pin.robot.model import RobotModel

mujoco = pytest.importorskip("mujoco", reason="the [mujoco] extra is not installed")


@pytest.fixture(scope="module")
def g1_pair(tmp_path_factory, g1_urdf):
    """(kinematic G1 RobotModel, MJCF text) from example-robot-data's URDF without its meshes."""
    urdf, _ = g1_urdf
    text = re.sub(r"<visual>.*?</visual>|<collision>.*?</collision>", "", Path(urdf).read_text(), flags=re.DOTALL)
    folder = tmp_path_factory.mktemp("g1")
    src = folder / "g1.urdf"
    src.write_text(text)
    mj = mujoco.MjModel.from_xml_path(str(src))
    mjcf = folder / "g1.xml"
    mujoco.mj_saveLastXML(str(mjcf), mj)
    return RobotModel.load(src), mjcf.read_text()


def _write(tmp_path, text, name="g1.xml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_same_robot_agrees_to_1e5(g1_pair, tmp_path):
    robot, text = g1_pair
    check = mujoco_fk_check(robot, _write(tmp_path, text), n_random=8)
    assert check["agree"] and check["max_error"] < FK_TOLERANCE
    assert check["bodies_compared"] == robot.n_joints and not check["free_joint"]
    assert "agree" in format_check(check)


def test_free_joint_mjcf_agrees_under_random_root_poses(g1_pair, tmp_path):
    robot, text = g1_pair
    text = text.replace("<worldbody>", '<worldbody><body name="pelvis"><freejoint/>'
                        '<inertial pos="0 0 0" mass="3" diaginertia="0.01 0.01 0.01"/>', 1)
    text = text.replace("</worldbody>", "</body></worldbody>", 1)
    check = mujoco_fk_check(robot, _write(tmp_path, text), n_random=8, seed=1)
    assert check["free_joint"] and check["agree"]
    assert check["bodies_compared"] == robot.n_joints + 1  # the pelvis too


def test_a_body_moved_by_1cm_is_reported_with_1cm(g1_pair, tmp_path):
    robot, text = g1_pair
    m = re.search(r'(<body name="left_knee_link" pos=")([^"]+)(")', text)
    x, y, z = (float(v) for v in m.group(2).split())
    edited = text[:m.start()] + f'{m.group(1)}{x} {y} {z + 0.01}{m.group(3)}' + text[m.end():]
    check = mujoco_fk_check(robot, _write(tmp_path, edited), n_random=8)
    assert not check["agree"]
    assert check["max_error"] == pytest.approx(0.01, abs=1e-5)
    assert check["per_body"]["left_knee_link"] == pytest.approx(0.01, abs=1e-5)
    assert check["per_body"]["right_knee_link"] < FK_TOLERANCE
    assert "DIFFER" in format_check(check)


def test_a_missing_joint_is_named(g1_pair, tmp_path):
    robot, text = g1_pair
    edited = text.replace('name="waist_yaw_joint"', 'name="torso_twist"')
    check = mujoco_fk_check(robot, _write(tmp_path, edited), n_random=2)
    assert not check["agree"]
    assert check["joints_only_in_mjcf"] == ["torso_twist"]
    assert check["joints_only_in_model"] == ["waist_yaw_joint"]


def test_an_unrelated_mjcf_is_an_input_error(g1_pair, tmp_path):
    robot, _ = g1_pair
    path = _write(tmp_path, '<mujoco><worldbody><body name="box"><geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(InputError, match="same robot"):
        mujoco_fk_check(robot, path, qs=np.atleast_2d(robot.neutral()))


def test_compare_command_reports_the_mujoco_check(g1_pair, tmp_path, capsys):
    import json

    from umr_pin.cli import main
    from umr_pin.conventions import qpos_pin_to_mujoco

    robot, text = g1_pair
    mjcf = _write(tmp_path, text)
    qs = np.repeat(robot.neutral()[None], 3, axis=0)
    clip = tmp_path / "clip.npz"
    np.savez(clip, qpos=qpos_pin_to_mujoco(qs), robot_joint_names=np.array(robot.joint_names), fps=30.0)
    out = tmp_path / "cmp.json"
    code = main(["compare", str(clip), str(clip), "--robot", str(robot.spec.description), "--mjcf", str(mjcf),
                 "--check-mjcf", "--no-self-collision", "--json", str(out)])
    assert code == 0
    check = json.loads(out.read_text())["mujoco_check"]
    assert check["agree"] and check["max_error"] < FK_TOLERANCE
    assert "MuJoCo FK check" in capsys.readouterr().out
