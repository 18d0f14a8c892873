"""Robot surface: FK agrees with yourdfpy, Jacobians with finite differences, normals point outward,
hidden inner shells are filtered, skeleton fallback for geometry-less robots."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pinocchio as pin
import pytest
import trimesh

from umr_pin.sampling import sample_surface
from umr_pin.robot import RobotModel
from umr_pin.robot.exterior import ray_intersector
from umr_pin.robot.meshes import geometry_mesh
from umr_pin.robot.surface import (
    SOURCES,
    corner_smoothed_normals,
    robot_surface,
)

N = 1024  # enough points for every property; the default 4096 is benchmarked in scripts/bench_robot.py


@pytest.fixture(scope="module")
def g1() -> RobotModel:
    return RobotModel.load("g1")


@pytest.fixture(scope="module")
def g1_surface(g1):
    return robot_surface(g1, n_points=N, seed=3)


@pytest.fixture(scope="module")
def talos() -> RobotModel:
    return RobotModel.load("talos")


@functools.lru_cache(maxsize=64)
def _mesh_file(path: str) -> trimesh.Trimesh:
    return trimesh.load(path, force="mesh", process=False)


def _random_q(robot, rng) -> np.ndarray:
    q = pin.randomConfiguration(robot.model, np.r_[-np.ones(7), np.nan_to_num(robot.lower, neginf=-3.0)],
                                np.r_[np.ones(7), np.nan_to_num(robot.upper, posinf=3.0)])
    q[3:7] /= np.linalg.norm(q[3:7])
    return q


def _raw_mesh(robot, q, model="visual"):
    """All faces (hidden ones included) of the robot's visual meshes, posed at q."""
    data = robot.forward(q)
    V, F, off = [], [], 0
    for g in (robot.visual_model if model == "visual" else robot.collision_model).geometryObjects:
        m = geometry_mesh(g)
        if m is None:
            continue
        M = data.oMi[g.parentJoint]
        V.append(m.vertices @ M.rotation.T + M.translation)
        F.append(m.faces + off)
        off += len(m.vertices)
    return np.concatenate(V), np.concatenate(F)


def test_surface_is_cached_read_only_and_consistent(g1, g1_surface):
    s = g1_surface
    assert robot_surface(g1, n_points=N, seed=3) is s
    assert s.points.shape == (N, 3) and s.local_points.shape == (N, 3)
    assert not s.points.flags.writeable
    np.testing.assert_allclose(np.linalg.norm(s.normals, axis=1), 1.0, atol=1e-12)
    # points lie on their exterior-mesh face at the given barycentric weights
    tri = s.mesh_vertices[s.mesh_faces[s.face_ids]]
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", s.barycentric, tri), s.points, atol=1e-12)
    np.testing.assert_array_equal(s.mesh_joint_ids[s.face_ids], s.joint_ids)
    # re-posing at the sampling configuration reproduces the world points, normals and mesh
    p, n = s.posed(g1, s.q)
    np.testing.assert_allclose(p, s.points, atol=1e-12)
    np.testing.assert_allclose(n, s.normals, atol=1e-12)
    np.testing.assert_allclose(s.mesh_at(g1, s.q), s.mesh_vertices, atol=1e-12)
    # G1 has visual meshes on every link; all 29 joints + the root carry points
    assert set(s.link_sources.values()) == {"visual"}
    assert len(np.unique(s.joint_ids)) >= 25
    # FPS spreads points: no two are closer than a small fraction of the mean spacing
    from scipy.spatial import cKDTree

    d, _ = cKDTree(s.points).query(s.points, k=2)
    assert d[:, 1].min() > 0.2 * d[:, 1].mean()


