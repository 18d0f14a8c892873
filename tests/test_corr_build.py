"""Tests of umr_pin.correspondence.build and .correspondence: bindings, cache, determinism, save/load, command.

The robot tests use iCub (the registry robot with the cheapest surface) and the Anny template at
N = 256 with a few training steps: fast, and every property checked here holds at any N.
"""

import argparse
import dataclasses
import json

import numpy as np
import pytest
import trimesh

from umr_pin.correspondence import (
    Correspondence,
    TrainSettings,
    bind_to_mesh,
    build,
    build_correspondence,
    build_from_arrays,
    cache_path,
    interpolate,
    main_faces,
    sample_even,
)
from umr_pin.errors import InputError

SMALL = TrainSettings(num_points=256, steps=15, lr=3e-3, geodesic_k=8)


# ------------------------------------------------------------------------------- array-level step
@pytest.fixture(scope="module")
def shapes():
    human = trimesh.creation.icosphere(3, radius=0.5).apply_scale([0.5, 0.6, 1.7]).apply_translation([0, 0, 0.85])
    robot = trimesh.creation.icosphere(3, radius=0.5).apply_scale([0.4, 0.7, 1.3]).apply_translation([0, 0, 0.65])
    links = (robot.triangles_center[:, 2] > 0.65).astype(np.int64)
    samples = sample_even(robot.vertices, robot.faces, 256, 9000).points
    return human, robot, links, samples


def test_build_from_arrays_bindings(shapes):
    human, robot, links, samples = shapes
    r = build_from_arrays(human.vertices, human.faces, robot.vertices, robot.faces, links, samples, [0, 0, 0.65],
                          human_center=[0, 0, 0.85], settings=TrainSettings(num_points=256, steps=10, geodesic_k=8),
                          progress=False)
    assert r["segments"].tolist() == [-1] * 256
    np.testing.assert_allclose(interpolate(human.vertices, human.faces, r["human_faces"], r["human_bary"]),
                               r["human_points"], atol=1e-12)
    np.testing.assert_allclose(interpolate(robot.vertices, robot.faces, r["robot_faces"], r["robot_bary"]),
                               r["robot_points"], atol=1e-9)
    np.testing.assert_array_equal(r["robot_link_ids"], links[r["robot_faces"]])
    # Slots are ordered: the upper half of the human maps to the upper half of the robot.
    up_h = r["human_points"][:, 2] > 0.85
    assert np.mean((r["robot_points"][:, 2] > 0.65) == up_h) > 0.9
    assert r["human_height"] == pytest.approx(np.ptp(human.vertices[:, 2]))
    assert set(r["seconds"]) == {"sampling", "geodesic", "training", "binding"}
    with pytest.raises(InputError):
        build_from_arrays(human.vertices, human.faces, robot.vertices, robot.faces, links, samples, [0, 0, 0.65],
                          settings=TrainSettings(num_points=256, steps=1, geodesic_k=8), progress=False)


def test_main_faces_drops_small_components_only():
    body = trimesh.creation.icosphere(3, radius=0.5)
    eye = trimesh.creation.icosphere(1, radius=0.03).apply_translation([0.4, 0.1, 0.1])  # 0.36 % of the area
    mesh = trimesh.util.concatenate([body, eye])
    keep = main_faces(mesh.vertices, mesh.faces)
    assert keep[:len(body.faces)].all() and not keep[len(body.faces):].any()
    # A triangle soup of the same body (every face its own vertices) is one component after welding.
    soup = mesh.vertices[mesh.faces].reshape(-1, 3)
    keep_soup = main_faces(soup, np.arange(len(soup)).reshape(-1, 3))
    np.testing.assert_array_equal(keep_soup, keep)


# ---------------------------------------------------------------------------------- robot + anny
@pytest.fixture(scope="module")
def anny():
    from umr_pin.sources.anny_body import AnnyBody

    try:
        return AnnyBody.load()
    except InputError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="module")
def icub():
    from umr_pin.robot.model import RobotModel

    return RobotModel.load("icub")


@pytest.fixture(scope="module")
def built(icub, anny, tmp_path_factory):
    folder = tmp_path_factory.mktemp("corr")
    return build_correspondence(icub, anny, SMALL, cache_dir=folder, progress=False), folder


