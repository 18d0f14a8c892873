"""``umr-pin evaluate``: JSON per clip, the summary, pictures, one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from umr_pin.cli import main
from umr_pin.conventions import qpos_pin_to_mujoco
from umr_pin.io.result import RetargetResult
from umr_pin.robot.model import RobotModel


@pytest.fixture(scope="module")
def g1():
    return RobotModel.load("g1")


def test_two_clips_give_two_reports_and_a_summary(g1, tmp_path, capsys):
    q = g1.set_root_on_floor(g1.neutral())
    qs = np.repeat(q[None], 4, axis=0)
    sunk = qs.copy()
    sunk[:, 2] -= 0.02
    RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1").save(tmp_path / "stand.npz")
    np.savez(tmp_path / "sunk_mj.npz", qpos=qpos_pin_to_mujoco(sunk), robot_joint_names=np.array(g1.joint_names),
             fps=30.0)
    out = tmp_path / "reports"
    code = main(["evaluate", str(tmp_path / "stand.npz"), str(tmp_path / "sunk_mj.npz"), "--robot", "g1",
                 "--out", str(out), "--plots", "--sheet", "--no-self-collision"])
    assert code == 0
    stand = json.loads((out / "stand.eval.json").read_text())
    sunk_rep = json.loads((out / "sunk_mj.eval.json").read_text())
    assert stand["floor"]["max_depth"] == pytest.approx(0.0, abs=1e-9)
    assert sunk_rep["floor"]["max_depth"] == pytest.approx(0.02, abs=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert [r["clip"] for r in summary["rows"]] == ["stand.npz", "sunk_mj.npz"]
    assert summary["max"]["floor_max_cm"] == pytest.approx(2.0, abs=1e-6)
    for name in ("stand.series.png", "stand.sheet.png", "sunk_mj.sheet.png"):
        assert (out / name).stat().st_size > 1000
    assert "MEAN" in capsys.readouterr().out


def test_pictures_without_an_output_folder_are_a_one_line_error(tmp_path, capsys):
    path = tmp_path / "x.npz"
    path.write_bytes(b"")
    assert main(["evaluate", str(path), "--gif"]) == 2
    assert "--out" in capsys.readouterr().err


def test_a_result_is_evaluated_on_the_robot_it_was_made_with(g1, tmp_path):
    """Without --robot, a registry robot's result is read with the registry's limits (its overrides
    are part of the robot), a bare URDF's result with that URDF."""
    urdf = str(g1.spec.description)
    # the registry narrows the G1's knees to >= 0.1 rad; the URDF allows -0.087
    knee = g1.joint_names.index("left_knee_joint")
    assert g1.lower[knee] == pytest.approx(0.1) and RobotModel.load(urdf).lower[knee] < 0.0
    q = g1.set_root_on_floor(g1.neutral())
    qs = np.repeat(q[None], 3, axis=0)
    qs[:, 7 + knee] = 0.0  # inside the URDF's limits, outside the registry's
    made = RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1", robot_description=urdf)
    made.save(tmp_path / "made_on_g1.npz")
    out = tmp_path / "reports"
    assert main(["evaluate", str(tmp_path / "made_on_g1.npz"), "--out", str(out), "--no-self-collision"]) == 0
    rep = json.loads((out / "made_on_g1.eval.json").read_text())
    assert rep["joint_limits"]["count"] == 3 and rep["joint_limits_description"]["count"] == 0
    from umr_pin.commands.compare import result_robot

    assert result_robot(made) == "g1"
    # a robot loaded from its URDF path keeps that path (the id is the file's stem, not a registry id)
    bare = RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1_29dof_rev_1_0",
                          robot_description=urdf)
    assert result_robot(bare) == urdf
    # a registry id whose description is another file is not taken for the registry's robot ...
    other = RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1",
                           robot_description=str(tmp_path / "g1.urdf"))
    assert result_robot(other) == str(tmp_path / "g1.urdf")
    # ... unless it is the same description by content (a result made where the package lives elsewhere)
    moved = RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=30.0, robot_id="g1",
                           robot_description="/elsewhere/g1_29dof_rev_1_0.urdf", robot_hash=g1.description_hash)
    assert result_robot(moved) == "g1"
