"""SMPL-X source: LBS known answers on a synthetic model, file formats, world frame, errors."""

from __future__ import annotations

import logging
import os
import pickle

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from synthetic_smplx import (
    N_POSE,
    box_owner,
    make_model,
    make_motion,
    save_npz,
    save_pkl,
    zup_to_yup_motion,
)

from umr_pin.errors import InputError
from umr_pin.sources import smplx as sx
from umr_pin.sources.segments import INDEX


@pytest.fixture(scope="module")
def arrays():
    return make_model()


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory, arrays):
    d = tmp_path_factory.mktemp("smplx_model")
    save_npz(d / "SMPLX_NEUTRAL.npz", arrays)
    return d


@pytest.fixture(scope="module")
def model(model_dir):
    return sx.SmplxModel.load(model_dir)


def _subtree(j: int) -> np.ndarray:
    inside = np.zeros(sx.N_JOINTS, dtype=bool)
    inside[j] = True
    for k in range(j + 1, sx.N_JOINTS):
        inside[k] = inside[sx.PARENTS[k]]
    return inside


def _zero_pose(n: int = 1):
    return {"global_orient": np.zeros((n, 3)), "body_pose": np.zeros((n, 63)), "hand_pose": np.zeros((n, 90)),
            "jaw_pose": np.zeros((n, 3)), "eye_pose": np.zeros((n, 6))}


