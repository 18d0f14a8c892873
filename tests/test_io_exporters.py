"""Tests of umr_pin.io.exporters: round trips of every format, quaternion orders, joint mapping, fps."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.io.exporters import FORMATS, export
from umr_pin.io.readers import csv_meta_path, detect_format, read_trajectory
from umr_pin.io.result import RetargetResult

#: Model order of the toy robot (as a URDF would give it) ...
MODEL = ("waist_yaw", "left_hip", "left_knee", "right_hip", "right_knee", "left_elbow")
#: ... and the MJCF (consumer) order, different on purpose.
MJCF_ORDER = ("left_hip", "left_knee", "right_hip", "right_knee", "waist_yaw", "left_elbow")
S = np.sqrt(0.5)


def _mjcf(tmp_path, names=MJCF_ORDER):
    joints = "".join(f'<body name="b{i}"><joint name="{n}" axis="0 1 0"/>' for i, n in enumerate(names))
    xml = (f'<mujoco><worldbody><body name="pelvis"><freejoint name="root"/>{joints}'
           f'{"</body>" * len(names)}</body></worldbody></mujoco>')
    path = tmp_path / "toy.xml"
    path.write_text(xml)
    return path


def _result(rng, T=16, fps=30.0, quat=None) -> RetargetResult:
    q = np.zeros((T, 7 + len(MODEL)))
    q[:, :3] = rng.normal(size=(T, 3))
    if quat is None:
        quat = Rotation.from_rotvec(rng.normal(size=(T, 3))).as_quat()
    q[:, 3:7] = quat
    q[:, 7:] = rng.uniform(-2, 2, size=(T, len(MODEL)))
    return RetargetResult(qpos=q, joint_names=MODEL, fps=fps, robot_id="toy", robot_description="toy.urdf",
                          source_path="walk.bvh", source_format="bvh", scale=0.8,
                          frame_ids=np.arange(T) * 4)


@pytest.mark.parametrize("fmt", FORMATS)
def test_round_trip_every_format(tmp_path, rng, fmt):
    r = _result(rng)
    mjcf = _mjcf(tmp_path)
    path = export(r, fmt, tmp_path / f"out.{fmt}", mjcf=mjcf)
    back = read_trajectory(path)  # format detected from content
    assert back.joint_names == MJCF_ORDER  # written in the consumer's order ...
    assert back.fps == 30.0
    same = back.to_model_order(MODEL)  # ... and maps back by name
    np.testing.assert_allclose(same.root_pos, r.root_pos, atol=1e-6)
    np.testing.assert_allclose(same.joints, r.joints, atol=1e-6)
    # same rotation (quaternion sign kept too)
    np.testing.assert_allclose(same.root_quat_xyzw, r.root_quat_xyzw, atol=1e-6)
    again = read_trajectory(path, fmt=fmt)
    np.testing.assert_array_equal(again.qpos(), back.qpos())


def test_detected_formats(tmp_path, rng):
    r = _result(rng)
    expected = {"mujoco-npz": "umr-npz", "beyondmimic-csv": "csv", "lafan-csv": "csv",
                "protomotions-npz": "protomotions-npz", "gmr-pkl": "gmr-pkl"}
    for fmt, name in expected.items():
        assert detect_format(export(r, fmt, tmp_path / f"x_{fmt}")) == name


def test_quaternion_order_of_a_known_rotation(tmp_path, rng):
    quat = np.tile(Rotation.from_euler("z", 90, degrees=True).as_quat(), (4, 1))  # x,y,z,w = 0,0,S,S
    np.testing.assert_allclose(quat[0], [0, 0, S, S], atol=1e-15)
    r = _result(rng, T=4, quat=quat)
    csv = export(r, "beyondmimic-csv", tmp_path / "m.csv")
    rows = np.loadtxt(csv, delimiter=",")
    assert rows.shape == (4, 7 + len(MODEL))
    np.testing.assert_allclose(rows[:, 3:7], np.tile([0, 0, S, S], (4, 1)), atol=1e-9)
    np.testing.assert_allclose(rows[:, :3], r.root_pos, atol=1e-9)
    lafan = np.loadtxt(export(r, "lafan-csv", tmp_path / "l.csv"), delimiter=",")
    np.testing.assert_array_equal(lafan, rows)
    with np.load(export(r, "mujoco-npz", tmp_path / "m.npz"), allow_pickle=False) as d:
        np.testing.assert_allclose(d["qpos"][:, 3:7], np.tile([S, 0, 0, S], (4, 1)), atol=1e-12)
        assert str(d["root_quat_order"]) == "wxyz"
    with np.load(export(r, "protomotions-npz", tmp_path / "p.npz"), allow_pickle=False) as d:
        np.testing.assert_allclose(d["base_frame_wxyz"], np.tile([S, 0, 0, S], (4, 1)), atol=1e-12)
    with open(export(r, "gmr-pkl", tmp_path / "g.pkl"), "rb") as fh:
        g = pickle.load(fh)  # our own file, written by this test
    np.testing.assert_allclose(g["root_rot"], np.tile([0, 0, S, S], (4, 1)), atol=1e-12)


def test_mujoco_npz_has_the_umr_keys(tmp_path, rng):
    r = _result(rng)
    path = export(r, "mujoco-npz", tmp_path / "m.npz", mjcf=_mjcf(tmp_path))
    with np.load(path, allow_pickle=False) as d:
        assert {"qpos", "fps", "frame_ids", "robot_joint_names", "robot_name", "source_data", "source_format",
                "smpl_scale"} <= set(d.files)
        assert d["qpos"].shape == (16, 13)
        assert tuple(d["robot_joint_names"]) == MJCF_ORDER
        np.testing.assert_array_equal(d["frame_ids"], r.frame_ids)
        assert float(d["fps"][0]) == 30.0 and float(d["smpl_scale"][0]) == pytest.approx(0.8)
        assert str(d["robot_name"]) == "toy" and str(d["source_data"]) == "walk.bvh"
        assert str(d["robot_xml"]).endswith("toy.xml") and str(d["source_format"]) == "bvh"
        # joint columns are the model columns permuted by name
        perm = [MODEL.index(n) for n in MJCF_ORDER]
        np.testing.assert_allclose(d["qpos"][:, 7:], r.joints[:, perm], atol=0)


def test_gmr_pkl_is_a_plain_dict(tmp_path, rng):
    r = _result(rng)
    with open(export(r, "gmr-pkl", tmp_path / "g.pkl"), "rb") as fh:
        g = pickle.load(fh)
    assert type(g) is dict
    assert set(g) == {"fps", "root_pos", "root_rot", "dof_pos", "local_body_pos", "link_body_list", "joint_names"}
    assert g["local_body_pos"] is None and g["link_body_list"] is None and g["fps"] == 30.0
    assert g["dof_pos"].shape == (16, len(MODEL)) and g["joint_names"] == list(MODEL)


def test_csv_defaults_to_30_fps_by_resampling(tmp_path, rng):
    T = 33
    t = np.arange(T) / 120.0
    quat = Rotation.from_rotvec(2.0 * t[:, None] * np.array([0, 0, 1.0])).as_quat()
    r = _result(rng, T=T, fps=120.0, quat=quat)
    path = export(r, "beyondmimic-csv", tmp_path / "c.csv")
    back = read_trajectory(path)
    assert back.fps == 30.0 and back.n_frames == 9  # 32/120 s -> frames 0..8 at 30 fps
    np.testing.assert_allclose(back.qpos(), r.qpos[::4], atol=1e-9)
    same_rate = read_trajectory(export(r, "beyondmimic-csv", tmp_path / "d.csv", fps=120.0))
    assert same_rate.n_frames == T
    kept = read_trajectory(export(r, "mujoco-npz", tmp_path / "m.npz"))  # npz formats keep the rate
    assert kept.fps == 120.0 and kept.n_frames == T
    side = csv_meta_path(path).read_text()
    assert '"root_quat_order": "xyzw"' in side


def test_joint_mismatch_and_unknown_format_are_clear_errors(tmp_path, rng):
    r = _result(rng)
    with pytest.raises(InputError, match=r"\['left_ankle'\].*missing"):
        export(r, "gmr-pkl", tmp_path / "a.pkl", joint_order=MJCF_ORDER + ("left_ankle",))
    with pytest.raises(InputError, match=r"\['left_elbow'\].*not in the requested order"):
        export(r, "gmr-pkl", tmp_path / "b.pkl", mjcf=_mjcf(tmp_path, MJCF_ORDER[:-1]))
    with pytest.raises(InputError, match="unknown export format"):
        export(r, "fbx", tmp_path / "c.fbx")
    assert not list(tmp_path.glob("*.pkl"))  # nothing written on error
