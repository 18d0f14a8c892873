"""Tests of driving the Anny body from a BVH skeleton."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.errors import InputError
from umr_pin.sources import bvh as bvh_io
from umr_pin.sources import segments
from umr_pin.sources.anny_body import AnnyBody
from umr_pin.sources.bvh_drive import (
    DIRECTION_CHILD,
    BvhDriveSettings,
    _leg_length,
    _smallest_rotation,
    bvh_surface_motion,
    drive_arrays,
    rest_alignment,
)
from umr_pin.sources.skeleton_map import map_skeleton

pytest.importorskip("anny")


@pytest.fixture(scope="module")
def body() -> AnnyBody:
    return AnnyBody.load()


def test_smallest_rotation(rng):
    for _ in range(20):
        a, b = rng.normal(size=(2, 3))
        R = _smallest_rotation(a, b)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(R) - 1) < 1e-12
        np.testing.assert_allclose(R @ (a / np.linalg.norm(a)), b / np.linalg.norm(b), atol=1e-12)
        # smallest: the rotation axis is perpendicular to both directions
        axis = Rotation.from_matrix(R).as_rotvec()
        assert abs(axis @ a) < 1e-9 and abs(axis @ b) < 1e-9
    R = _smallest_rotation(np.array([0, 0, 1.0]), np.array([0, 0, -1.0]))
    np.testing.assert_allclose(R @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)


def test_drive_round_trip_on_own_skeleton(body, rng):
    """A 'BVH' that is Anny's own skeleton, turned by a yaw, reproduces Anny's pose turned by it."""
    yaw = Rotation.from_euler("z", 0.7).as_matrix()
    rest = {n: yaw @ body.rest_world[i, :3, 3] for i, n in enumerate(body.bone_names)}
    Q = rest_alignment(body, rest)
    for name in body.bone_names:
        np.testing.assert_allclose(Q[name], yaw, atol=1e-9)
    L = Rotation.from_rotvec(rng.normal(scale=0.3, size=(5 * body.n_bones, 3))).as_matrix()
    L = L.reshape(5, body.n_bones, 3, 3)
    dR = body.world_rotation_changes(body.forward_kinematics(L, np.zeros((5, 3))))
    # the BVH skeleton's world rotations from its (yawed) rest: yaw dR yaw^T
    world = {n: yaw @ dR[:, i] @ yaw.T for i, n in enumerate(body.bone_names)}
    hips = rng.normal(size=(5, 3))
    L2, root = drive_arrays(body, world, hips, Q, root_scale=1.0)
    np.testing.assert_allclose(root, hips)
    j1 = body.joint_positions(L, np.zeros((5, 3))) @ yaw.T
    j2 = body.joint_positions(L2, np.zeros((5, 3)))
    np.testing.assert_allclose(j2, j1, atol=1e-9)


@pytest.fixture(scope="module")
def cmu(shared_data):
    path = shared_data / "bvh" / "cmu_131_01.bvh"
    motion = bvh_surface_motion(path)
    clip = bvh_io.read_bvh(path)
    mapping = map_skeleton(clip.names)
    mpu, up = bvh_io.detect_units(clip, mapping)
    heading = bvh_io.heading_alignment(clip, mapping, up)
    positions, _ = clip.to_world(None, mpu, up, heading)
    ids = np.arange(0, motion.n_frames, 4)  # the 30 fps sample the floor was taken from
    verts = np.concatenate([v for _, v in motion.chunks(ids, chunk_size=64)])
    return motion, clip, mapping, positions, ids, verts


def test_cmu_metadata_and_frame(cmu):
    motion, clip, mapping, _, _, verts = cmu
    assert motion.n_frames == clip.n_frames == 994 and motion.fps == 120.0
    assert motion.provenance["format"] == "bvh" and motion.provenance["skeleton_family"] == mapping.family
    assert abs(verts[..., 2].min()) < 1e-9          # the lowest surface point over the clip is on the floor
    names = motion.joint_names
    j0 = motion.joints([0])[0]
    left = j0[names.index("LeftUpLeg")] - j0[names.index("RightUpLeg")]
    assert left[1] / np.linalg.norm(left) > 0.95     # facing +x at the start
    np.testing.assert_allclose(j0[0, :2], 0.0, atol=1e-9)


def _check_directions(motion, clip, mapping, positions):
    names = motion.joint_names
    frames = np.array([0, 300, 650, 993])
    J = motion.joints(frames)
    src = {c: clip.index(s) for c, s in mapping.canonical_to_source.items()}
    checked = 0
    for bone, child in DIRECTION_CHILD.items():
        d_bvh = positions[frames][:, src[child]] - positions[frames][:, src[bone]]
        if np.linalg.norm(d_bvh, axis=-1).min() < 0.02:
            continue
        d = J[:, names.index(child)] - J[:, names.index(bone)]
        cos = np.sum(d * d_bvh, axis=-1) / np.linalg.norm(d, axis=-1) / np.linalg.norm(d_bvh, axis=-1)
        assert cos.min() > 0.999, bone
        checked += 1
    assert checked >= 18


def test_cmu_bone_directions_follow_the_skeleton(cmu):
    motion, clip, mapping, positions, _, _ = cmu
    _check_directions(motion, clip, mapping, positions)


def test_rest_frame_alignment_also_follows(cmu, shared_data, body):
    _, clip, mapping, positions, _, _ = cmu
    path = shared_data / "bvh" / "cmu_131_01.bvh"
    motion = bvh_surface_motion(path, settings=BvhDriveSettings(rest_frame=200), body=body)
    assert motion.provenance["rest_frame"] == 200
    _check_directions(motion, clip, mapping, positions)
    with pytest.raises(InputError, match="rest_frame"):
        bvh_surface_motion(path, settings=BvhDriveSettings(rest_frame=5000), body=body)


def test_cmu_body_fits_the_legs_and_keeps_foot_contacts(cmu):
    motion, clip, mapping, positions, ids, verts = cmu
    names = motion.joint_names
    src = {c: clip.index(s) for c, s in mapping.canonical_to_source.items()}
    rest = clip.rest_world_positions(motion.provenance["metres_per_unit"], motion.provenance["up_axis"])
    J0 = motion.joints([0])[0]
    anny_leg = _leg_length({n: J0[i] for i, n in enumerate(names)})
    assert abs(anny_leg - _leg_length({c: rest[j] for c, j in src.items()})) < 0.01
    for side, toe in (("left", "LeftToeBase"), ("right", "RightToeBase")):
        foot = np.flatnonzero(motion.segments == segments.INDEX[side + "Foot"])
        toe_xy = positions[ids][:, src[toe], :2]
        stance = np.linalg.norm(np.diff(toe_xy, axis=0), axis=-1) * 30.0 < 0.1   # the skeleton's stance
        assert stance.mean() > 0.3
        z = verts[:, foot, 2]
        lowest = np.argsort(z, axis=1)[:, :30]
        assert np.median(z.min(axis=1)[1:][stance]) < 0.05
        xy = verts[:, foot, :2]
        a = np.take_along_axis(xy[:-1], lowest[:-1, :, None], axis=1)
        b = np.take_along_axis(xy[1:], lowest[:-1, :, None], axis=1)
        slide = np.linalg.norm(b - a, axis=-1).mean(axis=1) * 30.0                # m/s of the sole
        assert np.median(slide[stance]) < 0.1, side


#: CMU "3dsMax-friendly" joint names -> LAFAN1 names (LHipJoint / Neck stay unknown to LAFAN1's table).
_TO_LAFAN = {"lowerback": "Spine", "Chest": "Spine1", "Chest2": "Spine2", "lowerneck": "Neck", "Neck": "NeckTop"}
for _side in ("Left", "Right"):
    _TO_LAFAN.update({f"{_side}Hip": f"{_side}UpLeg", f"{_side}Knee": f"{_side}Leg", f"{_side}Ankle": f"{_side}Foot",
                      f"{_side}Collar": f"{_side}Shoulder", f"{_side}Shoulder": f"{_side}Arm",
                      f"{_side}Elbow": f"{_side}ForeArm", f"{_side}Wrist": f"{_side}Hand"})


def test_other_family_with_unmapped_bones(cmu, shared_data, body, tmp_path):
    """The same clip under LAFAN1 names (hip joints, neck top and fingers unmapped) drives the body
    the same way for every mapped bone; unmapped bones follow their parents."""
    from dataclasses import replace

    _, clip, _, positions, _, _ = cmu
    renamed = replace(clip, names=tuple(_TO_LAFAN.get(n, n) for n in clip.names))
    path = tmp_path / "lafan_named.bvh"
    bvh_io.write_bvh(renamed, path)
    motion = bvh_surface_motion(path, body=body)
    mapping = map_skeleton(bvh_io.read_bvh(path).names)
    assert mapping.family == "lafan1" and "LHipJoint" in mapping.unmapped
    names = motion.joint_names
    J = motion.joints([0, 500])
    src = {c: renamed.index(s) for c, s in mapping.canonical_to_source.items()}
    for bone, child in (("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot"), ("RightArm", "RightForeArm"),
                        ("Spine", "Spine1")):
        d_bvh = positions[[0, 500]][:, src[child]] - positions[[0, 500]][:, src[bone]]
        d = J[:, names.index(child)] - J[:, names.index(bone)]
        cos = np.sum(d * d_bvh, -1) / np.linalg.norm(d, axis=-1) / np.linalg.norm(d_bvh, axis=-1)
        assert cos.min() > 0.999, bone