def test_points_follow_yourdfpy_forward_kinematics(g1, g1_surface, rng):
    """World positions of surface points by Pinocchio FK == yourdfpy FK of the same mesh point (1e-6 m)."""
    yourdfpy = pytest.importorskip("yourdfpy")
    s = g1_surface
    urdf = yourdfpy.URDF.load(str(g1.spec.description), load_meshes=False, build_scene_graph=True,
                              mesh_dir=str(g1.spec.package_dirs[0]))
    q = _random_q(g1, rng)
    urdf.update_cfg({name: float(q[7 + i]) for i, name in enumerate(g1.joint_names)})
    p_pin, _ = s.posed(g1, q)
    data = g1.forward(q)
    root = pin.XYZQUATToSE3(q[:7]).homogeneous
    picked = rng.choice(N, size=24, replace=False)
    checked = 0
    for i in picked:
        geom = g1.visual_model.geometryObjects[int(s.mesh_geometry[s.face_ids[i]])]
        assert SOURCES[s.mesh_sources[s.face_ids[i]]] == "visual"
        link = g1.model.frames[geom.parentFrame].name
        # the point in the mesh file's own frame (undo Pinocchio's joint->geometry placement and scale)
        p_mesh = geom.placement.actInv(s.local_points[i]) / np.asarray(geom.meshScale)
        visuals = urdf.link_map[link].visuals
        k = int(geom.name.rsplit("_", 1)[1])
        origin = visuals[k].origin if visuals[k].origin is not None else np.eye(4)
        T = root @ urdf.get_transform(link, urdf.base_link) @ origin
        p_yourdf = T[:3, :3] @ p_mesh + T[:3, 3]
        np.testing.assert_allclose(p_pin[i], p_yourdf, atol=1e-6)
        # ... and that mesh-frame point is on the mesh file as stored
        mesh_file = _mesh_file(geom.meshPath)
        _, dist, _ = trimesh.proximity.closest_point(mesh_file, p_mesh[None])
        assert dist[0] < 1e-6
        np.testing.assert_allclose(p_pin[i], data.oMi[int(s.joint_ids[i])].act(s.local_points[i]), atol=1e-12)
        checked += 1
    assert checked == 24


def test_point_and_normal_jacobians_match_finite_differences(g1, g1_surface, rng, fd_jacobian):
    s = g1_surface
    q = _random_q(g1, rng)
    idx = rng.choice(N, size=25, replace=False)
    p, Jp, n, Jn = s.jacobians(g1, q, g1.model.createData())
    plus = lambda x, dx: pin.integrate(g1.model, x, dx)
    data = g1.model.createData()
    fp = lambda x: s.posed(g1, x, data)[0][idx]
    fn = lambda x: s.posed(g1, x, data)[1][idx]
    Jp_fd = fd_jacobian(fp, q, plus=plus, ndx=g1.nv).reshape(len(idx), 3, g1.nv)
    Jn_fd = fd_jacobian(fn, q, plus=plus, ndx=g1.nv).reshape(len(idx), 3, g1.nv)
    np.testing.assert_allclose(Jp[idx], Jp_fd, atol=1e-6)
    np.testing.assert_allclose(Jn[idx], Jn_fd, atol=1e-6)
    np.testing.assert_allclose(p[idx], fp(q), atol=1e-12)
    np.testing.assert_allclose(n[idx], fn(q), atol=1e-12)


def _outward_fractions(surface, V, F):
    """(escape, inward): rays from p + 1e-4 n along +n that hit nothing; rays along -n that hit the robot."""
    ri = ray_intersector(V, F)
    out = ri.intersects_first(surface.points + 1e-4 * surface.normals, surface.normals) < 0
    inn = ri.intersects_first(surface.points - 1e-4 * surface.normals, -surface.normals) >= 0
    return out.mean(), inn.mean()


def test_normals_point_outward(g1, g1_surface):
    """Against every raw visual face: a ray into the body (-n) hits it, a ray along +n mostly escapes.

    +n rays that do hit are legitimate: at the T-pose the legs face each other and some links are
    concave; half of the hits are more than 2.5 cm away, only 3.4 % within 5 mm (measured at
    N = 4096: G1 77.6 % escape and 100 % inward hits, Talos and GR1T2 70 % and 99.9 %).
    """
    s = g1_surface
    V, F = _raw_mesh(g1, s.q)
    escape, inward = _outward_fractions(s, V, F)
    assert inward > 0.97, inward
    assert escape > 0.70, escape
    flipped = dataclasses.replace(s, normals=-s.normals)
    escape_f, inward_f = _outward_fractions(flipped, V, F)
    assert escape_f < 0.1 and inward_f < inward


