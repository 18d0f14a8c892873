"""Tests of umr_pin.correspondence.build: end to end on small shapes, bindings, cache reuse."""

import numpy as np
import pytest
import trimesh

from umr_pin.correspondence import (
    TrainSettings,
    build,
    build_correspondence,
    sample_even,
)
from umr_pin.errors import InputError


@pytest.fixture(scope="module")
def shapes():
    human = trimesh.creation.icosphere(3, radius=0.5).apply_scale([0.5, 0.6, 1.7]).apply_translation([0, 0, 0.85])
    robot = trimesh.creation.icosphere(3, radius=0.5).apply_scale([0.4, 0.7, 1.3]).apply_translation([0, 0, 0.65])
    links = (robot.triangles_center[:, 2] > 0.65).astype(np.int64)
    samples = sample_even(robot.vertices, robot.faces, 256, 9000).points
    return human, robot, links, samples


def _build(shapes, tmp_path, **kw):
    human, robot, links, samples = shapes
    args = {"human_center": [0, 0, 0.85], "settings": TrainSettings(num_points=256, steps=10, geodesic_k=8),
            "cache_path": tmp_path / "corr.npz", "progress": False}
    args.update(kw)
    return build_correspondence(human.vertices, human.faces, robot.vertices, robot.faces, links, samples,
                                [0, 0, 0.65], "robot-hash-1", **args)


def test_end_to_end_bindings(shapes, tmp_path):
    human, robot, links, _ = shapes
    c = _build(shapes, tmp_path)
    assert c.n_slots == 256 and c.human_labels.tolist() == [-1] * 256
    tri = human.vertices[human.faces[c.human_face_ids]]
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", c.human_barycentric, tri), c.human_points, atol=1e-12)
    rtri = robot.vertices[robot.faces[c.robot_face_ids]]
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", c.robot_barycentric, rtri), c.robot_points, atol=1e-9)
    np.testing.assert_array_equal(c.robot_link_ids, links[c.robot_face_ids])
    np.testing.assert_allclose(np.linalg.norm(c.robot_normals, axis=1), 1.0)
    # Slots are ordered: the upper half of the human maps to the upper half of the robot.
    up_h = c.human_points[:, 2] > 0.85
    assert np.mean((c.robot_points[:, 2] > 0.65) == up_h) > 0.9
    assert c.human_height == pytest.approx(np.ptp(human.vertices[:, 2]))


def test_cache_is_reused_only_for_the_same_inputs(shapes, tmp_path, monkeypatch):
    first = _build(shapes, tmp_path)

    def no_training(*a, **k):
        raise AssertionError("training ran although the cache matched")

    monkeypatch.setattr(build, "train_correspondence", no_training)
    again = _build(shapes, tmp_path)
    assert again.key == first.key
    np.testing.assert_array_equal(again.robot_points, first.robot_points)
    with pytest.raises(AssertionError, match="training ran"):
        _build(shapes, tmp_path, human_seed=7)  # another input: the stale file is not used
    with pytest.raises(InputError):
        _build(shapes, tmp_path, human_center=None)
