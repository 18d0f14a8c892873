"""Stage I losses (reference UMR section 1.10), on one predicted cloud at a time.

Neighbour *indices* come from a ``scipy.spatial.cKDTree`` (no gradient flows through an arg-min);
the loss *values* are then gathered and computed in torch, so autograd gives the exact gradient of
the same piecewise-smooth function that a dense ``torch.cdist`` version differentiates, at a fraction
of the cost (4096 x 4096: 288 ms dense against about 8 ms here, architecture notes pitfall 5).

* Chamfer (squared, symmetric), P (N, 3) predicted, Q (M, 3) target::

      L_c = mean_i min_j |p_i - q_j|^2 + mean_j min_i |p_i - q_j|^2

* Repulsion over the K nearest *other* predicted points, radius r (canonical units)::

      L_r = mean_{i, k <= K} exp(-|p_i - p_nn_k(i)|^2 / r^2)

* Edge smoothness of the residual field R (N, 3) over directed graph edges E (i, j)::

      L_e = mean_{(i, j) in E} |r_i - r_j|^2          (summed over x, y, z)

  For training, :class:`EdgeSmoothness` evaluates the same value as a quadratic form,
  ``L_e = tr(R^T L R) / |E|`` with the graph Laplacian ``L = sum_(i,j) (e_i - e_j)(e_i - e_j)^T``
  (a constant sparse matrix), and its gradient ``dL_e/dR = 2 L R / |E|``: one sparse product instead of
  gathering and scattering |E| = 131k rows (about 15x faster here).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import torch
from scipy.spatial import cKDTree

# the reference weights and repulsion settings live beside TrainSettings, which reads them without torch
from .train import REPULSION_K, REPULSION_RADIUS


def _numpy(x: torch.Tensor) -> np.ndarray:
    return x.detach().to(torch.float64).cpu().numpy()


def chamfer_loss(pred: torch.Tensor, target: torch.Tensor, target_tree: cKDTree | None = None) -> torch.Tensor:
    """Symmetric squared Chamfer ``L_c`` between pred (N, 3) and target (M, 3); scalar tensor.

    ``target_tree`` (a cKDTree of ``target``) may be passed in when the target is fixed across calls.
    """
    p = _numpy(pred)
    tree = target_tree if target_tree is not None else cKDTree(_numpy(target))
    _, to_target = tree.query(p, k=1)
    _, to_pred = cKDTree(p).query(_numpy(target), k=1)
    forward = (pred - target[torch.from_numpy(to_target)]).square().sum(-1).mean()
    backward = (pred[torch.from_numpy(to_pred)] - target).square().sum(-1).mean()
    return forward + backward


def repulsion_loss(pred: torch.Tensor, k: int = REPULSION_K, radius: float = REPULSION_RADIUS) -> torch.Tensor:
    """Repulsion ``L_r`` of pred (N, 3) over its k nearest other points; scalar tensor."""
    _, nn_idx = cKDTree(_numpy(pred)).query(_numpy(pred), k=k + 1)
    nn_idx = torch.from_numpy(nn_idx[:, 1:])  # drop the point itself (distance 0 comes first)
    d2 = (pred[:, None, :] - pred[nn_idx]).square().sum(-1)
    return torch.exp(-d2 / radius ** 2).mean()


def edge_smoothness_loss(residual: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
    """Edge term ``L_e`` of residual (N, 3) over edges (E, 2) int64; scalar tensor."""
    return (residual[edges[:, 0]] - residual[edges[:, 1]]).square().sum(-1).mean()


def edge_laplacian(edges: np.ndarray, n: int) -> sp.csr_matrix:
    """Laplacian (n, n) float64 of the directed edges (E, 2): ``sum_(i,j) (e_i - e_j)(e_i - e_j)^T``."""
    e = np.asarray(edges, dtype=np.int64)
    i, j = e[:, 0], e[:, 1]
    ones = np.ones(len(e))
    adj = sp.coo_matrix((ones, (i, j)), shape=(n, n)).tocsr()
    adj = adj + adj.T
    return (sp.diags(np.asarray(adj.sum(axis=1)).ravel()) - adj).tocsr()


class _QuadraticForm(torch.autograd.Function):
    """``sum(R * (L R)) / E`` for a constant symmetric sparse L; gradient ``2 L R / E``."""

    @staticmethod
    def forward(ctx, residual: torch.Tensor, lap: sp.csr_matrix, count: int) -> torch.Tensor:
        r = residual.detach().numpy()
        lr = torch.from_numpy(np.asarray(lap @ r, dtype=r.dtype))
        ctx.save_for_backward(lr)
        ctx.count = count
        return (residual.detach() * lr).sum() / count

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        (lr,) = ctx.saved_tensors
        return grad * (2.0 / ctx.count) * lr, None, None


class EdgeSmoothness:
    """``L_e`` of a residual (N, 3) float32 over fixed edges (E, 2), via the graph Laplacian (see module)."""

    def __init__(self, edges: np.ndarray, n: int) -> None:
        e = np.asarray(edges, dtype=np.int64)
        if e.ndim != 2 or e.shape[1] != 2 or len(e) == 0:
            raise ValueError(f"edges must be a non-empty (E, 2) array, got {e.shape}")
        self.count = len(e)
        self.laplacian = edge_laplacian(e, n).astype(np.float32)

    def __call__(self, residual: torch.Tensor) -> torch.Tensor:
        lap = self.laplacian if residual.dtype == torch.float32 else self.laplacian.astype(np.float64)
        return _QuadraticForm.apply(residual, lap, self.count)


def chamfer_loss_dense(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """``L_c`` with a dense ``torch.cdist`` (N, M) matrix: the brute-force reference for tests."""
    d2 = torch.cdist(pred, target).square()
    return d2.min(dim=1).values.mean() + d2.min(dim=0).values.mean()


def repulsion_loss_dense(pred: torch.Tensor, k: int = REPULSION_K, radius: float = REPULSION_RADIUS) -> torch.Tensor:
    """``L_r`` with a dense ``torch.cdist`` and ``topk``: the brute-force reference for tests."""
    d2 = torch.cdist(pred, pred).square()
    d2 = d2 + torch.diag(torch.full((len(pred),), float("inf"), dtype=pred.dtype))
    near = torch.topk(d2, k, dim=1, largest=False).values
    return torch.exp(-near / radius ** 2).mean()
