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
