"""Tests of umr_pin.commands.export: the ``umr-pin export`` subcommand."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.commands import export as export_cmd
from umr_pin.errors import InputError
from umr_pin.io.readers import read_trajectory
from umr_pin.io.result import RetargetResult

MODEL = ("b_joint", "a_joint", "c_joint")
MJCF_ORDER = ("a_joint", "b_joint", "c_joint")


def _parser():
    from umr_pin.cli import build_parser

    return build_parser()


def _files(tmp_path, rng, T=9, fps=60.0):
    q = np.zeros((T, 10))
    q[:, :3] = rng.normal(size=(T, 3))
    q[:, 3:7] = Rotation.from_rotvec(0.1 * np.arange(T)[:, None] * np.array([0, 0, 1.0])).as_quat()
    q[:, 7:] = rng.normal(size=(T, 3))
    res = RetargetResult(qpos=q, joint_names=MODEL, fps=fps, robot_id="toy").save(tmp_path / "res.npz")
    joints = "".join(f'<body name="b{i}"><joint name="{n}"/>' for i, n in enumerate(MJCF_ORDER))
    mjcf = tmp_path / "toy.xml"
    mjcf.write_text(f"<mujoco><worldbody><body><freejoint/>{joints}</body></body></body></body></worldbody></mujoco>")
    return res, mjcf, q


def test_every_option_has_help():
    sub = _parser()._subparsers._group_actions[0]
    p = sub.choices["export"]
    assert p.description and export_cmd.HELP
    for action in p._actions:
        if not isinstance(action, argparse._HelpAction):
            assert action.help, action.dest


def test_export_to_csv_in_mjcf_order_at_30_fps(tmp_path, rng):
    res, mjcf, q = _files(tmp_path, rng)
    args = _parser().parse_args(["export", str(res), "--to", "beyondmimic-csv", "--out",
                                 str(tmp_path / "o.csv"), "--mjcf", str(mjcf)])
    assert args._run(args) == 0
    rows = np.loadtxt(tmp_path / "o.csv", delimiter=",")
    assert rows.shape == (5, 10)  # 60 -> 30 fps
    np.testing.assert_allclose(rows[:, 7:], q[::2, 7:][:, [1, 0, 2]], atol=1e-9)  # a, b, c
    np.testing.assert_allclose(rows[:, 3:7], q[::2, 3:7], atol=1e-9)


def test_export_keeps_rate_for_npz_and_converts_foreign_files(tmp_path, rng):
    res, mjcf, q = _files(tmp_path, rng)
    p = _parser()
    args = p.parse_args(["export", str(res), "--to", "mujoco-npz", "--out", str(tmp_path / "m.npz")])
    export_cmd.run(args)
    back = read_trajectory(tmp_path / "m.npz")
    assert back.fps == 60.0 and back.joint_names == MODEL
    np.testing.assert_allclose(back.qpos(), q, atol=1e-12)
    # a foreign file as input: the MuJoCo npz just written, to a GMR pickle at 20 fps
    args = p.parse_args(["export", str(tmp_path / "m.npz"), "--to", "gmr-pkl", "--out", str(tmp_path / "g.pkl"),
                         "--fps", "20"])
    export_cmd.run(args)
    g = read_trajectory(tmp_path / "g.pkl")
    assert g.fps == 20.0 and g.n_frames == 3
    np.testing.assert_allclose(g.joints, q[::3, 7:], atol=1e-12)


def test_errors_are_input_errors(tmp_path, rng):
    res, mjcf, q = _files(tmp_path, rng)
    p = _parser()
    with pytest.raises(SystemExit):
        p.parse_args(["export", str(res), "--to", "fbx", "--out", "x"])
    bad = tmp_path / "bad.xml"
    bad.write_text('<mujoco><worldbody><body><joint name="a_joint"/></body></worldbody></mujoco>')
    args = p.parse_args(["export", str(res), "--to", "lafan-csv", "--out", str(tmp_path / "x.csv"),
                         "--mjcf", str(bad)])
    with pytest.raises(InputError, match="not in the requested order"):
        export_cmd.run(args)


def test_runs_through_the_main_cli(tmp_path, rng, monkeypatch, capsys):
    from umr_pin import cli

    res, mjcf, q = _files(tmp_path, rng)
    out = tmp_path / "p.npz"
    assert cli.main(["export", str(res), "--to", "protomotions-npz", "--out", str(out), "--mjcf", str(mjcf)]) == 0
    with np.load(out, allow_pickle=False) as d:
        assert tuple(d["joint_names"]) == MJCF_ORDER
        np.testing.assert_allclose(d["joint_angles"], q[:, 7:][:, [1, 0, 2]], atol=1e-12)
    # a user error is one line on stderr and exit code 2
    assert cli.main(["export", str(tmp_path / "missing.npz"), "--to", "gmr-pkl", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.npz" in err[0]
