"""Tests of umr_pin.correspondence.network: zero start, exact sparse max-pool backward, invariances."""

import torch

from umr_pin.correspondence.network import TemplateResidualAE


def _model(n=64, sparse=True, seed=0):
    g = torch.Generator().manual_seed(seed)
    template = torch.rand(n, 3, generator=g)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        m = TemplateResidualAE(template, sparse_backward=sparse)
    return m, template


def test_starts_at_the_template():
    m, template = _model()
    recon, res = m(torch.randn(2, 100, 3))
    assert recon.shape == (2, 64, 3)
    torch.testing.assert_close(recon, template.expand(2, -1, -1), rtol=0, atol=0)
    assert (res == 0).all()


def test_sparse_backward_equals_dense_max_pool_gradient():
    """In float64: the two backwards sum in different orders, and in float32 one parameter
    gradient of 8192 differed by 2.2e-4 relative on an AMD EPYC (none on the AVX-512 machine
    before); in float64 they agree to ~1e-14."""
    torch.manual_seed(1)
    dense, _ = _model(sparse=False)
    sparse, _ = _model(sparse=True)
    sparse.load_state_dict(dense.state_dict())
    for m in (dense, sparse):  # a non-zero last layer so every parameter receives a gradient
        torch.nn.init.normal_(m.decoder[-1].weight, generator=torch.Generator().manual_seed(2))
        m.double()
    x = torch.randn(2, 300, 3, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    w = torch.randn(2, 64, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64)
    grads = []
    for m in (dense, sparse):
        xi = x.clone().requires_grad_(True)
        recon, _ = m(xi)
        (recon * w).sum().backward()
        grads.append([xi.grad] + [p.grad for p in m.parameters()])
    for a, b in zip(*grads):
        torch.testing.assert_close(a, b, rtol=1e-9, atol=1e-12)
    assert grads[1][0].abs().sum(-1).gt(0).sum() <= 2 * 1024  # only winning points get a gradient


def test_point_order_and_batch_do_not_matter():
    m, _ = _model()
    torch.nn.init.normal_(m.decoder[-1].weight, generator=torch.Generator().manual_seed(5))
    x = torch.randn(2, 200, 3, generator=torch.Generator().manual_seed(6))
    perm = torch.randperm(200, generator=torch.Generator().manual_seed(7))
    with torch.no_grad():
        a = m(x)[0]
        b = m(x[:, perm])[0]
        c = m(x[1:])[0]
    torch.testing.assert_close(a, b)
    torch.testing.assert_close(a[1:], c)  # LayerNorm: a cloud's output does not depend on the batch
    m.train()
    torch.testing.assert_close(m(x)[0].detach(), a)  # same in train and eval mode