def test_bindings_round_trip(built, icub, anny):
    from umr_pin.robot.surface import robot_surface
    from umr_pin.sources.segments import INDEX

    c, _ = built
    assert c.n_points == 256 and c.robot_tpose.shape == (icub.nq,)
    # Human side: every point is its barycentric combination of its template triangle.
    np.testing.assert_allclose(interpolate(anny.template, anny.faces, c.human_faces, c.human_bary), c.human_points,
                               atol=1e-12)
    # Robot side: the joint-frame binding reproduces the world points and normals at the T-pose ...
    data = icub.forward(c.robot_tpose)
    H = np.array([M.homogeneous for M in data.oMi])[c.robot_joint_ids]
    np.testing.assert_allclose(np.einsum("nij,nj->ni", H[:, :3, :3], c.robot_local_points) + H[:, :3, 3],
                               c.robot_points, atol=1e-10)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", H[:, :3, :3], c.robot_local_normals), c.robot_normals,
                               atol=1e-10)
    np.testing.assert_allclose(np.linalg.norm(c.robot_normals, axis=1), 1.0, atol=1e-9)
    # ... and the points lie on the exterior mesh: re-binding a bound point gives itself, on the same link.
    surf = robot_surface(icub, n_points=256, seed=build.ROBOT_SEED)
    again = bind_to_mesh(c.robot_points, surf.mesh_vertices, surf.mesh_faces)
    assert again.distance.max() < 1e-9
    np.testing.assert_array_equal(surf.mesh_joint_ids[again.face_ids], c.robot_joint_ids)
    # Labels: segment labels of the Anny template, none on the eyes (small components are not sampled).
    assert (c.segments >= 0).all() and INDEX["head"] in c.segments
    keep = main_faces(anny.template, anny.faces)
    assert keep[c.human_faces].all() and not keep.all()
    assert c.scale == pytest.approx(c.robot_height / c.human_height)
    assert c.robot_height == pytest.approx(icub.height, rel=0.02)


