"""Tests of umr_pin.io.readers: foreign formats, the restricted unpickler, joint mapping by name."""

from __future__ import annotations

import io
import os
import pickle
import zipfile

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.conventions import xyzw_to_wxyz
from umr_pin.errors import InputError
from umr_pin.io.readers import Trajectory, detect_format, load_npz_safely, read_trajectory, safe_pickle_load

NAMES = ("left_hip", "left_knee", "right_hip", "right_knee", "waist_yaw")


def _mjcf(tmp_path, names=NAMES, name="robot.xml"):
    joints = "".join(f'<body name="b{i}"><joint name="{n}"/>' for i, n in enumerate(names))
    path = tmp_path / name
    path.write_text(f'<mujoco><worldbody><body name="pelvis"><freejoint/>{joints}{"</body>" * len(names)}'
                    "</body></worldbody></mujoco>")
    return path


def _configs(rng, T=10):
    pos = rng.normal(size=(T, 3))
    quat = Rotation.from_rotvec(rng.normal(size=(T, 3))).as_quat()  # x,y,z,w
    joints = rng.uniform(-2, 2, size=(T, len(NAMES)))
    return pos, quat, joints


def _assert_same(a: Trajectory, b: Trajectory, atol=1e-12):
    assert a.joint_names == b.joint_names and a.fps == b.fps and a.n_frames == b.n_frames
    np.testing.assert_allclose(a.qpos(), b.qpos(), atol=atol)


