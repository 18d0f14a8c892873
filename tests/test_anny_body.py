"""Tests of the Anny body source: compact cache, numpy skinning against Anny, frames, segments.

The one-time Anny build (about a minute, once per machine) happens in the session fixture.
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from umr_pin.sources import segments
from umr_pin.sources.anny_body import AnnyBody, anny_surface_motion

pytest.importorskip("anny")


@pytest.fixture(scope="session")
def body() -> AnnyBody:
    return AnnyBody.load()


def _random_local(body: AnnyBody, n: int, rng: np.random.Generator, scale: float = 0.6) -> np.ndarray:
    rv = rng.normal(scale=scale / np.sqrt(3), size=(n, body.n_bones, 3))
    return Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(n, body.n_bones, 3, 3)


def test_cached_load_is_fast_and_needs_no_anny(body):
    code = ("import sys, time; from umr_pin.sources.anny_body import AnnyBody; t = time.perf_counter(); "
            "b = AnnyBody.load(); dt = time.perf_counter() - t; "
            "print(dt, 'anny' in sys.modules, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert float(out[0]) < 1.0
    assert out[1] == "False" and out[2] == "False"
    t = time.perf_counter()
    again = AnnyBody.load(body.phenotype)
    assert time.perf_counter() - t < 1.0
    np.testing.assert_array_equal(again.template, body.template)
    with pytest.raises(Exception, match="not a bone"):
        body.bone_index("LeftWing")


def test_numpy_skinning_equals_anny(body, rng):
    """Our LBS from the cache equals Anny's own posed vertices (world parameterization) to 1e-5 m."""
    import torch

    from umr_pin.sources.anny_body import _anny_model

    L = _random_local(body, 3, rng)
    root = body.rest_world[0, :3, 3] + rng.normal(scale=0.3, size=(3, 3))
    G = body.forward_kinematics(L, root)
    ours = body.pose(G)
    C_inv = np.linalg.inv(body.anny_to_world)
    with _anny_model() as model:
        W = torch.as_tensor(C_inv @ G, dtype=model.dtype)
        with torch.no_grad():
            out = model(pose_parameters=W, phenotype_kwargs=dict(body.phenotype), pose_parameterization="world")
    theirs = out["vertices"].numpy() @ body.anny_to_world[:3, :3].T + body.anny_to_world[:3, 3]
    assert np.abs(ours - theirs).max() < 1e-5
    assert np.abs(ours - body.template).max() > 0.1  # the poses are not trivial