def test_zero_pose_is_template_plus_shape_blend(model, arrays, rng):
    betas = rng.normal(size=16)
    verts, joints = model.forward(**_zero_pose(), betas=betas, transl=np.array([[0.1, 0.2, 0.3]]))
    expected = arrays["v_template"] + np.einsum("vcs,s->vc", arrays["shapedirs"][:, :, :16], betas)
    np.testing.assert_allclose(verts[0], expected + [0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(joints[0], arrays["J_regressor"] @ expected + [0.1, 0.2, 0.3], atol=1e-12)
    assert model.n_betas == 300 and model.n_expression == 10  # 310 columns: 300 shape + 10 expression


def test_single_joint_rotation_moves_only_its_weighted_vertices(tmp_path, rng):
    arrays = make_model(pose_scale=0.0)
    model = sx.SmplxModel.load(save_npz(tmp_path / "SMPLX_NEUTRAL.npz", arrays))
    elbow = sx.JOINT_NAMES.index("left_elbow")
    rotvec = np.array([0.3, -0.7, 0.4])
    pose = _zero_pose()
    pose["body_pose"][0, 3 * (elbow - 1):3 * elbow] = rotvec
    verts, joints = model.forward(**pose)
    rest, rest_j = model.forward(**_zero_pose())
    R = Rotation.from_rotvec(rotvec).as_matrix()
    centre = rest_j[0, elbow]
    w = arrays["weights"][:, _subtree(elbow)].sum(axis=1)
    rotated = (rest[0] - centre) @ R.T + centre
    np.testing.assert_allclose(verts[0], w[:, None] * rotated + (1 - w[:, None]) * rest[0], atol=1e-12)
    assert np.array_equal(verts[0][w == 0], rest[0][w == 0])
    assert np.abs(verts[0][w > 0] - rest[0][w > 0]).max() > 0.05
    sub = _subtree(elbow)
    np.testing.assert_allclose(joints[0][sub], (rest_j[0][sub] - centre) @ R.T + centre, atol=1e-12)
    np.testing.assert_array_equal(joints[0][~sub], rest_j[0][~sub])


def test_pose_blend_shapes_known_answer(model, arrays):
    eye = sx.JOINT_NAMES.index("left_eye_smplhf")
    rotvec = np.array([0.2, 0.5, -0.1])
    pose = _zero_pose()
    pose["eye_pose"][0, :3] = rotvec
    verts, _ = model.forward(**pose)
    feature = np.zeros(N_POSE)
    feature[9 * (eye - 1):9 * eye] = (Rotation.from_rotvec(rotvec).as_matrix() - np.eye(3)).reshape(-1)
    expected = arrays["v_template"] + np.einsum("vcp,p->vc", arrays["posedirs"], feature)
    still = arrays["weights"][:, eye] == 0
    np.testing.assert_allclose(verts[0][still], expected[still], atol=1e-12)
    assert np.abs(expected - arrays["v_template"]).max() > 1e-4  # the blend shape does move them


def test_python2_pkl_and_npz_give_the_same_body(tmp_path, model, arrays, rng):
    pkl = sx.SmplxModel.load(save_pkl(tmp_path / "SMPLX_NEUTRAL.pkl", arrays))
    assert hasattr(pkl.J_regressor, "tocsr") and pkl.parents[0] == -1
    n = 3
    args = {"global_orient": rng.normal(size=(n, 3)), "body_pose": rng.normal(0, 0.3, (n, 63)),
            "hand_pose": rng.normal(0, 0.3, (n, 90)), "jaw_pose": rng.normal(0, 0.1, (n, 3)),
            "eye_pose": rng.normal(0, 0.1, (n, 6)), "betas": rng.normal(size=10),
            "transl": rng.normal(size=(n, 3)), "expression": rng.normal(size=(n, 10))}
    v1, j1 = model.forward(**args)
    v2, j2 = pkl.forward(**args)
    np.testing.assert_allclose(v1, v2, atol=1e-12)
    np.testing.assert_allclose(j1, j2, atol=1e-12)
    # expression changes the face only through its blend shapes
    v3, _ = model.forward(**{**args, "expression": None})
    assert np.abs(v3 - v1).max() > 1e-3


def test_heights_are_the_posed_vertices_along_an_axis(model, rng):
    n = 40  # crosses SKIN_BATCH
    pose = rng.normal(0, 0.3, (n, 55, 3))
    v_shaped, rest = model.shape(rng.normal(size=10))
    transl = rng.normal(size=(n, 3))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    verts, _ = model.pose(pose, v_shaped, rest, transl)
    np.testing.assert_allclose(model.heights(pose, v_shaped, rest, transl, axis), verts @ axis, atol=1e-12)


def _write_motion(path, motion):
    np.savez(path, **motion)
    return path


def test_chunked_posing_equals_all_at_once(tmp_path, model_dir):
    path = _write_motion(tmp_path / "clip.npz", make_motion(n_frames=140))  # > BLEND_BATCH and SKIN_BATCH
    sm = sx.smplx_surface_motion(path, model_dir)
    whole = sm.vertices(np.arange(sm.n_frames))
    chunks = np.concatenate([v for _, v in sm.chunks(chunk_size=7)])
    np.testing.assert_array_equal(whole.shape, (140, sm.n_vertices, 3))
    np.testing.assert_allclose(chunks, whole, atol=1e-12)
    ids = np.array([33, 2, 17])
    np.testing.assert_allclose(sm.vertices(ids), whole[ids], atol=1e-12)


def test_world_frame_floor_and_facing(tmp_path, model_dir):
    path = _write_motion(tmp_path / "clip.npz", make_motion(n_frames=20))
    sm = sx.smplx_surface_motion(path, model_dir)
    verts = sm.vertices(np.arange(sm.n_frames))
    assert abs(verts[..., 2].min()) < 1e-12
    assert abs(sm.template[:, 2].min()) < 1e-12
    owner = box_owner()
    for v in (sm.template, verts[0]):
        left = v[owner == 1].mean(0) - v[owner == 2].mean(0)  # left hip - right hip: body left
        up = v[owner == 15].mean(0) - v[owner == 0].mean(0)  # head - pelvis
        assert left[1] / np.linalg.norm(left) > 0.95
        assert up[2] / np.linalg.norm(up) > 0.9
        forward = np.cross(left, up)[:2]  # heading on the floor
        assert forward[0] / np.linalg.norm(forward) > 0.99
    joints = sm.joints([0])
    np.testing.assert_allclose(joints[0, 0, :2], 0.0, atol=1e-12)  # frame-0 pelvis above the origin
    assert sm.fps == 60.0 and sm.joint_names[20] == "left_wrist"


def test_yup_and_zup_inputs_give_the_same_world_surface(tmp_path, model, model_dir):
    motion = make_motion(n_frames=10)
    _, rest_joints = model.shape(motion["betas"])
    yup = zup_to_yup_motion(motion, rest_joints[0])
    no_key = {k: v for k, v in yup.items() if k != "output_up"}
    z = sx.smplx_surface_motion(_write_motion(tmp_path / "z.npz", motion), model_dir)
    y = sx.smplx_surface_motion(_write_motion(tmp_path / "y.npz", yup), model_dir)
    d = sx.smplx_surface_motion(_write_motion(tmp_path / "d.npz", no_key), model_dir)
    ids = np.arange(10)
    np.testing.assert_allclose(y.vertices(ids), z.vertices(ids), atol=1e-9)
    np.testing.assert_allclose(d.vertices(ids), z.vertices(ids), atol=1e-9)
    assert (z.provenance["up"], y.provenance["up"], d.provenance["up_source"]) == ("z", "y", "detected")
    wrong = sx.smplx_surface_motion(tmp_path / "y.npz", model_dir, up="z")  # the override wins
    assert wrong.provenance["up_source"] == "argument"
    assert np.abs(wrong.vertices(ids) - z.vertices(ids)).max() > 0.1


def test_hand_poses_are_used(tmp_path, model_dir):
    motion = make_motion(n_frames=4)
    flat = dict(motion, poses=motion["poses"].copy())
    flat["poses"][:, 75:] = 0.0
    a = sx.smplx_surface_motion(_write_motion(tmp_path / "a.npz", motion), model_dir)
    b = sx.smplx_surface_motion(_write_motion(tmp_path / "b.npz", flat), model_dir)
    hand = box_owner() >= 25
    delta = np.linalg.norm(a.vertices(range(4)) - b.vertices(range(4)), axis=-1)
    assert delta[:, hand].max() > 0.01
    assert a.provenance["hands"] == "motion"


def test_split_keys_and_pca_hands(tmp_path, model, model_dir, rng):
    motion = make_motion(n_frames=5)
    coeffs = rng.normal(size=(5, 12))
    full = motion["poses"].copy()
    full[:, 75:] = model.hands_from_pca(coeffs).reshape(5, -1)
    split = {"root_orient": full[:, :3], "pose_body": full[:, 3:66], "pose_jaw": full[:, 66:69],
             "pose_eye": full[:, 69:75], "pose_hand": coeffs, "trans": motion["trans"],
             "betas": motion["betas"], "mocap_framerate": np.array(60.0), "output_up": np.array("z")}
    a = sx.smplx_surface_motion(_write_motion(tmp_path / "split.npz", split), model_dir)
    b = sx.smplx_surface_motion(_write_motion(tmp_path / "full.npz", dict(motion, poses=full)), model_dir)
    np.testing.assert_allclose(a.vertices(range(5)), b.vertices(range(5)), atol=1e-12)
    left = coeffs[:, :6] @ model.hands_components[0, :6]
    np.testing.assert_allclose(full[:, 75:120], left, atol=1e-12)


def test_betas_beyond_ten_are_used(tmp_path, model_dir):
    motion = make_motion(n_frames=2)
    short = dict(motion, betas=motion["betas"][:10])
    a = sx.smplx_surface_motion(_write_motion(tmp_path / "a.npz", motion), model_dir)
    b = sx.smplx_surface_motion(_write_motion(tmp_path / "b.npz", short), model_dir)
    assert np.abs(a.template - b.template).max() > 1e-3
    assert len(a.provenance["betas"]) == 300


def test_betas_truncated_to_a_legacy_model_are_logged(tmp_path, caplog):
    legacy = sx.SmplxModel.load(save_npz(tmp_path / "SMPLX_NEUTRAL.npz", make_model(n_shape_columns=20)))
    assert legacy.n_betas == 10 and legacy.n_expression == 10
    with caplog.at_level(logging.WARNING, logger="umr_pin.sources.smplx"):
        v, _ = legacy.shape(np.arange(1.0, 17.0))
    assert "16 betas" in caplog.text
    np.testing.assert_allclose(v, legacy.shape(np.arange(1.0, 11.0))[0])


def test_segments_follow_the_skinning(tmp_path, model_dir):
    sm = sx.smplx_surface_motion(_write_motion(tmp_path / "clip.npz", make_motion(n_frames=2)), model_dir)
    owner = box_owner()
    seg = sm.segments
    assert set(seg[owner == 0]) == {INDEX["hips"]}
    assert set(seg[owner == 18]) == {INDEX["leftForeArm"]}
    assert set(seg[owner == 22]) == {INDEX["head"]}
    assert set(seg[owner == 52]) == {INDEX["rightHand"]}
    assert set(seg[owner == 11]) == {INDEX["rightFoot"]}
    assert set(seg[owner == 16]) <= {INDEX["leftArm"], INDEX["leftUpperArm"]}
    assert INDEX["leftUpperArm"] in set(seg)


def test_gender_picks_the_model_file(tmp_path, arrays):
    male = dict(arrays, v_template=arrays["v_template"] * 1.1)
    save_npz(tmp_path / "SMPLX_NEUTRAL.npz", arrays)
    save_npz(tmp_path / "SMPLX_MALE.npz", male)
    motion = dict(make_motion(n_frames=2), gender=np.array("male"))
    path = _write_motion(tmp_path / "m.npz", motion)
    assert sx.smplx_surface_motion(path, tmp_path).provenance["gender"] == "male"
    assert sx.smplx_surface_motion(path, tmp_path, gender="neutral").provenance["gender"] == "neutral"
    with pytest.raises(InputError, match="SMPLX_FEMALE.npz"):
        sx.smplx_surface_motion(path, tmp_path, gender="female")


def test_missing_model_names_the_file_and_where_to_get_it(tmp_path):
    for where in (tmp_path, tmp_path / "nope.npz"):
        with pytest.raises(InputError) as err:
            sx.SmplxModel.load(where)
        msg = str(err.value)
        assert "SMPLX_NEUTRAL.npz" in msg and sx.SMPLX_URL in msg and "--smplx-model" in msg


def test_missing_model_key_is_named(tmp_path, arrays):
    path = save_npz(tmp_path / "SMPLX_NEUTRAL.npz", {k: v for k, v in arrays.items() if k != "weights"})
    with pytest.raises(InputError, match=r"SMPLX_NEUTRAL\.npz has no key 'weights'"):
        sx.SmplxModel.load(path)
    bad = save_npz(tmp_path / "b.npz", dict(arrays, posedirs=arrays["posedirs"][:, :, :10]))
    with pytest.raises(InputError, match="'posedirs' must be"):
        sx.SmplxModel.load(bad)


def test_bad_motion_files_are_named(tmp_path, model_dir, caplog):
    motion = make_motion(n_frames=3)
    cases = {
        "no_trans": ({k: v for k, v in motion.items() if k != "trans"}, r"no_trans\.npz has no key 'trans'"),
        "no_pose": ({k: v for k, v in motion.items() if k != "poses"}, "'poses', 'pose_aa'"),
        "shape": (dict(motion, poses=motion["poses"][:, :100]), r"'poses' must be \(T, 165\)"),
        "nan": (dict(motion, poses=np.where(np.arange(165) == 7, np.nan, motion["poses"])), "NaN"),
        "empty": (dict(motion, poses=np.zeros((0, 165)), trans=np.zeros((0, 3))), "zero frames"),
        "frames": (dict(motion, trans=motion["trans"][:2]), "'trans' has 2 frames"),
    }
    for name, (data, pattern) in cases.items():
        path = _write_motion(tmp_path / f"{name}.npz", data)
        with pytest.raises(InputError, match=pattern):
            sx.smplx_surface_motion(path, model_dir)
    no_fps = {k: v for k, v in motion.items() if k != "mocap_frame_rate"}
    with caplog.at_level(logging.WARNING, logger="umr_pin.sources.smplx"):
        sm = sx.smplx_surface_motion(_write_motion(tmp_path / "fps.npz", no_fps), model_dir)
    assert sm.fps == sx.DEFAULT_FPS and "assuming 30 fps" in caplog.text


class _Exploit:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_restricted_unpickler_refuses_code(tmp_path):
    marker = tmp_path / "pwned"
    path = tmp_path / "SMPLX_NEUTRAL.pkl"
    path.write_bytes(pickle.dumps({"v_template": _Exploit(marker)}, protocol=2))
    with pytest.raises(InputError, match="refusing to unpickle .*system"):
        sx.SmplxModel.load(path)
    npz = tmp_path / "evil.npz"
    np.savez(npz, v_template=np.array([_Exploit(marker)], dtype=object))
    with pytest.raises(InputError, match="refusing to unpickle"):
        sx.read_npz(npz)
    assert not marker.exists()


def test_chumpy_arrays_are_read_without_chumpy(tmp_path, arrays, monkeypatch):
    import sys
    import types

    fake = types.ModuleType("chumpy.ch")

    class Ch:  # pickles like chumpy: class chumpy.ch.Ch with its value in the state's 'x'
        def __init__(self, x):
            self.x = x

    Ch.__module__, Ch.__qualname__ = "chumpy.ch", "Ch"
    fake.Ch = Ch
    monkeypatch.setitem(sys.modules, "chumpy", types.ModuleType("chumpy"))
    monkeypatch.setitem(sys.modules, "chumpy.ch", fake)
    path = tmp_path / "SMPLX_NEUTRAL.pkl"
    path.write_bytes(pickle.dumps(dict(arrays, shapedirs=Ch(arrays["shapedirs"])), protocol=2))
    monkeypatch.delitem(sys.modules, "chumpy.ch")
    loaded = sx.SmplxModel.load(path)
    np.testing.assert_array_equal(loaded.shapedirs, arrays["shapedirs"][:, :, :300])