class _Evil:
    """Unpickling this would run a shell command."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_gmr_pkl_and_umr_npz_of_the_same_configurations_read_equal(tmp_path, rng):
    pos, quat, joints = _configs(rng)
    gmr = {"fps": 30.0, "root_pos": pos, "root_rot": quat, "dof_pos": joints, "local_body_pos": None,
           "link_body_list": None}
    (tmp_path / "clip.pkl").write_bytes(pickle.dumps(gmr, protocol=4))
    qpos = np.concatenate([pos, xyzw_to_wxyz(quat), joints], axis=1)  # MuJoCo layout, w first
    # UMR stores joint names as an object array, which np.load refuses without allow_pickle
    np.savez_compressed(tmp_path / "clip_umr.npz", qpos=qpos, fps=np.array([30.0], np.float32),
                        frame_ids=np.arange(10, dtype=np.int32), robot_joint_names=np.array(NAMES, dtype=object),
                        robot_name=np.array("toy"), smpl_scale=np.array([0.7]))
    mjcf = _mjcf(tmp_path)
    from_pkl = read_trajectory(tmp_path / "clip.pkl", mjcf=mjcf)
    from_npz = read_trajectory(tmp_path / "clip_umr.npz")
    assert detect_format(tmp_path / "clip.pkl") == "gmr-pkl"
    assert detect_format(tmp_path / "clip_umr.npz") == "umr-npz"
    _assert_same(from_pkl, from_npz)
    np.testing.assert_allclose(from_npz.root_quat_xyzw, quat, atol=1e-12)
    np.testing.assert_array_equal(from_npz.frame_ids, np.arange(10))


def test_holosoma_npz_with_object_columns(tmp_path, rng):
    pos, quat, joints = _configs(rng)
    obj = np.tile([0.5, 0, 0.2, 1, 0, 0, 0], (10, 1))
    qpos = np.concatenate([pos, xyzw_to_wxyz(quat), joints, obj], axis=1)
    np.savez(tmp_path / "h.npz", qpos=qpos, fps=np.array(30), cost=np.zeros(10))
    assert detect_format(tmp_path / "h.npz") == "holosoma-npz"
    with pytest.raises(InputError, match=r"h\.npz.*no joint names.*MJCF"):
        read_trajectory(tmp_path / "h.npz")
    t = read_trajectory(tmp_path / "h.npz", mjcf=_mjcf(tmp_path))
    assert t.joint_names == NAMES
    np.testing.assert_allclose(t.qpos(), np.concatenate([pos, quat, joints], axis=1), atol=1e-12)
    with pytest.raises(InputError, match="hinge/slide joints"):
        read_trajectory(tmp_path / "h.npz", mjcf=_mjcf(tmp_path, NAMES[:3], "short.xml"))


def test_shared_gmr_pkl_and_npz_agree(shared_data, tmp_path):
    folder = shared_data / "gmr"
    npz = read_trajectory(folder / "cmu_131_01_g1_h1.75.npz")
    assert npz.n_frames == 249 and npz.n_joints == 29 and npz.fps == 30.0
    mjcf = _mjcf(tmp_path, npz.joint_names, "g1_order.xml")
    pkl = read_trajectory(folder / "cmu_131_01_g1_h1.75.pkl", mjcf=mjcf)
    _assert_same(pkl, npz, atol=1e-9)
    # the npz stores w first (root_quat_order 'wxyz'); the reader returns x,y,z,w
    raw = np.load(folder / "cmu_131_01_g1_h1.75.npz")["qpos"]
    np.testing.assert_allclose(npz.root_quat_xyzw[0], raw[0, [4, 5, 6, 3]], atol=0)


def test_restricted_unpickler_refuses_code(tmp_path):
    marker = tmp_path / "pwned"
    evil = pickle.dumps({"root_pos": _Evil(marker)})
    (tmp_path / "evil.pkl").write_bytes(evil)
    with pytest.raises(InputError, match=r"evil\.pkl.*refusing to load global (posix|nt)\.system"):
        read_trajectory(tmp_path / "evil.pkl")
    assert not marker.exists()
    with pytest.raises(InputError, match=r"refusing.*Trajectory"):
        safe_pickle_load(pickle.dumps(Trajectory(np.zeros((1, 3)), [[0, 0, 0, 1]], np.zeros((1, 0)), (), 30)))
    # the same attack through an object array inside an npz
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array([_Evil(marker)], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(tmp_path / "evil.npz", "w") as zf:
        zf.writestr("qpos.npy", buf.getvalue())
    with pytest.raises(InputError, match=r"evil\.npz: key 'qpos': unsafe .*refusing"):
        load_npz_safely(tmp_path / "evil.npz")
    assert not marker.exists()


def test_restricted_unpickler_accepts_plain_data():
    data = {"a": [1, 2.5, "x", None, True], "b": (np.arange(3, dtype=np.int32), np.float64(2.0)),
            "c": {1, 2}, "d": np.array(["u", "v"]), "e": b"raw", "f": np.zeros((2, 2), dtype=np.float32)}
    for protocol in (2, 4, 5):
        back = safe_pickle_load(pickle.dumps(data, protocol=protocol))
        assert back["a"] == data["a"] and back["c"] == {1, 2} and back["e"] == b"raw"
        np.testing.assert_array_equal(back["b"][0], data["b"][0])
        assert back["b"][0].dtype == np.int32 and back["b"][1] == 2.0
        np.testing.assert_array_equal(back["d"], data["d"])
        assert back["f"].dtype == np.float32


def test_csv_without_names_needs_an_mjcf(tmp_path, rng):
    pos, quat, joints = _configs(rng)
    np.savetxt(tmp_path / "c.csv", np.concatenate([pos, quat, joints], axis=1), delimiter=",", fmt="%.17g")
    with pytest.raises(InputError, match=r"c\.csv.*no joint names"):
        read_trajectory(tmp_path / "c.csv")
    t = read_trajectory(tmp_path / "c.csv", mjcf=_mjcf(tmp_path), fps=50)
    assert t.joint_names == NAMES and t.fps == 50.0
    np.testing.assert_allclose(t.root_quat_xyzw, quat, atol=1e-15)
    assert read_trajectory(tmp_path / "c.csv", fmt="lafan-csv", mjcf=_mjcf(tmp_path)).fps == 30.0


def test_to_model_order_maps_by_name_and_refuses_mismatches(rng):
    pos, quat, joints = _configs(rng)
    t = Trajectory(pos, quat, joints, NAMES, 30.0, "toy")
    order = ("waist_yaw", "right_knee", "left_hip", "left_knee", "right_hip")
    m = t.to_model_order(order)
    for k, n in enumerate(order):
        np.testing.assert_array_equal(m.joints[:, k], joints[:, NAMES.index(n)])
    with pytest.raises(InputError, match=r"\['neck'\].*missing"):
        t.to_model_order(order + ("neck",))
    with pytest.raises(InputError, match=r"\['waist_yaw'\].*not in the requested order"):
        t.to_model_order(order[1:])
    with pytest.raises(InputError, match="no joint names"):
        Trajectory(pos, quat, joints, None, 30.0, "toy").to_model_order(order)


def test_bad_inputs_are_input_errors(tmp_path, rng):
    pos, quat, joints = _configs(rng)
    with pytest.raises(InputError, match="norm"):
        Trajectory(pos, quat * 2, joints, NAMES, 30.0, "toy")
    np.savez(tmp_path / "other.npz", something=np.zeros(3))
    with pytest.raises(InputError, match=r"other\.npz.*not a known trajectory layout"):
        read_trajectory(tmp_path / "other.npz")
    (tmp_path / "list.pkl").write_bytes(pickle.dumps([1, 2, 3]))
    with pytest.raises(InputError, match="expected GMR's dict"):
        read_trajectory(tmp_path / "list.pkl")
    (tmp_path / "junk.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(InputError, match=r"junk\.csv"):
        read_trajectory(tmp_path / "junk.csv")
    with pytest.raises(InputError, match="unknown trajectory format"):
        read_trajectory(tmp_path / "junk.csv", fmt="bvh")
    with pytest.raises(InputError, match="not found"):
        read_trajectory(tmp_path / "nothing.npz")


def test_trainer_motion_npz_full_qpos_and_root_body(tmp_path, rng):
    pos, quat, joints = _configs(rng)
    qpos = np.concatenate([pos, xyzw_to_wxyz(quat), joints], axis=1)
    bodies_pos = np.stack([pos, pos + 0.1], axis=1)
    bodies_quat = np.stack([xyzw_to_wxyz(quat), np.tile([1.0, 0, 0, 0], (10, 1))], axis=1)
    common = dict(fps=np.array(50), body_pos_w=bodies_pos, body_quat_w=bodies_quat,
                  body_names=np.array(["pelvis", "torso"]), joint_names=np.array(NAMES))
    np.savez(tmp_path / "holo.npz", joint_pos=qpos, **common)  # holosoma: joint_pos is the full qpos
    np.savez(tmp_path / "bm.npz", joint_pos=joints, **common)  # BeyondMimic-style: joints only
    expected = np.concatenate([pos, quat, joints], axis=1)
    for name in ("holo.npz", "bm.npz"):
        assert detect_format(tmp_path / name) == "motion-npz"
        t = read_trajectory(tmp_path / name)
        assert t.joint_names == NAMES and t.fps == 50.0
        np.testing.assert_allclose(t.qpos(), expected, atol=1e-12)
    np.savez(tmp_path / "nonames.npz", joint_pos=joints, fps=np.array(50), body_pos_w=bodies_pos,
             body_quat_w=bodies_quat)
    with pytest.raises(InputError, match=r"nonames\.npz.*'joint_names'"):
        read_trajectory(tmp_path / "nonames.npz", mjcf=_mjcf(tmp_path))