def test_save_load_round_trip_and_robot_check(built, icub, tmp_path):
    c, folder = built
    path = tmp_path / "c.npz"
    c.save(path)
    back = Correspondence.load(path, expected_key=c.key)
    for name in c.__dataclass_fields__:
        a, b = getattr(c, name), getattr(back, name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
            assert a.dtype.kind == b.dtype.kind, name
        else:
            assert a == b, name
    with pytest.raises(InputError, match="other inputs"):
        Correspondence.load(path, expected_key="0" * 64)
    c.check_robot(icub)
    renamed = dataclasses.replace(c, robot_links=np.where(c.robot_links == c.robot_links[0], "no_such_link",
                                                           c.robot_links))
    with pytest.raises(InputError, match="no_such_link"):
        renamed.check_robot(icub)
    from umr_pin.robot.model import RobotModel

    with pytest.raises(InputError, match="rebuild"):
        c.check_robot(RobotModel.load("g1"))
    # The quality report next to the cache and in the object.
    report = json.loads(cache_path(icub.id, c.template_hash, folder).with_suffix(".json").read_text())
    for key in ("chamfer", "coverage", "semantic", "uncovered_links", "seconds", "cache_path", "cache_key"):
        assert key in report, key
    assert report["cache_key"] == c.key == c.quality["cache_key"]
    assert set(report["seconds"]) >= {"sampling", "geodesic", "training", "binding"}
    assert 0 < report["chamfer"] < 0.05 and 0 < report["coverage"] <= 1


def test_cache_reuse_invalidation_and_determinism(built, icub, anny, monkeypatch):
    from umr_pin.robot.model import RobotModel

    c, folder = built
    path = cache_path(icub.id, c.template_hash, folder)
    real_train = build.train_correspondence
    calls = []

    def counting(*a, **k):
        calls.append(1)
        return real_train(*a, **k)

    monkeypatch.setattr(build, "train_correspondence", counting)
    again = build_correspondence(icub, anny, SMALL, cache_dir=folder, progress=False)
    assert not calls and again.key == c.key  # reused
    # Another T-pose (one joint moved by 0.05 rad): another key, the stale file is not used.
    moved = RobotModel.load("icub")
    q = icub.tpose.copy()
    q[7 + moved.joint_names.index("l_elbow")] += 0.05
    moved.__dict__["tpose"] = q  # the T-pose is a cached property: override this instance's value
    other = build_correspondence(moved, anny, SMALL, cache_dir=folder, progress=False)
    assert len(calls) == 1 and other.key != c.key
    np.testing.assert_array_equal(other.robot_tpose, q)
    # Determinism: rebuilding the original inputs (force) gives bit-identical arrays.
    fresh = build_correspondence(icub, anny, SMALL, cache_dir=folder, force=True, progress=False)
    assert len(calls) == 2 and fresh.key == c.key
    for name in ("human_faces", "human_bary", "robot_joint_ids", "robot_local_points", "robot_normals"):
        np.testing.assert_array_equal(getattr(fresh, name), getattr(c, name))
    assert Correspondence.load(path).key == c.key  # the file again holds the original inputs' result
    # A different seed changes the answer (so the determinism check above can fail).
    seeded = build_correspondence(icub, anny, dataclasses.replace(SMALL, seed=1), cache_dir=folder,
                                  progress=False)
    assert seeded.key != c.key and not np.array_equal(seeded.robot_local_points, c.robot_local_points)
    # The centring is part of the key too; an unknown one is refused.
    mid = build_correspondence(icub, anny, SMALL, cache_dir=folder, progress=False, centre="mid-height")
    assert mid.key not in (c.key, seeded.key) and mid.quality["centre"] == "mid-height"
    with pytest.raises(InputError, match="centre"):
        build_correspondence(icub, anny, SMALL, cache_dir=folder, progress=False, centre="navel")


def test_command_end_to_end(built, tmp_path, capsys):
    from umr_pin.commands import correspondence as cmd

    report = tmp_path / "report.json"
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    args = parser.parse_args(["--robot", "icub", "--points", "256", "--steps", "5", "--report", str(report),
                              "--cache-dir", str(tmp_path / "cache")])
    assert cmd.run(args) == 0
    out = capsys.readouterr().out
    assert "built" in out and "semantic" in out
    data = json.loads(report.read_text())
    assert data["n_points"] == 256 and data["steps"] == 5 and data["robot"] == "icub"
    stored = Correspondence.load(data["cache_path"], expected_key=data["cache_key"])
    assert stored.n_points == 256
    assert stored.key == data["cache_key"] and str(tmp_path / "cache") in data["cache_path"]
    assert cmd.run(args) == 0 and "reused" in capsys.readouterr().out
    with pytest.raises(InputError, match="--points"):
        cmd.run(parser.parse_args(["--robot", "icub", "--points", "3"]))


def test_unsegmented_source(built, icub, anny):
    from umr_pin.sources.motion import SurfaceMotion

    c, folder = built
    bare = SurfaceMotion(template=anny.template, faces=anny.faces, segments=None, fps=30.0, n_frames=1,
                         pose_fn=lambda ids: np.repeat(anny.template[None], len(ids), axis=0))
    u = build_correspondence(icub, bare, SMALL, cache_dir=folder, progress=False)
    assert (u.segments == -1).all() and u.quality["semantic"] == {} and u.quality["semantic_ok"] is None
    assert u.template_hash != c.template_hash and u.key != c.key
    assert u.human_height == pytest.approx(c.human_height)


def test_command_bvh_source_uses_the_anny_template(shared_data, tmp_path, capsys):
    from umr_pin.commands import correspondence as cmd

    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    common = ["--robot", "icub", "--points", "256", "--steps", "3", "--cache-dir", str(tmp_path)]
    assert cmd.run(parser.parse_args(common)) == 0 and "built" in capsys.readouterr().out
    bvh = min((shared_data / "bvh").glob("*.bvh"))
    assert cmd.run(parser.parse_args(common + ["--source", str(bvh)])) == 0
    assert "reused" in capsys.readouterr().out  # a BVH drives Anny: the same Stage I template and cache
    with pytest.raises(InputError, match="does not exist"):
        cmd.run(parser.parse_args(common + ["--source", str(tmp_path / "missing.bvh")]))


def test_command_mesh_sequence_source_uses_its_own_template(anny, tmp_path, capsys):
    from umr_pin.commands import correspondence as cmd

    seq = tmp_path / "seq.npz"
    np.savez(seq, vertices=np.repeat(anny.template[None], 2, axis=0), faces=anny.faces, fps=np.asarray(30.0))
    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    report = tmp_path / "r.json"
    assert cmd.run(parser.parse_args(["--robot", "icub", "--points", "256", "--steps", "3", "--source", str(seq),
                                      "--cache-dir", str(tmp_path), "--report", str(report)])) == 0
    assert "unsegmented source" in capsys.readouterr().out
    data = json.loads(report.read_text())
    assert data["semantic"] == {} and data["source"] == str(seq)


def test_a_cached_correspondence_loads_without_torch(small_g1_correspondence):
    """The cache key's torch version comes from the package metadata; a cache hit never imports
    torch (1.6-2.3 s of a `umr-pin retarget` call)."""
    import subprocess
    import sys

    import torch

    assert build._torch_version() == torch.__version__
    _, path = small_g1_correspondence
    code = (
        "import dataclasses, sys\n"
        "from umr_pin.correspondence.build import build_correspondence\n"
        "from umr_pin.correspondence.train import TrainSettings\n"
        "from umr_pin.robot import RobotModel\n"
        "from umr_pin.sources.anny_body import AnnyBody\n"
        "small = dataclasses.replace(TrainSettings.fast(), num_points=1024, steps=40)\n"
        "body = AnnyBody.load()\n"
        "assert 'torch' not in sys.modules, 'the body template imported torch'\n"
        f"c = build_correspondence(RobotModel.load('g1'), body, small, cache_dir={str(path.parent)!r}, progress=False)\n"
        "print(c.n_points, 'torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1024", "False"], out.stdout
