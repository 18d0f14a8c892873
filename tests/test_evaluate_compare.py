"""Comparison of trajectories: zeros against itself, equal across file formats, alignment, the CLI."""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from umr_pin.cli import main
from umr_pin.conventions import qpos_pin_to_mujoco
from umr_pin.evaluate.compare import compare, most_different_joints, quat_angle
from umr_pin.evaluate.report import EvalSettings, RobotEvaluator
from umr_pin.io.readers import Trajectory, read_trajectory
from umr_pin.io.result import RetargetResult
from umr_pin.robot.model import RobotModel

FPS = 30.0


@pytest.fixture(scope="module")
def g1():
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def evaluator(g1):
    return RobotEvaluator(g1, EvalSettings(self_collision=False))


@pytest.fixture(scope="module")
def qs(g1):
    """A 20-frame swaying clip standing on the floor, joints within their limits."""
    rng = np.random.default_rng(3)
    q0 = g1.set_root_on_floor(g1.neutral())
    T = 20
    out = np.repeat(q0[None], T, axis=0)
    lo, hi = np.maximum(g1.lower, -0.5), np.minimum(g1.upper, 0.5)
    phase = rng.uniform(0, 2 * np.pi, g1.n_joints)
    t = np.arange(T) / FPS
    out[:, 7:] = lo + (hi - lo) * (0.5 + 0.4 * np.sin(2 * np.pi * t[:, None] + phase))
    out[:, 0] += 0.3 * t
    yaw = 0.5 * t
    out[:, 3:7] = np.stack([np.zeros(T), np.zeros(T), np.sin(yaw / 2), np.cos(yaw / 2)], axis=1)
    return out


def test_trajectory_compared_with_itself_gives_zeros(g1, evaluator, qs):
    tr = Trajectory.from_qpos(qs, g1.joint_names, FPS, "a")
    res = compare(tr, tr, g1, evaluator)
    assert res["joints"]["max"] == 0.0 and res["bodies"]["max"] == 0.0
    assert res["root"]["position_max"] == 0.0 and res["root"]["angle_max"] == pytest.approx(0.0, abs=1e-12)
    for va, vb in res["side_by_side"].values():
        assert va == vb


def test_known_joint_offset_shows_up_in_that_joint_only(g1, evaluator, qs):
    b = qs.copy()
    k = g1.joint_index("left_elbow_joint")
    b[:, 7 + k] += 0.2
    res = compare(Trajectory.from_qpos(qs, g1.joint_names, FPS), Trajectory.from_qpos(b, g1.joint_names, FPS), g1,
                  evaluator, metrics=False)
    assert res["joints"]["per_joint"]["left_elbow_joint"]["mean"] == pytest.approx(0.2)
    assert most_different_joints(res, 1) == ["left_elbow_joint"]
    assert res["joints"]["max"] == pytest.approx(0.2)
    assert res["bodies"]["per_link"]["pelvis"] == 0.0 and res["bodies"]["max"] > 0.01


def _order_mjcf(path, names) -> None:
    """An MJCF that only lists hinge joints in ``names`` order (all the GMR reader needs)."""
    bodies = "".join(f'<body name="b{k}"><joint name="{n}"/>' for k, n in enumerate(names))
    path.write_text(f"<mujoco><worldbody><body name='root'><freejoint/>{bodies}{'</body>' * len(names)}"
                    "</body></worldbody></mujoco>")