def test_inner_shells_of_talos_are_filtered(talos):
    """Talos' visual meshes carry hidden inner shells: the exterior keeps well under half the area,
    and sampled points see the outside far more often than points sampled on all faces would."""
    s = robot_surface(talos, n_points=N, seed=1)
    assert s.exterior_area / s.raw_area < 0.6
    V, F = _raw_mesh(talos, s.q)
    escape, inward = _outward_fractions(s, V, F)
    # unfiltered area-weighted samples on every raw face, with their (outward-or-not) face normals
    raw = sample_surface(V, F, N, np.random.default_rng(1))
    ri = ray_intersector(V, F)
    tri = V[F[raw.face_ids]]
    nf = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    nf /= np.linalg.norm(nf, axis=1, keepdims=True)
    both = [ri.intersects_first(raw.points + 1e-4 * sgn * nf, sgn * nf) < 0 for sgn in (1.0, -1.0)]
    raw_escape = np.mean(both[0] | both[1])  # best of both sides: an upper bound for unfiltered sampling
    assert escape > 0.6 and inward > 0.97, (escape, inward)
    assert raw_escape < escape - 0.2, (raw_escape, escape)


def test_skeleton_fallback_for_simple_humanoid():
    robot = RobotModel.load("simple_humanoid")
    q = robot.set_root_on_floor(robot.neutral())
    geo = robot.link_geometry
    assert geo.geometry_poor
    # its collision "test" capsule (radius 1 m) and 1-m box are rejected as degenerate
    assert not geo.usable["collision"] and not geo.usable["visual"]
    s = robot_surface(robot, n_points=512, q=q)
    assert set(s.link_sources.values()) == {"skeleton"}
    # capsules of radius 0.035 x skeleton height around the bones: every point is about that far from
    # the nearest bone segment
    data = robot.forward(q)
    dist = []
    for jid, parts in geo.skeleton.items():
        M = data.oMi[jid]
        for part in parts:
            a, b, _r = part.segment
            a, b = M.act(a), M.act(b)
            ab = b - a
            t = np.clip(((s.points - a) @ ab) / max(ab @ ab, 1e-18), 0.0, 1.0)
            dist.append(np.linalg.norm(s.points - (a + t[:, None] * ab), axis=1))
    # (faces straddling the crease where two capsules meet may dip slightly into the neighbour)
    err = np.abs(np.min(dist, axis=0) - geo.radius) / geo.radius
    assert np.mean(err < 0.05) > 0.98 and err.max() < 0.25, (np.mean(err < 0.05), err.max())
    extent = np.ptp(s.points, axis=0)
    assert 1.0 < extent[2] < 1.6  # a 1.2-m skeleton, not the 3-m test capsule


def test_corner_normals_smooth_a_sphere_and_keep_cube_faces_flat():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    rng = np.random.default_rng(0)
    samp = sample_surface(sphere.vertices, sphere.faces, 200, rng)
    n = corner_smoothed_normals(sphere.vertices, sphere.faces, samp.face_ids, samp.barycentric)
    radial = samp.points / np.linalg.norm(samp.points, axis=1, keepdims=True)
    tri = sphere.vertices[sphere.faces[samp.face_ids]]
    flat = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flat /= np.linalg.norm(flat, axis=1, keepdims=True)
    err_smooth = np.arccos(np.clip((n * radial).sum(1), -1, 1)).mean()
    err_flat = np.arccos(np.clip((flat * radial).sum(1), -1, 1)).mean()
    assert err_smooth < 0.5 * err_flat
    box = trimesh.creation.box()  # 90-degree creases: normals stay the face normals
    samp = sample_surface(box.vertices, box.faces, 100, rng)
    n = corner_smoothed_normals(box.vertices, box.faces, samp.face_ids, samp.barycentric)
    np.testing.assert_allclose(n, box.face_normals[samp.face_ids], atol=1e-12)
