"""Tests of umr_pin.correspondence.losses: k-d-tree losses against dense torch versions (value and gradient)."""

import numpy as np
import pytest
import torch

from umr_pin.correspondence.losses import (
    EdgeSmoothness,
    chamfer_loss,
    chamfer_loss_dense,
    edge_laplacian,
    edge_smoothness_loss,
    repulsion_loss,
    repulsion_loss_dense,
)


def _clouds(seed=0, n=300, m=250):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, 3, generator=g, dtype=torch.float64), torch.rand(m, 3, generator=g, dtype=torch.float64) * 1.3


def _value_and_grad(fn, x, *args):
    x = x.clone().requires_grad_(True)
    v = fn(x, *args)
    v.backward()
    return v.detach(), x.grad


def test_chamfer_matches_dense():
    p, q = _clouds()
    v, g = _value_and_grad(chamfer_loss, p, q)
    vd, gd = _value_and_grad(chamfer_loss_dense, p, q)
    torch.testing.assert_close(v, vd)
    torch.testing.assert_close(g, gd)
    assert float(chamfer_loss(q, q)) == 0.0


def test_chamfer_known_answer():
    p = torch.tensor([[0.0, 0, 0]], dtype=torch.float64)
    q = torch.tensor([[1.0, 0, 0], [0, 2.0, 0]], dtype=torch.float64)
    # forward: min distance^2 = 1; backward: mean(1, 4) = 2.5
    assert float(chamfer_loss(p, q)) == pytest.approx(3.5)


@pytest.mark.parametrize("k,r", [(8, 0.035), (3, 0.2)])
def test_repulsion_matches_dense(k, r):
    p, _ = _clouds(1)
    v, g = _value_and_grad(repulsion_loss, p, k, r)
    vd, gd = _value_and_grad(repulsion_loss_dense, p, k, r)
    torch.testing.assert_close(v, vd)
    torch.testing.assert_close(g, gd)


def test_edge_laplacian_form_matches_gather_and_fd(fd_jacobian):
    rng = np.random.default_rng(2)
    n = 40
    edges = np.stack([rng.integers(0, n, 200), rng.integers(0, n, 200)], 1)
    res = torch.randn(n, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    et = torch.from_numpy(edges)
    loss = EdgeSmoothness(edges, n)
    v, g = _value_and_grad(loss, res)
    vd, gd = _value_and_grad(edge_smoothness_loss, res, et)
    torch.testing.assert_close(v, vd)
    torch.testing.assert_close(g, gd)
    fd = fd_jacobian(lambda x: np.array([float(loss(torch.from_numpy(x.reshape(n, 3))))]), res.numpy().ravel())
    np.testing.assert_allclose(fd.ravel(), g.numpy().ravel(), atol=1e-7)
    lap = edge_laplacian(edges, n).toarray()
    np.testing.assert_allclose(lap.sum(1), 0.0, atol=1e-12)
    np.testing.assert_allclose(lap, lap.T)