def test_gmr_pkl_and_umr_npz_of_the_same_configurations_compare_equal(g1, evaluator, qs, tmp_path):
    # GMR: root x,y,z,w, dof in the MJCF order, no names; UMR npz: MuJoCo qpos w,x,y,z with its names
    rng = np.random.default_rng(0)
    mj_order = np.array(g1.joint_names)[rng.permutation(g1.n_joints)]  # an MJCF order unlike the URDF's
    mjcf = tmp_path / "robot.xml"
    _order_mjcf(mjcf, mj_order)
    cols = [g1.joint_index(n) for n in mj_order]
    pkl = tmp_path / "clip.pkl"
    with open(pkl, "wb") as fh:
        pickle.dump({"fps": FPS, "root_pos": qs[:, :3], "root_rot": qs[:, 3:7], "dof_pos": qs[:, 7:][:, cols],
                     "local_body_pos": None, "link_body_list": None}, fh)
    perm = rng.permutation(g1.n_joints)  # the UMR npz lists its joints in a third order
    npz = tmp_path / "clip_umr.npz"
    mj = qpos_pin_to_mujoco(qs)
    np.savez(npz, qpos=np.concatenate([mj[:, :7], mj[:, 7:][:, perm]], axis=1),
             robot_joint_names=np.array(g1.joint_names)[perm], fps=FPS)
    a, b = read_trajectory(pkl, mjcf=mjcf), read_trajectory(npz)
    res = compare(a, b, g1, evaluator)
    assert res["joints"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert res["bodies"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert res["root"]["angle_max"] == pytest.approx(0.0, abs=1e-7)
    for va, vb in res["side_by_side"].values():
        assert va == pytest.approx(vb, abs=1e-9)
    # read in the wrong (URDF) order, the same pickle differs
    wrong = tmp_path / "wrong.xml"
    _order_mjcf(wrong, g1.joint_names)
    assert compare(read_trajectory(pkl, mjcf=wrong), b, g1, evaluator, metrics=False)["joints"]["max"] > 0.1


def test_b_at_twice_the_rate_is_resampled_onto_a(g1, evaluator, qs):
    a = Trajectory.from_qpos(qs[::2], g1.joint_names, FPS / 2)
    b = Trajectory.from_qpos(qs, g1.joint_names, FPS)
    res = compare(a, b, g1, evaluator, metrics=False)
    assert res["frames"] == len(qs[::2]) and res["fps"] == FPS / 2
    assert res["joints"]["max"] < 1e-9  # every A frame is an exact B frame


def test_frame_ids_align_a_clip_that_starts_later(g1, evaluator, qs):
    ids = np.arange(len(qs))
    a = Trajectory.from_qpos(qs, g1.joint_names, FPS, frame_ids=ids)
    b = Trajectory.from_qpos(qs[5:], g1.joint_names, FPS, frame_ids=ids[5:])
    res = compare(a, b, g1, evaluator, metrics=False)
    assert res["frames"] == len(qs) - 5 and res["joints"]["max"] == 0.0
    by_time = compare(a, b, g1, evaluator, metrics=False, by="time")
    assert by_time["frames"] == len(qs) - 5 and by_time["joints"]["max"] > 0.01


def test_quaternion_angle_is_sign_blind():
    q = np.array([[0.0, 0.0, np.sin(0.2), np.cos(0.2)]])
    assert quat_angle(q, -q)[0] == pytest.approx(0.0, abs=1e-12)
    assert quat_angle(q, np.array([[0.0, 0.0, 0.0, 1.0]]))[0] == pytest.approx(0.4)


def test_compare_command_writes_json_and_plots(g1, qs, tmp_path, capsys):
    res = RetargetResult(qpos=qs, joint_names=g1.joint_names, fps=FPS, robot_id="g1")
    ours = tmp_path / "ours.npz"
    res.save(ours)
    npz = tmp_path / "theirs.npz"
    np.savez(npz, qpos=qpos_pin_to_mujoco(qs), robot_joint_names=np.array(g1.joint_names), fps=FPS)
    out = tmp_path / "cmp.json"
    code = main(["compare", str(ours), str(npz), "--json", str(out), "--plots", str(tmp_path / "plots"),
                 "--no-self-collision"])
    assert code == 0
    data = json.loads(out.read_text())
    assert data["joints"]["max"] == pytest.approx(0.0, abs=1e-12)
    assert data["metrics_a"]["floor"]["max_depth"] == data["metrics_b"]["floor"]["max_depth"]
    for name in ("joints.png", "metrics.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 1000
    assert "joint angle difference" in capsys.readouterr().out


def test_compare_command_without_a_robot_is_a_one_line_error(tmp_path, qs, capsys, g1):
    npz = tmp_path / "theirs.npz"
    np.savez(npz, qpos=qpos_pin_to_mujoco(qs), robot_joint_names=np.array(g1.joint_names), fps=FPS)
    assert main(["compare", str(npz), str(npz)]) == 2
    assert "--robot" in capsys.readouterr().err
