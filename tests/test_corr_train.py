"""Tests of umr_pin.correspondence.train: a sphere template learns a stretched ellipsoid, deterministically."""

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree

from umr_pin.correspondence.geodesic import geodesic_knn
from umr_pin.correspondence.losses import chamfer_loss_dense
from umr_pin.sampling import sample_even
from umr_pin.correspondence.train import TrainSettings, augment, train_correspondence
from umr_pin.errors import ConfigError, InputError

N = 512


@pytest.fixture(scope="module")
def pair():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.5)
    ellipsoid = sphere.copy().apply_scale([0.6, 1.4, 0.8])
    human = sample_even(sphere.vertices, sphere.faces, N, 0)
    robot = sample_even(ellipsoid.vertices, ellipsoid.faces, N, 1)
    nb = geodesic_knn(sphere.vertices, sphere.faces, human.points, human.face_ids, k=16)
    return human.points, robot.points, nb


def _chamfer(a, b):
    return float(chamfer_loss_dense(torch.from_numpy(np.asarray(a)), torch.from_numpy(np.asarray(b))))


def test_learns_the_ellipsoid_and_keeps_neighbours(pair):
    human, robot, nb = pair
    out, hist = train_correspondence(human, robot, nb, TrainSettings(num_points=N, steps=60), progress=False)
    assert out.shape == (N, 3) and hist["chamfer"].shape == (60,)
    before, after = _chamfer(human, robot), _chamfer(out, robot)
    assert after < before / 10
    # Neighbours stay neighbours: template neighbours end up about one output spacing apart,
    # far closer than random pairs of output points.
    _, tnb = cKDTree(human).query(human, k=7)
    spacing = cKDTree(out).query(out, k=2)[0][:, 1].mean()
    moved = np.linalg.norm(out[:, None] - out[tnb[:, 1:]], axis=-1).mean()
    random = np.linalg.norm(out[:, None] - out[np.random.default_rng(0).integers(0, N, (N, 6))], axis=-1).mean()
    assert moved < 3.0 * spacing < random / 3
    # Ordering: template x, y, z stay monotone with the output's (the warp is nearly a stretch).
    for axis in range(3):
        assert np.corrcoef(human[:, axis], out[:, axis])[0, 1] > 0.95


def test_same_seed_same_output_and_no_global_rng(pair):
    human, robot, nb = pair
    s = TrainSettings(num_points=N, steps=8, seed=3)
    torch.manual_seed(123)
    state = torch.get_rng_state()
    a, _ = train_correspondence(human, robot, nb, s, progress=False)
    assert torch.equal(torch.get_rng_state(), state)  # the caller's random state is untouched
    b, _ = train_correspondence(human, robot, nb, s, progress=False)
    np.testing.assert_array_equal(a, b)
    c, _ = train_correspondence(human, robot, nb, TrainSettings(num_points=N, steps=8, seed=4), progress=False)
    assert not np.array_equal(a, c)


def test_human_mode_returns_the_human_reconstruction(pair):
    human, robot, nb = pair
    out, hist = train_correspondence(human, robot, nb, TrainSettings(num_points=N, steps=5, train_human=True),
                                     progress=False)
    assert hist["human_side"].shape == (N, 3)
    assert _chamfer(hist["human_side"], human) < _chamfer(out, human)


def test_augment_rolls_about_forward_axis_only():
    x = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.3, 0.4]]])
    y = augment(x, TrainSettings(noise_sigma=0.0, permute=False), torch.Generator().manual_seed(0))
    torch.testing.assert_close(y[0, 0], x[0, 0])  # the forward axis is fixed
    torch.testing.assert_close(y[0, 1].norm(), x[0, 1].norm())
    angle = torch.atan2(y[0, 1, 2], y[0, 1, 1]) - torch.atan2(x[0, 1, 2], x[0, 1, 1])
    assert 0 < abs(float(angle)) <= 0.05


def test_bad_settings_and_inputs_are_rejected(pair):
    human, robot, nb = pair
    with pytest.raises(ConfigError):
        TrainSettings(lr=-1.0)
    with pytest.raises(InputError):
        train_correspondence(human, robot, nb[:10], TrainSettings(num_points=N, steps=1), progress=False)
    with pytest.raises(InputError):
        train_correspondence(human[:, :2], robot, nb, TrainSettings(num_points=N, steps=1), progress=False)
    with pytest.raises(InputError, match="num_points"):
        train_correspondence(human, robot, nb, TrainSettings(steps=1), progress=False)


def test_fast_schedule_and_edge_list_input(pair):
    human, robot, nb = pair
    fast = TrainSettings.fast(num_points=N)
    assert fast.steps < TrainSettings().steps and fast.num_points == N
    pairs = np.stack([np.repeat(np.arange(N), nb.shape[1]), nb.ravel()], 1)
    s = TrainSettings(num_points=N, steps=3)
    a, _ = train_correspondence(human, robot, nb, s, progress=False)
    b, _ = train_correspondence(human, robot, pairs, s, progress=False)
    np.testing.assert_array_equal(a, b)