def test_template_frame_and_rest(body):
    t = body.template
    assert t.shape == (13718, 3) and body.faces.shape == (27420, 3)
    assert abs(t[:, 2].min()) < 1e-12
    np.testing.assert_allclose(body.pose(body.rest_world[None])[0], t, atol=1e-12)
    head = body.rest_world[:, :3, 3]
    idx = body.bone_index
    # facing +x: toes ahead of the ankles; left on +y; T-pose arms horizontal along y
    assert head[idx("LeftToeBase"), 0] > head[idx("LeftFoot"), 0] + 0.05
    assert head[idx("LeftHand"), 1] > 0.5 and head[idx("RightHand"), 1] < -0.5
    arm = head[idx("LeftHand")] - head[idx("LeftArm")]
    assert abs(arm[2]) / np.linalg.norm(arm) < 0.1
    assert 1.5 < body.height < 1.8
    # a closed surface with outward (counter-clockwise) faces
    import trimesh

    mesh = trimesh.Trimesh(t, body.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and 0.03 < mesh.volume < 0.12
    # the weights are a partition of unity
    np.testing.assert_allclose(np.asarray(body.weights.sum(axis=1)).ravel(), 1.0, atol=1e-9)


def test_forward_kinematics_definition(body, rng):
    """dR_b = dR_parent L_b, bone lengths preserved, root head at root_translation."""
    L = _random_local(body, 4, rng)
    root = rng.normal(size=(4, 3))
    G = body.forward_kinematics(L, root)
    dR = body.world_rotation_changes(G)
    for b, p in enumerate(body.parents):
        expect = L[:, b] if p < 0 else dR[:, p] @ L[:, b]
        np.testing.assert_allclose(dR[:, b], expect, atol=1e-12)
    np.testing.assert_allclose(G[:, 0, :3, 3], root)
    rest_h = body.rest_world[:, :3, 3]
    h = G[..., :3, 3]
    for b, p in enumerate(body.parents[1:], start=1):
        np.testing.assert_allclose(np.linalg.norm(h[:, b] - h[:, p], axis=-1),
                                   np.linalg.norm(rest_h[b] - rest_h[p]), atol=1e-12)
    # Rx(-90 deg) in world-aligned axes takes the left arm from +y (T-pose) down to -z
    L0, p0 = body.rest_local()
    L0[0, body.bone_index("LeftArm")] = Rotation.from_euler("x", -90, degrees=True).as_matrix()
    j = body.joint_positions(L0, p0)[0]
    d = j[body.bone_index("LeftForeArm")] - j[body.bone_index("LeftArm")]
    assert d[2] < -0.9 * np.linalg.norm(d)


def test_vertex_subsets_and_hull_vertices(body, rng):
    L = _random_local(body, 6, rng)
    root = rng.normal(size=(6, 3))
    full = body.pose_local(L, root)
    ids = body.hull_vertex_ids()
    np.testing.assert_allclose(body.pose_local(L, root, vertex_ids=ids), full[:, ids], atol=1e-12)
    assert len(ids) < 0.3 * len(body.template)
    err = full[:, ids, 2].min(axis=1) - full[..., 2].min(axis=1)
    assert (err >= 0).all() and err.max() < 0.005


def test_segments_non_empty_and_mirrored(body):
    labels = body.segment_labels()
    counts = np.bincount(labels, minlength=len(segments.SEGMENTS))
    assert (counts > 0).all(), dict(zip(segments.SEGMENTS, counts))
    for name in segments.SEGMENTS:
        twin = segments.mirror(name)
        a, b = counts[segments.INDEX[name]], counts[segments.INDEX[twin]]
        assert abs(a - b) <= 0.05 * max(a, b), (name, a, b)
    # left segments lie on +y in the T-pose
    assert body.template[labels == segments.INDEX["leftHand"], 1].min() > 0.5
    assert body.template[labels == segments.INDEX["rightFoot"], 1].max() < 0.0


def test_surface_motion_chunked_equals_whole(body, rng):
    L = _random_local(body, 7, rng, scale=0.3)
    root = np.tile(body.rest_world[0, :3, 3], (7, 1)) + rng.normal(scale=0.1, size=(7, 3))
    motion = anny_surface_motion(body, L, root, fps=30.0, provenance={"format": "test"})
    whole = motion.vertices(np.arange(7))
    chunked = np.concatenate([v for _, v in motion.chunks(chunk_size=3)])
    np.testing.assert_allclose(chunked, whole, atol=1e-12)
    np.testing.assert_allclose(whole, body.pose_local(L, root), atol=1e-12)
    assert motion.provenance["body_model"] == "anny" and motion.segments is not None
    np.testing.assert_allclose(motion.joints([2])[0], body.joint_positions(L[2:3], root[2:3])[0])
    # posing a vertex subset (what Stage II reads) equals indexing the whole mesh, also on a frame view
    vids = np.sort(rng.choice(len(body.template), 500, replace=False))
    np.testing.assert_allclose(motion.vertices([1, 4], vids), whole[[1, 4]][:, vids], atol=1e-12)
    view = motion.with_frames([4, 1])
    np.testing.assert_allclose(view.vertices([0], vids), whole[[4]][:, vids], atol=1e-12)
    assert np.array_equal(motion.lowest_candidates(), body.hull_vertex_ids())
    with pytest.raises(IndexError):
        motion.vertices([0], [len(body.template)])


def test_bad_phenotype_and_bone_names_raise():
    from umr_pin.errors import InputError

    with pytest.raises(InputError, match="stature"):
        AnnyBody.load({"stature": 0.5})
    with pytest.raises(InputError, match="outside"):
        AnnyBody.load({"height": 1.5})
    with pytest.raises(InputError, match="outside the Anny range"):
        AnnyBody.for_height(2.6, cache=False)


def test_for_height_fits_the_template(body):
    tall = AnnyBody.for_height(1.85, cache=False)
    assert abs(tall.height - 1.85) < 1e-3
    assert tall.phenotype["height"] > body.phenotype["height"]
    assert tall.template.shape == body.template.shape
