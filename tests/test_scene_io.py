"""Scene input: meshes and pose files round-trip, bad input names file and line, scaling, convex parts, samples."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from umr_pin.conventions import quat_xyzw_to_matrix
from umr_pin.errors import InputError
from umr_pin.scene import (
    Scene,
    SceneObject,
    box_mesh,
    convex_parts,
    identity_poses,
    load_mesh,
    load_poses,
    load_scene,
    sample_scene,
    with_convex_parts,
)


def _poses(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return np.concatenate([rng.normal(size=(n, 3)), q], axis=1)


def _write_csv(path, P, header=True):
    lines = ["px,py,pz,qx,qy,qz,qw"] if header else []
    lines += [",".join(f"{x:.17g}" for x in row) for row in P]
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("suffix", [".obj", ".stl", ".ply"])
def test_mesh_formats_round_trip(tmp_path, suffix):
    m = trimesh.creation.box(extents=[0.4, 0.6, 0.2])
    path = tmp_path / f"box{suffix}"
    m.export(path)
    v, f = load_mesh(path)
    back = trimesh.Trimesh(v, f)
    assert back.volume == pytest.approx(0.4 * 0.6 * 0.2, rel=1e-6)
    np.testing.assert_allclose(back.bounds, m.bounds, atol=1e-6)
    v_y, _ = load_mesh(path, up="y")  # y-up file: its +y becomes +z
    np.testing.assert_allclose(np.ptp(v_y, axis=0), [0.4, 0.2, 0.6], atol=1e-6)


def test_mesh_errors_name_the_file(tmp_path):
    with pytest.raises(InputError, match="nope.obj"):
        load_mesh(tmp_path / "nope.obj")
    bad = tmp_path / "box.dae"
    bad.write_text("x")
    with pytest.raises(InputError, match="box.dae"):
        load_mesh(bad)


def test_csv_and_npz_poses_round_trip(tmp_path, rng):
    P = _poses(rng, 5)
    _write_csv(tmp_path / "p.csv", P)
    np.testing.assert_allclose(load_poses(tmp_path / "p.csv"), P, atol=1e-15)
    _write_csv(tmp_path / "q.csv", P, header=False)
    np.testing.assert_allclose(load_poses(tmp_path / "q.csv"), P, atol=1e-15)
    np.savez(tmp_path / "p.npz", poses=P)
    np.testing.assert_allclose(load_poses(tmp_path / "p.npz"), P)
    np.savez(tmp_path / "s.npz", position=P[:, :3], quaternion=P[:, 3:])
    np.testing.assert_allclose(load_poses(tmp_path / "s.npz"), P)


@pytest.mark.parametrize("kind, pattern", [
    ("columns", r"p\.csv: line 4 has 6 columns"),
    ("nan", r"p\.csv: line 4 holds NaN"),
    ("quat", r"p\.csv: line 4 has a quaternion of norm"),
    ("text", r"p\.csv: line 4 holds a value that is not a number"),
])
def test_bad_csv_names_file_and_line(tmp_path, rng, kind, pattern):
    P = _poses(rng, 4)
    _write_csv(tmp_path / "p.csv", P)
    lines = (tmp_path / "p.csv").read_text().splitlines()
    row = lines[3].split(",")  # the third pose row is file line 4 (after the header)
    if kind == "columns":
        row = row[:6]
    elif kind == "nan":
        row[1] = "nan"
    elif kind == "quat":
        row[3:7] = ["0.5", "0.5", "0.5", "0.9"]
    else:
        row[2] = "abc"
    lines[3] = ",".join(row)
    (tmp_path / "p.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=pattern):
        load_poses(tmp_path / "p.csv")


def test_missing_pose_file_and_frame_count(tmp_path, rng):
    with pytest.raises(InputError, match="gone.csv"):
        load_poses(tmp_path / "gone.csv")
    trimesh.creation.box(extents=[0.3, 0.3, 0.3]).export(tmp_path / "cube.obj")
    _write_csv(tmp_path / "p.csv", _poses(rng, 4))
    with pytest.raises(InputError, match="4 pose rows but the motion has 5"):
        load_scene(objects=((tmp_path / "cube.obj", tmp_path / "p.csv"),), n_frames=5)
    scene = load_scene((tmp_path / "cube.obj",), ((tmp_path / "cube.obj", tmp_path / "p.csv"),), n_frames=4)
    assert [o.name for o in scene.objects] == ["cube", "cube_2"]
    assert scene.objects[0].static and not scene.objects[1].static and scene.objects[1].held
    assert scene.n_frames == 4


def test_scaling_matches_the_target_map(rng):
    v, f = box_mesh([0.4, 0.6, 0.2])
    P = _poses(rng, 3)
    obj = SceneObject("box", v, f, P)
    c, s = np.array([0.3, -0.2, 0.0]), 0.7
    scaled = Scene((obj,)).scaled(s, c).objects[0]
    for t in range(3):
        # the scaled object's world vertices are the scaled world vertices (x -> c + s (x - c))
        np.testing.assert_allclose(scaled.world_vertices(t), c + s * (obj.world_vertices(t) - c), atol=1e-12)
    R, _p = obj.pose(1)
    np.testing.assert_allclose(R, quat_xyzw_to_matrix(P[1, 3:]))


def _l_shape():
    a = trimesh.creation.box(extents=[1.0, 0.4, 0.2], transform=trimesh.transformations.translation_matrix([0.5, 0.2, 0.1]))
    b = trimesh.creation.box(extents=[0.2, 0.4, 1.0], transform=trimesh.transformations.translation_matrix([0.1, 0.2, 0.5]))
    return trimesh.boolean.union([a, b])


def test_concave_mesh_splits_into_convex_parts():
    from umr_pin.scene import available_method

    if available_method() == "hull":
        pytest.skip("no convex decomposition installed (pip install coacd, or vhacdx)")
    m = _l_shape()
    parts = convex_parts(m.vertices, m.faces, name="L")
    assert len(parts) >= 2
    hulls = [trimesh.convex.convex_hull(p) for p in parts]
    inside = np.array([[0.6, 0.2, 0.1], [0.1, 0.2, 0.8]])  # in the two arms
    hollow = np.array([[0.45, 0.2, 0.45]])  # in the L's empty corner, inside its convex hull
    assert m.convex_hull.contains(hollow).all()
    for x in inside:
        assert any(h.contains([x])[0] for h in hulls)
    assert not any(h.contains(hollow)[0] for h in hulls)
    box_parts = convex_parts(*box_mesh([0.3, 0.3, 0.3]))
    assert len(box_parts) == 1 and len(box_parts[0]) == 8  # convex: its own hull
    scene = with_convex_parts(Scene((SceneObject("L", m.vertices, m.faces),)))
    assert len(scene.objects[0].parts) == len(parts)


def test_samples_lie_on_the_moving_surface_area_weighted(rng):
    v, f = box_mesh([1.0, 0.5, 0.1])  # faces: 0.5 (z), 0.1 (y), 0.05 (x) m^2 per side
    P = _poses(rng, 2)
    pts = sample_scene(Scene((SceneObject("plate", v, f, P),)), count=1024)
    assert len(pts) == 1024
    m = trimesh.Trimesh(v, f)
    _, dist, _ = trimesh.proximity.closest_point(m, pts.local)
    assert dist.max() < 1e-9
    on_top = np.abs(np.abs(pts.local[:, 2]) - 0.05) < 1e-9
    assert 0.5 * 2 / 1.3 - 0.08 < on_top.mean() < 0.5 * 2 / 1.3 + 0.08  # share of the area
    R, p = SceneObject("plate", v, f, P).pose(1)
    np.testing.assert_allclose(pts.world(1), pts.local @ R.T + p, atol=1e-12)


def test_bad_objects_are_refused():
    v, f = box_mesh([0.3, 0.3, 0.3])
    P = identity_poses(2)
    P[1, 3:] = [0.0, 0.0, 0.0, 2.0]
    with pytest.raises(InputError, match="box: line 2 has a quaternion"):
        SceneObject("box", v, f, P)
    with pytest.raises(InputError, match="different numbers of frames"):
        Scene((SceneObject("a", v, f, identity_poses(2)), SceneObject("b", v, f, identity_poses(3))))
