"""Shared test fixtures.

Real mocap lives in ``../shared/data`` (or ``$UMR_PIN_SHARED_DATA``); tests that need it skip
cleanly when it is absent.  The project itself never reads it at run time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest


def _shared_data() -> Path | None:
    env = os.environ.get("UMR_PIN_SHARED_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(Path(__file__).resolve().parents[2] / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Folder of the shared CMU clips and GMR outputs; skips the test when it is absent."""
    root = _shared_data()
    if root is None:
        pytest.skip("shared test data not found (set UMR_PIN_SHARED_DATA)")
    return root


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(0)


@pytest.fixture(autouse=True)
def _pinocchio_seed() -> None:
    """Pinocchio's own generator (``pin.randomConfiguration``) seeded before every test: a test's
    configurations then do not depend on the tests that ran before it in the process (one drew a
    pose whose pair distance broke the premise of tests/test_retarget_self_contact.py's
    test_activation in one CI run of 634)."""
    import pinocchio as pin

    pin.seed(0)


def finite_difference_jacobian(f, x: np.ndarray, eps: float = 1e-6, plus=None, ndx: int | None = None) -> np.ndarray:
    """Central finite-difference Jacobian of ``f`` at ``x``: (len(f(x)), ndx).

    ``plus(x, dx)`` is the retraction (e.g. ``lambda q, v: pin.integrate(model, q, v)``), default
    ``x + dx``; ``ndx`` is the tangent dimension (default ``len(x)``).
    """
    plus = plus or (lambda a, d: a + d)
    ndx = len(x) if ndx is None else ndx
    cols = []
    for k in range(ndx):
        d = np.zeros(ndx)
        d[k] = eps
        fp = np.asarray(f(plus(x, d)), dtype=float).reshape(-1)
        fm = np.asarray(f(plus(x, -d)), dtype=float).reshape(-1)
        cols.append((fp - fm) / (2 * eps))
    return np.stack(cols, axis=1)


@pytest.fixture
def fd_jacobian():
    """The shared finite-difference Jacobian check every block passes."""
    return finite_difference_jacobian


@pytest.fixture(scope="session")
def g1_urdf() -> tuple[str, list[str]]:
    """(urdf path, package_dirs) of example-robot-data's Unitree G1 29-dof; skips when not installed."""
    import site

    share = Path(site.getsitepackages()[0]) / "cmeel.prefix" / "share"
    urdf = share / "example-robot-data" / "robots" / "g1_description" / "urdf" / "g1_29dof_rev_1_0.urdf"
    if not urdf.is_file():
        pytest.skip("example-robot-data G1 URDF not installed")
    return str(urdf), [str(share)]


@pytest.fixture(scope="session")
def registry_robot():
    """``registry_robot(id)`` -> RobotModel of a registry robot, loaded once per test session.

    Loading reads the meshes (0.3-7 s per robot); files that only read a model can share it.
    Do not mutate the model you get (copy configurations before changing them).
    """
    from umr_pin.robot import RobotModel

    cache = {}

    def get(rid: str):
        if rid not in cache:
            cache[rid] = RobotModel.load(rid)
        return cache[rid]

    return get


@pytest.fixture(scope="session")
def identity_correspondence():
    """``identity_correspondence(robot)`` -> (surface, correspondence): the robot's own exterior
    surface as the source template, every surface point its own partner (scale 1, unsegmented).
    Only the attributes the Retargeter reads."""
    from types import SimpleNamespace

    from umr_pin.robot.surface import robot_surface

    def make(robot):
        surf = robot_surface(robot)
        n = surf.n_points
        corr = SimpleNamespace(
            key="identity-test", n_points=n, human_faces=surf.face_ids, human_bary=surf.barycentric,
            human_points=surf.points, segments=np.full(n, -1), robot_joint_ids=surf.joint_ids,
            robot_links=surf.link_names, robot_local_points=surf.local_points,
            robot_local_normals=surf.local_normals, robot_points=surf.points, robot_normals=surf.normals,
            robot_tpose=robot.tpose, human_height=robot.height, robot_height=robot.height, scale=1.0)
        return surf, corr

    return make


@pytest.fixture(scope="session")
def small_g1_correspondence(tmp_path_factory):
    """(robot, path) of a small, quickly trained Stage I correspondence of the Anny template on G1.

    N = 1024 points and 40 training steps: enough for end-to-end tests of the CLI and the batch, not
    for quality numbers (those are in scripts/bench.py).
    """
    import dataclasses

    from umr_pin.correspondence.build import build_correspondence
    from umr_pin.correspondence.train import TrainSettings
    from umr_pin.robot import RobotModel
    from umr_pin.sources.anny_body import AnnyBody

    root = tmp_path_factory.mktemp("corr")
    robot = RobotModel.load("g1")
    small = dataclasses.replace(TrainSettings.fast(), num_points=1024, steps=40)
    corr = build_correspondence(robot, AnnyBody.load(), small, cache_dir=root, progress=False)
    path = root / "g1_small.npz"
    corr.save(path)
    return robot, path
